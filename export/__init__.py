"""Export stage (installed as ``edgeseg.export``): trained models → self-describing ONNX files.

Today: the pipeline metadata every exported graph carries (profile, preprocessing spec,
class names), so the runtime rebuilds the whole pipeline from the ONNX file alone. The
graph variants (full, reduced fc6, pruned, hashed, INT8) arrive with the export issue.
"""

from edgeseg.export.metadata import (
    METADATA_KEY,
    METADATA_VERSION,
    attach_pipeline_metadata,
    pipeline_metadata,
)

__all__ = ["METADATA_KEY", "METADATA_VERSION", "attach_pipeline_metadata", "pipeline_metadata"]
