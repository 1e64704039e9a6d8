"""Training-throughput levers: the auto rules (never slower than off), bf16 vs FP32 agreement,
the data cache, progressive crops, the one-cycle schedule, the weight average, and resume with
every deterministic lever on."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from edgeseg.config import load_profile
from edgeseg.config.train import TrainConfig
from edgeseg.data.reader import DatasetReader
from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.errors import ConfigError, NoValidDepthError
from edgeseg.model import build_model_from_profile
from edgeseg.reports.report import cpu_flags
from edgeseg.train.checkpoint import load_checkpoint, load_trained_net
from edgeseg.train.ema import WeightEMA
from edgeseg.train.levers import (
    autocast_fcn,
    choose_compute_levers,
    choose_fused_optimizer,
    choose_num_workers,
    data_cache_choice,
    native_bf16,
    settled,
)
from edgeseg.train.loop import RunSpec, TrainingInterrupted, read_run_spec, train_run
from edgeseg.train.optim import build_optimizer, learning_rate_factor
from edgeseg.train.samples import SampleStream, sample_seed
from edgeseg.train.stages import stage_profile
from tests.train_data import make_dataset, tiny_rgbh_profile

CPU = torch.device("cpu")
AVX2_ONLY = frozenset({"avx", "avx2", "fma"})
WITH_BF16 = AVX2_ONLY | {"avx512f", "avx512_bf16"}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("levers") / "ds")


def _tiny_net(*overrides: str) -> torch.nn.Module:
    profile = tiny_rgbh_profile("train.stages=[rgbh]", *overrides)
    return build_model_from_profile(profile, seed=0).train()


def _fake_timer(seconds: dict[tuple[bool, bool], float]):
    """A step timer whose answer is a table of (channels_last, bf16) → seconds."""
    calls: list[tuple[bool, bool]] = []

    def timer(net: torch.nn.Module, channels_last: bool, bf16: bool) -> float:
        calls.append((channels_last, bf16))
        return seconds[(channels_last, bf16)]
    return timer, calls


# --- auto rules ---------------------------------------------------------------------------------
def test_cpu_flags_reads_the_flags_line(tmp_path: Path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: X\nflags\t\t: fpu avx2 avx512_bf16\n\n"
                    "processor\t: 1\nflags\t\t: fpu\n")
    assert cpu_flags(info) == {"fpu", "avx2", "avx512_bf16"}
    assert cpu_flags(tmp_path / "missing") == frozenset()
    assert native_bf16(CPU, WITH_BF16) and not native_bf16(CPU, AVX2_ONLY)
    assert native_bf16(CPU, frozenset({"amx_bf16"}))


def test_bf16_auto_stays_off_without_native_bf16_even_if_it_measured_faster() -> None:
    cfg = replace(TrainConfig(), bf16="auto", channels_last=False)
    timer, calls = _fake_timer({(False, False): 1.0, (False, True): 0.1})
    choice = choose_compute_levers(cfg, _tiny_net(), timer, CPU, remaining_steps=10,
                                   flags=AVX2_ONLY)
    assert choice.bf16 is False and "no AVX512_BF16" in choice.reasons["bf16"]
    assert (False, True) not in calls  # not even probed


@pytest.mark.parametrize("bf16_seconds, expected", [(0.5, True), (0.97, False), (2.0, False)])
def test_bf16_auto_keeps_bf16_only_when_clearly_faster(bf16_seconds: float, expected: bool) -> None:
    cfg = replace(TrainConfig(), bf16="auto", channels_last=False)
    timer, _ = _fake_timer({(False, False): 1.0, (False, True): bf16_seconds})
    choice = choose_compute_levers(cfg, _tiny_net(), timer, CPU, remaining_steps=10,
                                   flags=WITH_BF16)
    assert choice.bf16 is expected
    assert choice.seconds["channels_last=False, bf16=True"] == bf16_seconds


def test_auto_levers_pick_the_fastest_combination_and_explicit_values_win() -> None:
    table = {(False, False): 1.0, (True, False): 0.8, (False, True): 0.7, (True, True): 0.5}
    auto = replace(TrainConfig(), bf16="auto", channels_last="auto")
    timer, _ = _fake_timer(table)
    choice = choose_compute_levers(auto, _tiny_net(), timer, CPU, remaining_steps=10,
                                   flags=WITH_BF16)
    assert (choice.channels_last, choice.bf16) == (True, True)
    fixed = replace(auto, channels_last=False)
    timer, calls = _fake_timer(table)
    choice = choose_compute_levers(fixed, _tiny_net(), timer, CPU, remaining_steps=10,
                                   flags=WITH_BF16)
    assert (choice.channels_last, choice.bf16) == (False, True)
    assert {c[0] for c in calls} == {False}
    assert choice.reasons["channels_last"] == "profile: false"


def test_settled_needs_the_leaders_slowest_round_clearly_under_every_other_fastest() -> None:
    assert settled({"off": [1.0, 1.1, 0.9], "bf16": [0.5, 0.6, 0.8]})        # 0.8 < 0.855
    assert not settled({"off": [1.0, 1.1, 0.84], "bf16": [0.5, 0.6, 0.8]})   # 0.8 ≥ 0.798
    assert settled({"off": [1.0, 1.0, 1.0], "bf16": [2.0, 2.1, 1.9]})        # off leads clearly
    assert not settled({"off": [1.0, 1.0, 1.0], "bf16": [1.0, 1.0, 1.0]})    # a tie never is


def test_the_probe_stops_after_three_rounds_once_settled_and_runs_five_otherwise() -> None:
    auto = replace(TrainConfig(), bf16="auto", channels_last=False)
    clear, calls = _fake_timer({(False, False): 1.0, (False, True): 0.5})
    choose_compute_levers(auto, _tiny_net(), clear, CPU, remaining_steps=10, flags=WITH_BF16)
    assert len(calls) == 2 * (1 + 3)  # a warm-up each, then 3 rounds
    sequence = iter([1.0, 0.9] + [1.0, 0.97, 0.9, 0.93] * 5)  # warm-ups, then rounds overlap

    def close(net: torch.nn.Module, channels_last: bool, bf16: bool) -> float:
        close.calls += 1
        return next(sequence)
    close.calls = 0
    choice = choose_compute_levers(auto, _tiny_net(), close, CPU, remaining_steps=10,
                                   flags=WITH_BF16)
    assert close.calls == 2 * (1 + 5)
    assert choice.bf16 is False  # median 0.97 against 1.0: not 5 % faster


def test_compile_auto_is_not_tried_when_off_and_the_probe_keeps_the_rng() -> None:
    cfg = replace(TrainConfig(), bf16="auto", channels_last="auto")
    timer, _ = _fake_timer({k: 1.0 for k in [(a, b) for a in (0, 1) for b in (0, 1)]})
    net = _tiny_net()
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    choice = choose_compute_levers(cfg, net, timer, CPU, remaining_steps=10, flags=WITH_BF16)
    assert torch.equal(torch.rand(3), expected)
    # A tie keeps every lever off: nothing is switched on for no measured gain.
    assert (choice.channels_last, choice.bf16, choice.compile) == (False, False, False)
    assert choice.reasons["compile"] == "profile: false"


def test_num_workers_auto_keeps_a_worker_only_when_faster() -> None:
    cfg = replace(TrainConfig(), num_workers="auto")
    assert choose_num_workers(cfg, {0: 4.0, 1: 2.0}.__getitem__, steps=4)[0] == 1
    assert choose_num_workers(cfg, {0: 2.0, 1: 2.0}.__getitem__, steps=4)[0] == 0
    assert choose_num_workers(cfg, {0: 2.0, 1: 3.0}.__getitem__, steps=4)[0] == 0
    assert choose_num_workers(replace(cfg, num_workers=2), {}.__getitem__)[:2] == (2, "profile: 2")


def _timeline(*seconds: float):
    """run_steps answering ``seconds`` in turn, recording the worker counts asked for."""
    asked: list[int] = []
    answers = iter(seconds)

    def run_steps(workers: int) -> float:
        asked.append(workers)
        return next(answers)
    return run_steps, asked


def test_num_workers_auto_measures_the_second_round_and_skips_it_when_the_worker_lost_the_first() -> None:
    cfg = replace(TrainConfig(), num_workers="auto")
    # The first round is a warm-up: a worker that won it is timed again, and the second round
    # decides (here the worker loses it: 0 workers).
    run_steps, asked = _timeline(4.0, 2.0, 1.0, 2.0)
    workers, reason, seconds = choose_num_workers(cfg, run_steps, steps=4)
    assert asked == [0, 1, 0, 1] and workers == 0
    assert seconds == {"workers=0": 0.25, "workers=1": 0.5} and "first round" not in reason
    run_steps, asked = _timeline(4.0, 2.0, 2.0, 1.0)
    assert choose_num_workers(cfg, run_steps, steps=4)[0] == 1 and asked == [0, 1, 0, 1]
    # A worker slower than 0 workers in the round that favours it is not timed again.
    for first in ((1.0, 2.5), (1.0, 1.0)):
        run_steps, asked = _timeline(*first)
        workers, reason, seconds = choose_num_workers(cfg, run_steps, steps=4)
        assert asked == [0, 1] and workers == 0 and "first round" in reason
        assert seconds == {"workers=0": first[0] / 4, "workers=1": first[1] / 4}


def _build(train: TrainConfig):
    stage = train.stage("rgbh")
    return lambda net, fused: build_optimizer(net, train=train, stage=stage, fused=fused)


@pytest.mark.parametrize("fused_seconds, expected", [(0.5, True), (0.97, False), (1.5, False)])
def test_fused_optimizer_auto_keeps_the_fused_kernel_only_when_clearly_faster(
        fused_seconds: float, expected: bool) -> None:
    cfg = replace(TrainConfig(optimizer="adam"), fused_optimizer="auto")
    kinds = []

    def timer(optimizer: torch.optim.Optimizer) -> float:
        fused = bool(optimizer.param_groups[0]["fused"])
        kinds.append(fused)
        return fused_seconds if fused else 1.0
    net = _tiny_net()
    state = torch.random.get_rng_state()
    keep, reason, seconds = choose_fused_optimizer(cfg, net, _build(cfg), rounds=3, timer=timer)
    assert keep is expected and reason.startswith(f"auto: {'on' if expected else 'off'}")
    assert seconds == {"optimizer fused": fused_seconds, "optimizer loop": 1.0}
    assert kinds == [False, True] * 4  # a warm-up step each, then 3 interleaved rounds
    assert torch.equal(torch.random.get_rng_state(), state)  # the random gradients are undone
    fixed = replace(cfg, fused_optimizer=True)
    assert choose_fused_optimizer(fixed, _tiny_net(), _build(fixed))[:2] == (True, "profile: true")


def test_fused_optimizer_auto_is_off_where_torch_has_no_fused_kernel() -> None:
    cfg = replace(TrainConfig(optimizer="adam"), fused_optimizer="auto")

    def build(net: torch.nn.Module, fused: bool) -> torch.optim.Optimizer:
        if fused:  # what torch raises for a device or dtype without a fused kernel
            raise RuntimeError("`fused=True` requires all the params to be floating point "
                               "Tensors of supported devices: ['cuda', 'xpu'] but float32 and "
                               "privateuseone")
        return torch.optim.AdamW(net.parameters())
    keep, reason, _ = choose_fused_optimizer(cfg, _tiny_net(), build,
                                             timer=lambda optimizer: 1.0)
    assert keep is False and reason.startswith("auto: off, no fused kernel here (")


@pytest.mark.parametrize("optimizer", ["adam", "sgd"])
def test_the_fused_kernel_matches_the_loop_kernel_to_float32_rounding(
        optimizer: str) -> None:
    """The oracle is torch's per-tensor loop: 5 steps on the same gradients, weight decay and
    the CRF group included, agree to a few float32 ulps (the kernels round differently)."""
    profile = tiny_rgbh_profile("train.stages=[crf]", "train.crf_lr_multiplier=10")
    train = replace(profile.train, optimizer=optimizer, weight_decay=1e-2)
    nets = [build_model_from_profile(profile, seed=0).train() for _ in range(2)]
    optimizers = [build_optimizer(net, train=train, stage=train.stage("crf"), fused=fused)
                  for net, fused in zip(nets, (False, True))]
    assert [bool(g["fused"]) for g in optimizers[1].param_groups] == [True] * 3
    assert not any(g["fused"] for g in optimizers[0].param_groups)
    generator = torch.Generator().manual_seed(3)
    trained = [[p for p in net.parameters() if p.requires_grad] for net in nets]
    for _ in range(5):
        grads = [torch.randn(p.shape, generator=generator) for p in trained[0]]
        for params, optimizer_ in zip(trained, optimizers):
            for param, grad in zip(params, grads):
                param.grad = grad.clone()
            optimizer_.step()
    start = dict(build_model_from_profile(profile, seed=0).named_parameters())
    names = [name for name, p in nets[0].named_parameters() if p.requires_grad]
    for name, a, b in zip(names, *trained):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6, msg=name)
        assert not torch.equal(a, start[name]), name  # every group stepped
    assert any(name.startswith("crf.") for name in names)


def test_data_cache_auto_follows_the_memory_budget() -> None:
    cfg = replace(TrainConfig(), data_cache="auto", data_cache_max_gb=1.0)
    assert data_cache_choice(cfg, 1000, 900_000)[0] is True     # 0.9 GB
    assert data_cache_choice(cfg, 1000, 1_100_000)[0] is False  # 1.1 GB
    assert data_cache_choice(replace(cfg, data_cache=False), 1, 1)[0] is False


def test_lever_keys_take_true_false_or_auto_only() -> None:
    assert load_profile("tiny", ["train.bf16=auto"]).train.bf16 == "auto"
    assert load_profile("tiny", ["train.num_workers=auto"]).train.num_workers == "auto"
    with pytest.raises(ConfigError, match=r"train\.bf16: expected true or false or one of"):
        load_profile("tiny", ["train.bf16=maybe"])
    with pytest.raises(ConfigError, match="crop_schedule"):
        load_profile("tiny", ["train.crop_size=[64, 48]", "train.crop_schedule=[[0.5, 96, 48]]"])
    with pytest.raises(ConfigError, match="until_fraction rising"):
        load_profile("tiny", ["train.crop_size=[64, 48]",
                              "train.crop_schedule=[[0.5, 32, 32], [0.4, 48, 32]]"])


# --- bf16 numerics ------------------------------------------------------------------------------
@pytest.mark.skipif(not native_bf16(CPU), reason="the CPU has no native bf16 (AVX512_BF16/AMX)")
def test_a_bf16_step_agrees_with_an_fp32_step() -> None:
    """Same weights, same batch: loss within 2 %, gradients within 0.98 cosine similarity.

    bf16 keeps 8 bits of mantissa (relative rounding 2^-9 ≈ 0.2 % per operation); over a dozen
    layers the scores drift by about a per cent, the loss by less."""
    net = _tiny_net("train.crop_size=null")
    generator = torch.Generator().manual_seed(0)
    rgb = torch.randn(2, 3, 64, 96, generator=generator) * 50
    depth = torch.randn(2, 1, 64, 96, generator=generator)
    labels = torch.randint(0, 6, (2, 64, 96), generator=generator)
    results = {}
    for bf16 in (False, True):
        net.zero_grad()
        torch.manual_seed(1)  # the same dropout masks
        with autocast_fcn(net, bf16):
            scores = net(rgb, depth)
        assert scores.dtype == torch.float32  # the loss never sees bf16
        loss = torch.nn.functional.cross_entropy(scores, labels)
        loss.backward()
        grad = torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None])
        results[bf16] = (float(loss.detach()), grad.clone())
    assert results[True][0] == pytest.approx(results[False][0], rel=0.02)
    cosine = torch.nn.functional.cosine_similarity(results[True][1], results[False][1], dim=0)
    assert float(cosine) > 0.98
    assert all(p.dtype == torch.float32 for p in net.parameters())  # master weights stay FP32


# --- data ---------------------------------------------------------------------------------------
def test_cached_frames_give_the_same_samples_over_epochs(data_dir: Path) -> None:
    profile = tiny_rgbh_profile("train.augment=true")
    reader = DatasetReader(data_dir, split="train")
    plain = SegmentationDataset(reader, profile, augment=True, balance_labels=True, seed=0)
    cached = SegmentationDataset(reader, profile, augment=True, balance_labels=True, seed=0)
    cached.share_cache({})
    for epoch in (0, 1, 2):
        plain.set_epoch(epoch)
        cached.set_epoch(epoch)
        for index in range(len(reader)):
            a, b = plain[index], cached[index]
            for key in ("rgb", "depth", "labels"):
                assert torch.equal(a[key], b[key]), (epoch, index, key)
    assert len(cached._cache) == len(reader) and not plain._cache
    # The donors' object regions are kept with the frames (and give the same samples above).
    assert cached.donors.keep_objects and cached.donors._objects
    assert not plain.donors.keep_objects and not plain.donors._objects


def test_progressive_crops_follow_the_schedule(data_dir: Path) -> None:
    profile = tiny_rgbh_profile()
    frames = SegmentationDataset(DatasetReader(data_dir, split="train"), profile, seed=0)
    # 10 steps of 2 x 3 crops: steps 0-2 (< 0.3 x 10) 32x16, steps 3-5 48x32, then 64x48.
    stream = SampleStream(frames, seed=0, stage_index=1, crop_size=(64, 48),
                          crop_schedule=((0.3, 32, 16), (0.6, 48, 32)), iterations=10,
                          positions_per_step=6)
    expected = {0: (32, 16), 17: (32, 16), 18: (48, 32), 35: (48, 32), 36: (64, 48), 59: (64, 48)}
    for position, (w, h) in expected.items():
        sample = stream[position]
        assert tuple(sample["rgb"].shape) == (3, h, w), position
        assert tuple(sample["labels"].shape) == (h, w)


def test_a_stage_takes_its_own_crop_schedule_and_warmup() -> None:
    profile = tiny_rgbh_profile("train.crop_schedule=[[0.5, 48, 32]]", "train.warmup_steps=3",
                                "train.crf.crop_schedule=[]", "train.crf.warmup_steps=0",
                                "train.rgb.warmup_steps=7")
    rgb, rgbh, crf = (stage_profile(profile, s).train for s in ("rgb", "rgbh", "crf"))
    assert (rgb.crop_schedule, rgb.warmup_steps) == (((0.5, 48, 32),), 7)
    assert (rgbh.crop_schedule, rgbh.warmup_steps) == (((0.5, 48, 32),), 3)
    assert (crf.crop_schedule, crf.warmup_steps) == ((), 0)
    assert stage_profile(stage_profile(profile, "crf"), "crf").train == crf  # idempotent
    frames = SegmentationDataset(DatasetReader(Path(__file__).parent / "data" / "warehouse",
                                               split="test"), profile, seed=0)
    for train, first in ((rgbh, (48, 32)), (crf, (64, 48))):
        stream = SampleStream(frames, seed=0, stage_index=1, crop_size=train.crop_size,
                              crop_schedule=train.crop_schedule, iterations=4)
        assert tuple(stream[0]["labels"].shape) == first[::-1]
    with pytest.raises(ConfigError, match=r"crf\.crop_schedule\[0\]: expected crops no larger"):
        tiny_rgbh_profile("train.crf.crop_schedule=[[0.5, 128, 32]]")
    with pytest.raises(ConfigError, match="warmup_steps"):
        tiny_rgbh_profile("train.crf.warmup_steps=-1")


def test_augment_crop_only_warps_straight_to_each_scheduled_crop(data_dir: Path) -> None:
    profile = tiny_rgbh_profile()
    frames = SegmentationDataset(DatasetReader(data_dir, split="train"), profile, augment=True,
                                 seed=0)
    asked: list[tuple[int, int] | None] = []
    augmenter = frames.augmenter

    def recording(frame, rng, out_size=None):
        asked.append(out_size)
        return augmenter(frame, rng, out_size=out_size)

    frames.augmenter = recording
    schedule = dict(crop_size=(64, 48), crop_schedule=((0.5, 32, 16),), iterations=4,
                    positions_per_step=2)
    crop_first = SampleStream(frames, seed=0, stage_index=1, augment_crop_only=True, **schedule)
    whole = SampleStream(frames, seed=0, stage_index=1, **schedule)
    for position, size in ((0, (32, 16)), (3, (32, 16)), (4, (64, 48)), (7, (64, 48))):
        for stream, expected in ((crop_first, size), (whole, None)):
            asked.clear()
            sample = stream[position]
            assert asked == [expected], (position, asked)
            assert tuple(sample["rgb"].shape) == (3, size[1], size[0])
            assert tuple(sample["labels"].shape) == (size[1], size[0])
    # The crop-first sample is not the whole-frame path's (another window of another draw).
    assert not torch.equal(crop_first[5]["rgb"], whole[5]["rgb"])


def test_an_augmented_view_without_valid_depth_falls_back_to_the_frame_as_read(data_dir: Path) -> None:
    # A zoom into a region beyond the sensor's range leaves no valid depth to encode (seen at
    # step 9,806 of a randomised run, which it stopped): the sample is then the frame as read.
    profile = tiny_rgbh_profile()
    frames = SegmentationDataset(DatasetReader(data_dir, split="train"), profile, augment=True,
                                 seed=0)
    augmenter = frames.augmenter
    asked: list[tuple[int, int] | None] = []

    def beyond_range(frame, rng, out_size=None):
        asked.append(out_size)
        out = augmenter(frame, rng, out_size=out_size)
        return replace(out, points=np.full_like(out.points, np.nan))

    frames.augmenter = beyond_range
    schedule = dict(crop_size=(64, 48), iterations=4, positions_per_step=2)
    for crop_only, tries in ((True, [(64, 48), None]), (False, [None])):
        stream = SampleStream(frames, seed=0, stage_index=1, augment_crop_only=crop_only, **schedule)
        for position in (0, 3):
            asked.clear()
            sample = stream[position]
            assert asked == tries  # every augmented view tried, then none
            _, index = stream.frame_of(position)
            as_read = frames.sample(index, augment=False)
            rng = np.random.default_rng(sample_seed(0, 1, position, 1))  # the stream's window
            h, w = as_read["labels"].shape
            y0, x0 = int(rng.integers(0, h - 48 + 1)), int(rng.integers(0, w - 64 + 1))
            for key in ("rgb", "depth"):
                assert torch.equal(sample[key], as_read[key][:, y0:y0 + 48, x0:x0 + 64])
            assert torch.equal(sample["labels"], as_read["labels"][y0:y0 + 48, x0:x0 + 64])
    # A frame without valid depth as read is still an error.
    frames.augmenter = augmenter
    frame = frames.load_frame(0)
    frames.share_cache({i: replace(frame, points=np.full_like(frame.points, np.nan))
                        for i in range(len(frames))})
    with pytest.raises(NoValidDepthError):
        SampleStream(frames, seed=0, stage_index=1, augment_crop_only=True, **schedule)[0]


# --- schedule and weight average ----------------------------------------------------------------
def test_warmup_then_cosine_schedule_values() -> None:
    cfg = replace(TrainConfig(), lr_schedule="cosine", warmup_steps=4)
    factors = [learning_rate_factor(s, train=cfg, iterations=12) for s in range(13)]
    # warm-up 1/4, 2/4, 3/4, 4/4; then cos over the 8 remaining steps: 0.5 (1 + cos(pi k / 8)).
    assert factors[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert factors[4] == pytest.approx(1.0)
    assert factors[6] == pytest.approx(0.5 * (1 + math.cos(math.pi / 4)))
    assert factors[8] == pytest.approx(0.5)
    assert factors[12] == pytest.approx(0.0, abs=1e-12)


def test_weight_average_matches_the_recurrence_by_hand() -> None:
    net = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        net.weight.fill_(0.0)
    ema = WeightEMA(net, decay=0.5)
    expected = 0.0
    for t, value in enumerate([1.0, 2.0, 3.0, 4.0]):
        with torch.no_grad():
            net.weight.fill_(value)
        ema.update(net)
        decay = min(0.5, (1 + t) / (10 + t))  # 0.1, 0.1818, 0.25, 0.3077
        expected = decay * expected + (1 - decay) * value
        assert float(ema.state["weight"]) == pytest.approx(expected)
    with ema.applied(net):
        assert float(net.weight.detach()) == pytest.approx(expected)
    assert float(net.weight.detach()) == 4.0


# --- the loop with levers -----------------------------------------------------------------------
LEVERS = ("train.stages=[rgbh, crf]", "train.rgbh.iterations=4", "train.crf.iterations=2",
          "train.accumulate_steps=1", "train.checkpoint_every=1", "train.validate_every=2",
          "train.lr_schedule=cosine", "train.warmup_steps=1", "train.ema_decay=0.9",
          "train.crop_size=[64, 48]", "train.crop_schedule=[[0.5, 48, 32]]",
          "train.channels_last=true", "train.data_cache=true", "train.augment_crop_only=true",
          "train.crf.crop_schedule=[]", "train.crf.warmup_steps=0",
          "train.optimizer=adam", "train.fused_optimizer=true")


def test_resume_with_levers_matches_an_uninterrupted_run(data_dir: Path, tmp_path: Path) -> None:
    profile = tiny_rgbh_profile(*LEVERS)

    def spec(out: Path) -> RunSpec:
        return RunSpec(profile=profile, data_dir=data_dir, out_dir=out, stages=("rgbh", "crf"),
                       progress=False)
    reference = train_run(spec(tmp_path / "a"))
    with pytest.raises(TrainingInterrupted):
        train_run(spec(tmp_path / "b"), should_stop=lambda stage, step: (stage, step) == ("rgbh", 3))
    resumed = train_run(read_run_spec(tmp_path / "b", progress=False))
    a, b = load_checkpoint(reference), load_checkpoint(resumed)
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    stage = load_checkpoint(tmp_path / "a/rgbh/last.pt")
    assert stage["extra"]["levers"]["channels_last"] is True
    assert stage["extra"]["levers"]["fused_optimizer"] is True
    assert all(group["fused"] for group in stage["optimizer"]["param_groups"])
    # The stage's model is its weight average, which differs from the last iterate.
    assert "ema" in stage and any(not torch.equal(stage["ema"][k], v)
                                  for k, v in stage["model"].items() if v.is_floating_point())
    net, _, _ = load_trained_net(tmp_path / "a/rgbh/last.pt")
    for key, value in net.state_dict().items():
        assert torch.equal(value, stage["ema"][key]), key
    # Learning rates of the logged steps follow warm-up + cosine over the stage's 4 steps.
    lrs = [r["lr"] for r in stage["extra"]["log"]["train"]]
    base = profile.train.rgbh.learning_rate
    assert lrs == pytest.approx([base * f for f in (1.0, 1.0, 0.75, 0.25)])
    # The CRF stage's own warm-up of 0: cosine over both steps, 1 then 0.5 (with the section's
    # warm-up of 1 it would be 1, 1).
    crf_log = load_checkpoint(tmp_path / "a/crf/last.pt")["extra"]["log"]["train"]
    assert [r["lr"] for r in crf_log] == pytest.approx(
        [profile.train.crf.learning_rate * f for f in (1.0, 0.5)])


def test_rgbh_from_the_start_trains_without_an_rgb_stage(data_dir: Path, tmp_path: Path) -> None:
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.rgbh.iterations=2",
                                "train.accumulate_steps=1")
    model = train_run(RunSpec(profile=profile, data_dir=data_dir, out_dir=tmp_path / "r",
                              stages=("rgbh",), progress=False))
    payload = load_checkpoint(model)
    assert payload["profile"].model.input == "rgb_h" and payload["step"] == 2
    assert payload["extra"]["stages"] == ["rgbh"]
    log = load_checkpoint(tmp_path / "r/rgbh/last.pt")["extra"]["log"]["train"]
    assert len(log) == 2 and np.isfinite([r["loss"] for r in log]).all()


# DataLoader workers fork, and torch then keeps a SIGCHLD handler in the forking process that
# can crash a later test's subprocess handling: runs with workers go in a process of their own.
WORKER_RUN = """
import sys, torch
from pathlib import Path
from edgeseg.train.loop import RunSpec, train_run
from edgeseg.train.checkpoint import load_checkpoint
from tests.train_data import tiny_rgbh_profile
data, out, workers = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
profile = tiny_rgbh_profile(*sys.argv[4:], f"train.num_workers={workers}")
model = train_run(RunSpec(profile=profile, data_dir=data, out_dir=out, stages=("rgbh",),
                          progress=False))
torch.save(load_checkpoint(model)["model"], out / "weights.pt")
"""


def test_a_data_worker_gives_the_weights_of_the_in_process_loop(data_dir: Path,
                                                                tmp_path: Path) -> None:
    common = ["train.stages=[rgbh]", "train.rgbh.iterations=3", "train.accumulate_steps=1",
              "train.validate_every=0", "train.crop_size=[64, 48]", "train.data_cache=auto"]
    weights = {}
    for workers in ("0", "1", "auto"):
        out = tmp_path / workers
        done = subprocess.run([sys.executable, "-c", WORKER_RUN, str(data_dir), str(out), workers,
                               *common], capture_output=True, text=True, timeout=300,
                              cwd=Path(__file__).parent.parent)
        assert done.returncode == 0, done.stderr[-2000:]
        weights[workers] = torch.load(out / "weights.pt", weights_only=True)
        levers = load_checkpoint(out / "rgbh/last.pt")["extra"]["levers"]
        assert levers["num_workers"] == (int(workers) if workers != "auto" else levers["num_workers"])
        if workers == "auto":
            assert levers["reasons"]["num_workers"].startswith("auto: ")
    for name in ("1", "auto"):
        for key, value in weights["0"].items():
            assert torch.equal(value, weights[name][key]), (name, key)


def test_bench_train_step_writes_every_variant(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "bench"
    done = subprocess.run([sys.executable, "-m", "edgeseg", "bench", "train-step", "--profile",
                           "tiny", *[f"--set={s}" for s in ("model.input=rgb_h", "model.fusion=early",
                                                             "encoding.channels=h",
                                                             "train.crop_size=[64, 48]")],
                           "--data", str(data_dir), "--out", str(out), "--rounds", "1",
                           "--warmup", "0", "--steps", "1", "--no-progress"],
                          capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).parent.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads((out / "train_step.json").read_text())
    names = [v["name"] for v in report["variants"]]
    assert names[:7] == ["all off", "data_cache", "num_workers=1", "augment_crop_only",
                         "channels_last", "bf16", "fused_optimizer"]
    assert names[7] == "all on" and names[8].startswith("auto")
    assert report["variants"][6]["levers"]["fused_optimizer"] is True
    assert "fused_optimizer" in report["auto"]["reasons"]
    for row in report["variants"]:
        parts = row["seconds"]
        assert parts["total"] == pytest.approx(sum(parts[p] for p in ("data", "forward",
                                                                       "backward", "optimizer")))
        crops = report["batch"]["batch_size"] * report["batch"]["accumulate_steps"]
        assert row["crops_per_s"] == pytest.approx(crops / parts["total"])
    assert report["variants"][0]["factor"] == 1.0
    assert "avx2" in report["environment"]["cpu_flags"] or report["environment"]["cpu_flags"] == []
    assert "| all off |" in (out / "train_step.md").read_text()


def test_a_cached_run_decodes_each_training_frame_once_across_stages(
        data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``data_cache`` the stages share the decoded frames: each training frame is read
    from disk once in the run (without the cache, every epoch of every stage reads it)."""
    from edgeseg.data.reader import DatasetReader

    reads: list[tuple[str, int]] = []
    original = DatasetReader.__getitem__

    def counting(self, index):
        reads.append((self.split, index))
        return original(self, index)

    monkeypatch.setattr(DatasetReader, "__getitem__", counting)
    common = ("train.stages=[rgbh, crf]", "train.rgbh.iterations=6", "train.crf.iterations=4",
              "train.accumulate_steps=1", "train.validate_every=0", "train.crop_size=[64, 48]",
              "train.augment=false")
    train_run(RunSpec(profile=tiny_rgbh_profile(*common, "train.data_cache=true"),
                      data_dir=data_dir, out_dir=tmp_path / "cached", stages=("rgbh", "crf"),
                      progress=False))
    train_reads = [i for split, i in reads if split == "train"]
    frames = len(DatasetReader(data_dir, split="train"))
    assert 10 > frames  # 10 steps of one crop: more than one epoch, so without sharing ...
    assert sorted(train_reads) == list(range(frames))  # ... each frame once
    reads.clear()
    train_run(RunSpec(profile=tiny_rgbh_profile(*common, "train.data_cache=false"),
                      data_dir=data_dir, out_dir=tmp_path / "plain", stages=("rgbh", "crf"),
                      progress=False))
    assert len([i for split, i in reads if split == "train"]) > frames
