"""``edgeseg encode``: point clouds or depth images → H / HHA PNGs, with a timing line per frame."""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.cli.common import (
    add_depth_image_arguments,
    add_profile_arguments,
    check_depth_image_arguments,
    check_positive,
    parse_floats,
    parse_intrinsics,
    prepare_out_dir,
)
from edgeseg.config import load_profile, write_resolved_profile
from edgeseg.errors import InputError
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.encode_files import FrameSource, check_inputs, encode_files
from edgeseg.preprocess.ground_plane import check_plane_prior


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``encode``."""
    p = sub.add_parser(
        "encode", help="encode point clouds / depth images as H or HHA images",
        description="Fit the ground plane (once per sequence, as the profile says) and encode "
                    "each input as height-over-ground (H) or HHA, inpainted, as 8-bit PNGs, "
                    "float .npy, a preview PNG and a JSON/Markdown timing report.")
    p.add_argument("inputs", nargs="*", type=Path,
                   help=".pcd organized clouds or 16-bit depth PNGs, in sequence order")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    add_profile_arguments(p)
    p.add_argument("--channels", choices=("h", "hha"),
                   help="shortcut for --set encoding.channels=…")
    add_depth_image_arguments(p)
    p.add_argument("--rgb", type=Path, help="colour image of a single depth input")
    p.add_argument("--plane", metavar="A,B,C,D",
                   help="use this ground plane (a x + b y + c z + d = 0) instead of fitting")
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into a folder that already holds files")
    p.add_argument("--benchmark", action="store_true",
                   help="time our encoding against Open3D on synthetic 960x540 and 512x424 "
                        "clouds instead of encoding inputs")
    p.add_argument("--repeats", type=int, default=20, help="timed repeats per benchmark entry")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Encode the inputs (or run the benchmark)."""
    overrides = list(args.overrides) + ([f"encoding.channels={args.channels}"] if args.channels
                                        else [])
    profile = load_profile(args.profile, overrides)
    check_positive(args.repeats, "--repeats")
    check_depth_image_arguments(args)
    if args.benchmark:
        from edgeseg.benchmarks.encoding import run_encoding_benchmark

        prepare_out_dir(args.out, args.overwrite)
        write_resolved_profile(profile, args.out)
        run_encoding_benchmark(profile, args.out, repeats=args.repeats)
        return 0
    if not args.inputs:
        raise InputError("expected at least one input file (or --benchmark), got none")
    intrinsics = None
    if args.intrinsics:
        intrinsics = parse_intrinsics(args.intrinsics)
    plane = None
    if args.plane:
        plane = GroundPlane.from_coefficients(parse_floats(args.plane, 4, "--plane"))
        check_plane_prior(plane, profile.ground, "--plane")
    source = FrameSource(intrinsics, args.depth_scale, args.max_valid_raw, args.rgb)
    check_inputs(args.inputs, source)  # before anything is written
    prepare_out_dir(args.out, args.overwrite)
    write_resolved_profile(profile, args.out)
    encode_files(args.inputs, profile, args.out, source=source, plane=plane, on_frame=print)
    print(f"wrote {len(args.inputs)} frame(s) to {args.out}")
    return 0
