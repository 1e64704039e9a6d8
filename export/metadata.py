"""What an exported ONNX graph carries so nothing depends on a second config file.

One ``metadata_props`` entry, ``edgeseg.pipeline``, holds JSON: the resolved profile (with
its preprocessing spec, the ``encoding`` section) and the class names. The runtime reads it
with ONNX Runtime alone (``edgeseg.runtime.read_pipeline_metadata``).
"""

from __future__ import annotations

import json
from typing import Any

from edgeseg import __version__
from edgeseg.config.loader import profile_to_dict
from edgeseg.config.schema import Profile

METADATA_KEY = "edgeseg.pipeline"
METADATA_VERSION = 1


def pipeline_metadata(profile: Profile) -> dict[str, str]:
    """The ``{key: json}`` metadata of a pipeline built from ``profile``."""
    payload = {
        "metadata_version": METADATA_VERSION,
        "edgeseg_version": __version__,
        "class_names": list(profile.classes.names),
        "ignore_index": profile.classes.ignore_index,
        "preprocessing": profile_to_dict(profile)["encoding"],
        "profile": profile_to_dict(profile),
    }
    return {METADATA_KEY: json.dumps(payload, sort_keys=True)}


def attach_pipeline_metadata(model: Any, profile: Profile) -> Any:
    """Set the pipeline metadata on an ``onnx.ModelProto`` in place (replacing an old entry)."""
    for key, value in pipeline_metadata(profile).items():
        for prop in list(model.metadata_props):
            if prop.key == key:
                model.metadata_props.remove(prop)
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model
