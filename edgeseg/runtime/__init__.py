"""The torch-free runtime a robot process embeds (numpy, OpenCV, ONNX Runtime only).

Today: frame loading, the shared preprocessing (ground plane → H/HHA) and reading an ONNX
file's pipeline metadata. Inference, the fast CRF and per-stage profiling build on these.
Importing this package never imports torch or open3d (a test checks it).
"""

from edgeseg.config.schema import EncodingConfig, GroundConfig, Profile
from edgeseg.frame import Frame
from edgeseg.io.frames import load_frame
from edgeseg.plane import GroundPlane
from edgeseg.preprocess.depth_encoding import EncodedDepth, encode_depth
from edgeseg.preprocess.ground_plane import GroundPlaneTracker, fit_ground_plane
from edgeseg.preprocess.network_input import prepare_network_input
from edgeseg.preprocess.pipeline import FramePreprocessor, PreprocessedFrame
from edgeseg.runtime.model_file import PipelineMetadata, read_pipeline_metadata

__all__ = [
    "EncodedDepth",
    "EncodingConfig",
    "Frame",
    "FramePreprocessor",
    "GroundConfig",
    "GroundPlane",
    "GroundPlaneTracker",
    "PipelineMetadata",
    "PreprocessedFrame",
    "Profile",
    "encode_depth",
    "fit_ground_plane",
    "load_frame",
    "prepare_network_input",
    "read_pipeline_metadata",
]
