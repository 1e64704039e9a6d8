"""``edgeseg synth``: render a synthetic warehouse RGB-D dataset (see ``edgeseg.synth``)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from edgeseg.cli.common import prepare_out_dir
from edgeseg.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``synth``."""
    p = sub.add_parser(
        "synth", help="render a synthetic warehouse RGB-D dataset",
        description="Render procedural warehouse scenes (Open3D ray casting) with a Kinect v2-like "
                    "camera on a trolley: rgb/, depth/ (uint16 mm, 0 = no return), label/ PNGs "
                    "and dataset.yaml. Same seed and scene YAML give byte-identical files.")
    p.add_argument("--out", type=Path, required=True, help="output folder (new or empty)")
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
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"960x540"`` → (960, 540)."""
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit()):
        raise InputError(f"--resolution: expected WIDTHxHEIGHT like 960x540, got {text!r}")
    return int(w), int(h)


def run(args: argparse.Namespace) -> int:
    """Generate the dataset, print class frequencies and the throughput."""
    from edgeseg.atomic import atomic_write_png
    from edgeseg.data.format import default_colours
    from edgeseg.data.preview import frame_preview
    from edgeseg.data.reader import DatasetReader
    from edgeseg.reports.report import environment_info, write_json
    from edgeseg.synth.dataset_writer import (
        SynthJob,
        default_workers,
        generate_dataset,
        parse_splits,
    )
    from edgeseg.synth.scene_config import load_scene, resolve_scene_path

    width, height = parse_resolution(args.resolution)
    splits = parse_splits(args.split)
    scene = load_scene(args.scene)
    if args.frames < 1:
        raise InputError(f"--frames: expected at least 1, got {args.frames}")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise InputError(f"--workers: expected at least 1, got {workers}")
    prepare_out_dir(args.out, args.overwrite)
    print(f"synth: scene {scene.name!r} ({resolve_scene_path(args.scene)}), {args.frames} "
          f"frame(s) at {width}x{height}, seed {args.seed}, "
          f"{'sequence, ' if args.sequence else ''}{workers} worker(s)")
    job = SynthJob(out_dir=args.out, frames=args.frames, seed=args.seed, scene=scene,
                   width=width, height=height, splits=splits, sequence=args.sequence,
                   workers=workers)
    result = generate_dataset(job, progress=not args.no_progress and sys.stderr.isatty())
    reader = DatasetReader(args.out, validate=False)
    atomic_write_png(args.out / "preview.png",
                     frame_preview(reader[0], default_colours(reader.info.class_names)))
    print("class pixel frequencies [%] (cf. thesis table 4.2):")
    print(result.table, end="")
    write_json(args.out / "synth.json", {
        "command": "synth", "scene": scene.name, "frames": result.frames, "seed": args.seed,
        "resolution": [width, height], "sequence": args.sequence, "workers": workers,
        "seconds": result.seconds, "frames_per_s": result.frames_per_s,
        "environment": environment_info()})
    print(f"synth: {result.frames} frames at {width}x{height} in {result.seconds:.1f} s = "
          f"{result.frames_per_s:.2f} frames/s ({workers} worker(s)); wrote {args.out}")
    return 0
