"""The shared RGB-D preprocessing (numpy/OpenCV only): training and the runtime both call it.

Stages: ground plane (``ground_plane``) → depth channels H, disparity, angle
(``depth_encoding``, ``normals``) → hole filling (``inpaint``) → network input
(``network_input``). ``pipeline.FramePreprocessor`` chains them for a sequence of frames.
"""

from edgeseg.preprocess.depth_encoding import (
    EncodedDepth,
    encode_depth,
    points_to_disparity,
    scale_to_uint8,
)
from edgeseg.preprocess.ground_plane import GroundPlaneTracker, PlaneFit, fit_ground_plane
from edgeseg.preprocess.inpaint import inpaint_holes
from edgeseg.preprocess.network_input import prepare_network_input
from edgeseg.preprocess.normals import estimate_normals
from edgeseg.preprocess.pipeline import FramePreprocessor, PreprocessedFrame

__all__ = [
    "EncodedDepth",
    "FramePreprocessor",
    "GroundPlaneTracker",
    "PlaneFit",
    "PreprocessedFrame",
    "encode_depth",
    "estimate_normals",
    "fit_ground_plane",
    "inpaint_holes",
    "points_to_disparity",
    "prepare_network_input",
    "scale_to_uint8",
]
