"""``edgeseg extract``: synchronised frames of a bag → a dataset folder to annotate."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgeseg.cli.common import (
    add_bag_reading_arguments,
    add_split_arguments,
    check_depth_image_arguments,
    prepare_out_dir,
)
from edgeseg.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``extract``."""
    p = sub.add_parser(
        "extract", help="pull synchronised RGB-D frames from a bag into a dataset folder",
        description="Pair colour and depth like `edgeseg run`, keep every Nth frame or one per "
                    "D metres of camera motion, and write rgb/, depth/, label/ PNGs and "
                    "dataset.yaml (labels from --label-topic, else 255 = to annotate).")
    p.add_argument("--bag", type=Path, required=True, help="input bag (.bag, .db3, .mcap, folder)")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder (new or empty)")
    choose = p.add_mutually_exclusive_group()
    choose.add_argument("--every", type=int, default=None, metavar="N", help="keep every Nth frame")
    choose.add_argument("--min-motion-m", type=float, default=None, metavar="D",
                        help="keep a frame when the camera moved D metres since the last kept")
    p.add_argument("--pose-topic", help="PoseStamped/Odometry topic for --min-motion-m "
                                        "(default: the bag's only one)")
    p.add_argument("--label-topic", help="mono8 label Image topic stamped like the colour images")
    add_bag_reading_arguments(p, "metres per raw depth unit, input and output (default 0.001)")
    p.add_argument("--classes", default=None, metavar="A,B,…",
                   help="class names of the dataset (default: the default model's six); "
                        "labels from --label-topic index into them")
    add_split_arguments(p)
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into a folder that already holds files")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def _classes(text: str | None) -> dict[str, tuple[str, ...]]:
    if text is None:
        return {}
    names = tuple(n.strip() for n in text.split(","))
    if len(names) < 2 or not all(names) or len(set(names)) != len(names):
        raise InputError(f"--classes: expected at least 2 distinct comma-separated names, got "
                         f"{text!r}")
    return {"class_names": names}


def run(args: argparse.Namespace) -> int:
    """Extract and print what was kept."""
    from edgeseg.data.splits import parse_splits
    from edgeseg.robot.extract import ExtractJob, extract_frames
    from edgeseg.robot.source import TopicSelection

    if not args.bag.exists():
        raise InputError(f"--bag: expected an existing bag, got {args.bag} (no such file)")
    check_depth_image_arguments(args)
    job = ExtractJob(bag=args.bag, out=args.out,
                     topics=TopicSelection(args.image_topic, args.cloud_topic, args.depth_topic,
                                           args.camera_info_topic),
                     slop_ms=args.slop_ms, every=args.every, min_motion_m=args.min_motion_m,
                     pose_topic=args.pose_topic, label_topic=args.label_topic,
                     depth_scale_m=args.depth_scale, splits=parse_splits(args.split),
                     seed=args.seed, **_classes(args.classes))
    prepare_out_dir(args.out, args.overwrite)
    summary = extract_frames(job, progress=not args.no_progress and sys.stderr.isatty())
    print(f"extract: kept {summary.frames_kept} of {summary.frames_seen} frames "
          f"({summary.frames_labelled} with labels; {summary.unmatched} unmatched messages, "
          f"{summary.dropped} dropped); wrote {summary.out}")
    return 0
