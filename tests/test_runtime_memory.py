"""The scale stage's bounds and the runtime's memory over frames of many sizes (issue 22)."""

from __future__ import annotations

import math

import pytest

from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.runtime.model_file import TrainCamera
from edgeseg.runtime.scale import MAX_AREA_FACTOR, max_model_pixels, plan_model_scale

CAMERA = TrainCamera(180.0, 180.0, 320, 180)  # a 320x180 training camera, 57,600 px


def _k(fx: float, w: int, h: int) -> Intrinsics:
    return Intrinsics(fx, fx, (w - 1) / 2, (h - 1) / 2, w, h)


def test_scale_stage_keeps_ordinary_cameras_and_caps_the_area_of_absurd_ones() -> None:
    # 960x540 at fx 540: scale 1/3 → 320x180, no cap.
    plan = plan_model_scale((540, 960), _k(540.0, 960, 540), CAMERA)
    assert plan.size == (180, 320) and not plan.capped and plan.warning((540, 960)) == ""
    # The frame: 462x77 that the intrinsics enlarge 5.67x (2620x437 = 1.14 Mpx). The
    # cap is 4 x 57,600 = 230,400 px: scale √(230400 / 35574) = 2.5449 → 1175x195 (rounded down).
    plan = plan_model_scale((77, 462), _k(180.0 / 5.67, 462, 77), CAMERA)
    assert max_model_pixels(CAMERA) == 230_400 == MAX_AREA_FACTOR * 320 * 180
    assert plan.capped and plan.size == (195, 1175)
    assert plan.wanted_scale == pytest.approx(5.67) and plan.scale == pytest.approx(2.5449, abs=1e-4)
    assert "2620x437" in plan.warning((77, 462)) and "1175x195" in plan.warning((77, 462))
    # A frame already at the training scale but 36x its area (1920x1080 at fx 180) is capped too;
    # zoom 2 allows 4x the area.
    plan = plan_model_scale((1080, 1920), _k(180.0, 1920, 1080), CAMERA)
    assert plan.capped and plan.size == (360, 640)
    assert plan_model_scale((1080, 1920), _k(180.0, 1920, 1080), CAMERA, zoom=2.0).size == (720, 1280)


def test_scale_factors_outside_one_eighth_to_32x_focal_length_are_refused() -> None:
    with pytest.raises(InputError, match=r"focal length within 1/8x to 32x .* got fx = 22\.4"):
        plan_model_scale((45, 80), _k(22.4, 80, 45), CAMERA)  # 8.04x enlargement
    with pytest.raises(InputError, match="focal length within"):
        plan_model_scale((1080, 1920), _k(5800.0, 1920, 1080), CAMERA)  # 1/32.2
    assert plan_model_scale((45, 80), _k(22.6, 80, 45), CAMERA).size == (358, 637)  # 7.96x


def test_rss_stays_bounded_over_200_frames_of_random_sizes() -> None:
    """200 frames of random size 32x32 … 1920x1080 and random focal length through the runtime
    (the bundled model, FCN on ONNX Runtime, 1 thread, no CRF stage: the engine's memory is what
    is checked). Bounds: after frame 50, RSS stays within +100 MB of its value then (the issue
    asks +150); and the peak stays within 220 MB of the RSS before the first frame. Measured
    (docs/runtime.md): +17–50 MB and 138–162 MB; before the area cap the peak was 334 MB above
    (largest model-scale frame 979,416 px)."""
    from edgeseg.benchmarks.runtime_memory import rss_trace, summarize_trace
    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime import RuntimeConfig, Segmenter

    segmenter = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(
        engine="onnxruntime", threads=1, crf_iterations=0, upsample="nearest"))
    run = rss_trace(segmenter, 200, seed=0)
    summary = summarize_trace(run["rss_mb"])
    camera = segmenter.metadata.train_camera
    w, h = run["largest_model_size"]
    assert run["capped_frames"] > 0 and w * h <= max_model_pixels(camera), run
    assert summary["growth_after_50_mb"] <= 100.0, summary
    assert summary["rss_peak_mb"] - run["rss_before_mb"] <= 220.0, (summary, run["rss_before_mb"])
    assert not math.isnan(summary["rss_peak_mb"])


def test_openvino_engine_keeps_only_the_most_recent_compiled_shapes() -> None:
    pytest.importorskip("openvino")
    import numpy as np

    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime.engines import MAX_COMPILED_SHAPES, OnnxRuntimeEngine, OpenVinoEngine

    path = default_model_path("runtime")
    engine, reference = OpenVinoEngine(path, 1, "fp32"), OnnxRuntimeEngine(path, 1)
    rng = np.random.default_rng(0)

    def feed(h: int) -> dict[str, np.ndarray]:
        return {"rgb": rng.normal(0, 50, (1, 3, h, 48)).astype(np.float32),
                "depth": rng.normal(0, 50, (1, 1, h, 48)).astype(np.float32)}

    for i in range(MAX_COMPILED_SHAPES + 3):
        engine.run(feed(32 + 8 * i))
    first = (("depth", (1, 1, 32, 48)), ("rgb", (1, 3, 32, 48)))
    newest = (("depth", (1, 1, 32 + 8 * (MAX_COMPILED_SHAPES + 2), 48)),
              ("rgb", (1, 3, 32 + 8 * (MAX_COMPILED_SHAPES + 2), 48)))
    assert len(engine._compiled) == MAX_COMPILED_SHAPES == len(engine._local.requests)
    assert first not in engine._compiled and newest in engine._compiled
    again = feed(32)  # an evicted shape compiles again and still matches ONNX Runtime
    a, b = engine.run(again), reference.run(again)
    assert np.abs(a - b).max() < 1e-2 * max(1.0, float(np.abs(b).max()))
