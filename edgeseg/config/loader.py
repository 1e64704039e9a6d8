"""The one profile loader: YAML (+ one level of ``extends:``) + ``--set`` → frozen dataclasses.

Conversion is driven by the dataclasses' type hints, so adding a field to ``schema.py`` is the
whole change needed to make it configurable. Unknown keys are errors with a close-match hint.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from edgeseg.atomic import atomic_write_text
from edgeseg.config.bundled import bundled_names, resolve_bundled
from edgeseg.config.schema import Profile
from edgeseg.errors import ConfigError, EdgesegError

T = TypeVar("T")

RESOLVED_PROFILE_NAME = "profile.resolved.yaml"


def _hint(key: str, candidates: typing.Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _convert(value: Any, hint: Any, where: str) -> Any:
    """Convert a YAML value to the type ``hint``; raise ``ConfigError`` naming ``where``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping of keys, got {value!r}")
        return build_section(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        # Alternatives in order (e.g. ``bool | Literal["auto"]``): the first that takes the value.
        errors = []
        for alternative in non_none:
            try:
                return _convert(value, alternative, where)
            except ConfigError as err:
                errors.append(str(err).removeprefix(f"{where}: "))
        if len(errors) == 1:
            raise ConfigError(f"{where}: {errors[0]}")
        wanted = " or ".join(e.split(", got ")[0].removeprefix("expected ") for e in errors)
        raise ConfigError(f"{where}: expected {wanted}, got {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}"
                              f"{_hint(str(value), [str(a) for a in args])}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected a list of {len(args)} values, got {list(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported type hint {hint!r} at {where}")  # a schema bug, not user error


def build_section(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a mapping, rejecting unknown keys.

    ``where`` is the dotted path used in error messages (e.g. ``"ground"``).
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    prefix = f"{where}." if where else ""
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}: unknown key{_hint(str(key), names)}; "
                              f"expected one of {names}")
        kwargs[key] = _convert(value, hints[key], f"{prefix}{key}")
    try:
        return cls(**kwargs)
    except ConfigError as err:
        message = str(err)
        if where and not message.startswith(prefix):
            message = prefix + message
        raise ConfigError(message) from None


def _to_plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    return value


def section_to_dict(section: Any) -> dict[str, Any]:
    """Any frozen config dataclass as plain YAML/JSON data (tuples become lists)."""
    return _to_plain(dataclasses.asdict(section))


def profile_to_dict(profile: Profile) -> dict[str, Any]:
    """The profile as plain YAML/JSON data (tuples become lists); inverse of ``profile_from_dict``."""
    return section_to_dict(profile)


def profile_from_dict(data: dict[str, Any]) -> Profile:
    """Build a ``Profile`` from plain data, e.g. the copy stored inside a checkpoint or ONNX file."""
    if not isinstance(data, dict):
        raise ConfigError(f"profile: expected a mapping of sections, got {type(data).__name__}")
    return build_section(Profile, data)


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set: expected section.key=value, got {item!r}")
    path, text = item.split("=", 1)
    keys = path.strip().split(".")
    if not all(keys):
        raise ConfigError(f"--set: expected section.key=value, got {item!r}")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {path}: value {text!r} is not valid YAML ({err})") from None
    return keys, value


def apply_overrides(data: dict[str, Any], overrides: typing.Sequence[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with ``section.key=value`` overrides applied (values as YAML).

    Keys are checked against the schema when the result is built, so a typo still gets a hint.
    """
    result = copy.deepcopy(data)
    for item in overrides:
        keys, value = _parse_override(item)
        node = result
        for key in keys[:-1]:
            child = node.setdefault(key, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {item}: {key!r} is a value, not a section")
            node = child
        node[keys[-1]] = value
    return result


def read_utf8(path: Path, error: type[EdgesegError] = ConfigError) -> str:
    """The text of a YAML/JSON file, or ``error`` naming the file for unreadable or non-UTF-8
    bytes (a user mistake, not a traceback)."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: expected a UTF-8 text file, got byte 0x{err.object[err.start]:02x} "
                    f"at offset {err.start}") from None
    except OSError as err:
        raise error(f"{path}: expected a readable text file, got {err.strerror}") from None


def _read_yaml(path: Path) -> dict[str, Any]:
    text = read_utf8(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def bundled_profiles() -> list[str]:
    """Names of the profiles shipped with the package (``profiles/*.yaml``)."""
    return bundled_names()


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """A path to an existing YAML file, or the name of a bundled profile (``thesis``, ``tiny``)."""
    found = resolve_bundled(name_or_path)
    if found is not None:
        return found
    path = Path(name_or_path)
    names = bundled_profiles()
    raise ConfigError(f"profile: expected a YAML file or one of {names}, got {str(name_or_path)!r}"
                      f"{_hint(path.stem, names)}")


def load_profile_dict(name_or_path: str | Path) -> dict[str, Any]:
    """Read a profile YAML and resolve its single level of ``extends:`` into one mapping."""
    path = resolve_profile_path(name_or_path)
    data = _read_yaml(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends: expected a profile name or path, got {parent!r}")
    parent_path = path.parent / parent
    base = _read_yaml(resolve_profile_path(parent_path if parent_path.is_file() else parent))
    if "extends" in base:
        raise ConfigError(f"{path}: extends {parent!r}, which extends {base['extends']!r}: "
                          "expected one level of extends; merge them into one base profile")
    merged = _deep_merge(base, data)
    merged.setdefault("name", path.stem)
    return merged


def load_profile(name_or_path: str | Path = "thesis", overrides: typing.Sequence[str] = ()) -> Profile:
    """Load a profile by bundled name or path, apply ``--set`` overrides, validate everything."""
    data = apply_overrides(load_profile_dict(name_or_path), overrides)
    return profile_from_dict(data)


def write_resolved_profile(profile: Profile, out_dir: str | Path) -> Path:
    """Write the fully resolved profile next to an output (atomic); returns the file's path."""
    path = Path(out_dir) / RESOLVED_PROFILE_NAME
    text = yaml.safe_dump(profile_to_dict(profile), sort_keys=False)
    atomic_write_text(path, text)
    return path
