"""The torch-free runtime a robot process embeds (numpy, OpenCV, ONNX Runtime only).

Frame loading, the shared preprocessing (ground plane → H/HHA), an ONNX Runtime segmenter
that rebuilds its pipeline from the ONNX file's metadata, and the separable CRF in
numpy/OpenCV. Per-stage profiling against the thesis baseline builds on these.
Importing this package never imports torch or open3d (a test checks it).
"""

from edgeseg.config.schema import EncodingConfig, GroundConfig, Profile
from edgeseg.frame import Frame
from edgeseg.geometry.plane import GroundPlane
from edgeseg.io.frames import load_frame
from edgeseg.preprocess.depth_encoding import EncodedDepth, encode_depth
from edgeseg.preprocess.ground_plane import GroundPlaneTracker, fit_ground_plane
from edgeseg.preprocess.network_input import prepare_network_input
from edgeseg.preprocess.pipeline import FramePreprocessor, NetworkInput, PreprocessedFrame
from edgeseg.runtime.crf import CRFParameters, SeparableCRF
from edgeseg.runtime.model_file import (
    INPUT_DEPTH,
    INPUT_RGB,
    METADATA_KEY,
    METADATA_VERSION,
    OUTPUT_SCORES,
    PipelineMetadata,
    read_pipeline_metadata,
)
from edgeseg.runtime.segmenter import OnnxSegmenter, Segmentation

__all__ = [
    "INPUT_DEPTH",
    "INPUT_RGB",
    "METADATA_KEY",
    "METADATA_VERSION",
    "OUTPUT_SCORES",
    "CRFParameters",
    "EncodedDepth",
    "EncodingConfig",
    "Frame",
    "FramePreprocessor",
    "GroundConfig",
    "GroundPlane",
    "GroundPlaneTracker",
    "NetworkInput",
    "OnnxSegmenter",
    "PipelineMetadata",
    "PreprocessedFrame",
    "Profile",
    "Segmentation",
    "SeparableCRF",
    "encode_depth",
    "fit_ground_plane",
    "load_frame",
    "prepare_network_input",
    "read_pipeline_metadata",
]
