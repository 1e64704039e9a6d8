"""What an exported ONNX graph carries so nothing depends on a second config file.

One ``metadata_props`` entry, ``edgeseg.pipeline``, holds JSON: the resolved profile (with
its preprocessing spec, the ``encoding`` section), the class names, the training camera and
where the CRF runs. The schema and its parser belong to the runtime
(``edgeseg.runtime.model_file``); this module attaches the payload to an ``onnx.ModelProto``.
"""

from __future__ import annotations

from typing import Any

from edgeseg.config.schema import Profile
from edgeseg.runtime.model_file import (
    METADATA_KEY,
    METADATA_VERSION,
    TrainCamera,
    pipeline_metadata,
)

__all__ = ["METADATA_KEY", "METADATA_VERSION", "attach_pipeline_metadata", "pipeline_metadata",
           "train_camera_of"]


def train_camera_of(profile: Profile) -> TrainCamera | None:
    """The camera a net trained on ``profile``'s data saw: the scene camera at
    ``data.resolution`` (synthetic data), or None when the scene cannot be loaded."""
    from edgeseg.synth.dataset_writer import frame_intrinsics
    from edgeseg.synth.scene_config import load_scene

    try:
        scene = load_scene(profile.data.scene)
    except (OSError, ValueError):
        return None
    width, height = profile.data.resolution
    k = frame_intrinsics(scene, width, height)
    return TrainCamera(k.fx, k.fy, width, height)


def attach_pipeline_metadata(model: Any, profile: Profile, **options: Any) -> Any:
    """Set the pipeline metadata on an ``onnx.ModelProto`` in place (replacing an old entry).

    options: the keyword arguments of ``pipeline_metadata`` (crf, crf_parameters,
    train_camera, variant).
    """
    for key, value in pipeline_metadata(profile, **options).items():
        for prop in list(model.metadata_props):
            if prop.key == key:
                model.metadata_props.remove(prop)
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model
