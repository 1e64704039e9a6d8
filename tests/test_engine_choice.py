"""Engine ``auto`` by measurement (edgeseg.runtime.engine_choice): the fastest candidate whose
labels agree with ONNX Runtime's is kept, never a slower one than ONNX Runtime, and the choice
is cached per model file. Fake engines on a fake clock make the timings known by construction."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edgeseg.errors import InputError, ModelError
from edgeseg.pretrained import default_model_path
from edgeseg.reports.report import cpu_flags
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime import engine_choice as ec
from edgeseg.runtime.engines import openvino_available, openvino_has_bf16

SCORES = np.random.default_rng(0).normal(0, 1, (1, 6, 12, 16)).astype(np.float32)
FEEDS = [{"rgb": np.zeros((1, 3, 12, 16), np.float32)}] * 2


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class FakeEngine:
    """Costs ``ms`` of fake time per call; returns SCORES with classes permuted by ``order``
    (None: NaN scores, as a graph that overflows in low precision)."""

    def __init__(self, name: str, clock: FakeClock, ms: float, order=range(6)) -> None:
        self.name, self.clock, self.ms = name, clock, ms
        self.order = None if order is None else list(order)
        self.input_names = ("rgb",)

    def run(self, feed: dict) -> np.ndarray:
        self.clock.now += self.ms / 1e3
        if self.order is None:
            return np.full_like(SCORES, np.nan)
        return SCORES[:, self.order]


def _measure(costs: dict, clock: FakeClock, **kwargs) -> ec.EngineChoice:
    engines = {key: FakeEngine(key[0], clock, ms, order) for key, (ms, order) in costs.items()}
    return ec.measure_engines({key: (lambda e=e: e) for key, e in engines.items()}, FEEDS,
                              clock=clock, **kwargs)


def test_auto_keeps_the_fastest_engine_whose_labels_agree() -> None:
    clock = FakeClock()
    swapped = [1, 0, 2, 3, 4, 5]  # fastest of all, but labels 0 and 1 exchanged
    choice = _measure({ec.REFERENCE: (10.0, range(6)), ("openvino", "fp32"): (25.0, range(6)),
                       ("openvino", "bf16"): (4.0, range(6)), ("fake", "wrong"): (1.0, swapped)},
                      clock)
    assert (choice.engine, choice.precision) == ("openvino", "bf16")
    by_key = {(t.engine, t.precision): t for t in choice.timings}
    assert by_key[ec.REFERENCE].median_ms == pytest.approx(10.0)
    assert by_key[ec.REFERENCE].best_ms == pytest.approx(10.0)
    assert by_key[("openvino", "fp32")].median_ms == pytest.approx(25.0)
    assert by_key[("fake", "wrong")].agreement < 0.99 and by_key[ec.REFERENCE].agreement == 1.0
    # The reason states every measured number.
    for text in ("10.0 ms", "25.0 ms", "4.0 ms", "1.0 ms", "median 25.0", "agreement 1.000"):
        assert text in choice.reason


def test_an_engine_with_non_finite_scores_is_never_kept() -> None:
    # NaN scores argmax to class 0: were the reference's labels mostly 0, they would "agree".
    clock = FakeClock()
    choice = _measure({ec.REFERENCE: (10.0, range(6)), ("openvino", "bf16"): (2.0, None)}, clock)
    assert (choice.engine, choice.precision) == ec.REFERENCE
    assert {t.precision: t.agreement for t in choice.timings}["bf16"] == 0.0


def test_non_finite_reference_scores_keep_onnx_runtime() -> None:
    # A damaged model: the segmenter's own finite-score check refuses it at the first frame.
    clock = FakeClock()
    choice = _measure({ec.REFERENCE: (10.0, None), ("openvino", "bf16"): (2.0, None)}, clock)
    assert (choice.engine, choice.precision) == ec.REFERENCE and "not all finite" in choice.reason


def test_auto_never_keeps_an_engine_slower_than_onnx_runtime() -> None:
    clock = FakeClock()
    choice = _measure({ec.REFERENCE: (10.0, range(6)), ("openvino", "fp32"): (12.0, range(6)),
                       ("openvino", "bf16"): (30.0, range(6))}, clock)
    assert (choice.engine, choice.precision) == ec.REFERENCE


def test_choosable_restricts_the_choice_and_no_agreeing_candidate_is_an_error() -> None:
    clock = FakeClock()
    costs = {ec.REFERENCE: (3.0, range(6)), ("openvino", "fp32"): (9.0, range(6)),
             ("openvino", "bf16"): (5.0, [5, 4, 3, 2, 1, 0])}
    only_openvino = _measure(costs, clock, choosable=lambda key: key[0] == "openvino")
    assert (only_openvino.engine, only_openvino.precision) == ("openvino", "fp32")
    with pytest.raises(InputError, match="expected a candidate whose labels agree"):
        _measure(costs, clock, choosable=lambda key: key == ("openvino", "bf16"))
    with pytest.raises(InputError, match="expected"):
        _measure({("openvino", "fp32"): (1.0, range(6))}, clock)


class NoisyEngine(FakeEngine):
    """Costs the next value of ``costs_ms`` per call (other processes stealing the cores)."""

    def __init__(self, clock: FakeClock, costs_ms: list[float]) -> None:
        super().__init__("openvino", clock, 0.0)
        self.costs = iter(costs_ms)

    def run(self, feed: dict) -> np.ndarray:
        self.ms = next(self.costs)
        return super().run(feed)


def test_candidates_are_ranked_by_their_fastest_round() -> None:
    # Contention only adds time: a candidate that ran 6 ms once can do 6 ms; its median (40)
    # says how busy the machine was. Two untimed agreement runs come first.
    clock = FakeClock()
    noisy = NoisyEngine(clock, [90, 90, 40, 6, 40, 45, 40])
    steady = FakeEngine("onnxruntime", clock, 10.0)
    choice = ec.measure_engines({ec.REFERENCE: lambda: steady, ("openvino", "bf16"): lambda: noisy},
                                FEEDS, clock=clock)
    timing = {t.precision: t for t in choice.timings}["bf16"]
    assert (timing.best_ms, timing.median_ms) == (pytest.approx(6.0), pytest.approx(40.0))
    assert (choice.engine, choice.precision) == ("openvino", "bf16")


def test_cache_round_trip_and_damaged_cache_is_ignored(tmp_path) -> None:
    clock = FakeClock()
    choice = _measure({ec.REFERENCE: (10.0, range(6)), ("openvino", "bf16"): (4.0, range(6))}, clock)
    assert ec.load_cached("k", tmp_path) is None
    ec.store_cached("k", choice, tmp_path)
    assert ec.load_cached("k", tmp_path) == choice
    assert ec.load_cached("other", tmp_path) is None
    (tmp_path / ec.CACHE_FILE).write_text("{not json")
    assert ec.load_cached("k", tmp_path) is None
    ec.store_cached("k", choice, tmp_path)  # a damaged file is replaced, not a failure
    assert json.loads((tmp_path / ec.CACHE_FILE).read_text())["choices"]["k"]["engine"] == "openvino"


def test_cache_key_changes_with_the_file_and_threads(tmp_path) -> None:
    a, b = tmp_path / "a.onnx", tmp_path / "b.onnx"
    a.write_bytes(b"model a")
    b.write_bytes(b"model b")
    candidates = [ec.REFERENCE, ("openvino", "bf16")]
    assert ec.cache_key(a, 2, candidates) == ec.cache_key(a, 2, candidates)
    assert ec.cache_key(a, 2, candidates) != ec.cache_key(b, 2, candidates)
    assert ec.cache_key(a, 2, candidates) != ec.cache_key(a, 1, candidates)
    assert ec.cache_key(a, 2, candidates) != ec.cache_key(a, 2, candidates[:1])
    # a reference whose threads sleep times differently: its own key; spinning keeps the old one
    assert ec.cache_key(a, 2, candidates) == ec.cache_key(a, 2, candidates, True)
    assert ec.cache_key(a, 2, candidates) != ec.cache_key(a, 2, candidates, False)


def test_cache_key_changes_with_what_openvino_sees_of_the_cpu(tmp_path, monkeypatch) -> None:
    # The same kernel flag list with bf16 hidden from CPUID (docs/runtime_ab/avx2_only.c): a
    # choice measured natively must not be reused there.
    model = tmp_path / "a.onnx"
    model.write_bytes(b"model a")
    candidates = [ec.REFERENCE, ("openvino", "fp32")]
    monkeypatch.setattr(ec, "openvino_capabilities", lambda: frozenset({"FP32", "INT8", "BF16"}))
    native = ec.cache_key(model, 2, candidates)
    monkeypatch.setattr(ec, "openvino_capabilities", lambda: frozenset({"FP32", "INT8"}))
    assert ec.cache_key(model, 2, candidates) != native
    monkeypatch.setattr(ec, "openvino_capabilities", lambda: frozenset({"INT8", "BF16", "FP32"}))
    assert ec.cache_key(model, 2, candidates) == native


def test_spin_wait_reaches_onnx_runtime_session_options() -> None:
    """Read back from ONNX Runtime's own session: off sets allow_spinning 0 for both pools;
    on leaves ORT's default (no entry)."""
    from edgeseg.robot.segment import onnx_segmenter
    from edgeseg.runtime.engines import OnnxRuntimeEngine

    off = OnnxRuntimeEngine(default_model_path("runtime"), 1, spin_wait=False).session.get_session_options()
    for pool in ("intra_op", "inter_op"):
        assert off.get_session_config_entry(f"session.{pool}.allow_spinning") == "0"
    on = OnnxRuntimeEngine(default_model_path("runtime"), 1).session.get_session_options()
    with pytest.raises(Exception, match="allow_spinning"):
        on.get_session_config_entry("session.intra_op.allow_spinning")
    config = RuntimeConfig(engine="onnxruntime", threads=1, spin_wait=False)
    seg = Segmenter.from_onnx(default_model_path("runtime"), config)
    assert seg.engine.session.get_session_options().get_session_config_entry(
        "session.intra_op.allow_spinning") == "0"
    # the robot's streaming paths (replay, live worker) build their segmenter not spinning
    assert onnx_segmenter(default_model_path("runtime"), threads=1).config.spin_wait is False


@pytest.mark.skipif(not openvino_available(), reason="the [openvino] extra is not installed")
def test_segmenter_auto_measures_once_then_uses_the_cache(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("EDGESEG_CACHE_DIR", str(tmp_path))
    calls = []
    measure = ec.measure_engines
    monkeypatch.setattr(ec, "measure_engines", lambda *a, **k: calls.append(1) or measure(*a, **k))
    model = default_model_path("runtime")
    first = Segmenter.from_onnx(model, RuntimeConfig(threads=2))
    choice = first.engine_choice
    # bf16 is measured only where OpenVINO has bf16 kernels. A CPU whose flag list (an
    # independent reading of CPUID) has AVX512_BF16 or AMX has them; OpenVINO also finds them
    # on some AVX2 CPUs whose extensions the list does not name.
    if {"avx512_bf16", "amx_bf16"} & cpu_flags():
        assert openvino_has_bf16()
    assert len(calls) == 1
    assert {(t.engine, t.precision) for t in choice.timings} == {
        ec.REFERENCE, ("openvino", "fp32")} | ({("openvino", "bf16")} if openvino_has_bf16() else set())
    kept = next(t for t in choice.timings if (t.engine, t.precision) == (choice.engine,
                                                                         choice.precision))
    reference = next(t for t in choice.timings if (t.engine, t.precision) == ec.REFERENCE)
    assert kept.agreement >= 0.99 and kept.best_ms <= reference.best_ms
    assert first.engine.name == choice.engine and ", agreement" in first.engine_reason
    second = Segmenter.from_onnx(model, RuntimeConfig(threads=2))
    assert len(calls) == 1 and "cached" in second.engine_reason
    assert second.engine.name == first.engine.name
    # engine="openvino", precision="auto": OpenVINO's precisions are measured, ORT is not kept.
    ov = Segmenter.from_onnx(model, RuntimeConfig(engine="openvino", threads=2))
    assert ov.engine.name == "openvino" and len(calls) == 2


class NanEngine:
    """An engine whose scores are NaN: a graph overflowing in bf16 on some real frame."""

    name = "openvino"
    precision = "bf16"

    def __init__(self, input_names: tuple[str, ...]) -> None:
        self.input_names = input_names

    def run(self, feed: dict) -> np.ndarray:
        rgb = feed["rgb"]
        return np.full((1, 6) + rgb.shape[2:], np.nan, np.float32)


def test_auto_drops_a_kept_engine_that_gives_non_finite_scores(monkeypatch, tmp_path) -> None:
    import edgeseg.runtime.engines as engines
    from edgeseg.data.reader import DatasetReader

    monkeypatch.setattr(engines, "openvino_available", lambda: False)
    seg = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=1))
    reference = seg.engine
    assert seg.engine_choice is not None and seg.engine_choice.engine == "onnxruntime"
    # As if the measurement had kept OpenVINO bf16 (cached under "k"):
    kept = ec.EngineChoice("openvino", "bf16", "openvino bf16 (auto, …)",
                           (ec.EngineTiming("onnxruntime", "as stored", 10.0, 10.0, 1.0),
                            ec.EngineTiming("openvino", "bf16", 4.0, 4.0, 0.999)), cache_key="k")
    monkeypatch.setattr(ec, "cache_dir", lambda: tmp_path)
    seg.engine_choice, seg.engine = kept, NanEngine(reference.input_names)
    frame = DatasetReader(Path(__file__).parent / "data" / "warehouse", split="test")[0]
    result = seg(frame)
    assert seg.engine is reference and result.engine == "onnxruntime"
    assert "openvino bf16 gave non-finite scores" in seg.engine_reason
    assert ec.load_cached("k", tmp_path).engine == "onnxruntime"  # the next start keeps ORT
    expected = Segmenter.from_onnx(default_model_path("runtime"),
                                   RuntimeConfig(engine="onnxruntime", threads=1))(frame)
    np.testing.assert_array_equal(result.labels, expected.labels)
    # An explicitly requested engine is not replaced: the scores are a model error.
    explicit = Segmenter.from_onnx(default_model_path("runtime"),
                                   RuntimeConfig(engine="onnxruntime", threads=1))
    explicit.engine = NanEngine(reference.input_names)
    with pytest.raises(ModelError, match="expected finite scores"):
        explicit(frame)
