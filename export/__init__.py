"""Export stage (installed as ``edgeseg.export``): trained models → self-describing ONNX files.

``export_onnx`` writes one graph with the pipeline metadata of the model-file contract
(``edgeseg.runtime.model_file``: profile, preprocessing spec, class names), so the runtime
rebuilds the whole pipeline from the ONNX file alone.
"""

from edgeseg.export.metadata import attach_pipeline_metadata
from edgeseg.runtime.model_file import METADATA_KEY, METADATA_VERSION, pipeline_metadata

__all__ = ["METADATA_KEY", "METADATA_VERSION", "attach_pipeline_metadata", "pipeline_metadata"]
