"""The driver of ``edgeseg eval`` over many datasets: parts of datasets as tasks, their
confusion matrices summed in a fixed order (dataset, then part), scored once.

Sums, not means: the merged metrics are those of one evaluation over all the frames, exactly
(integer matrices; ``tests/test_cluster.py`` checks it). The overlays are those of the first
frames scored, as in one pass.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeseg.cluster.fleet_run import WorkerStats, finished_tasks
from edgeseg.cluster.tasks import DatasetPart, EvalSettings, TaskReport, evaluate_part
from edgeseg.errors import InputError


@dataclass(frozen=True)
class ManyEvalRun:
    """The merged result, its JSON report (``job``: executor, workers, failures), the files."""

    result: Any
    report: dict[str, Any]
    files: list[Path]
    failed: dict[str, str]


def plan_dataset_parts(datasets: Sequence[Path], split: str, *, chunk_frames: int = 0,
                       max_frames: int = 0) -> list[DatasetPart]:
    """Parts of ``chunk_frames`` frames (0: one per dataset) of the split of each dataset, in
    order; ``max_frames`` > 0 keeps the first that many frames of all datasets together.
    Each dataset is validated here, once (the parts then read it without checking again)."""
    from edgeseg.data.reader import DatasetReader

    if chunk_frames < 0 or max_frames < 0:
        raise InputError(f"--chunk-frames/--max-frames: expected counts of at least 0, got "
                         f"{chunk_frames} and {max_frames}")
    parts: list[DatasetPart] = []
    left = max_frames if max_frames > 0 else None
    for data in datasets:
        count = len(DatasetReader(data, split=split, validate=True))
        if left is not None:
            count, left = min(count, left), left - min(count, left)
        step = chunk_frames if chunk_frames > 0 else max(count, 1)
        parts += [DatasetPart(str(data), i, start, min(start + step, count))
                  for i, start in enumerate(range(0, count, step))]
    return parts


def evaluate_many(datasets: Sequence[Path], out: Path, settings: EvalSettings, executor: Any, *,
                  chunk_frames: int = 0, max_frames: int = 0, progress: bool = False,
                  connect_s: float = 0.0) -> ManyEvalRun:
    """Evaluate ``settings.model`` on the split of every dataset, on ``executor``, and write
    one report into ``out`` (as ``edgeseg eval``; plus ``datasets`` and ``job``). A part that
    fails is listed in ``failed`` and the report (the others are scored); all failing is an
    error."""
    from edgeseg.config import write_resolved_profile
    from edgeseg.evaluation.outputs import eval_report, write_eval_outputs
    from edgeseg.evaluation.runner import score_tally

    parts = plan_dataset_parts(datasets, settings.split, chunk_frames=chunk_frames,
                               max_frames=max_frames)
    started = time.perf_counter()
    ids = {executor.submit(evaluate_part, part, settings): part for part in parts}
    reports: dict[tuple[str, int], TaskReport] = {}
    failed: dict[str, str] = {}
    workers: dict[str, WorkerStats] = {}
    for part, finished in finished_tasks(executor, ids, desc="eval", progress=progress):
        if finished.error is not None:
            failed[f"{part.data}[{part.start}:{part.stop}]"] = finished.error
        else:
            report: TaskReport = finished.value
            reports[(part.data, part.index)] = report
            workers.setdefault(report.worker, WorkerStats()).add(report, report.frames)
    ordered = [reports[(p.data, p.index)] for p in parts if (p.data, p.index) in reports]
    if not ordered:
        raise InputError(f"--data: expected at least one dataset part to evaluate, got "
                         f"{len(failed)} failed (first: {next(iter(failed.items()), ('', 'none'))})")
    total = ordered[0].extra["tally"]
    for report in ordered[1:]:
        total.merge(report.extra["tally"])
    total.overlays = total.overlays[:settings.overlay_frames]
    total.where = ", ".join(str(d) for d in datasets)
    result = score_tally(total, settings.trimap_width_px)
    wall_s = time.perf_counter() - started
    first = ordered[0].extra
    report_json = eval_report(result, model=settings.model, model_kind=first["kind"],
                              data=", ".join(str(d) for d in datasets), split=settings.split)
    frames = dict.fromkeys((str(d) for d in datasets), 0)
    for key, done in reports.items():
        frames[key[0]] += done.frames
    report_json["datasets"] = [{"data": d, "frames": n} for d, n in frames.items()]
    report_json["job"] = {
        "executor": executor.name, "slots": executor.workers, "parts": len(parts),
        "wall_s": round(wall_s, 3), "connect_s": round(connect_s, 3), "failed": failed,
        "workers": {w: s.to_dict() for w, s in sorted(workers.items())}}
    out.mkdir(parents=True, exist_ok=True)
    files = write_eval_outputs(out, report_json, result)
    files.append(write_resolved_profile(first["profile"], out))
    return ManyEvalRun(result, report_json, files, failed)
