"""``edgeseg profile --accuracy``: mIU against latency over the variants of an export folder.

Each ONNX file of a folder (its variant name from the metadata, else the file stem) × CRF
settings (for files with the CRF as a stage: every requested iteration count, 0 = off) on a
labelled dataset at its own size → mIU, trimap mIU (20 px band, thesis § 4.2.1), PA and p50
latency per row, and the Pareto front (rows no other row beats on both latency and mIU).
Reports: ``accuracy.json`` / ``accuracy.md`` / ``pareto.png``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.benchmarks.runtime_profile import save_png, write_report
from edgeseg.errors import InputError
from edgeseg.evaluation.metrics import ConfusionAccumulator
from edgeseg.reports.report import environment_info, markdown_table
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.model_file import read_pipeline_metadata
from edgeseg.runtime.segmenter import Segmenter


def model_files(path: str | Path) -> list[Path]:
    """The ONNX files of an export folder (sorted), or ``[path]`` for one file."""
    path = Path(path)
    if path.is_file():
        return [path]
    files = sorted(path.glob("*.onnx")) if path.is_dir() else []
    if not files:
        raise InputError(f"--model: expected an ONNX file or a folder of them, got {path}")
    return files


def profile_accuracy(models: Sequence[Path], data: str | Path, *, split: str | None = "test",
                     crf_iterations: Sequence[int | None] = (0, None), threads: int | None = 2,
                     engine: str = "auto", max_frames: int = 0, zoom: float = 1.0,
                     progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """mIU, trimap mIU and p50 latency of every model × CRF setting on a labelled dataset.

    Models with the CRF as a stage get one row per ``crf_iterations`` entry (0 = CRF off,
    None = the model's own iterations, as the runtime runs it); others one row. Frames are
    used at their own size (labels compared at that size); the
    trimap band is 20 px wide (thesis § 4.2.1).
    """
    from edgeseg.data.reader import DatasetReader

    reader = DatasetReader(data, split=split)
    count = len(reader) if max_frames <= 0 else min(max_frames, len(reader))
    if count == 0:
        raise InputError(f"{data}: expected labelled frames in split {split!r}, got none")
    frames = [reader[i] for i in range(count)]
    rows = []
    for path in models:
        meta = read_pipeline_metadata(path)
        if tuple(reader.info.class_names) != meta.class_names:
            raise InputError(f"{path}: expected the dataset's classes "
                             f"{list(reader.info.class_names)}, got {list(meta.class_names)}")
        settings = list(crf_iterations) if meta.crf.placement == "stage" else [None]
        for iterations in settings:
            seg = Segmenter.from_onnx(path, RuntimeConfig(engine=engine, threads=threads,
                                                          crf_iterations=iterations, zoom=zoom,
                                                          plane_policy="per_frame"))
            accumulator = ConfusionAccumulator(meta.class_names, meta.profile.classes.ignore_index,
                                               (20.0,))
            seg(frames[0])  # warm-up
            totals = []
            for frame in frames:
                result = seg(frame)
                totals.append(result.timings_ms["total"])
                accumulator.add(frame.labels, result.labels)
            scores = accumulator.scores()
            crf_label = {"graph": "in graph", "none": "none"}.get(
                meta.crf.placement, f"stage, {seg.crf_iterations} it." if seg.crf_iterations
                else "off")
            row = {"variant": meta.variant or path.stem, "file": path.name, "crf": crf_label,
                   "engine": seg.engine.name, "mIU": scores["mIU"],
                   "trimap_mIU": scores["trimap"]["20"]["mIU"], "PA": scores["PA"],
                   "p50_ms": float(np.median(totals)),
                   "size_mb": path.stat().st_size / 1e6}
            rows.append(row)
            if progress is not None:
                progress(f"{row['variant']} ({row['crf']}): mIU {row['mIU']:.3f}, p50 "
                         f"{row['p50_ms']:.1f} ms")
    for row, optimal in zip(rows, pareto_flags([(r["p50_ms"], r["mIU"]) for r in rows])):
        row["pareto"] = optimal
    size = frames[0].size
    return {"command": "profile --accuracy", "data": str(data), "split": split, "frames": count,
            "input_size": [size[1], size[0]], "threads": threads, "zoom": zoom, "rows": rows,
            "environment": environment_info()}


def pareto_flags(points: Sequence[tuple[float, float]]) -> list[bool]:
    """For (latency, accuracy) points: True where no other point is at least as fast and at
    least as accurate and strictly better in one of the two (the Pareto front)."""
    return [not any(t <= latency and a >= accuracy and (t < latency or a > accuracy)
                    for t, a in points) for latency, accuracy in points]


def accuracy_markdown(report: dict[str, Any]) -> str:
    """The accuracy table (Pareto-optimal rows marked)."""
    rows = [[r["variant"], r["crf"], r["engine"], f"{r['mIU']:.3f}",
             "n/a" if r["trimap_mIU"] is None else f"{r['trimap_mIU']:.3f}", r["p50_ms"],
             r["size_mb"], "yes" if r["pareto"] else ""] for r in report["rows"]]
    return (f"# edgeseg profile --accuracy\n\n{report['frames']} frames of `{report['data']}` "
            f"({report['split']}), {report['input_size'][0]}x{report['input_size'][1]} in and "
            f"out, {report['threads']} thread(s).\n\n"
            + markdown_table(["variant", "CRF", "engine", "mIU", "trimap mIU", "p50 ms", "MB",
                              "Pareto"], rows))


def plot_pareto(report: dict[str, Any], path: Path) -> Path:
    """mIU against p50 latency, one point per row, the Pareto front joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for r in report["rows"]:
        ax.plot(r["p50_ms"], r["mIU"], "o", color="tab:blue" if r["pareto"] else "tab:gray")
        ax.annotate(f"{r['variant']} ({r['crf']})", (r["p50_ms"], r["mIU"]), fontsize=7,
                    xytext=(4, 3), textcoords="offset points")
    front = sorted((r for r in report["rows"] if r["pareto"]), key=lambda r: r["p50_ms"])
    ax.plot([r["p50_ms"] for r in front], [r["mIU"] for r in front], "-", color="tab:blue",
            alpha=0.5, label="Pareto front")
    ax.set_xlabel("p50 latency per frame [ms]")
    ax.set_ylabel("mIU")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{report['frames']} frames, {report['input_size'][0]}x{report['input_size'][1]}")
    return save_png(fig, path)


def write_accuracy(out: Path, report: dict[str, Any]) -> list[Path]:
    """accuracy.json, accuracy.md and pareto.png (the PNG only where matplotlib is installed)."""
    return write_report(out, "accuracy", report, accuracy_markdown, ("pareto.png", plot_pareto))
