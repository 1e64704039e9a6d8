"""The torch-free runtime a robot process embeds (numpy, OpenCV, ONNX Runtime only).

``Segmenter.from_onnx(path, RuntimeConfig(...))`` rebuilds the whole pipeline from the ONNX
file's metadata and runs it as timed stages (scale → preprocess → infer → CRF → upsample) on
ONNX Runtime or OpenVINO; ``SegmentationResult`` holds the labels, timings, and on demand the
overlay, the coloured point cloud and the objects. Also: frame loading, the shared
preprocessing, the separable CRF in numpy/OpenCV and the model-file contract.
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
from edgeseg.runtime.config import RuntimeConfig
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
from edgeseg.runtime.objects import DetectedObject, find_objects
from edgeseg.runtime.result import SegmentationResult
from edgeseg.runtime.segmenter import Segmenter

__all__ = [
    "INPUT_DEPTH",
    "INPUT_RGB",
    "METADATA_KEY",
    "METADATA_VERSION",
    "OUTPUT_SCORES",
    "CRFParameters",
    "DetectedObject",
    "EncodedDepth",
    "EncodingConfig",
    "Frame",
    "FramePreprocessor",
    "GroundConfig",
    "GroundPlane",
    "GroundPlaneTracker",
    "NetworkInput",
    "PipelineMetadata",
    "PreprocessedFrame",
    "Profile",
    "RuntimeConfig",
    "SegmentationResult",
    "Segmenter",
    "SeparableCRF",
    "encode_depth",
    "find_objects",
    "fit_ground_plane",
    "load_frame",
    "prepare_network_input",
    "read_pipeline_metadata",
]
