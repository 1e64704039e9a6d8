"""Pull synchronised frames out of a recording into the dataset format (thesis § 4.1's
sample-selection tool), ready to annotate and fine-tune on.

Frames are paired like ``edgeseg run`` pairs them and kept by one rule: every Nth frame
(``every``), or each frame whose camera moved at least ``min_motion_m`` since the last kept
one (positions from a ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry`` topic). Each
kept frame becomes ``rgb/<name>.png``, ``depth/<name>.png`` (16-bit, ``depth_scale_m``) and
``label/<name>.png``: the labels of a ``label_topic`` message with the colour image's stamp
(e.g. ground truth, or an earlier ``edgeseg run`` as a pre-annotation), else all 255 =
ignore (to be annotated). ``dataset.yaml`` lists the frames with their stamps and
intrinsics (from CameraInfo, or fitted to the organized cloud), and their splits
(``splits``: contiguous blocks in time, ``edgeseg.data.splits.assign_sequence_splits``; the
bag's name is each frame's ``sequence``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_png
from edgeseg.data.format import (
    DEPTH_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_DIR,
    RGB_DIR,
    default_colours,
    write_dataset_yaml,
)
from edgeseg.data.splits import assign_sequence_splits
from edgeseg.errors import InputError
from edgeseg.geometry.camera import fit_intrinsics, points_to_depth
from edgeseg.io.depth_png import write_depth_png
from edgeseg.robot.bag import BagReader
from edgeseg.robot.kit import header_stamp_ns, stamp_to_ns
from edgeseg.robot.messages import IMAGE, image_to_rgb
from edgeseg.robot.source import BagFrameSource, SyncedFrame, TopicSelection, resolve_topics

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
DEFAULT_CLASSES = ("ground", "pallet", "person", "forklift", "marker", "void")
IGNORE = 255
# A kept frame waits for its label message this many further frames, then is written
# without one (labels are logged a little after their image, never long after).
LABEL_WAIT_FRAMES = 4


@dataclass(frozen=True)
class ExtractJob:
    """What to extract. Exactly one of ``every`` / ``min_motion_m`` (neither: every frame)."""

    bag: Path
    out: Path
    topics: TopicSelection = TopicSelection()
    slop_ms: float = 30.0
    every: int | None = None
    min_motion_m: float | None = None
    pose_topic: str | None = None
    label_topic: str | None = None
    depth_scale_m: float = 0.001
    class_names: Sequence[str] = DEFAULT_CLASSES
    splits: tuple[tuple[str, float], ...] = (("train", 0.8), ("val", 0.1), ("test", 0.1))
    seed: int = 0

    def __post_init__(self) -> None:
        if self.every is not None and self.min_motion_m is not None:
            raise InputError("expected --every or --min-motion-m, got both")
        if self.every is not None and self.every < 1:
            raise InputError(f"--every: expected at least 1, got {self.every}")
        if self.min_motion_m is not None and not self.min_motion_m > 0:
            raise InputError(f"--min-motion-m: expected a positive distance, got "
                             f"{self.min_motion_m}")


@dataclass(frozen=True)
class ExtractSummary:
    """Frames paired, frames kept, of which labelled; unmatched messages and dropped frames."""

    frames_seen: int
    frames_kept: int
    frames_labelled: int
    unmatched: int
    dropped: int
    out: Path


def _position(msg: Any) -> np.ndarray:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose  # Odometry nests twice
    p = pose.position
    return np.array([p.x, p.y, p.z], np.float64)


def extract_frames(job: ExtractJob, *, progress: bool = True) -> ExtractSummary:
    """Extract ``job.bag``'s selected frames into ``job.out`` (an empty or new folder)."""
    from tqdm import tqdm

    out = Path(job.out)
    for sub in (RGB_DIR, DEPTH_DIR, LABEL_DIR):
        (out / sub).mkdir(parents=True, exist_ok=True)
    latest_pose: list[np.ndarray] = []
    labels_by_stamp: dict[int, np.ndarray] = {}
    records: list[dict[str, Any]] = []
    pending: deque[tuple[SyncedFrame, int]] = deque()

    with BagReader(job.bag) as reader:
        topics = resolve_topics(reader.topics, job.topics)
        extra = {}
        pose_topic = job.pose_topic
        if job.min_motion_m is not None and pose_topic is None:
            poses = sorted(t for t, m in reader.topics.items() if m in POSE_TYPES)
            if len(poses) != 1:
                raise InputError(f"--min-motion-m: expected --pose-topic or one pose topic "
                                 f"({', '.join(POSE_TYPES)}) in the bag, got {poses}")
            pose_topic = poses[0]
        if pose_topic is not None:
            if reader.topics.get(pose_topic) not in POSE_TYPES:
                raise InputError(f"--pose-topic: expected a topic of type {' or '.join(POSE_TYPES)}"
                                 f", got {pose_topic!r} ({reader.topics.get(pose_topic)})")

            def keep_pose(item: Any) -> None:
                latest_pose[:] = [_position(item.msg)]

            extra[pose_topic] = keep_pose
        if job.label_topic is not None:
            if reader.topics.get(job.label_topic) != IMAGE:
                raise InputError(f"--label-topic: expected an Image topic, got "
                                 f"{job.label_topic!r} ({reader.topics.get(job.label_topic)})")

            def keep_labels(item: Any) -> None:
                labels_by_stamp[header_stamp_ns(item.msg)] = image_to_rgb(item.msg)[..., 0]
                while len(labels_by_stamp) > 4 * LABEL_WAIT_FRAMES:
                    del labels_by_stamp[min(labels_by_stamp)]

            extra[job.label_topic] = keep_labels
        source = BagFrameSource(reader, topics, slop_ns=int(round(job.slop_ms * 1e6)),
                                depth_scale_m=job.depth_scale_m, extra=extra)
        bar = tqdm(desc="extract", unit="frame", disable=not progress)
        seen = 0
        last_kept: np.ndarray | None = None
        try:
            for synced in source:
                seen += 1
                bar.update(1)
                keep = True
                if job.every is not None:
                    keep = (seen - 1) % job.every == 0
                elif job.min_motion_m is not None:
                    if not latest_pose:
                        keep = False  # no pose yet: the motion is unknown
                    else:
                        here = latest_pose[0]
                        keep = last_kept is None or \
                            float(np.linalg.norm(here - last_kept)) >= job.min_motion_m
                        if keep:
                            last_kept = here
                if keep:
                    pending.append((synced, seen))
                while pending and (job.label_topic is None
                                   or stamp_to_ns(pending[0][0].colour_header.stamp)
                                   in labels_by_stamp
                                   or seen - pending[0][1] >= LABEL_WAIT_FRAMES):
                    records.append(_write_frame(out, pending.popleft()[0], len(records),
                                                labels_by_stamp, job.depth_scale_m))
            while pending:
                records.append(_write_frame(out, pending.popleft()[0], len(records),
                                            labels_by_stamp, job.depth_scale_m))
        finally:
            bar.close()
            _write_yaml(out, records, job)
    stats = source.stats
    return ExtractSummary(frames_seen=seen, frames_kept=len(records),
                          frames_labelled=sum(1 for r in records if r["labelled"]),
                          unmatched=stats.unmatched, dropped=sum(stats.dropped.values()), out=out)


def _write_frame(out: Path, synced: SyncedFrame, index: int, labels_by_stamp: dict[int, Any],
                 depth_scale_m: float) -> dict[str, Any]:
    frame = synced.frame
    name = f"{index:06d}"
    stamp = stamp_to_ns(synced.colour_header.stamp)
    labels = labels_by_stamp.get(stamp)
    labelled = labels is not None and labels.shape == frame.size
    if not labelled:
        labels = np.full(frame.size, IGNORE, np.uint8)
    assert frame.rgb is not None
    atomic_write_png(out / RGB_DIR / f"{name}.png", frame.rgb)
    write_depth_png(out / DEPTH_DIR / f"{name}.png", points_to_depth(frame.points), depth_scale_m)
    atomic_write_png(out / LABEL_DIR / f"{name}.png", labels)
    intrinsics = frame.intrinsics or fit_intrinsics(frame.points)
    return {"name": name, "rgb": f"{RGB_DIR}/{name}.png", "depth": f"{DEPTH_DIR}/{name}.png",
            "label": f"{LABEL_DIR}/{name}.png", "split": None, "sequence": None, "ground_plane": None,
            "timestamp_s": stamp * 1e-9, "intrinsics": intrinsics.to_dict(),
            "labelled": labelled}


def _write_yaml(out: Path, records: list[dict[str, Any]], job: ExtractJob) -> None:
    names = list(job.class_names)
    sequence = Path(job.bag).stem if Path(job.bag).suffix else Path(job.bag).name
    splits = assign_sequence_splits([sequence] * len(records), job.splits, job.seed)
    for record, split in zip(records, splits):
        record["split"], record["sequence"] = split, sequence
    data = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "source": {"bag": str(job.bag), "every": job.every, "min_motion_m": job.min_motion_m,
                   "label_topic": job.label_topic,
                   "splits": [[n, f] for n, f in job.splits], "seed": job.seed},
        "classes": {"names": names, "ignore_index": IGNORE,
                    "colours": [list(c) for c in default_colours(names)]},
        "depth_scale_m": job.depth_scale_m,
        "frames": [{k: v for k, v in r.items() if k != "labelled"} for r in records],
    }
    write_dataset_yaml(out, data)
