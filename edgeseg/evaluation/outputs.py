"""The files ``edgeseg eval`` writes: JSON (schema in docs/training.md), CSV, Markdown, the
trimap curve (thesis fig. 4.4 / Kohli et al.: accuracy over band widths) and overlays."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write, atomic_write_png, atomic_write_text
from edgeseg.evaluation.runner import EvalResult
from edgeseg.reports.report import environment_info, markdown_table, write_json

SCHEMA = "edgeseg-eval/1"
SUMMARY_KEYS = ("PA", "mPA", "mIU", "fwIU", "mFP")


def eval_report(result: EvalResult, *, model: str, model_kind: str, data: str, split: str
                ) -> dict[str, Any]:
    """The JSON document: metadata first, then the metrics of ``result``."""
    s = result.scores
    width = f"{s['trimap_width_px']:g}"
    report: dict[str, Any] = {
        "schema": SCHEMA, "model": model, "model_kind": model_kind, "data": data, "split": split,
        "frames": result.frames, "seconds": round(result.seconds, 3),
        "class_names": list(s["per_class"]),
    }
    report.update({key: s[key] for key in SUMMARY_KEYS})
    report["pixels"] = s["pixels"]
    report["per_class"] = s["per_class"]
    report["trimap_width_px"] = s["trimap_width_px"]
    report["trimap_mPA"] = s["trimap"][width]["mPA"]
    report["trimap_mIU"] = s["trimap"][width]["mIU"]
    report["trimap"] = s["trimap"]
    report["trimap_per_class"] = s["trimap_per_class"]
    report["confusion"] = s["confusion"]
    report["environment"] = environment_info()
    return report


def _num(value: float | None) -> str:
    return "" if value is None else f"{value:.6f}"


def metrics_csv(report: dict[str, Any]) -> str:
    """One row per class (PA, IU, FPR, pixels, trimap PA/IU) and a ``mean`` row."""
    width = f"{report['trimap_width_px']:g}"
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["class", "PA", "IU", "FPR", "pixels", f"trimap{width}_PA", f"trimap{width}_IU"])
    for name, row in report["per_class"].items():
        band = report["trimap_per_class"][name]
        writer.writerow([name, _num(row["PA"]), _num(row["IU"]), _num(row["FPR"]), row["pixels"],
                         _num(band["PA"]), _num(band["IU"])])
    writer.writerow(["mean", _num(report["mPA"]), _num(report["mIU"]), _num(report["mFP"]),
                     report["pixels"], _num(report["trimap_mPA"]), _num(report["trimap_mIU"])])
    return buffer.getvalue()


def metrics_markdown(report: dict[str, Any]) -> str:
    """Summary, per-class and trimap-width tables (cf. thesis tables 4.8 and 4.9)."""
    width = f"{report['trimap_width_px']:g}"
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    lines = [f"# Evaluation: {Path(report['model']).name} on {report['split']}", "",
             f"Model `{report['model']}` ({report['model_kind']}), data `{report['data']}`, split "
             f"`{report['split']}`: {report['frames']} frame(s), {report['pixels']:,} labelled "
             f"pixels, {report['seconds']:.1f} s.", ""]
    lines.append(markdown_table(["PA", "mPA", "mIU", "fwIU", "mFP", f"trimap {width}px mPA",
                                 f"trimap {width}px mIU"],
                                [[fmt(report[k]) for k in SUMMARY_KEYS]
                                 + [fmt(report["trimap_mPA"]), fmt(report["trimap_mIU"])]]))
    rows = [[name, fmt(r["PA"]), fmt(r["IU"]), fmt(r["FPR"]),
             fmt(report["trimap_per_class"][name]["PA"]), fmt(report["trimap_per_class"][name]["IU"]),
             f"{r['pixels']:,}"] for name, r in report["per_class"].items()]
    lines += ["", markdown_table(["class", "PA", "IU", "FPR", f"trimap {width}px PA",
                                  f"trimap {width}px IU", "pixels"], rows)]
    rows = [[f"{w} px", fmt(v["PA"]), fmt(v["mPA"]), fmt(v["mIU"])]
            for w, v in report["trimap"].items()]
    lines += ["", markdown_table(["trimap band", "PA", "mPA", "mIU"], rows)]
    return "\n".join(lines) + "\n"


def plot_trimap(report: dict[str, Any], path: Path) -> Path:
    """mPA and mIU inside the trimap band over band widths, whole-image values dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    widths = [float(w) for w in report["trimap"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, colour in (("mIU", "tab:blue"), ("mPA", "tab:orange")):
        values = [report["trimap"][w][key] for w in report["trimap"]]
        ax.plot(widths, [float("nan") if v is None else v for v in values], "o-", color=colour,
                label=f"trimap {key}")
        if report[key] is not None:
            ax.axhline(report[key], color=colour, ls="--", lw=1, label=f"whole image {key}")
    ax.set_xscale("log")
    ax.set_xticks(widths)
    ax.set_xticklabels([f"{w:g}" for w in widths])
    ax.set_xlabel("trimap band width [px]")
    ax.set_ylabel("score")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{Path(report['model']).name}: {report['split']}, {report['frames']} frame(s)")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100))
    plt.close(fig)
    return path


def write_eval_outputs(out: Path, report: dict[str, Any], result: EvalResult) -> list[Path]:
    """metrics.json, metrics.csv, metrics.md, trimap.png and overlays/<frame>.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_json(out / "metrics.json", report),
             atomic_write_text(out / "metrics.csv", metrics_csv(report)),
             atomic_write_text(out / "metrics.md", metrics_markdown(report)),
             plot_trimap(report, out / "trimap.png")]
    for name, image in result.overlays:
        paths.append(atomic_write_png(out / "overlays" / f"{name}.png", image))
    return paths
