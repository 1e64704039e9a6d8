"""The driver of ``edgeseg select`` over many inputs: dataset folders (or parts of them) and
bags as scoring tasks, the pick over all their frames here, the picked frames copied into one
dataset folder with where each came from.

Scoring (the model's uncertainty and the thumbnails of every frame) is the work and runs on
the workers; the greedy pick (``rank_frames``: most uncertain first, near-duplicates of a
picked frame skipped) needs every frame's scores at once and is cheap, so it runs on the
driver over the union. The result is the pick ``edgeseg select`` makes over one folder
holding all those frames under the same names (``tests/test_cluster_select.py`` checks it).

A bag is read the way ``edgeseg extract --every N`` reads it (synchronised colour + depth,
its default splits): its task extracts it into ``OUT/.extract/NAME/`` and scores that
folder, and the picked frames are copied from there; the staging folders are removed at the
end (they hold every kept frame until the pick, as ``extract`` would).

With two or more inputs a frame's name in the output is ``INPUT-FRAME`` (INPUT: the folder's
name, the bag's stem), so frames of several inputs cannot clash; with one input names stay.
"""

from __future__ import annotations

import platform
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeseg.cluster.fleet_run import WorkerStats, finished_tasks
from edgeseg.cluster.inputs import output_names
from edgeseg.cluster.tasks import SelectPart, SelectSettings, TaskReport, score_select_part
from edgeseg.data.format import DATASET_FILE, FORMAT_NAME, FORMAT_VERSION, DatasetInfo
from edgeseg.errors import EdgesegError, InputError

STAGING = ".extract"


@dataclass(frozen=True)
class ManySelectRun:
    """The frames picked (pick order), frames scored, seconds, the report, failed inputs
    (input or part → error)."""

    picked: tuple[str, ...]
    scored: int
    seconds: float
    report: dict[str, Any]
    failed: dict[str, str]


def is_dataset(path: Path) -> bool:
    """Whether ``path`` is a dataset folder (holds ``dataset.yaml``); anything else is taken
    for a bag (``.bag``, ``.db3``, ``.mcap``, a rosbag2 folder)."""
    return path.is_dir() and (path / DATASET_FILE).is_file()


def _is_rosbag2_folder(path: Path) -> bool:
    return (path / "metadata.yaml").is_file() or any(
        q.suffix in (".db3", ".mcap") for q in path.iterdir())


def input_name(path: Path) -> str:
    """The name of an input in output frame names: a folder's name, a bag file's stem."""
    return path.stem if path.is_file() else path.name


def clear_staging(out: Path) -> None:
    """Remove what an interrupted select left in ``out``: its staging folder, when that is
    all there is (a worker killed by Ctrl-C may have written a frame after the driver's own
    clean-up)."""
    if out.is_dir() and [p.name for p in out.iterdir()] == [STAGING]:
        shutil.rmtree(out / STAGING, ignore_errors=True)


def plan_select_parts(inputs: Sequence[Path], out: Path, settings: SelectSettings, *,
                      chunk_frames: int = 0) -> tuple[list[SelectPart], dict[str, DatasetInfo],
                                                      dict[str, str]]:
    """(parts in input order, dataset input → its info, input → why it cannot be scored).

    A dataset gives parts of ``chunk_frames`` frames of the split (0: one part); it is read
    and its colour and depth files checked here, so a broken one is reported before any work.
    A bag is one part (its frames are known only once it is read)."""
    from edgeseg.annotate.prelabel import check_frame_files
    from edgeseg.data.format import read_dataset_info

    if chunk_frames < 0:
        raise InputError(f"--chunk-frames: expected 0 (whole inputs) or more, got {chunk_frames}")
    names = output_names(list(inputs), input_name)
    many = len(inputs) > 1
    parts: list[SelectPart] = []
    infos: dict[str, DatasetInfo] = {}
    failed: dict[str, str] = {}
    for path in inputs:
        prefix = f"{names[path]}-" if many else ""
        if path.is_dir() and not is_dataset(path) and not _is_rosbag2_folder(path):
            failed[str(path)] = (f"{path}: expected a dataset folder (with {DATASET_FILE}) or a "
                                 "bag, got a folder with neither")
            continue
        if not is_dataset(path):
            parts.append(SelectPart(str(path), str(out / STAGING / names[path]), 0,
                                    prefix=prefix, bag=True))
            continue
        try:
            info = read_dataset_info(path)
            count = len(info.frames_in(settings.split))
            check_frame_files(path, settings.split)
        except EdgesegError as err:
            failed[str(path)] = str(err)
            continue
        infos[str(path)] = info
        step = chunk_frames if chunk_frames > 0 else count
        parts += [SelectPart(str(path), str(path), i, start, min(start + step, count), prefix)
                  for i, start in enumerate(range(0, count, step))]
    return parts, infos, failed


def check_common(infos: list[DatasetInfo], bags: bool, settings: SelectSettings) -> None:
    """One class list and one depth scale in every input (bags: ``extract``'s classes and
    ``--depth-scale``), else an ``InputError``: one output folder has one of each."""
    from edgeseg.robot.extract import DEFAULT_CLASSES

    classes = {info.class_names for info in infos} | ({tuple(DEFAULT_CLASSES)} if bags else set())
    scales = {info.depth_scale_m for info in infos} | ({settings.depth_scale_m} if bags else set())
    if len(classes) > 1:
        raise InputError(f"inputs: expected one class list in every input, got "
                         f"{' and '.join(str(list(c)) for c in sorted(classes))}")
    if len(scales) > 1:
        raise InputError(f"inputs: expected one depth_scale_m in every input (bags: --depth-scale),"
                         f" got {sorted(scales)}")


def select_many(inputs: Sequence[Path], out: Path, settings: SelectSettings, executor: Any, *,
                count: int, min_distance: float, chunk_frames: int = 0, progress: bool = False,
                connect_s: float = 0.0) -> ManySelectRun:
    """Score every input on ``executor``, pick ``count`` frames over all of them, copy them
    into ``out`` (an existing, writable folder) with ``dataset.yaml`` and ``select.json/.md``.

    An input that cannot be scored is listed in ``failed`` and the report, and the pick is
    over the others; none scored is an error. Ctrl-C cancels the tasks, removes the staging
    folders and raises ``KeyboardInterrupt`` with nothing of the selection written (what a
    dying worker writes after that is removed by the next select into ``out``:
    ``clear_staging``)."""
    from edgeseg.annotate.select import check_pick_options, rank_frames
    from edgeseg.annotate.uncertainty import check_model_options

    check_pick_options(count, min_distance)
    check_model_options(Path(settings.model), settings.threads)
    parts, infos, failed = plan_select_parts(inputs, out, settings, chunk_frames=chunk_frames)
    check_common(list(infos.values()), any(p.bag for p in parts), settings)
    started = time.perf_counter()
    ids = {executor.submit(score_select_part, part, settings): part for part in parts}
    reports: dict[tuple[str, int], TaskReport] = {}
    workers: dict[str, WorkerStats] = {}
    try:
        for part, finished in finished_tasks(executor, ids, desc="select", progress=progress):
            report: TaskReport | None = finished.value
            if finished.error is not None or report is None or report.status != "done":
                where = part.source if sum(p.source == part.source for p in parts) == 1 \
                    else f"{part.source}[{part.start}:{part.stop}]"
                failed[where] = finished.error or (report.error if report else None) or "failed"
            else:
                reports[(part.source, part.index)] = report
                workers.setdefault(report.worker, WorkerStats()).add(report, report.frames)
    except KeyboardInterrupt:  # the tasks are cancelled: what they extracted goes too
        shutil.rmtree(out / STAGING, ignore_errors=True)
        raise
    done = [(p, reports[(p.source, p.index)]) for p in parts if (p.source, p.index) in reports]
    if not done:
        where, error = next(iter(failed.items()), ("inputs", "none"))
        raise InputError(f"inputs: expected at least one input to score, got {len(failed)} "
                         f"failed (first: {error if error.startswith(where) else f'{where}: {error}'})")
    scores: dict[str, tuple[float, float]] = {}
    embeddings: dict[str, Any] = {}
    provenance: dict[str, dict[str, Any]] = {}
    for _, report in done:
        scores.update(report.extra["scores"])
        embeddings.update(report.extra["embeddings"])
        provenance.update(report.extra["frames"])
    ranking = rank_frames(scores, embeddings, count, min_distance)
    for row in ranking:
        row.update(provenance[row["name"]])
    picked = [row["name"] for row in ranking if row["decision"] == "picked"]
    _write_picked(out, [p for p, _ in done], infos, {n: provenance[n] for n in picked},
                  len(inputs) > 1, settings)
    shutil.rmtree(out / STAGING, ignore_errors=True)
    seconds = time.perf_counter() - started
    result = _report(inputs, parts, reports, failed, settings, count, min_distance, ranking,
                     picked, seconds)
    from edgeseg.annotate.select import write_select_report
    from edgeseg.reports.report import environment_info

    result["job"] = {"executor": executor.name, "slots": executor.workers, "parts": len(parts),
                     "wall_s": round(seconds, 3), "connect_s": round(connect_s, 3),
                     "workers": {w: s.to_dict() for w, s in sorted(workers.items())},
                     "environment": environment_info()}
    write_select_report(out, result)
    return ManySelectRun(tuple(picked), len(scores), seconds, result, failed)


def _write_picked(out: Path, parts: list[SelectPart], infos: dict[str, DatasetInfo],
                  picked: dict[str, dict[str, Any]], many: bool, settings: SelectSettings) -> None:
    """Copy the picked frames (key → provenance; copied in input order) and write
    ``dataset.yaml`` (entries carry their split, sequence, plane, time and intrinsics;
    ``source.frames`` says where each came from)."""
    from edgeseg.annotate.select import copy_frame_files
    from edgeseg.data.format import read_dataset_info, write_dataset_yaml

    entries, sources = [], {}
    first: DatasetInfo | None = None
    for data in dict.fromkeys(p.data for p in parts):  # each folder once, in order
        part = next(p for p in parts if p.data == data)
        info = infos.get(data) or read_dataset_info(data)  # a bag's: read once it is extracted
        first = first or info
        for record in info.frames_in(settings.split):
            key = part.prefix + record.name
            if key not in picked:
                continue
            paths = copy_frame_files(info.root, record, out, key if many else None)
            entries.append({"name": key, **paths, "split": record.split,
                            "sequence": record.sequence,
                            "ground_plane": None if record.ground_plane is None
                            else list(record.ground_plane),
                            "timestamp_s": record.timestamp_s,
                            "intrinsics": record.intrinsics or info.intrinsics,
                            **({"class_pixels": list(record.class_pixels)}
                               if record.class_pixels is not None else {})})
            sources[key] = picked[key]
    assert first is not None
    write_dataset_yaml(out, {
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION,
        "source": {"selected_from": list(dict.fromkeys(p.source for p in parts)),
                   "frames": sources},
        "classes": {"names": list(first.class_names), "ignore_index": first.ignore_index,
                    "colours": [list(c) for c in first.class_colours]},
        "depth_scale_m": first.depth_scale_m, "frames": entries})


def _report(inputs: Sequence[Path], parts: list[SelectPart],
            reports: dict[tuple[str, int], TaskReport], failed: dict[str, str],
            settings: SelectSettings, count: int, min_distance: float,
            ranking: list[dict[str, Any]], picked: list[str], seconds: float) -> dict[str, Any]:
    from edgeseg import __version__

    per_input = []
    for path in inputs:
        mine = [p for p in parts if p.source == str(path)]
        per_input.append({
            "input": str(path), "kind": "bag" if any(p.bag for p in mine) else "dataset",
            "frames_scored": sum(reports[(p.source, p.index)].frames for p in mine
                                 if (p.source, p.index) in reports),
            "picked": sum(1 for row in ranking if row["input"] == str(path)
                          and row["decision"] == "picked"),
            "error": next((e for w, e in failed.items()
                           if w == str(path) or w.startswith(f"{path}[")), None)})
    return {"schema": "edgeseg-select/1", "edgeseg_version": __version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "threads": settings.threads, "frames": ", ".join(str(p) for p in inputs),
            "inputs": per_input, "model": settings.model, "split": settings.split,
            "every": settings.every, "count": count, "min_distance": min_distance,
            "frames_scored": len(ranking), "seconds": round(seconds, 3), "picked": picked,
            "failed": failed, "ranking": ranking}
