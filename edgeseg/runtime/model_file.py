"""Read the pipeline description an exported ONNX file carries, with ONNX Runtime only."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from edgeseg.config.loader import profile_from_dict
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.export.metadata import METADATA_KEY, METADATA_VERSION

SUPPORTED_METADATA_VERSIONS = (METADATA_VERSION,)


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
