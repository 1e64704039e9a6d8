"""``edgeseg encode``: point clouds or depth images → H / HHA PNGs, with a timing line per frame."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from edgeseg.atomic import atomic_write, atomic_write_png, atomic_write_text
from edgeseg.camera import Intrinsics
from edgeseg.cli.common import add_profile_arguments, check_positive, parse_floats, prepare_out_dir
from edgeseg.config import load_profile, write_resolved_profile
from edgeseg.errors import InputError
from edgeseg.io.frames import load_frame
from edgeseg.plane import GroundPlane
from edgeseg.preprocess.ground_plane import check_plane_prior
from edgeseg.preprocess.pipeline import FramePreprocessor, PreprocessedFrame
from edgeseg.report import environment_info, markdown_table, write_json
from edgeseg.visualize import colorize, side_by_side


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
    p.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                   help="pinhole intrinsics in pixels (required for depth images)")
    p.add_argument("--depth-scale", type=float, default=0.001, metavar="M",
                   help="metres per raw depth unit (default 0.001 = mm; ESANet: 0.0001)")
    p.add_argument("--max-valid-raw", type=int, default=None,
                   help="raw depth values above this are invalid (e.g. 65534: 65535 = saturated)")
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


def _save_npy(path: Path, array: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, array)
    atomic_write(path, lambda tmp: tmp.write_bytes(buffer.getvalue()))


def _write_outputs(out: Path, name: str, rgb: np.ndarray | None, result: PreprocessedFrame,
                   channels: str) -> list[str]:
    enc = result.encoded
    written = [f"{name}_h.png"]
    atomic_write_png(out / written[0], enc.image_u8[..., 0])
    if channels == "hha":
        written.append(f"{name}_hha.png")
        atomic_write_png(out / written[-1], enc.image_u8)
    written.append(f"{name}_values.npy")
    _save_npy(out / written[-1], enc.values)
    missing = ~enc.valid[..., 0]
    tiles = [] if rgb is None else [rgb]
    tiles += [colorize(enc.image_u8[..., 0], missing), colorize(enc.image_u8[..., 0])]
    labels = ([] if rgb is None else ["RGB"]) + ["H (black = no return)", "H inpainted"]
    if channels == "hha":
        tiles.append(enc.image_u8)
        labels.append("HHA")
    written.append(f"{name}_preview.png")
    atomic_write_png(out / written[-1], side_by_side(tiles, labels))
    return written


def run(args: argparse.Namespace) -> int:
    """Encode the inputs (or run the benchmark)."""
    overrides = list(args.overrides) + ([f"encoding.channels={args.channels}"] if args.channels
                                        else [])
    profile = load_profile(args.profile, overrides)
    check_positive(args.repeats, "--repeats")
    if args.benchmark:
        from edgeseg.benchmarks.encoding import run_encoding_benchmark

        prepare_out_dir(args.out, args.overwrite)
        write_resolved_profile(profile, args.out)
        run_encoding_benchmark(profile, args.out, repeats=args.repeats)
        return 0
    if not args.inputs:
        raise InputError("expected at least one input file (or --benchmark), got none")
    missing = [str(p) for p in args.inputs if not p.is_file()]
    if missing:
        raise InputError(f"expected existing input files, got missing {missing}")
    if args.rgb is not None and len(args.inputs) != 1:
        raise InputError(f"--rgb: expected exactly one depth input, got {len(args.inputs)}")
    intrinsics = None
    if args.intrinsics:
        fx, fy, cx, cy = parse_floats(args.intrinsics, 4, "--intrinsics")
        intrinsics = Intrinsics(fx, fy, cx, cy, 1, 1)  # size taken from each depth image
    plane = None
    if args.plane:
        plane = GroundPlane.from_coefficients(parse_floats(args.plane, 4, "--plane"))
        check_plane_prior(plane, profile.ground, "--plane")
    prepare_out_dir(args.out, args.overwrite)
    write_resolved_profile(profile, args.out)
    pre = FramePreprocessor(profile.ground, profile.encoding, plane)
    report = {"command": "encode", "profile": profile.name, "channels": profile.encoding.channels,
              "environment": environment_info(), "frames": []}
    rows = []
    for path in args.inputs:
        frame = load_frame(path, intrinsics=intrinsics, depth_scale_m=args.depth_scale,
                           max_valid_raw=args.max_valid_raw, rgb_path=args.rgb)
        result = pre.process(frame)
        files = _write_outputs(args.out, frame.name, frame.rgb, result, profile.encoding.channels)
        fit = pre.tracker.last_fit if result.plane_fitted else None
        entry = {
            "input": str(path), "size": list(frame.size), "plane": result.plane.coefficients,
            "plane_fitted": result.plane_fitted,
            "inlier_fraction": None if fit is None else fit.inlier_fraction,
            "valid_fraction": float(result.encoded.valid[..., 0].mean()),
            "timings_ms": result.timings_ms, "outputs": files,
        }
        report["frames"].append(entry)
        write_json(args.out / "encode.json", report)  # after every frame: Ctrl-C loses nothing
        fit_text = (f"fitted, {fit.inlier_fraction:.0%} inliers, " if fit is not None
                    else "cached, ")
        print(f"{path.name}: {frame.size[1]}x{frame.size[0]}, plane "
              f"{result.timings_ms['plane_ms']:.1f} ms ({fit_text}camera "
              f"{result.plane.camera_height_m:.2f} m), {profile.encoding.channels.upper()} "
              f"{result.timings_ms['encode_ms']:.1f} ms")
        rows.append([path.name, f"{frame.size[1]}x{frame.size[0]}", result.plane_fitted,
                     result.timings_ms["plane_ms"], result.timings_ms["encode_ms"]])
    table = markdown_table(["input", "size", "plane fitted", "plane ms", "encode ms"], rows)
    atomic_write_text(args.out / "encode.md", f"# edgeseg encode ({profile.name})\n\n{table}")
    print(f"wrote {len(args.inputs)} frame(s) to {args.out}")
    return 0
