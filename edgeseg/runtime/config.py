"""``RuntimeConfig``: how a ``Segmenter`` runs a model file (engine, threads, stages).

Everything about the *model* (preprocessing, classes, CRF parameters, training camera) comes
from the ONNX file's metadata; this holds only the choices of the process that embeds it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from edgeseg.errors import ConfigError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.pipeline import PLANE_POLICIES, PlanePolicy

ENGINES = ("auto", "onnxruntime", "openvino")
PRECISIONS = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class RuntimeConfig:
    """Choices of the embedding process.

    engine: "onnxruntime", "openvino" (the ``[openvino]`` extra) or "auto": every installed
        engine and precision is timed on a sample frame at start-up and the fastest whose
        labels agree with ONNX Runtime's on two frames (>= 0.99) is kept, cached per model file and CPU
        (``engine_choice.py``; ``Segmenter.engine_reason`` states the numbers).
    threads: intra-op threads of the engine (None: the engine's default, all cores).
    spin_wait: ONNX Runtime's threads busy-wait between kernels (its default) or sleep. Spinning
        makes one call faster, but in a stream the spinning threads take the cores the other
        stages need: on 2 cores, side by side, sequential calls ran at 47.0 frames/s spinning
        and 44.8 without, ``Segmenter.stream`` at 44.5 and 65.0 (docs/runtime.md). The robot
        paths that stream (``onnx_segmenter``: ``edgeseg run``, the live worker) and
        ``edgeseg profile --stream`` turn it off.
    precision: OpenVINO's inference precision: "bf16", "fp32" or "auto" (measured like the
        engine). ONNX Runtime runs the graph as stored (INT8 QDQ files as INT8 on both), so
        "bf16" with engine "onnxruntime" is an error.
    crf_iterations: mean-field iterations of the CRF stage (None: the iterations the model's
        CRF was trained with, ``iterations_train``, at most its ``iterations_infer``: 5 for
        the bundled model; 0 skips the stage). Ignored when the CRF is inside the graph.
    scale_to_model: the scale stage: resize each frame to the pixel scale the net was trained
        at (focal length of the metadata's ``train_camera`` vs the frame's intrinsics).
    zoom: run the net at ``zoom`` times the training scale (1.0: exactly it). Larger costs
        zoom² in the network and CRF; docs/results.md measures what it buys.
    upsample: labels back to the input size: "guided" (colour-guided at label boundaries) or
        "nearest".
    probabilities: also return class probabilities float32 (C, H, W) at the input size.
    intrinsics: the camera's intrinsics, for frames that carry none (else they are fitted
        from the organized cloud).
    plane: a ground plane known for the whole sequence (else per-frame ``Frame.ground_plane``,
        else fitted as ``plane_policy`` says).
    plane_policy: "per_sequence" (a robot's stream: fitted once and cached, re-estimated as
        the model's profile ``ground`` section says; thread-safe) or "per_frame" (independent
        frames, e.g. a dataset: each frame without a plane gets its own fit).
    """

    engine: Literal["auto", "onnxruntime", "openvino"] = "auto"
    threads: int | None = None
    spin_wait: bool = True
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    crf_iterations: int | None = None
    scale_to_model: bool = True
    zoom: float = 1.0
    upsample: Literal["guided", "nearest"] = "guided"
    probabilities: bool = False
    intrinsics: Intrinsics | None = None
    plane: GroundPlane | None = None
    plane_policy: PlanePolicy = "per_sequence"

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ConfigError(f"engine: expected one of {list(ENGINES)}, got {self.engine!r}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"precision: expected one of {list(PRECISIONS)}, got "
                              f"{self.precision!r}")
        if self.engine == "onnxruntime" and self.precision == "bf16":
            # ONNX Runtime runs the graph as stored: the request would be dropped unseen.
            raise ConfigError("precision: expected 'auto' or 'fp32' with engine 'onnxruntime' "
                              "(it runs the graph as stored; bf16 is OpenVINO's), got 'bf16'")
        if self.threads is not None and (not isinstance(self.threads, int)
                                         or isinstance(self.threads, bool)
                                         or not 1 <= self.threads <= 1024):
            raise ConfigError(f"threads: expected None or an int in 1..1024, got {self.threads!r}")
        if not isinstance(self.spin_wait, bool):
            raise ConfigError(f"spin_wait: expected True or False, got {self.spin_wait!r}")
        if self.crf_iterations is not None and (
                not isinstance(self.crf_iterations, int) or isinstance(self.crf_iterations, bool)
                or not 0 <= self.crf_iterations <= 50):
            raise ConfigError(f"crf_iterations: expected None or an int in 0..50, got "
                              f"{self.crf_iterations!r}")
        if not (isinstance(self.zoom, (int, float)) and not isinstance(self.zoom, bool)
                and 0.25 <= self.zoom <= 4.0):
            raise ConfigError(f"zoom: expected a factor in 0.25..4, got {self.zoom!r}")
        if self.upsample not in ("guided", "nearest"):
            raise ConfigError(f"upsample: expected 'guided' or 'nearest', got {self.upsample!r}")
        if self.intrinsics is not None and not isinstance(self.intrinsics, Intrinsics):
            raise ConfigError(f"intrinsics: expected an Intrinsics or None, got "
                              f"{type(self.intrinsics).__name__}")
        if self.plane_policy not in PLANE_POLICIES:
            raise ConfigError(f"plane_policy: expected one of {list(PLANE_POLICIES)}, got "
                              f"{self.plane_policy!r}")
        if self.plane is not None and not isinstance(self.plane, GroundPlane):
            raise ConfigError(f"plane: expected a GroundPlane or None, got "
                              f"{type(self.plane).__name__}")
