"""``Segmenter``: frame → scale → preprocess → infer → CRF → upsample → ``SegmentationResult``.

What a robot process embeds (no torch)::

    from edgeseg.runtime import RuntimeConfig, Segmenter
    seg = Segmenter.from_onnx("edge_rgbh_crf_stage.onnx", RuntimeConfig(threads=2))
    result = seg(frame)              # Frame: points (H, W, 3) + rgb (H, W, 3)
    result.labels                    # uint8 (H, W) at the input's size
    result.timings_ms                # {"scale": …, "preprocess": …, …, "total": …}
    result.objects()                 # people, pallets, forklifts with 3D distances

The ONNX file carries the resolved profile, the training camera and (for ``--crf stage``
exports) the trained CRF (``edgeseg.runtime.model_file``), so the segmenter rebuilds the
training preprocessing exactly. Stages, each timed:

1. scale: the frame is resampled to the pixel scale the net was trained at (``scale.py``).
   It runs before the depth encoding, so the encoding works on 1/9 of the pixels of a
   960x540 frame for a 320x180 model and sees the cloud the net was trained on.
2. preprocess: ground plane (the frame's, the config's, or fitted and cached per sequence as
   the profile's ``ground`` section says; thread-safe), H/HHA encoding, network input.
3. infer: the engine (ONNX Runtime or OpenVINO, ``engines.py``).
4. CRF: ``SeparableCRF`` with the metadata's trained parameters and ``crf_iterations``
   iterations; skipped when the CRF is inside the graph or the model has none.
5. upsample: labels back to the input size, colour-guided at boundaries (``upsample.py``).

One segmenter may be called from several threads at once.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from edgeseg.errors import InputError, ModelError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.reports.visualize import default_colours
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.crf import SeparableCRF
from edgeseg.runtime.engines import Engine, OnnxRuntimeEngine, OpenVinoEngine, choose_engine
from edgeseg.runtime.model_file import (
    INPUT_DEPTH,
    INPUT_RGB,
    PipelineMetadata,
    metadata_from_map,
)
from edgeseg.runtime.result import SegmentationResult
from edgeseg.runtime.scale import frame_intrinsics, model_scale_size, resize_frame
from edgeseg.runtime.upsample import upsample_labels

# FCN-8s pools 5 times (stride 32); smaller inputs have no stride-32 cell left.
MIN_MODEL_SIDE_PX = 32


def _softmax(scores: np.ndarray) -> np.ndarray:
    z = scores - scores.max(axis=0, keepdims=True)
    np.exp(z, out=z)
    z /= z.sum(axis=0, keepdims=True)
    return z


class Segmenter:
    """Segment frames with an exported edgeseg model. Build with ``Segmenter.from_onnx``.

    Attributes: ``metadata`` (``PipelineMetadata``), ``profile``, ``class_names``,
    ``config`` (``RuntimeConfig``), ``engine`` (its ``name``: "onnxruntime"/"openvino"),
    ``engine_reason`` (why ``auto`` chose it), ``crf_placement`` ("graph"/"stage"/"none").
    """

    def __init__(self, engine: Engine, metadata: PipelineMetadata, config: RuntimeConfig,
                 *, path: str | Path = "model", engine_reason: str = "") -> None:
        self.engine = engine
        self.metadata = metadata
        self.config = config
        self.path = Path(path)
        self.engine_reason = engine_reason or engine.name
        self.profile = metadata.profile
        self.class_names = metadata.class_names
        self.class_colours = tuple(tuple(c) for c in default_colours(self.class_names))
        self.crf_placement = metadata.crf.placement
        self.preprocessor = FramePreprocessor(self.profile.ground, self.profile.encoding,
                                              plane=config.plane, plane_policy=config.plane_policy)
        self._crf_lock = threading.Lock()
        self._crfs: dict[int, SeparableCRF] = {}
        self._check_graph()

    @classmethod
    def from_onnx(cls, path: str | Path, config: RuntimeConfig | None = None) -> Segmenter:
        """Open an exported ONNX file on the engine ``config.engine`` says.

        Raises ``InputError`` for a missing or unreadable file and ``ModelError`` for a file
        without valid edgeseg metadata or whose graph disagrees with it.
        """
        config = RuntimeConfig() if config is None else config
        if not isinstance(config, RuntimeConfig):
            raise InputError(f"config: expected a RuntimeConfig, got {type(config).__name__}")
        name, reason = choose_engine(config.engine)
        # The metadata is read through ONNX Runtime in both cases: one parser, one contract.
        ort_engine = OnnxRuntimeEngine(path, config.threads)
        metadata = metadata_from_map(ort_engine.metadata_map(), path)
        segmenter = cls(ort_engine, metadata, config, path=path, engine_reason=reason)
        if name == "openvino":
            precision = config.precision
            if precision == "auto" and metadata.crf.placement == "graph":
                # The in-graph CRF's mean-field softmaxes overflow in bf16: the bundled model
                # gave NaN scores (OpenVINO 2026.5, AVX512-BF16). fp32 unless bf16 is asked for.
                precision = "fp32"
            segmenter.engine = OpenVinoEngine(path, config.threads, precision)
        return segmenter

    @property
    def crf_iterations(self) -> int:
        """Mean-field iterations the CRF stage runs (0: no CRF stage)."""
        if self.crf_placement != "stage" or self.config.crf_iterations == 0:
            return 0
        if self.config.crf_iterations is not None:
            return self.config.crf_iterations
        return self.metadata.crf.config.iterations_infer

    def _check_graph(self) -> None:
        engine = self.engine
        if not isinstance(engine, OnnxRuntimeEngine):
            return
        names = set(engine.input_names)
        depth_channels = self.profile.encoding.num_depth_channels
        wants_depth = self.profile.model.input != "rgb"
        expected = {INPUT_RGB} | ({INPUT_DEPTH} if wants_depth else set())
        if names != expected:
            raise ModelError(f"{self.path}: expected graph inputs {sorted(expected)} for model.input "
                             f"{self.profile.model.input!r}, got {sorted(names)}")
        channels = engine.input_channels()
        if channels.get(INPUT_RGB) not in (None, 3):
            raise ModelError(f"{self.path}: expected input 'rgb' with 3 channels, got "
                             f"{channels[INPUT_RGB]}")
        if wants_depth and channels.get(INPUT_DEPTH) not in (None, depth_channels):
            raise ModelError(f"{self.path}: expected input 'depth' with {depth_channels} channel(s) "
                             f"for encoding.channels {self.profile.encoding.channels!r}, got "
                             f"{channels[INPUT_DEPTH]}")
        out = engine.output_channels()
        if "scores" not in engine.output_names:
            raise ModelError(f"{self.path}: expected an output named 'scores', got "
                             f"{list(engine.output_names)}")
        if out is not None and out != len(self.class_names):
            raise ModelError(f"{self.path}: expected {len(self.class_names)} score channels for the "
                             f"classes {list(self.class_names)}, got {out}")

    def crf_stage(self, iterations: int) -> SeparableCRF:
        """The CRF stage's ``SeparableCRF`` with ``iterations`` mean-field iterations (cached)."""
        with self._crf_lock:
            crf = self._crfs.get(iterations)
            if crf is None:
                stage = self.metadata.crf
                crf = SeparableCRF(replace(stage.config, iterations_infer=iterations),
                                   stage.parameters)
                self._crfs[iterations] = crf
            return crf

    def run_network(self, rgb: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        """Scores float32 (C, h, w) for one prepared input (rgb (3, h, w), depth (c, h, w))."""
        feed = {INPUT_RGB: rgb[None].astype(np.float32, copy=False)}
        if INPUT_DEPTH in self.engine.input_names:
            if depth is None:
                raise InputError(f"{self.path}: expected a depth input, got None")
            feed[INPUT_DEPTH] = depth[None].astype(np.float32, copy=False)
        scores = self.engine.run(feed)
        c = len(self.class_names)
        if scores.ndim != 4 or scores.shape[:2] != (1, c) or scores.shape[2:] != rgb.shape[1:]:
            raise ModelError(f"{self.path}: expected scores (1, {c}, {rgb.shape[1]}, {rgb.shape[2]}) "
                             f"for the classes {list(self.class_names)}, got {scores.shape}")
        # NaN argmaxes to class 0 everywhere: a damaged model must not pass as "all ground".
        if not np.isfinite(scores).all():
            bad = int(np.count_nonzero(~np.isfinite(scores)))
            raise ModelError(f"{self.path}: expected finite scores, got {bad} NaN/inf values (a "
                             "damaged model, or NaN/inf in its input)")
        return scores[0]

    def segment_arrays(self, points: np.ndarray, rgb: np.ndarray, *,
                       intrinsics: Intrinsics | None = None, plane: GroundPlane | None = None,
                       name: str = "frame") -> SegmentationResult:
        """``self(Frame(points, rgb, …))``: points float32 (H, W, 3) camera frame, metres, NaN
        = no return; rgb uint8 (H, W, 3) registered to them."""
        return self(Frame(points=points, rgb=rgb, intrinsics=intrinsics, ground_plane=plane,
                          name=name))

    def __call__(self, frame: Frame) -> SegmentationResult:
        """Segment one frame (points + RGB); see the module docstring for the stages."""
        if not isinstance(frame, Frame):
            raise InputError(f"expected a Frame (edgeseg.frame.Frame), got {type(frame).__name__}; "
                             "use segment_arrays(points, rgb) for plain arrays")
        if frame.rgb is None:
            raise InputError(f"{frame.name}: expected a frame with an RGB image, got none")
        cfg = self.config
        t0 = time.perf_counter()
        size = frame.size
        small = frame
        camera = self.metadata.train_camera
        if cfg.scale_to_model and camera is not None:
            intrinsics = frame_intrinsics(frame, cfg.intrinsics)
            small = resize_frame(frame, model_scale_size(size, intrinsics, camera, cfg.zoom),
                                 intrinsics)
        model_size = small.size
        if min(model_size) < MIN_MODEL_SIDE_PX:
            raise InputError(f"{frame.name}: expected a frame of at least {MIN_MODEL_SIDE_PX} px a "
                             f"side at the model's scale, got {model_size[1]}x{model_size[0]} (from "
                             f"{size[1]}x{size[0]})")
        t1 = time.perf_counter()
        net_input = self.preprocessor.network_input(small)
        pre = net_input.preprocessed
        t2 = time.perf_counter()
        scores = self.run_network(net_input.rgb, net_input.depth)
        t3 = time.perf_counter()
        iterations = self.crf_iterations
        logits = scores
        if iterations:
            crf = self.crf_stage(iterations)
            height = pre.encoded.image_u8[..., 0] if crf.config.use_height else None
            if cfg.probabilities:
                logits = crf.refine_logits(scores, small.rgb, height)
                labels_small = logits.argmax(axis=0).astype(np.uint8)
            else:
                labels_small = crf.refine_labels(scores, small.rgb, height)
        else:
            labels_small = scores.argmax(axis=0).astype(np.uint8)
        t4 = time.perf_counter()
        if cfg.upsample == "guided":
            labels = upsample_labels(labels_small, size, rgb=frame.rgb, rgb_small=small.rgb,
                                     sigma_color=self.profile.crf.theta_beta)
        else:
            labels = upsample_labels(labels_small, size)
        probabilities = None
        if cfg.probabilities:
            import cv2

            probs = _softmax(np.array(logits, np.float32))
            if probs.shape[1:] != size:
                probs = np.stack([cv2.resize(p, (size[1], size[0]), interpolation=cv2.INTER_LINEAR)
                                  for p in probs])
            probabilities = probs
        t5 = time.perf_counter()
        timings = {"scale": (t1 - t0) * 1e3, "preprocess": (t2 - t1) * 1e3,
                   "infer": (t3 - t2) * 1e3, "crf": (t4 - t3) * 1e3,
                   "upsample": (t5 - t4) * 1e3, "total": (t5 - t0) * 1e3}
        return SegmentationResult(labels=labels, timings_ms=timings, frame=frame, plane=pre.plane,
                                  class_names=self.class_names, class_colours=self.class_colours,
                                  model_size=model_size, probabilities=probabilities,
                                  engine=self.engine.name)

    segment = __call__

