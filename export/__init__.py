"""Export stage (installed as ``edgeseg.export``): trained models → self-describing ONNX files.

``export_onnx`` (``onnx_graph``) writes one graph with the pipeline metadata of the model-file
contract (``edgeseg.runtime.model_file``: profile, preprocessing spec, class names), checked
against torch on real frames (``parity``) before it is renamed into place. ``export_folder``
(``variants``) adds the compressed variants of ``edgeseg.compress``, each with its provenance
(``provenance``), measured (``measure``) and listed in the folder's manifest (``manifest``).
"""

from edgeseg.export.metadata import attach_pipeline_metadata
from edgeseg.runtime.model_file import METADATA_KEY, METADATA_VERSION, pipeline_metadata

__all__ = ["METADATA_KEY", "METADATA_VERSION", "attach_pipeline_metadata", "pipeline_metadata"]
