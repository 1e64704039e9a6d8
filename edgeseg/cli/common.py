"""Pieces every subcommand shares: ``--profile``/``--set`` and argument parsers for vectors."""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Any

from edgeseg.config import load_profile
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError


def add_profile_arguments(parser: argparse.ArgumentParser, default: str = "thesis") -> None:
    """Add ``--profile`` and repeatable ``--set section.key=value``."""
    parser.add_argument("--profile", default=default,
                        help=f"bundled profile name or YAML path (default: {default})")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="SECTION.KEY=VALUE",
                        help="override a profile value (YAML syntax), e.g. ground.max_tilt_deg=20")


def profile_from_args(args: argparse.Namespace) -> Profile:
    """The resolved profile of a parsed command line."""
    return load_profile(args.profile, args.overrides)


def parse_floats(text: str, count: int, name: str) -> tuple[float, ...]:
    """Parse ``"a,b,c"`` into exactly ``count`` floats, or raise ``InputError``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise InputError(f"{name}: expected {count} comma-separated numbers, got {text!r}")
    return values


def prepare_out_dir(out: Path, overwrite: bool, *, require_empty: bool = True,
                    also: str = "") -> None:
    """Create ``out`` and check it can be written; refuse a folder that already holds files
    unless ``overwrite`` (or not ``require_empty``).

    Nothing is lost: the checks run before anything is written, so a bad ``--out`` (a file,
    a read-only place) fails in a second, not after the work. ``also``: another way out for
    the message about a folder holding files (e.g. ``--resume``).
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: expected a folder, got the file {out}")
    if require_empty and out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"--out: expected an empty or new folder, got {out} holding files "
                         f"(pass --overwrite to write into it{also}; nothing was changed)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        # os.access says nothing for root or read-only mounts: try a real file.
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as err:
        raise InputError(f"--out: expected a writable folder, got {out} "
                         f"({err.strerror or err})") from None


def check_depth_image_arguments(args: argparse.Namespace) -> None:
    """``--depth-scale`` (finite, in (0, 1] m per unit) and ``--max-valid-raw`` (1..65535) of
    ``add_depth_image_arguments``, checked before any file is read so the message names them."""
    from edgeseg.io.depth_png import MAX_RAW

    if not (math.isfinite(args.depth_scale) and 0 < args.depth_scale <= 1):
        raise InputError(f"--depth-scale: expected metres per raw depth unit, a finite number in "
                         f"(0, 1] (0.001 = mm), got {args.depth_scale}")
    max_valid_raw = getattr(args, "max_valid_raw", None)  # extract and run have no such option
    if max_valid_raw is not None and not 1 <= max_valid_raw <= MAX_RAW:
        raise InputError(f"--max-valid-raw: expected a raw depth value in 1..{MAX_RAW} (0 already "
                         f"means no return), got {max_valid_raw}")


def check_positive(value: int, flag: str, minimum: int = 1) -> int:
    """``value`` when ≥ ``minimum``, else ``InputError`` naming ``flag``."""
    if value < minimum:
        raise InputError(f"{flag}: expected an integer of at least {minimum}, got {value}")
    return value


def parse_intrinsics(text: str) -> Any:
    """``--intrinsics FX,FY,CX,CY`` (pixels) → ``Intrinsics``. Its size is nominal: reading a
    depth image (``load_frame``) sets the image's own width and height."""
    from edgeseg.geometry.camera import Intrinsics

    fx, fy, cx, cy = parse_floats(text, 4, "--intrinsics")
    return Intrinsics(fx, fy, cx, cy, 1, 1)


def add_depth_image_arguments(parser: argparse.ArgumentParser) -> None:
    """``--intrinsics``, ``--depth-scale`` and ``--max-valid-raw``: how to read 16-bit depth
    images (``load_frame``)."""
    parser.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                        help="pinhole intrinsics in pixels (required for depth images)")
    parser.add_argument("--depth-scale", type=float, default=0.001, metavar="M",
                        help="metres per raw depth unit (default 0.001 = mm; ESANet: 0.0001)")
    parser.add_argument("--max-valid-raw", type=int, default=None,
                        help="raw depth values above this are invalid (e.g. 65534: 65535 = "
                             "saturated)")


DEFAULT_REAL_SPLITS = "train=0.8,val=0.1,test=0.1"


def add_split_arguments(parser: argparse.ArgumentParser) -> None:
    """``--split`` fractions and ``--seed`` for recorded frames (``edgeseg.data.splits``)."""
    parser.add_argument("--split", default=DEFAULT_REAL_SPLITS,
                        help=f"split fractions (default {DEFAULT_REAL_SPLITS}); whole sequences "
                             "stay in one split, one sequence is cut into contiguous blocks")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the sequence shuffle (default 0)")


def add_bag_reading_arguments(parser: Any, depth_scale_help: str) -> None:
    """The topics, ``--slop-ms`` and ``--depth-scale`` of reading a bag's synchronised frames
    (run, extract, select; ``parser``: a parser or an argument group)."""
    parser.add_argument("--image-topic", help="colour sensor_msgs/Image topic (rgb8/bgr8/mono8)")
    parser.add_argument("--cloud-topic", help="organized sensor_msgs/PointCloud2 topic")
    parser.add_argument("--depth-topic",
                        help="depth sensor_msgs/Image topic (16UC1 mm or 32FC1 m)")
    parser.add_argument("--camera-info-topic", help="sensor_msgs/CameraInfo of the depth image")
    parser.add_argument("--slop-ms", type=float, default=30.0,
                        help="largest colour/depth stamp difference of a pair (default 30)")
    parser.add_argument("--depth-scale", type=float, default=0.001, metavar="M",
                        help=depth_scale_help)


def add_ground_profile_argument(parser: argparse.ArgumentParser) -> None:
    """``--ground-profile``: the ground-plane prior of another profile (a rig unlike the model's)."""
    parser.add_argument("--ground-profile", default=None, metavar="PROFILE",
                        help="take the ground-plane prior from this profile (e.g. mosd for a "
                             "table-top rig; default: the model's)")
