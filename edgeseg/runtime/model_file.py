"""The edgeseg ONNX model-file contract, read with ONNX Runtime only.

An exported graph has inputs ``rgb`` (N, 3, H, W) float32 and, for RGB-H / RGB-HHA nets,
``depth`` (N, 1|3, H, W) float32, and one output ``scores`` (N, C, H, W) float32 logits. One
``metadata_props`` entry, ``edgeseg.pipeline``, holds JSON: the metadata version, the resolved
profile (with its preprocessing spec, the ``encoding`` section) and the class names, so the
runtime rebuilds the whole pipeline from the file alone. ``edgeseg.export`` writes this
contract (importing it from here); the runtime reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from edgeseg import __version__
from edgeseg.config.loader import profile_from_dict, profile_to_dict
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError

INPUT_RGB, INPUT_DEPTH, OUTPUT_SCORES = "rgb", "depth", "scores"
METADATA_KEY = "edgeseg.pipeline"
METADATA_VERSION = 1
SUPPORTED_METADATA_VERSIONS = (METADATA_VERSION,)


def pipeline_metadata(profile: Profile) -> dict[str, str]:
    """The ``{key: json}`` metadata of a pipeline built from ``profile`` (the model-file payload)."""
    payload = {
        "metadata_version": METADATA_VERSION,
        "edgeseg_version": __version__,
        "class_names": list(profile.classes.names),
        "ignore_index": profile.classes.ignore_index,
        "preprocessing": profile_to_dict(profile)["encoding"],
        "profile": profile_to_dict(profile),
    }
    return {METADATA_KEY: json.dumps(payload, sort_keys=True)}


@dataclass(frozen=True)
class PipelineMetadata:
    """Everything needed to rebuild the pipeline around an ONNX graph."""

    profile: Profile
    class_names: tuple[str, ...]
    edgeseg_version: str


def open_session(path: str | Path, options: object | None = None,
                 providers: tuple[str, ...] = ("CPUExecutionProvider",)) -> object:
    """An ``onnxruntime.InferenceSession`` for ``path``; ``InputError`` for a missing or bad file."""
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected an ONNX file, got missing path {path}")
    try:
        return ort.InferenceSession(str(path), options, providers=list(providers))
    except Exception as err:  # onnxruntime raises its own exception types
        raise InputError(f"{path}: expected a valid ONNX model, got {err}") from None


def read_pipeline_metadata(path: str | Path) -> PipelineMetadata:
    """Read and validate the ``edgeseg.pipeline`` metadata of an ONNX file."""
    return pipeline_metadata_of(open_session(path), path)


def pipeline_metadata_of(session: object, path: str | Path) -> PipelineMetadata:
    """The pipeline metadata of an open ``onnxruntime.InferenceSession`` (``path`` for errors).

    Lets a caller that runs the model read its pipeline without loading the file twice.
    """
    meta = session.get_modelmeta().custom_metadata_map
    if METADATA_KEY not in meta:
        raise InputError(f"{path}: expected edgeseg pipeline metadata ({METADATA_KEY!r}), got "
                         f"keys {sorted(meta)}; export it with edgeseg export")
    payload = json.loads(meta[METADATA_KEY])
    version = payload.get("metadata_version")
    if version not in SUPPORTED_METADATA_VERSIONS:
        raise InputError(f"{path}: expected metadata version in {SUPPORTED_METADATA_VERSIONS}, "
                         f"got {version}")
    profile = profile_from_dict(payload["profile"])
    return PipelineMetadata(profile, tuple(payload["class_names"]), payload["edgeseg_version"])
