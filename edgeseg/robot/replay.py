"""Replay a bag through a segmenter and record the results as a bag (thesis § 4.5's
"Segmenter" + "Visualizer" nodes, offline).

For every synchronised frame the output bag gets, stamped like its input:

- ``<prefix>/labels``  ``sensor_msgs/Image`` mono8 (colour header)
- ``<prefix>/overlay`` ``sensor_msgs/Image`` rgb8 (colour header)
- ``<prefix>/cloud``   ``sensor_msgs/PointCloud2`` organized xyz + rgb (cloud/depth header)
- ``<prefix>/objects`` ``visualization_msgs/MarkerArray`` (cloud/depth header)

The output is written by ``BagWriter``: a damaged input, an error or Ctrl-C still leaves a
complete bag of every frame processed before it. Summary: frames processed, unmatched and
dropped, and per-stage latency; JSON + Markdown beside the output bag.
"""

from __future__ import annotations

import contextlib
import platform
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.blas import blas_info
from edgeseg.errors import EdgesegError, InputError
from edgeseg.frame import Frame
from edgeseg.robot.bag import BagReader, BagWriter
from edgeseg.robot.messages import (
    CLOUD,
    IMAGE,
    MARKER_ARRAY,
    coloured_cloud_message,
    label_message,
    marker_array_message,
    overlay_message,
)
from edgeseg.robot.raw import BagError
from edgeseg.robot.segment import FrameSegmenter
from edgeseg.robot.source import (
    BagFrameSource,
    SourceStats,
    SyncedFrame,
    TopicSelection,
    resolve_topics,
)
from edgeseg.robot.stats import LatencyStats
from edgeseg.runtime import DetectedObject, SegmentationResult, Segmenter


@dataclass(frozen=True)
class OutputTopics:
    """Names of the four output topics."""

    labels: str = "/edgeseg/labels"
    overlay: str = "/edgeseg/overlay"
    cloud: str = "/edgeseg/cloud"
    objects: str = "/edgeseg/objects"

    @classmethod
    def under(cls, prefix: str) -> OutputTopics:
        """The four topics below ``prefix`` (e.g. ``/edgeseg``)."""
        p = "/" + prefix.strip("/")
        return cls(f"{p}/labels", f"{p}/overlay", f"{p}/cloud", f"{p}/objects")


@dataclass(frozen=True)
class ReplayJob:
    """A replay: input bag, output bag, topics, pairing tolerance.

    slop_ms: the largest stamp difference of a colour/depth pair. queue_size: messages per
    topic the synchroniser keeps waiting. storage: ROS 2 output storage (None: like the
    input). first_frame / stop_frame: record only the synchronised frames numbered
    first_frame … stop_frame - 1 (0-based, in the order the bag yields them; stop_frame None:
    to the end): one part of a long bag. The frames before the part only advance the
    segmenter's per-sequence ground plane (``Segmenter.track_plane``), so the part comes out
    exactly as the same frames of one pass from the start; reading stops after the part.
    """

    bag: Path
    out: Path
    topics: TopicSelection = TopicSelection()
    slop_ms: float = 30.0
    queue_size: int = 10
    depth_scale_m: float = 0.001
    output_topics: OutputTopics = OutputTopics()
    storage: str | None = None
    overwrite: bool = False
    first_frame: int = 0
    stop_frame: int | None = None


@dataclass
class ReplaySummary:
    """What a replay did. ``stages`` are per-frame latencies (ms). ``outside_share``: the
    fraction of wall time spent outside the segmenter — bag reading, pairing, conversion to and
    from messages, writing — where the segmenter is its call plus the result's on-demand
    overlay, cloud colours and objects (``outputs_s``, runtime work);
    ``outside_share_strict`` counts those outputs as outside too. ``segment_dropped``: the
    part of ``dropped`` that the segmenter rejected (the rest failed conversion); with
    ``first_frame`` it counts the part's frames only."""

    bag: str
    out: str
    topics: dict[str, str | None]
    frames_processed: int = 0
    unmatched: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    messages_read: dict[str, int] = field(default_factory=dict)
    messages_written: int = 0
    wall_s: float = 0.0
    segment_s: float = 0.0
    outputs_s: float = 0.0
    read_s: float = 0.0
    convert_s: float = 0.0
    stages: dict[str, dict[str, float | int]] = field(default_factory=dict)
    interrupted: bool = False
    error: str | None = None
    indexed: bool = True
    first_frame: int = 0
    segment_dropped: dict[str, int] = field(default_factory=dict)

    @property
    def frames_per_s(self) -> float:
        """Processed frames per wall-clock second."""
        return self.frames_processed / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def outside_share(self) -> float:
        """Share of wall time outside the segmenter (its call and its result's outputs)."""
        inside = self.segment_s + self.outputs_s
        return max(0.0, 1.0 - inside / self.wall_s) if self.wall_s > 0 else 0.0

    @property
    def outside_share_strict(self) -> float:
        """Share of wall time outside the segmenter call alone."""
        return max(0.0, 1.0 - self.segment_s / self.wall_s) if self.wall_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"bag": self.bag, "out": self.out, "topics": self.topics,
                "frames_processed": self.frames_processed, "unmatched": self.unmatched,
                "dropped": self.dropped, "messages_read": self.messages_read,
                "messages_written": self.messages_written, "wall_s": round(self.wall_s, 3),
                "frames_per_s": round(self.frames_per_s, 3),
                "segment_s": round(self.segment_s, 3), "outputs_s": round(self.outputs_s, 3),
                "outside_share_strict": round(self.outside_share_strict, 4),
                "read_s": round(self.read_s, 3),
                "convert_s": round(self.convert_s, 3),
                "outside_share": round(self.outside_share, 4), "stages": self.stages,
                "interrupted": self.interrupted, "error": self.error, "indexed": self.indexed,
                "first_frame": self.first_frame, "segment_dropped": self.segment_dropped,
                "environment": {"python": platform.python_version(),
                                "machine": platform.machine(), "processor": platform.processor(),
                                "blas": blas_info()}}

    def markdown(self) -> str:
        """A Markdown report: counts and the per-stage latency table."""
        lines = [f"# edgeseg run: {self.bag}", "",
                 f"- output: {self.out}",
                 f"- frames processed: {self.frames_processed}; unmatched messages: "
                 f"{self.unmatched}; dropped frames: {sum(self.dropped.values())}"
                 + (f" ({', '.join(f'{k}: {v}' for k, v in self.dropped.items())})"
                    if self.dropped else ""),
                 f"- {self.frames_per_s:.2f} frames/s; outside the segmenter (bag I/O, "
                 f"conversion, writing): {100 * self.outside_share:.1f} % of {self.wall_s:.2f} s "
                 f"({100 * self.outside_share_strict:.1f} % counting the result's overlay, "
                 "cloud colours and objects as outside too)",
                 *(["- interrupted (Ctrl-C)"] if self.interrupted else []),
                 *([] if self.indexed else ["- the input had no usable index: read front to "
                                            "back"]),
                 *([f"- stopped by: {self.error}"] if self.error else []), "",
                 "| stage | frames | mean ms | p50 ms | p95 ms | max ms |",
                 "|---|---:|---:|---:|---:|---:|"]
        for name, s in self.stages.items():
            lines.append(f"| {name} | {s['count']} | {s['mean_ms']:.2f} | {s['p50_ms']:.2f} | "
                         f"{s['p95_ms']:.2f} | {s['max_ms']:.2f} |")
        return "\n".join(lines) + "\n"


def summary_paths(out: Path) -> tuple[Path, Path]:
    """Where the JSON and Markdown summaries of a replay to ``out`` go (beside it)."""
    return out.with_name(out.name + ".summary.json"), out.with_name(out.name + ".summary.md")


def replay_bag(job: ReplayJob, segment: FrameSegmenter, *,
               progress: bool = True) -> ReplaySummary:
    """Replay ``job.bag`` through ``segment`` into ``job.out``; returns the summary.

    Ctrl-C stops after the current frame (a second one at once): the summary says
    ``interrupted`` and the output bag is complete. A bag damaged mid-way raises
    ``BagError`` after the output bag of the frames before the damage has been closed (the
    summary's ``error`` says where).
    """
    from tqdm import tqdm

    if job.slop_ms < 0:
        raise InputError(f"--slop-ms: expected a non-negative number, got {job.slop_ms}")
    if job.first_frame < 0 or (job.stop_frame is not None and job.stop_frame < job.first_frame):
        raise InputError(f"frames: expected 0 <= first_frame <= stop_frame, got "
                         f"{job.first_frame} and {job.stop_frame}")
    if job.first_frame > 0 and not isinstance(segment, Segmenter):
        raise InputError(f"first_frame: expected a runtime Segmenter (it tracks the ground plane "
                         f"over the frames before the part), got {type(segment).__name__}")
    start = time.perf_counter()
    with BagReader(job.bag) as reader:
        topics = resolve_topics(reader.topics, job.topics)
        summary = ReplaySummary(str(job.bag), str(job.out),
                                {"image": topics.image, "cloud": topics.cloud,
                                 "depth": topics.depth, "camera_info": topics.camera_info},
                                indexed=reader.indexed, first_frame=job.first_frame)
        source = BagFrameSource(reader, topics, slop_ns=int(round(job.slop_ms * 1e6)),
                                queue_size=job.queue_size, depth_scale_m=job.depth_scale_m)
        storage = job.storage or reader.storage
        timing = _Timing()
        bar = tqdm(total=_expected_frames(reader, topics), desc="run", unit="frame",
                   disable=not progress)
        writer = BagWriter(job.out, storage=storage, overwrite=job.overwrite)
        try:
            with writer, _stop_on_sigint() as stop:
                out = job.output_topics
                for name, msgtype in ((out.labels, IMAGE), (out.overlay, IMAGE),
                                      (out.cloud, CLOUD), (out.objects, MARKER_ARRAY)):
                    writer.topic(name, msgtype)
                try:
                    _replay_frames(source, segment, writer, out, summary, timing, bar, stop,
                                   (job.first_frame, job.stop_frame))
                except KeyboardInterrupt:  # the second Ctrl-C
                    summary.interrupted = True
                except BagError as err:
                    summary.error = str(err)
        finally:
            bar.close()
            summary.wall_s = time.perf_counter() - start
            _finish(summary, source.stats, timing, writer.messages_written)
            write_summary(job.out, summary)
    if summary.error is not None:
        raise BagError(f"{summary.error}; the output bag {job.out} holds the "
                       f"{summary.frames_processed} frames processed before it")
    return summary


class _Timing:
    """Per-frame latencies: the replay's stages and the segmenter's own."""

    def __init__(self) -> None:
        # input: reading, deserializing, pairing and converting the messages of one frame.
        # segment: the segmenter call; outputs: the result's on-demand overlay, cloud colours
        # and objects (runtime work, counted with the segmenter); encode: messages; write.
        self.stages = {name: LatencyStats()
                       for name in ("input", "segment", "outputs", "encode", "write")}
        self.segmenter: dict[str, LatencyStats] = {}

    def add_segmenter(self, timings_ms: dict[str, float]) -> None:
        for key, ms in timings_ms.items():
            if key != "total":  # that is the segment stage itself
                self.segmenter.setdefault(key, LatencyStats()).add(ms)


def _replay_frames(source: BagFrameSource, segment: FrameSegmenter, writer: BagWriter,
                   out: OutputTopics, summary: ReplaySummary, timing: _Timing, bar: Any,
                   stop: _StopFlag, part: tuple[int, int | None] = (0, None)) -> None:
    """Segment and record every synchronised frame numbered ``part[0]`` … ``part[1] - 1``
    until the bag (or the part) ends or ``stop`` trips.

    Frames before ``part[0]`` only advance the segmenter's per-sequence ground plane
    (``Segmenter.track_plane``), so a part labels its frames as one pass from the start would.
    A segmenter with a ``stream`` method (the runtime's ``Segmenter``) gets the frames as a
    stream (stages of consecutive frames overlapped, results in order); the segment stage is
    then the time from a frame's hand-over to its result. Other callables are called per frame.
    """
    clock = time.perf_counter
    stages = timing.stages
    pending: deque[tuple[SyncedFrame, float]] = deque()  # handed over, result not yet out

    first, end = part

    def frames() -> Iterator[Frame]:
        iterator = iter(source)
        index = -1
        while not stop.requested:
            if end is not None and index + 1 >= end:
                return
            t_in = clock()
            synced = next(iterator, None)
            if synced is None:
                return
            index += 1
            if index < first:
                assert isinstance(segment, Segmenter)  # contract: checked by replay_bag
                with contextlib.suppress(EdgesegError):  # a frame the full pass drops as well
                    segment.track_plane(synced.frame)
                continue
            t0 = clock()
            stages["input"].add((t0 - t_in) * 1e3)
            bar.update(1)
            pending.append((synced, t0))
            yield synced.frame

    stream = getattr(segment, "stream", None)
    if stream is not None:
        results = stream(frames(), errors="yield")
    else:
        def call(frame: Frame) -> SegmentationResult | EdgesegError:
            try:
                return segment(frame)
            except EdgesegError as err:
                return err
        results = (call(frame) for frame in frames())
    # segment_s: wall time the loop waits for a result after its frame was handed over (the
    # call itself when called per frame; with a stream, frames are handed over ahead).
    waiting_since = clock()
    for result in results:
        synced, t0 = pending.popleft()
        t1 = clock()
        waited = t1 - max(t0, waiting_since)
        if isinstance(result, EdgesegError):  # e.g. no ground plane in this frame: dropped
            reason = str(result).split(", got")[0]
            summary.dropped[reason] = summary.dropped.get(reason, 0) + 1
            summary.segment_dropped[reason] = summary.segment_dropped.get(reason, 0) + 1
            summary.segment_s += waited
            waiting_since = clock()
            continue
        outputs = (result.overlay(), result.colored_cloud(), result.objects())
        t2 = clock()
        encode_ms, write_ms = _record(writer, out, synced, result, *outputs)
        summary.segment_s += waited
        summary.outputs_s += t2 - t1
        stages["segment"].add((t1 - t0) * 1e3)
        stages["outputs"].add((t2 - t1) * 1e3)
        stages["encode"].add(encode_ms)
        stages["write"].add(write_ms)
        timing.add_segmenter(result.timings_ms)
        summary.frames_processed += 1
        waiting_since = clock()
    if stop.requested:
        summary.interrupted = True


def _record(writer: BagWriter, topics: OutputTopics, synced: SyncedFrame,
            result: SegmentationResult, overlay: np.ndarray,
            cloud: tuple[np.ndarray, np.ndarray], objects: Sequence[DetectedObject]
            ) -> tuple[float, float]:
    """Write one frame's four outputs, stamped like its inputs; (encode ms, write ms)."""
    t0 = time.perf_counter()
    kit = writer.kit
    messages = (
        (topics.labels, label_message(kit, synced.colour_header, result.labels)),
        (topics.overlay, overlay_message(kit, synced.colour_header, overlay)),
        (topics.cloud, coloured_cloud_message(kit, synced.geometry_header, *cloud)),
        (topics.objects, marker_array_message(kit, synced.geometry_header, objects,
                                              result.class_colours)))
    t1 = time.perf_counter()
    for name, msg in messages:
        writer.write(name, synced.log_time_ns, msg)
    return (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3


def _expected_frames(reader: BagReader, topics: TopicSelection) -> int | None:
    """The progress bar's total: the colour (or cloud) message count, when the index has it."""
    return reader.message_counts().get(topics.image or topics.geometry)


def _finish(summary: ReplaySummary, stats: SourceStats, timing: _Timing, written: int) -> None:
    summary.unmatched = stats.unmatched
    for reason, count in stats.dropped.items():
        summary.dropped[reason] = summary.dropped.get(reason, 0) + count
    summary.messages_read = dict(stats.messages)
    summary.messages_written = written
    summary.read_s = stats.read_s
    summary.convert_s = stats.convert_s
    summary.stages = {
        **{name: s.to_dict() for name, s in timing.stages.items()},
        **{f"segment.{name.removesuffix('_ms')}": s.to_dict()
           for name, s in timing.segmenter.items()},
    }


def write_summary(out: Path, summary: ReplaySummary) -> None:
    """The summary of a replay to ``out`` as JSON and Markdown beside it (atomic writes)."""
    import json

    from edgeseg.atomic import atomic_write_text

    json_path, md_path = summary_paths(out)
    atomic_write_text(json_path, json.dumps(summary.to_dict(), indent=2) + "\n")
    atomic_write_text(md_path, summary.markdown())


def replay_bag_with_model(job: ReplayJob, model: str | Path, *, ground: Any = None,
                          threads: int | None = None, progress: bool = True) -> ReplaySummary:
    """``replay_bag`` with the ONNX model at ``model`` (the one place the robot code picks its
    segmenter). ground: a ``GroundConfig`` for the rig (None: the model profile's)."""
    from edgeseg.robot.segment import onnx_segmenter

    return replay_bag(job, onnx_segmenter(model, ground=ground, threads=threads),
                      progress=progress)


class _StopFlag:
    requested = False


@contextlib.contextmanager
def _stop_on_sigint() -> Iterator[_StopFlag]:
    """While active, the first SIGINT or SIGTERM asks the loop to stop after the current frame
    (a frame is written whole); a second one raises ``KeyboardInterrupt`` at once. Outside the
    main thread signals cannot be caught: the flag then never trips and Ctrl-C raises as usual."""
    flag = _StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handle(signum: int, frame: Any) -> None:
        if flag.requested:
            raise KeyboardInterrupt
        flag.requested = True

    previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
