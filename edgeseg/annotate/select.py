"""``edgeseg select``: the N frames of a folder whose labels would teach the model most.

Each frame is scored by the model's uncertainty (mean normalised softmax entropy; the margin
breaks ties), then picked greedily, most uncertain first, skipping any frame whose
embedding (grey + depth thumbnails, ``edgeseg.annotate.uncertainty``) is closer than
``min_distance`` to one already picked: a near-duplicate teaches little more. The picked
frames are copied into a new dataset folder (rgb/, depth/, label/, dataset.yaml with their
entries), ready for ``edgeseg prelabel``; ``select.json`` and ``select.md`` list every
frame's scores and why it was or was not picked.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg import __version__
from edgeseg.annotate.prelabel import check_frame_files
from edgeseg.annotate.uncertainty import embedding, open_segmenter, uncertainty
from edgeseg.atomic import atomic_write_bytes, atomic_write_text
from edgeseg.data.format import (
    DATASET_FILE,
    DEPTH_DIR,
    LABEL_DIR,
    RGB_DIR,
    FrameRecord,
    load_dataset_yaml,
    read_dataset_info,
    write_dataset_yaml,
)
from edgeseg.data.reader import DatasetReader
from edgeseg.errors import InputError
from edgeseg.reports.progress import progress as progress_bar

DEFAULT_MIN_DISTANCE = 0.04


@dataclass(frozen=True)
class SelectSummary:
    """The frames picked (in pick order), frames scored, seconds taken, the report."""

    picked: tuple[str, ...]
    scored: int
    seconds: float
    report: dict[str, Any]


def rank_frames(scores: dict[str, tuple[float, float]], embeddings: dict[str, np.ndarray],
                count: int, min_distance: float) -> list[dict[str, Any]]:
    """Every frame with its decision, in ranked order: ``scores`` name → (mean entropy, mean
    margin), ``embeddings`` name → vector. Picks at most ``count``.

    A frame's nearest picked frame is the one at the least ``distance`` (ties: the first
    name); the distances to all picked frames are one array operation, so ranking the
    frames of a fleet on the driver costs one (picked, D) difference per frame.
    """
    order = sorted(scores, key=lambda n: (-scores[n][0], -scores[n][1], n))
    dtype = np.result_type(*{np.asarray(v).dtype for v in embeddings.values()}) \
        if embeddings else np.float32
    picked: list[str] = []
    bank: np.ndarray | None = None  # the picked frames' embeddings, in pick order
    rows = []
    for name in order:
        vector = np.asarray(embeddings[name])
        nearest: tuple[float, str | None] = (float("inf"), None)
        if picked:
            assert bank is not None
            # the same float as distance(vector, picked one), for all picked at once
            dists = np.abs(bank[:len(picked)] - vector).mean(axis=1)
            best = dists.min()
            nearest = (float(best), min(picked[i] for i in np.flatnonzero(dists == best)))
        if len(picked) >= count:
            decision = "not needed"
        elif nearest[0] < min_distance:
            decision = f"near-duplicate of {nearest[1]}"
        else:
            decision = "picked"
            if bank is None:
                bank = np.empty((count, vector.size), dtype)
            bank[len(picked)] = vector.reshape(-1)
            picked.append(name)
        rows.append({"name": name, "mean_entropy": round(scores[name][0], 6),
                     "mean_margin": round(scores[name][1], 6),
                     "nearest_picked": nearest[1],
                     "nearest_distance": None if nearest[1] is None else round(nearest[0], 6),
                     "decision": decision})
    return rows


def _subset_yaml(frames: Path, names: list[str]) -> dict[str, Any]:
    """dataset.yaml of ``frames`` with only the frames ``names`` (their entries unchanged)."""
    info = read_dataset_info(frames)
    data = load_dataset_yaml((frames / DATASET_FILE).read_text(encoding="utf-8"))
    keep = set(names)
    if data.get("frames") is None:
        data["frames"] = [{"name": r.name, "rgb": r.rgb, "depth": r.depth, "label": r.label,
                           "split": r.split} for r in info.frames]
    data["frames"] = [f for f in data["frames"] if str(f["name"]) in keep]
    if isinstance(data.get("splits"), dict):
        data["splits"] = {k: [n for n in v or [] if str(n) in keep] for k, v in data["splits"].items()}
    for key in ("class_pixels", "class_frequencies"):  # of the whole folder: no longer true
        data.pop(key, None)
    data.setdefault("source", {})
    if isinstance(data["source"], dict):
        data["source"] = {**data["source"], "selected_from": str(Path(frames).resolve())}
    return data


def _markdown(report: dict[str, Any]) -> str:
    many = any("input" in row for row in report["ranking"])  # frames of several inputs
    lines = [f"# edgeseg select: {len(report['picked'])} of {report['frames_scored']} frames",
             "", f"Model `{report['model']}`, frames `{report['frames']}`, min distance "
             f"{report['min_distance']}.", "",
             "| rank | frame | " + ("input | input frame | " if many else "")
             + "mean entropy | mean margin | nearest picked | distance | decision |",
             "|---:|---|" + ("---|---|" if many else "") + "---:|---:|---|---:|---|"]
    for rank, row in enumerate(report["ranking"], start=1):
        dist = "" if row["nearest_distance"] is None else f"{row['nearest_distance']:.4f}"
        where = f"{row['input']} | {row['frame']} | " if many else ""
        lines.append(f"| {rank} | {row['name']} | {where}{row['mean_entropy']:.4f} | "
                     f"{row['mean_margin']:.4f} | {row['nearest_picked'] or ''} | {dist} | "
                     f"{row['decision']} |")
    failed = report.get("failed") or {}
    if failed:
        lines += ["", "Failed inputs (not scored; the others were):", ""]
        lines += [f"- `{where}`: {error}" for where, error in failed.items()]
    return "\n".join(lines) + "\n"


def write_select_report(out: Path, report: dict[str, Any]) -> None:
    """``select.json`` and ``select.md`` of ``report`` in ``out`` (atomic)."""
    atomic_write_text(out / "select.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(out / "select.md", _markdown(report))


def score_frames(segmenter: Any, reader: DatasetReader, indices: Iterable[int], *,
                 progress: bool = False) -> tuple[dict[str, tuple[float, float]],
                                                  dict[str, np.ndarray]]:
    """What the pick needs of frames ``indices`` of ``reader``, by frame name: (mean entropy,
    mean margin) of the model's probabilities (``uncertainty``), and the frame's embedding
    (float32 (2 * 16 * 12,), grey + depth thumbnails; ``embedding``). segmenter: from
    ``open_segmenter`` (probabilities on)."""
    scores: dict[str, tuple[float, float]] = {}
    embeddings: dict[str, np.ndarray] = {}
    for index in progress_bar(list(indices), enabled=progress, desc="select", unit="frame"):
        frame = reader[index]
        result = segmenter(frame)
        assert result.probabilities is not None and frame.rgb is not None
        score = uncertainty(result.probabilities)
        scores[frame.name] = (score.mean_entropy, score.mean_margin)
        embeddings[frame.name] = embedding(frame.rgb, frame.points[..., 2])
    return scores, embeddings


def copy_frame_files(root: Path, record: FrameRecord, out: Path,
                     name: str | None = None) -> dict[str, str]:
    """Copy a frame's rgb, depth and label files from the dataset ``root`` into ``out``:
    under their own relative paths (``name`` None), or as ``rgb/<name><suffix>`` etc.
    Returns the copies' paths relative to ``out`` (role → path); a missing label is skipped.
    """
    paths = {}
    for role, rel, folder in (("rgb", record.rgb, RGB_DIR), ("depth", record.depth, DEPTH_DIR),
                              ("label", record.label, LABEL_DIR)):
        target = rel if name is None else f"{folder}/{name}{Path(rel).suffix}"
        paths[role] = target
        if (root / rel).is_file():
            atomic_write_bytes(out / target, (root / rel).read_bytes())
    return paths


def check_pick_options(count: int, min_distance: float) -> None:
    """``--count`` at least 1 and ``--min-distance`` in [0, 1], else an ``InputError``."""
    if count < 1:
        raise InputError(f"--count: expected at least 1, got {count}")
    if not 0.0 <= min_distance <= 1.0:
        raise InputError(f"--min-distance: expected a number in [0, 1], got {min_distance}")


def select_frames(frames: Path, model: Path, count: int, out: Path, *,
                  min_distance: float = DEFAULT_MIN_DISTANCE, split: str | None = None,
                  threads: int | None = None, ground_profile: str | None = None,
                  progress: bool = False) -> SelectSummary:
    """Score ``frames`` (a dataset folder) with the ONNX ``model`` and copy the ``count``
    picked frames into ``out`` (an existing, writable folder); see the module docstring."""
    check_pick_options(count, min_distance)
    check_frame_files(frames, split)
    segmenter = open_segmenter(model, threads, ground_profile)
    reader = DatasetReader(frames, split=split, validate=False)
    start = time.perf_counter()
    scores, embeddings = score_frames(segmenter, reader, range(len(reader)), progress=progress)
    ranking = rank_frames(scores, embeddings, count, min_distance)
    picked = [row["name"] for row in ranking if row["decision"] == "picked"]
    root = reader.info.root
    for record in reader.records:
        if record.name in picked:
            copy_frame_files(root, record, out)
    write_dataset_yaml(out, _subset_yaml(root, picked))
    seconds = time.perf_counter() - start
    report = {"schema": "edgeseg-select/1", "edgeseg_version": __version__,
              "python": platform.python_version(), "machine": platform.machine(),
              "threads": threads, "frames": str(root), "model": str(model), "split": split,
              "count": count, "min_distance": min_distance, "frames_scored": len(scores),
              "seconds": round(seconds, 3), "picked": picked, "ranking": ranking}
    write_select_report(out, report)
    return SelectSummary(tuple(picked), len(scores), seconds, report)
