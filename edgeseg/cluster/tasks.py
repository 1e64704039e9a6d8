"""What a worker runs: a bag or a part of one (``run_bag_part``), the merge of a bag's parts
(``merge_bag_parts``), a part of a dataset's frames (``evaluate_part``), the frame-selection
scores of a part of a dataset or of a bag's frames (``score_select_part``).

Each worker process loads a model once and keeps it for every later task with the same model
file and options (``_MODELS``); a replay starts a new sequence (``Segmenter.reset_sequence``),
so a reused segmenter segments each bag as a fresh one would. Tasks return plain data and
catch the input errors of their own input (a damaged bag is that bag's failure); a worker
that dies is Ray's to restart.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from edgeseg.errors import EdgesegError
from edgeseg.evaluation.metrics import DEFAULT_TRIMAP_WIDTHS_PX

# (kind, model path, mtime ns, size, options...) → the loaded model, per worker process.
_MODELS: dict[tuple[Any, ...], Any] = {}


def worker_id() -> str:
    """``host:pid`` of this process: the unit of the per-worker statistics."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _cached(kind: str, path: str, options: tuple[Any, ...], load: Any) -> tuple[Any, float]:
    """The model ``load()`` builds, once per process and file version; (model, load seconds:
    0.0 when it was already loaded)."""
    stat = Path(path).stat()
    key = (kind, str(Path(path).resolve()), stat.st_mtime_ns, stat.st_size, *options)
    if key in _MODELS:
        return _MODELS[key], 0.0
    t0 = time.perf_counter()
    _MODELS[key] = model = load()
    return model, time.perf_counter() - t0


@dataclass(frozen=True)
class RunSettings:
    """What every part of one ``edgeseg run --bags`` job shares (the manifest records it).

    image/cloud/depth/camera_info_topic: as ``TopicSelection``; ground_profile: the profile
    whose ground prior replaces the model's (None: the model's); threads: ONNX Runtime
    threads per task.
    """

    model: str
    ground_profile: str | None = None
    threads: int | None = None
    image_topic: str | None = None
    cloud_topic: str | None = None
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    slop_ms: float = 30.0
    queue_size: int = 10
    depth_scale_m: float = 0.001
    prefix: str = "/edgeseg"
    storage: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class BagPart:
    """Frames ``first_frame`` … ``stop_frame - 1`` of ``bag`` (stop None: to the end) into the
    bag ``out``; part ``index`` of ``parts``."""

    bag: str
    out: str
    index: int = 0
    parts: int = 1
    first_frame: int = 0
    stop_frame: int | None = None


@dataclass
class TaskReport:
    """What a task did: status ``done``, ``failed`` (``error`` says why) or ``interrupted``;
    the replay summary (``ReplaySummary.to_dict()``) when there is one; where and how long
    it ran (seconds, of which ``load_s`` loading the model: 0 when the worker had it) and the
    CPU seconds its process used meanwhile (``cpu_s``: comparable on a loaded machine, where
    wall time is not)."""

    key: str
    index: int
    status: str
    worker: str
    task_s: float
    load_s: float = 0.0
    frames: int = 0
    error: str | None = None
    cpu_s: float = 0.0
    summary: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return asdict(self)


def _segmenter(settings: RunSettings) -> tuple[Any, float]:
    from edgeseg.config import load_profile
    from edgeseg.robot.segment import onnx_segmenter

    def load() -> Any:
        ground = load_profile(settings.ground_profile).ground if settings.ground_profile else None
        return onnx_segmenter(settings.model, ground=ground, threads=settings.threads)

    return _cached("segmenter", settings.model, (settings.ground_profile, settings.threads), load)


def run_bag_part(part: BagPart, settings: RunSettings) -> TaskReport:
    """Replay one bag (or one part of it) into ``part.out`` (replaced if there: the manifest,
    not the file's presence, says what is done). A damaged or unreadable bag is a ``failed``
    report; the frames before the damage stay in ``part.out`` as with ``edgeseg run``."""
    from edgeseg.robot.replay import OutputTopics, ReplayJob, replay_bag
    from edgeseg.robot.source import TopicSelection

    started, cpu = time.perf_counter(), time.process_time()
    report = TaskReport(part.bag, part.index, "failed", worker_id(), 0.0)
    try:
        segment, report.load_s = _segmenter(settings)
        segment.reset_sequence()  # a new bag: the plane is fitted afresh, as in a new process
        job = ReplayJob(bag=Path(part.bag), out=Path(part.out),
                        topics=TopicSelection(settings.image_topic, settings.cloud_topic,
                                              settings.depth_topic, settings.camera_info_topic),
                        slop_ms=settings.slop_ms, queue_size=settings.queue_size,
                        depth_scale_m=settings.depth_scale_m,
                        output_topics=OutputTopics.under(settings.prefix),
                        storage=settings.storage, overwrite=True,
                        first_frame=part.first_frame, stop_frame=part.stop_frame)
        summary = replay_bag(job, segment, progress=False)
    except EdgesegError as err:  # this bag's problem (damaged, not a bag, topics): reported
        report.error = str(err)
        _attach_summary(report, Path(part.out))
    else:
        report.summary = summary.to_dict()
        report.frames = summary.frames_processed
        report.status = "interrupted" if summary.interrupted else "done"
    report.task_s, report.cpu_s = time.perf_counter() - started, time.process_time() - cpu
    return report


def _attach_summary(report: TaskReport, out: Path) -> None:
    """The summary a failed replay left beside its output, when it got that far."""
    import json

    from edgeseg.robot.replay import summary_paths

    path = summary_paths(out)[0]
    if path.is_file():
        report.summary = json.loads(path.read_text())
        report.frames = int(report.summary.get("frames_processed", 0))


def merge_bag_parts(bag: str, parts: list[str], out: str,
                    summaries: list[dict[str, Any]]) -> TaskReport:
    """Concatenate the part bags ``parts`` (in order, messages copied still serialized) into
    ``out`` (atomic: ``BagWriter``), write the bag's summary beside it (``combine_summaries``)
    and delete the parts."""
    from edgeseg.robot.bag import BagReader, BagWriter
    from edgeseg.robot.replay import write_summary

    started, cpu = time.perf_counter(), time.process_time()
    report = TaskReport(bag, len(parts), "failed", worker_id(), 0.0)
    with BagReader(parts[0]) as first:
        storage, topics = first.storage, dict(first.topics)
    with BagWriter(out, storage=storage, overwrite=True) as writer:
        for name, msgtype in topics.items():
            writer.topic(name, msgtype)
        for part in parts:
            with BagReader(part) as reader:
                for message in reader.serialized_messages():
                    writer.write_serialized(message.topic, message.log_time_ns, message.data)
    summary = combine_summaries(bag, out, summaries)
    write_summary(Path(out), summary)
    for part in parts:
        _remove_bag(Path(part))
    folders = {Path(p).parent for p in parts} | {Path(p).parent.parent for p in parts}
    for folder in sorted(folders, key=lambda f: len(f.parts), reverse=True):  # deepest first
        with contextlib.suppress(OSError):  # only when empty: another bag's parts may be there
            folder.rmdir()
    report.status, report.frames = "done", summary.frames_processed
    report.summary = summary.to_dict()
    report.task_s, report.cpu_s = time.perf_counter() - started, time.process_time() - cpu
    return report


def _remove_bag(path: Path) -> None:
    from edgeseg.robot.replay import summary_paths

    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)
    for side in summary_paths(path):
        side.unlink(missing_ok=True)


def combine_summaries(bag: str, out: str, parts: list[dict[str, Any]]) -> Any:
    """One ``ReplaySummary`` for a bag replayed in parts (JSON dicts in part order).

    Sums: frames, messages written and the time fields (busy seconds of all parts: the frames
    before each part are read again, so ``read_s`` includes that re-reading). From the last
    part, which read the bag to its end: unmatched messages, messages read, conversion drops.
    Per-stage latency percentiles cannot be merged from percentiles: they stay in the parts'
    task reports, not here.
    """
    from edgeseg.robot.replay import ReplaySummary

    last = parts[-1]
    summary = ReplaySummary(bag, out, dict(last["topics"]), indexed=bool(last["indexed"]))
    summary.unmatched = int(last["unmatched"])
    summary.messages_read = dict(last["messages_read"])
    dropped = {k: v - last["segment_dropped"].get(k, 0) for k, v in last["dropped"].items()}
    for part in parts:
        for reason, count in part["segment_dropped"].items():
            dropped[reason] = dropped.get(reason, 0) + count
            summary.segment_dropped[reason] = summary.segment_dropped.get(reason, 0) + count
        summary.frames_processed += int(part["frames_processed"])
        summary.messages_written += int(part["messages_written"])
        for name in ("wall_s", "segment_s", "outputs_s", "read_s", "convert_s"):
            setattr(summary, name, getattr(summary, name) + float(part[name]))
    summary.dropped = {k: v for k, v in dropped.items() if v}
    return summary


@dataclass(frozen=True)
class EvalSettings:
    """What every part of one multi-dataset ``edgeseg eval`` shares. fallback_plane: plane
    coefficients (a, b, c, d) or None."""

    model: str
    split: str = "test"
    device: str = "cpu"
    threads: int | None = None
    without_crf: bool = False
    trimap_widths_px: tuple[float, ...] = DEFAULT_TRIMAP_WIDTHS_PX
    trimap_width_px: float = 20.0
    overlay_frames: int = 4
    fallback_plane: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class DatasetPart:
    """Frames ``start`` … ``stop - 1`` of split ``split`` of the dataset folder ``data``."""

    data: str
    index: int
    start: int
    stop: int


def evaluate_part(part: DatasetPart, settings: EvalSettings) -> TaskReport:
    """Score one part of a dataset: the report's ``extra`` holds the ``SplitTally`` (summed
    confusion matrices, overlays, skipped frames), the model's profile and kind."""
    from edgeseg.data.reader import DatasetReader
    from edgeseg.evaluation.predictors import open_model
    from edgeseg.evaluation.runner import tally_split
    from edgeseg.geometry.plane import GroundPlane

    started, cpu = time.perf_counter(), time.process_time()
    predictor, load_s = _cached(
        "predictor", settings.model, (settings.device, settings.threads, settings.without_crf),
        lambda: open_model(settings.model, device=settings.device, threads=settings.threads,
                           without_crf=settings.without_crf))
    reader = DatasetReader(part.data, split=settings.split, validate=False)
    fallback = (GroundPlane.from_coefficients(settings.fallback_plane)
                if settings.fallback_plane is not None else None)
    tally = tally_split(predictor, reader, indices=range(part.start, part.stop),
                        trimap_widths_px=settings.trimap_widths_px,
                        trimap_width_px=settings.trimap_width_px,
                        overlay_frames=settings.overlay_frames, fallback_plane=fallback)
    return TaskReport(part.data, part.index, "done", worker_id(), time.perf_counter() - started,
                      load_s, tally.accumulator.frames,
                      extra={"tally": tally, "profile": predictor.profile, "kind": predictor.kind},
                      cpu_s=time.process_time() - cpu)


@dataclass(frozen=True)
class SelectSettings:
    """What every part of one many-input ``edgeseg select`` shares. split: the frames scored
    (None: all). Bags only: every (keep every Nth synchronised frame), the topics, slop_ms
    and depth_scale_m, as ``edgeseg extract`` takes them."""

    model: str
    threads: int | None = None
    ground_profile: str | None = None
    split: str | None = None
    every: int = 1
    image_topic: str | None = None
    cloud_topic: str | None = None
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    slop_ms: float = 30.0
    depth_scale_m: float = 0.001


@dataclass(frozen=True)
class SelectPart:
    """Frames ``start`` … ``stop - 1`` (stop None: to the end) of the selected split of the
    dataset folder ``data``, part ``index`` of the input ``source``. A bag (``bag``) is first
    extracted into ``data`` (its staging folder), as ``edgeseg extract --every`` writes it.
    Frame names are keyed ``prefix + name`` (prefix "" with a single input)."""

    source: str
    data: str
    index: int = 0
    start: int = 0
    stop: int | None = None
    prefix: str = ""
    bag: bool = False


def extract_for_select(bag: Path, out: Path, settings: SelectSettings) -> int:
    """Extract every ``settings.every``-th synchronised frame of ``bag`` into the dataset
    folder ``out`` (replaced), exactly as ``edgeseg extract --every N`` with its default
    splits does; returns the frames kept (none: an ``InputError``)."""
    from edgeseg.errors import InputError
    from edgeseg.robot.extract import ExtractJob, extract_frames
    from edgeseg.robot.source import TopicSelection

    shutil.rmtree(out, ignore_errors=True)  # a retried task starts from an empty folder
    summary = extract_frames(ExtractJob(
        bag=bag, out=out, topics=TopicSelection(settings.image_topic, settings.cloud_topic,
                                                settings.depth_topic, settings.camera_info_topic),
        slop_ms=settings.slop_ms, every=settings.every, depth_scale_m=settings.depth_scale_m),
        progress=False)
    if summary.frames_kept == 0:
        raise InputError(f"{bag}: expected synchronised colour and depth frames, got none "
                         f"({summary.unmatched} unmatched messages)")
    return summary.frames_kept


def score_select_part(part: SelectPart, settings: SelectSettings) -> TaskReport:
    """Score one part for ``edgeseg select``: the report's ``extra`` holds, by key (prefix +
    frame name), ``scores`` (mean entropy, mean margin), ``embeddings`` (float32 vectors) and
    ``frames`` (provenance: input, frame name, timestamp_s; for a bag, ``bag_frame``: the
    synchronised frame's 0-based number in the bag). An input's own problem (a damaged bag,
    an unreadable image) is a ``failed`` report."""
    from edgeseg.annotate.select import score_frames
    from edgeseg.annotate.uncertainty import open_segmenter
    from edgeseg.data.reader import DatasetReader

    started, cpu = time.perf_counter(), time.process_time()
    report = TaskReport(part.source, part.index, "failed", worker_id(), 0.0)
    try:
        segmenter, report.load_s = _cached(
            "selector", settings.model, (settings.threads, settings.ground_profile),
            lambda: open_segmenter(Path(settings.model), settings.threads,
                                   settings.ground_profile))
        if part.bag:
            extract_for_select(Path(part.source), Path(part.data), settings)
        reader = DatasetReader(part.data, split=settings.split, validate=False)
        stop = len(reader) if part.stop is None else part.stop
        scores, embeddings = score_frames(segmenter, reader, range(part.start, stop))
    except EdgesegError as err:
        report.error = str(err)
    else:
        position = {r.name: i for i, r in enumerate(reader.info.frames)}
        frames = {}
        for record in reader.records[part.start:stop]:
            frames[part.prefix + record.name] = {
                "input": part.source, "frame": record.name, "timestamp_s": record.timestamp_s,
                **({"bag_frame": position[record.name] * settings.every} if part.bag else {})}
        report.extra = {"scores": {part.prefix + n: v for n, v in scores.items()},
                        "embeddings": {part.prefix + n: v for n, v in embeddings.items()},
                        "frames": frames}
        report.status, report.frames = "done", len(scores)
    report.task_s, report.cpu_s = time.perf_counter() - started, time.process_time() - cpu
    return report
