"""Pieces every subcommand shares: ``--profile``/``--set`` and argument parsers for vectors."""

from __future__ import annotations

import argparse
from pathlib import Path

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


def prepare_out_dir(out: Path, overwrite: bool) -> None:
    """Create ``out``; refuse a folder that already holds files unless ``overwrite``.

    Nothing is lost: the check runs before anything is written.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: expected a folder, got the file {out}")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"--out: expected an empty or new folder, got {out} holding files "
                         "(pass --overwrite to write into it; nothing was changed)")
    out.mkdir(parents=True, exist_ok=True)
