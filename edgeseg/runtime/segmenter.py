"""``OnnxSegmenter``: frame → shared preprocessing → ONNX Runtime → class labels (no torch).

The ONNX file carries the resolved profile (``read_pipeline_metadata``), so the segmenter
rebuilds exactly the training preprocessing (``FramePreprocessor.network_input``). The CRF,
when the model has one, is inside the graph.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor, PlanePolicy
from edgeseg.runtime.model_file import (
    INPUT_DEPTH,
    INPUT_RGB,
    OUTPUT_SCORES,
    open_session,
    pipeline_metadata_of,
)


@dataclass(frozen=True)
class Segmentation:
    """labels uint8 (H, W) class indices; scores float32 (C, H, W) logits; stage times in ms."""

    labels: np.ndarray
    scores: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)


class OnnxSegmenter:
    """Segment frames with an exported edgeseg ONNX model on ONNX Runtime (CPU by default).

    threads: intra-op threads (None: ONNX Runtime's default). plane_policy: how a frame
    without a recorded ground plane gets one (``FramePreprocessor``): ``per_sequence`` for a
    robot's stream, ``per_frame`` for independent dataset frames.
    """

    def __init__(self, path: str | Path, *, threads: int | None = None,
                 providers: tuple[str, ...] = ("CPUExecutionProvider",),
                 plane_policy: PlanePolicy = "per_sequence") -> None:
        import onnxruntime as ort

        self.path = Path(path)
        options = ort.SessionOptions()
        if threads is not None:
            options.intra_op_num_threads = threads
        # One session serves both the metadata and inference: the file is loaded once.
        self.session = open_session(path, options, providers)
        meta = pipeline_metadata_of(self.session, path)
        self.profile = meta.profile
        self.class_names = meta.class_names
        self.input_names = tuple(i.name for i in self.session.get_inputs())
        if INPUT_RGB not in self.input_names:
            raise InputError(f"{path}: expected an input named {INPUT_RGB!r}, got "
                             f"{list(self.input_names)}")
        self.preprocessor = FramePreprocessor(self.profile.ground, self.profile.encoding,
                                              plane_policy=plane_policy)

    def run_network(self, rgb: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        """Scores float32 (C, H, W) for one prepared input (rgb (3, H, W), depth (C, H, W))."""
        feed = {INPUT_RGB: rgb[None].astype(np.float32, copy=False)}
        if INPUT_DEPTH in self.input_names:
            if depth is None:
                raise InputError(f"{self.path}: expected a depth input, got None")
            feed[INPUT_DEPTH] = depth[None].astype(np.float32, copy=False)
        return self.session.run([OUTPUT_SCORES], feed)[0][0]

    def segment(self, frame: Frame) -> Segmentation:
        """Labels and scores for one frame (points + RGB)."""
        t0 = time.perf_counter()
        net_input = self.preprocessor.network_input(frame)
        t1 = time.perf_counter()
        scores = self.run_network(net_input.rgb, net_input.depth)
        t2 = time.perf_counter()
        labels = scores.argmax(0).astype(np.uint8)
        return Segmentation(labels, scores, {"preprocess_ms": (t1 - t0) * 1e3,
                                             "network_ms": (t2 - t1) * 1e3})
