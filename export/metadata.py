"""Attach the model-file contract's pipeline metadata to an ``onnx.ModelProto``.

The payload and its key are the runtime's (``edgeseg.runtime.model_file``): the writer here
and the reader there cannot drift apart.
"""

from __future__ import annotations

from typing import Any

from edgeseg.config.schema import Profile
from edgeseg.runtime.model_file import pipeline_metadata


def attach_pipeline_metadata(model: Any, profile: Profile) -> Any:
    """Set the pipeline metadata on an ``onnx.ModelProto`` in place (replacing an old entry)."""
    for key, value in pipeline_metadata(profile).items():
        for prop in list(model.metadata_props):
            if prop.key == key:
                model.metadata_props.remove(prop)
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model
