"""A stage's training log: per-step loss and learning rate, per-validation metrics.

The rows live in memory and inside every checkpoint (so a resumed run's log is exactly the
uninterrupted run's); the CSV files and the learning-curve PNG are rewritten atomically from
them: ``train_log.csv`` (step, lr, loss, seconds), ``val_log.csv`` (step, PA, mPA, mIU, fwIU,
mFP, trimap mPA/mIU, then PA_<class> and IU_<class> per class, the numbers the thesis
watched to catch neglected classes) and ``curves.png``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write, atomic_write_text

TRAIN_COLUMNS = ("step", "lr", "loss", "seconds")


def validation_row(step: int, scores: dict[str, Any], class_names: Sequence[str],
                   trimap_width_px: float) -> dict[str, Any]:
    """One ``val_log.csv`` row from ``ConfusionAccumulator.scores()``."""
    band = scores["trimap"].get(f"{trimap_width_px:g}", {})
    row: dict[str, Any] = {"step": step}
    for key in ("PA", "mPA", "mIU", "fwIU", "mFP"):
        row[key] = scores[key]
    row["trimap_mPA"] = band.get("mPA")
    row["trimap_mIU"] = band.get("mIU")
    for name in class_names:
        row[f"PA_{name}"] = scores["per_class"][name]["PA"]
        row[f"IU_{name}"] = scores["per_class"][name]["IU"]
    return row


def _csv_text(rows: list[dict[str, Any]], columns: Sequence[str]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    return buffer.getvalue()


class TrainLog:
    """Rows of one stage; ``write(folder)`` refreshes its CSVs (and ``plot`` the PNG)."""

    def __init__(self, class_names: Sequence[str], train_rows: list[dict[str, Any]] | None = None,
                 val_rows: list[dict[str, Any]] | None = None) -> None:
        self.class_names = tuple(class_names)
        self.train_rows = list(train_rows or [])
        self.val_rows = list(val_rows or [])

    @property
    def val_columns(self) -> list[str]:
        """Columns of ``val_log.csv``."""
        head = ["step", "PA", "mPA", "mIU", "fwIU", "mFP", "trimap_mPA", "trimap_mIU"]
        return head + [f"{m}_{n}" for n in self.class_names for m in ("PA", "IU")]

    def state(self) -> dict[str, Any]:
        """Plain data for the checkpoint's ``extra``."""
        return {"train": self.train_rows, "val": self.val_rows}

    def write(self, folder: Path) -> None:
        """Rewrite ``train_log.csv`` and ``val_log.csv`` in ``folder``."""
        atomic_write_text(folder / "train_log.csv", _csv_text(self.train_rows, TRAIN_COLUMNS))
        atomic_write_text(folder / "val_log.csv", _csv_text(self.val_rows, self.val_columns))

    def plot(self, path: Path, title: str) -> bool:
        """Learning curves: loss (left), validation mIU/mPA and per-class IU (right).

        Returns False (and draws nothing) when matplotlib is not installed: the CSV logs
        hold the same numbers, so a missing plotting library never stops a run.
        """
        try:
            import matplotlib
        except ImportError:
            return False

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
        if self.train_rows:
            left.plot([r["step"] for r in self.train_rows], [r["loss"] for r in self.train_rows],
                      lw=1, color="tab:blue")
        left.set_xlabel("step")
        left.set_ylabel("training loss")
        left.set_yscale("log" if self.train_rows and min(r["loss"] for r in self.train_rows) > 0
                        else "linear")
        left.grid(alpha=0.3)
        steps = [r["step"] for r in self.val_rows]
        for key, style in (("mIU", "k-"), ("mPA", "k--"), ("trimap_mIU", "k:")):
            values = [r.get(key) for r in self.val_rows]
            if any(v is not None for v in values):
                right.plot(steps, [float("nan") if v is None else v for v in values], style,
                           lw=2, label=key, marker="o", ms=3)
        for name in self.class_names:
            values = [r.get(f"IU_{name}") for r in self.val_rows]
            if any(v is not None for v in values):
                right.plot(steps, [float("nan") if v is None else v for v in values], lw=1,
                           label=f"IU {name}", marker=".", ms=3)
        right.set_xlabel("step")
        right.set_ylabel("validation")
        right.set_ylim(0, 1)
        right.grid(alpha=0.3)
        if self.val_rows:
            right.legend(fontsize=7, ncol=2, loc="lower right")
        fig.suptitle(title)
        fig.tight_layout()
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100))
        plt.close(fig)
        return True
