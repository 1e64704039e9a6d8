"""The YAML files shipped in ``profiles/`` (installed as ``edgeseg.profiles``): profiles at its
top, scene descriptions in ``scenes/``. A name or a path → one existing file."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def bundled_names(*folder: str) -> list[str]:
    """Stems of the ``*.yaml`` files in ``edgeseg.profiles`` (or its sub-``folder``)."""
    root = resources.files("edgeseg.profiles").joinpath(*folder)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def resolve_bundled(name_or_path: str | Path, *folder: str) -> Path | None:
    """An existing file ``name_or_path``, else the bundled ``<folder>/<name>.yaml`` when a bare
    name (optionally with ``.yaml``) names one; None when neither exists."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = resources.files("edgeseg.profiles").joinpath(*folder, f"{path.stem}.yaml")
    if path.suffix in ("", ".yaml") and path.parent == Path(".") and candidate.is_file():
        return Path(str(candidate))
    return None
