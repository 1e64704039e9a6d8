"""Fine-tuning of compressed variants (issue 23): distillation from the parent, the teacher's
cache, stopping when the validation loss stops falling, and resume after an interruption.

Expected values come from a numpy KL written out per pixel, from counting calls, and from
runs whose answer is known by construction (a zero learning rate keeps the validation loss
constant; an uninterrupted run is the reference of a resumed one).
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import torch

from edgeseg.compress.distill import TeacherCache, combined_loss, distillation_kl
from edgeseg.compress.finetune import STOP_BUDGET, STOP_PLATEAU, finetune
from edgeseg.config import load_profile
from edgeseg.errors import ConfigError
from edgeseg.export.parity import load_net_frames
from edgeseg.model import build_model_from_profile

from .train_data import make_dataset, tiny_rgbh_profile

TINY_FT = ("train.crop_size=[48, 32]", "train.batch_size=2", "train.accumulate_steps=1",
           "augment.enabled=false", "model.norm=batch", "train.optimizer=adam",
           "compress.validate_every=2", "compress.patience=2", "compress.val_frames=2")


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ft_data") / "data", frames=10)


def tiny_profile(*overrides: str):
    return tiny_rgbh_profile(*TINY_FT, *overrides)


def numpy_kl(student: np.ndarray, teacher: np.ndarray, t: float) -> float:
    """T² · mean over pixels of Σ_c p_t (log p_t − log p_s), one pixel at a time."""
    n, c, h, w = student.shape
    total = 0.0
    for i in range(n):
        for y in range(h):
            for x in range(w):
                s = student[i, :, y, x] / t
                q = teacher[i, :, y, x] / t
                log_s = s - np.log(np.exp(s - s.max()).sum()) - s.max()
                log_q = q - np.log(np.exp(q - q.max()).sum()) - q.max()
                total += float((np.exp(log_q) * (log_q - log_s)).sum())
    return t * t * total / (n * h * w)


@pytest.mark.parametrize("temperature", [1.0, 2.0, 4.0])
def test_distillation_kl_matches_a_per_pixel_numpy_kl(temperature):
    rng = np.random.default_rng(0)
    student = rng.normal(0, 3, (2, 4, 3, 5)).astype(np.float64)
    teacher = rng.normal(0, 3, (2, 4, 3, 5)).astype(np.float64)
    got = float(distillation_kl(torch.from_numpy(student), torch.from_numpy(teacher), temperature))
    assert got == pytest.approx(numpy_kl(student, teacher, temperature), rel=1e-9)


def test_distillation_is_zero_for_the_teacher_itself_and_pulls_towards_it():
    teacher = torch.randn(1, 6, 4, 4)
    assert float(distillation_kl(teacher.clone(), teacher, 2.0)) == pytest.approx(0.0, abs=1e-6)
    student = torch.zeros(1, 6, 4, 4, requires_grad=True)
    distillation_kl(student, teacher, 2.0).backward()
    # A gradient step lowers the KL: the soft targets pull the student towards the teacher.
    with torch.no_grad():
        stepped = student - 0.5 * student.grad
    before = float(distillation_kl(student.detach(), teacher, 2.0))
    assert float(distillation_kl(stepped, teacher, 2.0)) < before


def test_combined_loss_weights_the_two_terms():
    label = torch.tensor(2.0)
    s, t = torch.randn(1, 3, 2, 2), torch.randn(1, 3, 2, 2)
    kl = float(distillation_kl(s, t, 3.0))
    assert float(combined_loss(label, s, t, weight=0.25, temperature=3.0)) == pytest.approx(
        0.75 * 2.0 + 0.25 * kl)
    assert float(combined_loss(label, s, None, weight=0.25, temperature=3.0)) == 2.0
    assert float(combined_loss(label, s, t, weight=0.0, temperature=3.0)) == 2.0


class CountingNet(torch.nn.Module):
    """A 'SegmentationNet' whose FCN scores are the rgb channels; counts its forward calls."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0
        self.scale = torch.nn.Parameter(torch.tensor(1.0))

    def forward_fcn(self, rgb, depth=None):
        self.calls += rgb.shape[0]
        return rgb * self.scale


def test_teacher_cache_runs_the_teacher_once_per_position_within_its_budget():
    net = CountingNet()
    rgb = torch.randn(2, 3, 4, 4)
    cache = TeacherCache(net, max_bytes=3 * 4 * 4 * 2 * 2)  # room for two float16 samples
    first = cache.scores([7, 8], rgb, None)
    again = cache.scores([7, 8], rgb, None)
    assert net.calls == 2 and torch.equal(first, again)
    assert torch.allclose(first, rgb, atol=1e-2)  # float16 storage
    cache.scores([9, 10], rgb, None)  # over the budget: computed, not stored
    cache.scores([9, 10], rgb, None)
    assert net.calls == 6
    assert cache.summary() == {"teacher_runs": 6, "teacher_cache_hits": 2, "cached_samples": 2,
                               "cached_bytes": 192}


def test_compress_profile_keys_are_checked():
    profile = load_profile("edge", ["compress.distill_temperature=3", "compress.distill_weight=0.7"])
    assert (profile.compress.distill_temperature, profile.compress.distill_weight) == (3.0, 0.7)
    with pytest.raises(ConfigError, match="compress.distill_weight"):
        load_profile("edge", ["compress.distill_weight=1.5"])
    with pytest.raises(ConfigError, match="did you mean 'distill_temperature'"):
        load_profile("edge", ["compress.distil_temperature=2"])


def test_finetune_stops_when_the_validation_loss_stops_falling(tiny_data):
    profile = tiny_profile()
    net = build_model_from_profile(profile, seed=0)
    val = load_net_frames(tiny_data, profile, split="val", max_frames=2)
    # Learning rate 0: the validation loss never falls, so the first validation is the best
    # and `patience` (2) more end the run: validations at steps 2, 4, 6 of a 40-step budget.
    result = finetune(net, profile, tiny_data, steps=40, learning_rate=0.0, val_frames=val)
    assert result.stop_reason == STOP_PLATEAU
    assert result.steps_run == 6 and [c["step"] for c in result.curve] == [2, 4, 6]
    assert result.best_step == 2
    assert len(result.losses) == 6 and not net.training


def test_finetune_without_validation_runs_the_budget_and_distils(tiny_data):
    profile = tiny_profile()
    net = build_model_from_profile(profile, seed=0)
    teacher = TeacherCache(build_model_from_profile(profile, seed=1))
    result = finetune(net, profile, tiny_data, steps=3, teacher=teacher)
    assert result.stop_reason == STOP_BUDGET and result.steps_run == 3 and result.curve == []
    # 3 steps x batch 2, each sample's teacher scores computed once.
    assert result.distillation["teacher_runs"] == 6
    assert result.distillation["weight"] == profile.compress.distill_weight


def _interrupt_at(step_to_stop: int):
    def after_step(step: int) -> None:
        if step == step_to_stop:
            os.kill(os.getpid(), signal.SIGINT)

    return after_step


def test_interrupted_finetune_resumes_to_the_uninterrupted_weights(tiny_data, tmp_path):
    profile = tiny_profile()
    val = load_net_frames(tiny_data, profile, split="val", max_frames=2)
    reference = build_model_from_profile(profile, seed=0)
    expected = finetune(reference, profile, tiny_data, steps=5, val_frames=val)

    net = build_model_from_profile(profile, seed=0)
    state = tmp_path / "ft.pt"
    with pytest.raises(KeyboardInterrupt):
        finetune(net, profile, tiny_data, steps=5, val_frames=val, state_path=state,
                 after_step=_interrupt_at(3))
    assert state.is_file()
    resumed_net = build_model_from_profile(profile, seed=0)
    resumed = finetune(resumed_net, profile, tiny_data, steps=5, val_frames=val, state_path=state)
    assert resumed.resumed_from == 3
    assert resumed.losses == pytest.approx(expected.losses, rel=1e-5)
    assert [c["step"] for c in resumed.curve] == [c["step"] for c in expected.curve] == [2, 4, 5]
    assert [c["val_loss"] for c in resumed.curve] == pytest.approx([c["val_loss"] for c in expected.curve])
    for (name, a), b in zip(reference.state_dict().items(), resumed_net.state_dict().values()):
        assert torch.allclose(a.float(), b.float(), atol=1e-6), name
    # A finished state is not run again: a third call returns at once with the same weights.
    again_net = build_model_from_profile(profile, seed=0)
    again = finetune(again_net, profile, tiny_data, steps=5, val_frames=val, state_path=state)
    assert again.resumed_from == 5 and again.steps_run == 5
    for a, b in zip(reference.state_dict().values(), again_net.state_dict().values()):
        assert torch.allclose(a.float(), b.float(), atol=1e-6)


def test_a_state_of_other_options_is_not_resumed(tiny_data, tmp_path):
    profile = tiny_profile()
    state = tmp_path / "ft.pt"
    finetune(build_model_from_profile(profile, seed=0), profile, tiny_data, steps=2, state_path=state)
    other = finetune(build_model_from_profile(profile, seed=0), profile, tiny_data, steps=3,
                     state_path=state)
    assert other.resumed_from == 0 and other.steps_run == 3


def test_export_overrides_only_the_compress_section():
    from edgeseg.errors import InputError
    from edgeseg.export.variants import with_compress_overrides

    profile = load_profile("edge")
    changed = with_compress_overrides(profile, ("compress.distill_temperature=4",))
    assert changed.compress.distill_temperature == 4.0 and changed.model == profile.model
    with pytest.raises(InputError, match="expected compress.KEY=VALUE"):
        with_compress_overrides(profile, ("model.width_multiplier=0.5",))
    with pytest.raises(ConfigError, match="compress.patience"):
        with_compress_overrides(profile, ("compress.patience=0",))


# --- the training loop's levers ----------------------------------------------------------------
def _weights(net: torch.nn.Module) -> list[torch.Tensor]:
    return [t.detach().clone() for t in net.state_dict().values()]


def test_finetune_caches_each_frame_once_across_calls_and_the_weights_do_not_change(
        tiny_data, monkeypatch):
    from edgeseg.data.reader import DatasetReader

    decoded: list[int] = []
    read = DatasetReader.__getitem__

    def counting(self, index):
        decoded.append(index)
        return read(self, index)
    monkeypatch.setattr(DatasetReader, "__getitem__", counting)
    plain = tiny_profile("train.data_cache=false")
    reference = build_model_from_profile(plain, seed=0)
    finetune(reference, plain, tiny_data, steps=3)
    uncached = len(decoded)
    assert uncached == 6  # 3 steps x 2 crops, each read from its PNGs

    cached = tiny_profile("train.data_cache=true")
    store: dict = {}
    decoded.clear()
    first = build_model_from_profile(cached, seed=0)
    result = finetune(first, cached, tiny_data, steps=3, frame_cache=store)
    assert result.levers["data_cache"] == "profile: true"
    assert len(decoded) == len(set(decoded)) == len(store)  # each frame decoded once, kept
    decoded.clear()
    second = build_model_from_profile(cached, seed=0)
    finetune(second, cached, tiny_data, steps=3, frame_cache=store)
    assert decoded == []  # a second variant of the same export decodes nothing
    for a, b, c in zip(_weights(reference), _weights(first), _weights(second)):
        assert torch.equal(a, b) and torch.equal(a, c)


def test_finetune_follows_the_profiles_optimiser_kernel_and_crop_only_keys(tiny_data, monkeypatch):
    import edgeseg.train.optim as optim
    import edgeseg.train.samples as samples

    asked: list[bool] = []
    kernels: list[bool] = []
    stream_init, build = samples.SampleStream.__init__, optim.build_optimizer

    def recording(self, *args, **kwargs):
        asked.append(kwargs.get("augment_crop_only", False))
        stream_init(self, *args, **kwargs)

    def building(*args, **kwargs):
        optimizer = build(*args, **kwargs)
        kernels.append(bool(optimizer.param_groups[0].get("fused")))
        return optimizer
    monkeypatch.setattr(samples.SampleStream, "__init__", recording)
    monkeypatch.setattr(optim, "build_optimizer", building)
    loop_profile = tiny_profile("train.fused_optimizer=false")
    fused_profile = tiny_profile("train.fused_optimizer=true", "train.augment_crop_only=true")
    loop_net = build_model_from_profile(loop_profile, seed=0)
    fused_net = build_model_from_profile(fused_profile, seed=0)
    loop = finetune(loop_net, loop_profile, tiny_data, steps=3)
    fused = finetune(fused_net, fused_profile, tiny_data, steps=3)
    assert asked == [False, True] and kernels == [False, True]
    assert loop.levers["fused_optimizer"] == "profile: false"
    assert fused.levers["fused_optimizer"] == "profile: true"
    assert fused.levers["augment_crop_only"] == "profile: true"
    assert fused.as_dict()["levers"] == fused.levers


# --- the compute levers (channels_last, bf16) --------------------------------------------------
def _record_fcn_passes(net: torch.nn.Module) -> list[tuple[bool, bool, bool]]:
    """(training, autocast on, input channels-last) of every pass through the first conv."""
    seen: list[tuple[bool, bool, bool]] = []
    conv = next(m for m in net.fcn.modules() if isinstance(m, torch.nn.Conv2d))

    def hook(module, args):
        x = args[0]
        seen.append((module.training, torch.is_autocast_enabled("cpu"),
                     x.dim() == 4 and x.shape[1] > 1
                     and x.is_contiguous(memory_format=torch.channels_last)
                     and not x.is_contiguous()))
    conv.register_forward_pre_hook(hook)
    return seen


def test_finetune_trains_the_fcn_in_bf16_channels_last_and_validates_in_fp32(tiny_data):
    # The train section's levers say otherwise: fine-tuning follows the compress section's.
    profile = tiny_profile("compress.channels_last=true", "compress.bf16=true",
                           "train.channels_last=false", "train.bf16=false")
    val = load_net_frames(tiny_data, profile, split="val", max_frames=2)
    net = build_model_from_profile(profile, seed=0)
    seen = _record_fcn_passes(net)
    result = finetune(net, profile, tiny_data, steps=2, val_frames=val)
    train_passes = [s for s in seen if s[0]]
    val_passes = [s for s in seen if not s[0]]
    assert len(train_passes) == 2 and all(s[1] and s[2] for s in train_passes)
    assert val_passes and not any(s[1] or s[2] for s in val_passes)  # FP32, as it came
    assert result.levers["bf16"] == "compress.bf16: true"
    assert result.levers["channels_last"] == "compress.channels_last: true"
    # The net leaves as it came: float32 weights in the default layout, no autocast.
    assert net.fcn_autocast is None
    assert all(p.dtype == torch.float32 and p.is_contiguous() for p in net.parameters())
    assert result.losses and all(np.isfinite(result.losses))


def test_quantisation_aware_finetune_keeps_the_compute_levers_off(tiny_data):
    on = tiny_profile("compress.channels_last=true", "compress.bf16=true")
    off = tiny_profile()
    a = build_model_from_profile(on, seed=0)
    seen = _record_fcn_passes(a)
    result = finetune(a, on, tiny_data, steps=2, compute_levers=False)
    assert seen and not any(s[1] or s[2] for s in seen)
    assert result.levers["bf16"].startswith("off: quantisation-aware")
    # Off is the FP32 path itself: the same weights as a profile without the levers.
    b = build_model_from_profile(off, seed=0)
    finetune(b, off, tiny_data, steps=2)
    for x, y in zip(_weights(a), _weights(b)):
        assert torch.equal(x, y)


def _fake_timer(favoured: bool):
    """A StepTimer under which channels-last is twice as fast (favoured) or twice as slow."""
    def make(batch, loss, device):
        def timed(net, channels_last, bf16):
            return 0.5 if channels_last == favoured else 1.0
        return timed
    return make


def test_auto_compute_levers_follow_the_probe_and_a_resumed_run_keeps_its_choice(
        tiny_data, tmp_path, monkeypatch):
    import edgeseg.train.levers as levers

    profile = tiny_profile("compress.channels_last=auto", "compress.bf16=false")
    monkeypatch.setattr(levers, "make_step_timer", _fake_timer(True))
    reference = build_model_from_profile(profile, seed=0)
    expected = finetune(reference, profile, tiny_data, steps=4)
    assert expected.levers["channels_last"].startswith("auto: on, measured")

    net = build_model_from_profile(profile, seed=0)
    state = tmp_path / "ft.pt"
    with pytest.raises(KeyboardInterrupt):
        finetune(net, profile, tiny_data, steps=4, state_path=state, after_step=_interrupt_at(2))
    # The probe would now say off; the resumed run keeps the saved choice and its path.
    monkeypatch.setattr(levers, "make_step_timer", _fake_timer(False))
    resumed_net = build_model_from_profile(profile, seed=0)
    seen = _record_fcn_passes(resumed_net)
    resumed = finetune(resumed_net, profile, tiny_data, steps=4, state_path=state)
    assert resumed.resumed_from == 2 and resumed.levers["channels_last"] == expected.levers["channels_last"]
    assert len(seen) == 2 and all(s[2] for s in seen)
    for a, b in zip(_weights(reference), _weights(resumed_net)):
        assert torch.equal(a, b)
    fresh = finetune(build_model_from_profile(profile, seed=0), profile, tiny_data, steps=1)
    assert fresh.levers["channels_last"].startswith("auto: off")
