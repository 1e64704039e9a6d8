"""The ONNX model-file contract between export and runtime: names, metadata schema, parsing.

An exported graph has inputs ``rgb`` (N, 3, H, W) float32 and, for RGB-H / RGB-HHA nets,
``depth`` (N, 1|3, H, W) float32 (``prepare_network_input``'s outputs), and one output
``scores`` (N, C, H, W) float32 logits. One ``metadata_props`` entry, ``edgeseg.pipeline``,
holds JSON (schema version ``METADATA_VERSION``)::

    metadata_version   int, 1 or 2
    edgeseg_version    str
    class_names        [str, ...]           (C names; must match the score channels)
    ignore_index       int
    preprocessing      {encoding section}   (a copy of profile.encoding, for readers)
    profile            {resolved profile}
    variant            str                  (v2, optional: e.g. "fp32", "int8"; else file stem)
    train_camera       {fx, fy, width, height} or null
                                            (v2: the camera the net was trained at, pixels;
                                            the runtime's scale stage brings frames to it)
    crf                {placement, ...}     (v2; v1 files: "graph" when profile.crf.enabled)
        placement      "graph" (CRF inside the graph), "stage" (graph = FCN alone, the runtime
                       runs ``SeparableCRF``) or "none" (no CRF)
        config         {crf section}        (stage: θ, iterations, grid factor ``downsample``)
        spatial_weight [C floats], bilateral_weight [C floats], compatibility [[C x C]]
                                            (stage: the trained parameters)

Writers (``edgeseg.export``) build the payload with ``build_metadata_payload``; the runtime
reads it with ONNX Runtime alone through ``parse_metadata_payload``. Every malformed file is
a ``ModelError`` saying what was expected.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from edgeseg import __version__
from edgeseg.config.loader import build_section, profile_from_dict, profile_to_dict, section_to_dict
from edgeseg.config.model import CRFConfig
from edgeseg.config.schema import Profile
from edgeseg.errors import ConfigError, EdgesegError, InputError, ModelError
from edgeseg.runtime.crf import CRFParameters

METADATA_KEY = "edgeseg.pipeline"
METADATA_VERSION = 2
SUPPORTED_METADATA_VERSIONS = (1, 2)
INPUT_RGB, INPUT_DEPTH, OUTPUT_SCORES = "rgb", "depth", "scores"
CRF_PLACEMENTS = ("graph", "stage", "none")

CRFPlacement = Literal["graph", "stage", "none"]


@dataclass(frozen=True)
class TrainCamera:
    """The pixel scale a net was trained at: focal lengths (px) of frames ``width`` x ``height``."""

    fx: float
    fy: float
    width: int
    height: int


@dataclass(frozen=True)
class CRFStage:
    """Where the CRF runs and, for ``placement == "stage"``, its trained parameters."""

    placement: CRFPlacement
    config: CRFConfig | None = None
    parameters: CRFParameters | None = None


@dataclass(frozen=True)
class PipelineMetadata:
    """Everything needed to rebuild the pipeline around an ONNX graph."""

    profile: Profile
    class_names: tuple[str, ...]
    edgeseg_version: str
    metadata_version: int = METADATA_VERSION
    variant: str | None = None
    train_camera: TrainCamera | None = None
    crf: CRFStage = CRFStage("graph")


def build_metadata_payload(profile: Profile, *, crf: CRFPlacement = "graph",
                           crf_parameters: CRFParameters | None = None,
                           train_camera: TrainCamera | None = None,
                           variant: str | None = None) -> dict[str, Any]:
    """The JSON payload (a dict) of a graph exported from a net trained with ``profile``.

    crf: where the CRF runs (see the module docstring); "stage" needs ``crf_parameters``.
    """
    if crf not in CRF_PLACEMENTS:
        raise InputError(f"crf: expected one of {list(CRF_PLACEMENTS)}, got {crf!r}")
    if crf == "stage" and crf_parameters is None:
        raise InputError("crf 'stage': expected the trained CRF parameters, got None")
    if crf != "none" and not profile.crf.enabled:
        raise InputError(f"crf {crf!r}: expected a profile with crf.enabled, got a net without a CRF "
                         "(export it with crf='none')")
    crf_entry: dict[str, Any] = {"placement": crf}
    if crf == "stage":
        crf_entry.update(
            config=section_to_dict(profile.crf),
            spatial_weight=np.asarray(crf_parameters.spatial_weight, np.float64).tolist(),
            bilateral_weight=np.asarray(crf_parameters.bilateral_weight, np.float64).tolist(),
            compatibility=np.asarray(crf_parameters.compatibility, np.float64).tolist())
    as_dict = profile_to_dict(profile)
    return {
        "metadata_version": METADATA_VERSION,
        "edgeseg_version": __version__,
        "class_names": list(profile.classes.names),
        "ignore_index": profile.classes.ignore_index,
        "preprocessing": as_dict["encoding"],
        "profile": as_dict,
        "variant": variant,
        "train_camera": None if train_camera is None else {
            "fx": train_camera.fx, "fy": train_camera.fy,
            "width": train_camera.width, "height": train_camera.height},
        "crf": crf_entry,
    }


def pipeline_metadata(profile: Profile, **options: Any) -> dict[str, str]:
    """The ``{METADATA_KEY: json}`` metadata of a graph exported from ``profile``; options are
    ``build_metadata_payload``'s (crf, crf_parameters, train_camera, variant)."""
    return {METADATA_KEY: json.dumps(build_metadata_payload(profile, **options), sort_keys=True)}


def _need(payload: dict, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if key not in payload:
        raise ModelError(f"{where}: expected key {key!r} in the edgeseg metadata, got keys "
                         f"{sorted(payload)}")
    value = payload[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise ModelError(f"{where}: expected {key!r} of type {names}, got {type(value).__name__}")
    return value


def _float_array(values: Any, shape: tuple[int, ...], name: str, where: str) -> np.ndarray:
    try:
        array = np.asarray(values, np.float32)
    except (TypeError, ValueError):
        raise ModelError(f"{where}: expected crf.{name} as numbers of shape {shape}, got "
                         f"{str(values)[:60]}") from None
    if array.shape != shape or not np.isfinite(array).all():
        raise ModelError(f"{where}: expected crf.{name} as finite numbers of shape {shape}, got "
                         f"shape {array.shape}")
    return array


def _parse_crf(entry: Any, num_classes: int, where: str) -> CRFStage:
    if not isinstance(entry, dict):
        raise ModelError(f"{where}: expected 'crf' as an object, got {type(entry).__name__}")
    placement = _need(entry, "placement", str, where + ": crf")
    if placement not in CRF_PLACEMENTS:
        raise ModelError(f"{where}: expected crf.placement in {list(CRF_PLACEMENTS)}, got "
                         f"{placement!r}")
    if placement != "stage":
        return CRFStage(placement)
    config_data = _need(entry, "config", dict, where + ": crf")
    try:
        config = build_section(CRFConfig, config_data)
    except ConfigError as err:
        raise ModelError(f"{where}: crf.config: {err}") from None
    c = num_classes
    parameters = CRFParameters(
        _float_array(_need(entry, "spatial_weight", list, where + ": crf"), (c,), "spatial_weight",
                     where),
        _float_array(_need(entry, "bilateral_weight", list, where + ": crf"), (c,),
                     "bilateral_weight", where),
        _float_array(_need(entry, "compatibility", list, where + ": crf"), (c, c), "compatibility",
                     where))
    return CRFStage("stage", config, parameters)


def parse_metadata_payload(text: str, where: str = "model") -> PipelineMetadata:
    """Parse and validate the JSON of the ``edgeseg.pipeline`` entry (``where``: for errors)."""
    try:
        payload = json.loads(text)
    except (json.JSONDecodeError, TypeError) as err:
        raise ModelError(f"{where}: expected JSON in the {METADATA_KEY!r} metadata, got invalid "
                         f"text ({err})") from None
    if not isinstance(payload, dict):
        raise ModelError(f"{where}: expected a JSON object in the {METADATA_KEY!r} metadata, got "
                         f"{type(payload).__name__}")
    version = payload.get("metadata_version")
    if version not in SUPPORTED_METADATA_VERSIONS or isinstance(version, bool):
        raise ModelError(f"{where}: expected metadata version in {SUPPORTED_METADATA_VERSIONS}, "
                         f"got {version!r} (re-export the model with this edgeseg)")
    profile_data = _need(payload, "profile", dict, where)
    names = _need(payload, "class_names", list, where)
    edgeseg_version = _need(payload, "edgeseg_version", str, where)
    try:
        profile = profile_from_dict(profile_data)
    except EdgesegError as err:
        raise ModelError(f"{where}: metadata profile: {err}") from None
    if not all(isinstance(n, str) for n in names) or tuple(names) != profile.classes.names:
        raise ModelError(f"{where}: expected class_names equal to the profile's "
                         f"{list(profile.classes.names)}, got {names}")
    if version == 1:
        crf = CRFStage("graph" if profile.crf.enabled else "none")
        return PipelineMetadata(profile, tuple(names), edgeseg_version, 1, None, None, crf)
    variant = payload.get("variant")
    if variant is not None and not isinstance(variant, str):
        raise ModelError(f"{where}: expected 'variant' of type str or null, got "
                         f"{type(variant).__name__}")
    camera_data = _need(payload, "train_camera", (dict, type(None)), where)
    camera = None
    if camera_data is not None:
        for key in ("fx", "fy", "width", "height"):
            _need(camera_data, key, (int, float), where + ": train_camera")
        camera = TrainCamera(float(camera_data["fx"]), float(camera_data["fy"]),
                             int(camera_data["width"]), int(camera_data["height"]))
        if not (camera.fx > 0 and camera.fy > 0 and camera.width > 0 and camera.height > 0):
            raise ModelError(f"{where}: expected a positive train_camera, got {camera_data}")
    crf = _parse_crf(_need(payload, "crf", dict, where), len(names), where)
    return PipelineMetadata(profile, tuple(names), edgeseg_version, int(version), variant, camera,
                            crf)


def open_session(path: str | Path, options: object | None = None,
                 providers: tuple[str, ...] = ("CPUExecutionProvider",)) -> object:
    """An ``onnxruntime.InferenceSession`` for ``path``; ``InputError`` for a missing or bad file."""
    import onnxruntime as ort

    if not isinstance(path, str | os.PathLike):
        raise InputError(f"path: expected an ONNX file path (str or os.PathLike), got "
                         f"{type(path).__name__}")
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


def metadata_from_map(meta: dict[str, str], path: str | Path) -> PipelineMetadata:
    """The pipeline metadata from a ``{key: value}`` map of an ONNX file's metadata_props."""
    if METADATA_KEY not in meta:
        raise ModelError(f"{path}: expected edgeseg pipeline metadata ({METADATA_KEY!r}), got "
                         f"keys {sorted(meta)}; export it with edgeseg export")
    return parse_metadata_payload(meta[METADATA_KEY], str(path))


def pipeline_metadata_of(session: object, path: str | Path) -> PipelineMetadata:
    """The pipeline metadata of an open ``onnxruntime.InferenceSession`` (``path`` for errors).

    Lets a caller that runs the model read its pipeline without loading the file twice.
    """
    return metadata_from_map(dict(session.get_modelmeta().custom_metadata_map), path)
