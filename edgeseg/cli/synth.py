"""``edgeseg synth``: render a synthetic warehouse RGB-D dataset (see ``edgeseg.synth``)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from edgeseg.cli.common import prepare_out_dir
from edgeseg.errors import InputError

if TYPE_CHECKING:
    from edgeseg.robot.recording import SequenceFrame
    from edgeseg.synth.scene_config import SceneConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``synth``."""
    p = sub.add_parser(
        "synth", help="render a synthetic warehouse RGB-D dataset",
        description="Render procedural warehouse scenes (Open3D ray casting) with a Kinect v2-like "
                    "camera on a trolley: rgb/, depth/ (uint16 mm, 0 = no return), label/ PNGs "
                    "and dataset.yaml. Same seed and scene YAML give byte-identical files.")
    p.add_argument("--out", type=Path, help="output folder (new or empty)")
    p.add_argument("--bag", type=Path, default=None,
                   help="with --sequence: write the sequence as a bag instead (.bag: ROS 1, else a "
                        "ROS 2 folder): colour, 16UC1 depth + CameraInfo a few ms later, "
                        "ground-truth labels and the camera pose")
    p.add_argument("--frames", type=int, required=True, help="number of frames")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--scene", default="warehouse",
                   help="bundled scene name (profiles/scenes/*.yaml) or a scene YAML path")
    p.add_argument("--resolution", default="960x540", metavar="WxH",
                   help="output size (default 960x540; intrinsics are scaled to it)")
    p.add_argument("--split", default="train=0.7,val=0.1,test=0.2",
                   help="split fractions (default train=0.7,val=0.1,test=0.2)")
    p.add_argument("--sequence", action="store_true",
                   help="one scene, a smooth trolley trajectory and walking people, timestamped")
    p.add_argument("--workers", type=int, default=None,
                   help=f"rendering processes (default: one per core, {os.cpu_count()})")
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into a folder that already holds files")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --out (same options): keep its finished "
                        "frames, render the rest; the files equal an uninterrupted run's")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"960x540"`` → (960, 540)."""
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit()):
        raise InputError(f"--resolution: expected WIDTHxHEIGHT like 960x540, got {text!r}")
    return int(w), int(h)


# Bag stamps start here (2023-11-14): ROS 1 treats a zero stamp as "unset".
BAG_START_NS = 1_700_000_000 * 1_000_000_000


def _sequence_frames(scene: SceneConfig, seed: int, count: int, width: int, height: int
                     ) -> Iterator[SequenceFrame]:
    """The generator's sequence frames, one at a time, as frames to record."""
    from edgeseg.robot.recording import SequenceFrame, rotation_to_quaternion
    from edgeseg.synth.dataset_writer import render_indexed_frame

    for index in range(count):
        frame, t, _ = render_indexed_frame(scene, seed=seed, index=index, width=width,
                                           height=height, sequence=True, sequence_frames=count)
        pose = (tuple(float(v) for v in frame.pose.position),
                rotation_to_quaternion(frame.pose.rotation))
        yield SequenceFrame(stamp_ns=BAG_START_NS + int(round(t * 1e9)), rgb=frame.rgb,
                            depth_m=frame.depth_m, intrinsics=frame.intrinsics,
                            labels=frame.labels, pose=pose)


def run_bag(args: argparse.Namespace) -> int:
    """``synth --sequence --bag OUT``: render the sequence straight into a bag."""
    from edgeseg.reports.progress import progress
    from edgeseg.robot.recording import write_sequence_bag
    from edgeseg.synth.scene_config import load_scene

    if not args.sequence:
        raise InputError("--bag: expected --sequence (a bag records one sequence), got none")
    if args.out is not None:
        raise InputError("expected --out (a dataset folder) or --bag, got both")
    width, height = parse_resolution(args.resolution)
    scene = load_scene(args.scene)
    if args.seed < 0:
        raise InputError(f"--seed: expected an integer of at least 0, got {args.seed}")
    if args.frames < 1:
        raise InputError(f"--frames: expected at least 1, got {args.frames}")
    frames = progress(_sequence_frames(scene, args.seed, args.frames, width, height),
                      total=args.frames, desc="synth", unit="frame",
                      enabled=not args.no_progress and sys.stderr.isatty())
    count = write_sequence_bag(args.bag, frames, overwrite=args.overwrite)
    print(f"synth: {count} frames of scene {scene.name!r} at {width}x{height}, seed {args.seed}, "
          f"written to the bag {args.bag}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Generate the dataset, print class frequencies and the throughput."""
    if args.bag is not None:
        return run_bag(args)
    if args.out is None:
        raise InputError("expected --out (a dataset folder) or --sequence --bag, got neither")
    from edgeseg.synth.dataset_writer import (
        SynthInterrupted,
        SynthJob,
        default_workers,
        parse_splits,
    )
    from edgeseg.synth.job import synthesize
    from edgeseg.synth.scene_config import load_scene, resolve_scene_path

    width, height = parse_resolution(args.resolution)
    if not (16 <= width <= 8192 and 16 <= height <= 8192):  # before any folder is made
        raise InputError(f"--resolution: expected 16..8192 pixels per side, got {width}x{height}")
    splits = parse_splits(args.split)
    scene = load_scene(args.scene)
    if args.seed < 0:
        raise InputError(f"--seed: expected an integer of at least 0, got {args.seed}")
    if args.frames < 1:
        raise InputError(f"--frames: expected at least 1, got {args.frames}")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise InputError(f"--workers: expected at least 1, got {workers}")
    prepare_out_dir(args.out, args.overwrite or args.resume,
                    also=", or --resume to continue an interrupted run")
    print(f"synth: scene {scene.name!r} ({resolve_scene_path(args.scene)}), {args.frames} "
          f"frame(s) at {width}x{height}, seed {args.seed}, "
          f"{'sequence, ' if args.sequence else ''}{workers} worker(s)")
    job = SynthJob(out_dir=args.out, frames=args.frames, seed=args.seed, scene=scene,
                   width=width, height=height, splits=splits, sequence=args.sequence,
                   workers=workers)
    try:
        result = synthesize(job, progress=not args.no_progress and sys.stderr.isatty(),
                            resume=args.resume)
    except SynthInterrupted as stop:
        print(f"synth: interrupted; {args.out}/dataset.yaml lists the {stop.done} of {stop.total} "
              f"frame(s) finished (readable as a dataset); continue with the same command and "
              "--resume", file=sys.stderr)
        raise
    print("class pixel frequencies [%] (cf. thesis table 4.2):")
    print(result.table, end="")
    print(f"synth: {result.frames} frames at {width}x{height} in {result.seconds:.1f} s = "
          f"{result.frames_per_s:.2f} frames/s ({workers} worker(s)); wrote {args.out}")
    return 0
