"""Where a compressed graph comes from: variant, its parameters and the hash of its parent file.

A second ``metadata_props`` entry, ``edgeseg.compression``, next to the pipeline metadata
(``edgeseg.pipeline``, whose schema the runtime owns): every compression step keeps the
pipeline entry as it is and appends one link to this chain, so a file names every step
between it and the FP32 export it was derived from.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

COMPRESSION_KEY = "edgeseg.compression"


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def metadata_value(model: Any, key: str) -> str | None:
    """The ``metadata_props`` value of ``key`` in an ``onnx.ModelProto`` (None if absent)."""
    for prop in model.metadata_props:
        if prop.key == key:
            return prop.value
    return None


def set_metadata_value(model: Any, key: str, value: str) -> None:
    """Set (replace) one ``metadata_props`` entry of an ``onnx.ModelProto`` in place."""
    for prop in list(model.metadata_props):
        if prop.key == key:
            model.metadata_props.remove(prop)
    entry = model.metadata_props.add()
    entry.key, entry.value = key, value


def compression_chain(model: Any) -> list[dict[str, Any]]:
    """The steps recorded in a ModelProto, oldest first ([] for a plain export)."""
    value = metadata_value(model, COMPRESSION_KEY)
    return [] if value is None else list(json.loads(value)["chain"])


def add_compression_step(model: Any, *, variant: str, parameters: dict[str, Any],
                         parent_sha256: str | None) -> Any:
    """Append one step (variant name, JSON-able parameters, parent file hash) in place.

    ``parent_sha256`` is None only for a step applied in torch before the first export
    (e.g. reduced fc6), whose parent is a checkpoint; the checkpoint's hash goes in
    ``parameters`` then.
    """
    chain = compression_chain(model)
    chain.append({"variant": variant, "parameters": parameters, "parent_sha256": parent_sha256})
    set_metadata_value(model, COMPRESSION_KEY, json.dumps({"chain": chain}, sort_keys=True))
    return model


def copy_metadata(source: Any, target: Any) -> Any:
    """Copy every ``metadata_props`` entry of ``source`` onto ``target`` (tools such as the
    quantiser or a simplifier may drop them); returns ``target``."""
    for prop in source.metadata_props:
        set_metadata_value(target, prop.key, prop.value)
    return target
