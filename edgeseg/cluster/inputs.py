"""``GLOB|LIST`` arguments (``--bags``, ``--data``) → existing paths, and output names."""

from __future__ import annotations

import glob
from collections.abc import Callable, Iterable
from pathlib import Path

from edgeseg.errors import InputError


def expand_inputs(specs: Iterable[str], option: str) -> list[Path]:
    """The paths that ``specs`` name, in order, each once.

    Each spec is a glob (``logs/2026-*/*.bag``, ``**`` recurses), a comma-separated list of
    paths or globs, or ``@FILE``: a text file with one path or glob a line (``#`` comments).
    A glob that matches nothing and a path that does not exist are errors naming ``option``.
    """
    found: list[Path] = []
    for spec in specs:
        for item in _items(spec, option):
            matches = sorted(glob.glob(item, recursive=True)) if glob.has_magic(item) else (
                [item] if Path(item).exists() else [])
            if not matches:
                what = "a glob that matches" if glob.has_magic(item) else "an existing path"
                raise InputError(f"{option}: expected {what}, got {item!r} (nothing there)")
            found += [Path(m) for m in matches]
    unique = list(dict.fromkeys(p.resolve() for p in found))
    if not unique:
        raise InputError(f"{option}: expected at least one path, got none")
    return unique


def _items(spec: str, option: str) -> list[str]:
    if spec.startswith("@"):
        listing = Path(spec[1:])
        if not listing.is_file():
            raise InputError(f"{option}: expected @FILE to name a list of paths, got {spec!r} "
                             "(no such file)")
        lines = (line.split("#", 1)[0].strip() for line in listing.read_text().splitlines())
        return [line for line in lines if line]
    return [part.strip() for part in spec.split(",") if part.strip()]


def output_names(inputs: list[Path], name_of: Callable[[Path], str]) -> dict[Path, str]:
    """input → ``name_of(input)``, the output's name in the job folder; two inputs with one
    output name are an error (rename one, or run them as two jobs)."""
    names: dict[str, Path] = {}
    for path in inputs:
        name = name_of(path)
        if name in names:
            raise InputError(f"inputs: expected one output name per input, got {name!r} for "
                             f"both {names[name]} and {path}")
        names[name] = path
    return {path: name for name, path in names.items()}
