"""Side-by-side evaluation of several models on one split: the ablation tables of docs/results.md
(the analogue of thesis tables 4.4, 4.7, 4.8 and A.2).

Every model (checkpoint or ONNX) runs through ``edgeseg eval``'s code path
(``evaluate_split``) on the same frames; the table has the thesis's metrics (PA, mPA, mIU,
fwIU, mFP, trimap mIU at 20 px) and per-class IU, and a PNG compares mIU and trimap mIU.

Run: ``python -m edgeseg.benchmarks.ablation --data DIR --split test --out DIR
NAME=PATH [NAME=PATH ...]`` → ``ablation.json``, ``ablation.md``, ``ablation.png``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write, atomic_write_text
from edgeseg.errors import InputError
from edgeseg.reports.report import markdown_table, write_json

SUMMARY = ("PA", "mPA", "mIU", "fwIU", "mFP", "trimap_mIU")


def parse_named_models(items: Sequence[str]) -> list[tuple[str, Path]]:
    """``["RGB=runs/a/model.pt", …]`` → ``[("RGB", Path(...)), …]``; names must be unique."""
    named = []
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise InputError(f"expected NAME=PATH, got {item!r}")
        named.append((name, Path(path)))
    names = [n for n, _ in named]
    if len(set(names)) != len(names):
        raise InputError(f"expected unique model names, got {names}")
    return named


def compare_models(models: Sequence[tuple[str, Path]], data: Path, split: str, *,
                   max_frames: int = 0, progress: bool = True) -> list[dict[str, Any]]:
    """One row per model: its name, path, the summary metrics and per-class IU."""
    from edgeseg.data.reader import DatasetReader
    from edgeseg.evaluation.outputs import eval_report
    from edgeseg.evaluation.predictors import open_model
    from edgeseg.evaluation.runner import evaluate_split

    reader = DatasetReader(data, split=split, validate=True)
    rows = []
    for name, path in models:
        predictor = open_model(path)
        result = evaluate_split(predictor, reader, overlay_frames=0, max_frames=max_frames,
                                progress=progress)
        report = eval_report(result, model=str(path), model_kind=predictor.kind, data=str(data),
                             split=split)
        rows.append({"name": name, "model": str(path), "frames": result.frames,
                     **{key: report[key] for key in SUMMARY},
                     "IU": {c: v["IU"] for c, v in report["per_class"].items()}})
    return rows


def ablation_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The comparison table: summary metrics, then IU per class."""
    classes = list(rows[0]["IU"]) if rows else []
    headers = ["model", *SUMMARY[:-1], "trimap mIU (20 px)", *(f"IU {c}" for c in classes)]
    table = [[r["name"], *(_cell(r[k]) for k in SUMMARY), *(_cell(r["IU"][c]) for c in classes)]
             for r in rows]
    return markdown_table(headers, table)


def _cell(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def plot_ablation(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Grouped bars of mIU and trimap mIU per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(rows)), 3.6))
    for offset, key, label in ((-0.2, "mIU", "mIU"), (0.2, "trimap_mIU", "trimap mIU (20 px)")):
        ax.bar(x + offset, [r[key] or 0.0 for r in rows], width=0.4, label=label)
    ax.set_xticks(x, [r["name"] for r in rows], rotation=20, ha="right")
    ax.set_ylim(0, 1)
    ax.set_ylabel("score")
    ax.legend(loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", metavar="NAME=PATH", help="checkpoint or .onnx")
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--split", default="test", help="split (default test)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--max-frames", type=int, default=0, help="first N frames (0 = all)")
    args = parser.parse_args(argv)
    models = parse_named_models(args.models)
    rows = compare_models(models, args.data, args.split, max_frames=args.max_frames)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "ablation.json", {"data": str(args.data), "split": args.split,
                                            "rows": rows})
    table = ablation_markdown(rows)
    atomic_write_text(args.out / "ablation.md", table + "\n")
    plot_ablation(rows, args.out / "ablation.png")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
