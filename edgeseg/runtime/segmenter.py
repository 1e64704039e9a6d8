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

One segmenter may be called from several threads at once. ``Segmenter.stream(frames)`` runs
stages 1-2, 3 and 4-5 of consecutive frames in three threads (order kept, same labels).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from edgeseg.errors import EdgesegError, InputError, ModelError, describe_array
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics, mask_invalid_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.pipeline import FramePreprocessor, NetworkInput
from edgeseg.reports.visualize import default_colours
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.crf import SeparableCRF
from edgeseg.runtime.engine_choice import EngineChoice, fall_back_to_reference, measured_engine
from edgeseg.runtime.engines import Engine, OnnxRuntimeEngine, OpenVinoEngine
from edgeseg.runtime.model_file import (
    INPUT_DEPTH,
    INPUT_RGB,
    PipelineMetadata,
    metadata_from_map,
)
from edgeseg.runtime.result import SegmentationResult
from edgeseg.runtime.scale import frame_intrinsics, plan_model_scale, resize_frame
from edgeseg.runtime.stream import run_pipelined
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
    ``engine_reason`` (why it runs: requested, or what ``auto`` measured), ``engine_choice``
    (``EngineChoice`` with every measurement, None unless measured), ``crf_placement``
    ("graph"/"stage"/"none").
    """

    def __init__(self, engine: Engine, metadata: PipelineMetadata, config: RuntimeConfig,
                 *, path: str | Path = "model", engine_reason: str = "") -> None:
        self.engine = engine
        self.metadata = metadata
        self.config = config
        self.path = Path(path)
        self.engine_reason = engine_reason or engine.name
        self.engine_choice: EngineChoice | None = None  # the measurements, where auto measured
        self._reference_engine: Engine | None = None  # ONNX Runtime, auto's fallback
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
        # The metadata is read through ONNX Runtime in both cases: one parser, one contract.
        ort_engine = OnnxRuntimeEngine(path, config.threads, spin_wait=config.spin_wait)
        metadata = metadata_from_map(ort_engine.metadata_map(), path)
        segmenter = cls(ort_engine, metadata, config, path=path)
        if config.engine == "onnxruntime":
            segmenter.engine_reason = "onnxruntime (requested)"
        elif config.engine == "openvino" and config.precision != "auto":
            segmenter.engine = OpenVinoEngine(path, config.threads, config.precision)
            segmenter.engine_reason = f"openvino {config.precision} (requested)"
        else:  # "auto" engine or precision: measured (engine_choice.py), cached per file and CPU
            segmenter._reference_engine = ort_engine
            segmenter.engine, segmenter.engine_choice = measured_engine(
                path, metadata, ort_engine, engine=config.engine, precision=config.precision,
                threads=config.threads)
            segmenter.engine_reason = segmenter.engine_choice.reason
        return segmenter

    @property
    def crf_iterations(self) -> int:
        """Mean-field iterations the CRF stage runs (0: no CRF stage). By default the unroll
        length the CRF-RNN was trained with, at most the file's ``iterations_infer``: for
        the bundled model 5 of 10, whose labels score the same mIU within 0.0002 on the
        960x540 test set for half the CRF time (docs/runtime.md, "CRF iterations")."""
        if self.crf_placement != "stage" or self.config.crf_iterations == 0:
            return 0
        if self.config.crf_iterations is not None:
            return self.config.crf_iterations
        trained = self.metadata.crf.config
        return min(trained.iterations_train, trained.iterations_infer)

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
        if not (isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[0] == 3
                and rgb.dtype.kind in "fiu"):
            raise InputError(f"rgb: expected a float32 array (3, h, w), got {describe_array(rgb)}")
        feed = {INPUT_RGB: rgb[None].astype(np.float32, copy=False)}
        if INPUT_DEPTH in self.engine.input_names:
            if depth is None:
                raise InputError(f"{self.path}: expected a depth input, got None")
            if not (isinstance(depth, np.ndarray) and depth.ndim == 3 and depth.dtype.kind in "fiu"
                    and depth.shape[1:] == rgb.shape[1:]):
                raise InputError(f"depth: expected a float32 array (c, {rgb.shape[1]}, "
                                 f"{rgb.shape[2]}) like rgb, got {describe_array(depth)}")
            feed[INPUT_DEPTH] = depth[None].astype(np.float32, copy=False)
        scores = self.engine.run(feed)
        c = len(self.class_names)
        if scores.ndim != 4 or scores.shape[:2] != (1, c) or scores.shape[2:] != rgb.shape[1:]:
            raise ModelError(f"{self.path}: expected scores (1, {c}, {rgb.shape[1]}, {rgb.shape[2]}) "
                             f"for the classes {list(self.class_names)}, got {scores.shape}")
        # NaN argmaxes to class 0 everywhere: a damaged model must not pass as "all ground".
        if not np.isfinite(scores).all():
            if self._fall_back_to_reference():  # auto's engine overflowed (e.g. bf16): retry
                return self.run_network(rgb, depth)
            bad = int(np.count_nonzero(~np.isfinite(scores)))
            raise ModelError(f"{self.path}: expected finite scores, got {bad} NaN/inf values (a "
                             "damaged model, or NaN/inf in its input)")
        return scores[0]

    def _fall_back_to_reference(self) -> bool:
        """Where ``auto`` kept an engine other than ONNX Runtime and it gives non-finite scores,
        switch to ONNX Runtime for good (recorded in ``engine_reason`` and the cache)."""
        with self._crf_lock:
            choice = self.engine_choice
            if (self.config.engine != "auto" or choice is None or self._reference_engine is None
                    or self.engine is self._reference_engine):
                return False
            failed = f"{choice.engine} {choice.precision}"
            self.engine_choice = fall_back_to_reference(choice, failed)
            self.engine_reason = self.engine_choice.reason
            self.engine = self._reference_engine
            return True

    def segment_arrays(self, points: np.ndarray, rgb: np.ndarray, *,
                       intrinsics: Intrinsics | None = None, plane: GroundPlane | None = None,
                       name: str = "frame") -> SegmentationResult:
        """``self(Frame(points, rgb, …))``: points float32 (H, W, 3) camera frame, metres, NaN
        = no return; rgb uint8 (H, W, 3) registered to them."""
        return self(Frame(points=points, rgb=rgb, intrinsics=intrinsics, ground_plane=plane,
                          name=name))

    def _model_frame(self, frame: Frame) -> tuple[Frame, tuple[str, ...]]:
        """Stage 1: ``frame`` at the pixel scale the net was trained at (or as it is), and the
        warnings of a capped scale (``plan_model_scale``)."""
        if 0 in frame.size:
            raise InputError(f"{frame.name}: points: expected a frame of at least 1x1 pixels, got an "
                             f"empty cloud of shape {frame.points.shape}")
        cfg = self.config
        size = frame.size
        small = frame
        camera = self.metadata.train_camera
        scale_warnings: tuple[str, ...] = ()
        if cfg.scale_to_model and camera is not None:
            intrinsics = frame_intrinsics(frame, cfg.intrinsics)
            plan = plan_model_scale(size, intrinsics, camera, cfg.zoom)
            small = resize_frame(frame, plan.size, intrinsics)
            scale_warnings = (plan.warning(size),) if plan.capped else ()
        model_size = small.size
        if min(model_size) < MIN_MODEL_SIDE_PX:
            raise InputError(f"{frame.name}: expected a frame of at least {MIN_MODEL_SIDE_PX} px a "
                             f"side at the model's scale, got {model_size[1]}x{model_size[0]} (from "
                             f"{size[1]}x{size[0]})")
        return small, scale_warnings

    def reset_sequence(self) -> None:
        """Start a new sequence (a new recording): the per-sequence plane is fitted afresh on
        the next frame, exactly as in a freshly built segmenter; the loaded model stays."""
        self.preprocessor.reset_sequence()

    def track_plane(self, frame: Frame) -> None:
        """Advance the per-sequence ground plane over ``frame`` as ``__call__`` would, without
        the network: a worker that starts in the middle of a recording runs the frames before
        its part through this and then segments exactly as one pass from the start would.
        Errors are those ``__call__`` raises for the frame (a frame it would drop)."""
        if frame.rgb is None:
            raise InputError(f"{frame.name}: expected a frame with an RGB image, got none")
        small, _ = self._model_frame(frame)
        # contract: process() masks invalid points before asking for the plane.
        points, invalid = mask_invalid_points(small.points)
        self.preprocessor.ground_plane(replace(small, points=points) if invalid else small)

    def __call__(self, frame: Frame) -> SegmentationResult:
        """Segment one frame (points + RGB); see the module docstring for the stages."""
        return self._finish(self._infer(self._prepare(frame)))

    segment = __call__

    def stream(self, frames: Iterable[Frame], *, queue_size: int = 1,
               errors: Literal["raise", "yield"] = "raise"
               ) -> Iterator[SegmentationResult | EdgesegError]:
        """Segment ``frames`` with the stages of consecutive frames overlapped: scale +
        preprocess, infer, and CRF + upsample each run in their own thread, joined by queues
        of ``queue_size`` frames, so throughput is set by the slowest stage, not their sum.

        Results come in the order of ``frames`` and equal ``self(frame)`` called in that order
        (the same stage functions; the plane cache sees the frames in the same order). At most
        about 3 x (queue_size + 1) frames are in flight, and ``frames`` is read only as fast as
        the pipeline drains. A frame the segmenter rejects (``EdgesegError``) raises at its
        place (``errors="raise"``: the stream ends there) or is yielded as the error in place
        of its result (``errors="yield"``). Stopping the iteration early stops the threads.
        """
        if errors not in ("raise", "yield"):
            raise InputError(f"errors: expected 'raise' or 'yield', got {errors!r}")
        for item in run_pipelined(frames, (self._prepare, self._infer, self._finish),
                                  queue_size=queue_size, catch=(EdgesegError,)):
            if isinstance(item, EdgesegError) and errors == "raise":
                raise item
            yield item

    def _prepare(self, frame: Frame) -> _InFlight:
        """Stages 1-2: scale and preprocess."""
        if not isinstance(frame, Frame):
            raise InputError(f"expected a Frame (edgeseg.frame.Frame), got {type(frame).__name__}; "
                             "use segment_arrays(points, rgb) for plain arrays")
        if frame.rgb is None:
            raise InputError(f"{frame.name}: expected a frame with an RGB image, got none")
        t0 = time.perf_counter()
        small, scale_warnings = self._model_frame(frame)
        t1 = time.perf_counter()
        net_input = self.preprocessor.network_input(small)
        t2 = time.perf_counter()
        return _InFlight(frame, small, net_input, {"scale": (t1 - t0) * 1e3,
                                                   "preprocess": (t2 - t1) * 1e3},
                         warnings=scale_warnings)

    def _infer(self, work: _InFlight) -> _InFlight:
        """Stage 3: the network."""
        t0 = time.perf_counter()
        work.scores = self.run_network(work.net_input.rgb, work.net_input.depth)
        work.timings_ms["infer"] = (time.perf_counter() - t0) * 1e3
        return work

    def _finish(self, work: _InFlight) -> SegmentationResult:
        """Stages 4-5: CRF, upsample (and the probabilities), → the result."""
        cfg = self.config
        frame, small, scores = work.frame, work.small, work.scores
        pre = work.net_input.preprocessed
        size = frame.size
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
        timings = dict(work.timings_ms, crf=(t4 - t3) * 1e3, upsample=(t5 - t4) * 1e3)
        timings["total"] = sum(timings.values())  # the frame's own work (no queue waits)
        return SegmentationResult(labels=labels, timings_ms=timings, frame=frame, plane=pre.plane,
                                  class_names=self.class_names, class_colours=self.class_colours,
                                  model_size=small.size, probabilities=probabilities,
                                  engine=self.engine.name, warnings=work.warnings)


@dataclass
class _InFlight:
    """One frame between stages: the frame, its model-scale copy, the network input, the
    scores once inferred, and the stage times so far (ms)."""

    frame: Frame
    small: Frame
    net_input: NetworkInput
    timings_ms: dict[str, float]
    scores: np.ndarray | None = None
    warnings: tuple[str, ...] = ()  # a capped scale (plan_model_scale), for the result
