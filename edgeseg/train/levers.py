"""The training loop's speed levers, and their ``auto`` choice by measurement on this machine.

Levers (profile keys of ``train``): ``channels_last``, ``bf16`` (autocast of the FCN),
``compile`` (``torch.compile`` of the FCN), ``num_workers`` (DataLoader processes),
``data_cache`` (decoded frames kept in memory) and ``fused_optimizer`` (the optimiser's fused
kernel). Each is on, off or ``"auto"``. An ``auto``
lever is decided at the start of a stage by timing forward + backward passes of a copy of the
stage's network on a real batch, candidates interleaved, and is kept only where it measured
faster than off — flags alone are a guess: bf16 is several times slower on a CPU without native
bf16 instructions, and even with them a thin net may not gain. The decision is written into
the stage's checkpoint, so a resumed run takes the same path (bit-identical for FP32).

Rules that need no timing: bf16 ``auto`` is off on a CPU without AVX512_BF16 or AMX (the probe
is not even run there); ``data_cache`` ``auto`` is on when the split's decoded frames fit in
``train.data_cache_max_gb`` (caching only removes work).
"""

from __future__ import annotations

import copy
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import torch

from edgeseg.config.train import TrainConfig
from edgeseg.reports.report import cpu_flags

NATIVE_BF16_FLAGS = ("avx512_bf16", "amx_bf16")
# A lever must beat off by this factor to be kept: timing noise on a shared machine is a few
# per cent, and a tie is not worth a numerics change.
KEEP_FACTOR = 0.95


def native_bf16(device: torch.device, flags: frozenset[str] | None = None) -> bool:
    """Whether ``device`` computes bfloat16 natively (CPU: AVX512_BF16 or AMX; CUDA: Ampere+)."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    flags = cpu_flags() if flags is None else flags
    return any(flag in flags for flag in NATIVE_BF16_FLAGS)


@dataclass(frozen=True)
class LeverChoice:
    """The levers a stage trains with, each with the reason it was chosen.

    reasons: lever → one line ("profile: true", "measured 0.41 vs 0.52 s/step", …);
    seconds: candidate name → the median forward + backward seconds the probe measured.
    """

    channels_last: bool = False
    bf16: bool = False
    compile: bool = False
    num_workers: int = 0
    data_cache: bool = False
    fused_optimizer: bool = False
    reasons: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def state(self) -> dict[str, Any]:
        """Plain data for the checkpoint."""
        return asdict(self)

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> LeverChoice:
        """Inverse of ``state``."""
        return cls(**state)

    def summary(self) -> str:
        """One line for the training log."""
        on = [name for name in ("channels_last", "bf16", "compile", "data_cache",
                                "fused_optimizer") if getattr(self, name)]
        return (f"levers: {', '.join(on) or 'none'}; {self.num_workers} data worker(s)"
                + "".join(f"; {k}: {v}" for k, v in self.reasons.items()))


def frame_bytes(frame: Any) -> int:
    """Bytes a decoded frame holds in the cache: points, colour and labels arrays."""
    return sum(a.nbytes for a in (frame.points, frame.rgb, frame.labels) if a is not None)


def data_cache_choice(cfg: TrainConfig, frames: int, bytes_per_frame: int) -> tuple[bool, str]:
    """``data_cache``: the profile's value, or ``auto``'s memory rule."""
    if cfg.data_cache != "auto":
        return bool(cfg.data_cache), f"profile: {str(cfg.data_cache).lower()}"
    gigabytes = frames * bytes_per_frame / 1e9
    keep = gigabytes <= cfg.data_cache_max_gb
    return keep, (f"auto: {frames} frames x {bytes_per_frame / 1e6:.2f} MB = {gigabytes:.2f} GB "
                  f"{'<=' if keep else '>'} data_cache_max_gb {cfg.data_cache_max_gb:g}")


# A training step the probe times: (net, channels_last, bf16) → seconds of forward + backward.
StepTimer = Callable[[torch.nn.Module, bool, bool], float]


def make_step_timer(batch: dict[str, Any], loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                    device: torch.device) -> StepTimer:
    """A ``StepTimer`` on one real batch: forward, loss, backward (no optimiser step)."""
    def timed(net: torch.nn.Module, channels_last: bool, bf16: bool) -> float:
        rgb, depth, labels = to_device(batch, device, channels_last)
        net.zero_grad(set_to_none=True)
        start = time.perf_counter()
        with autocast_fcn(net, bf16):
            scores = net(rgb, depth if net.depth_channels else None)
        loss_fn(scores, labels).backward()
        if device.type == "cuda":
            torch.cuda.synchronize()
        return time.perf_counter() - start
    return timed


def to_device(batch: dict[str, Any], device: torch.device,
              channels_last: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch's (rgb, depth, labels) on ``device``, images channels-last if asked."""
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    rgb = batch["rgb"].to(device).contiguous(memory_format=fmt)
    depth = batch["depth"].to(device).contiguous(memory_format=fmt)
    return rgb, depth, batch["labels"].to(device)


@contextmanager
def autocast_fcn(net: Any, enabled: bool) -> Iterator[None]:
    """bfloat16 autocast of ``net``'s FCN for the block (the CRF and the loss stay FP32)."""
    inner = net.module if hasattr(net, "module") else net  # DDP wraps the net
    previous = inner.fcn_autocast
    inner.fcn_autocast = torch.bfloat16 if enabled else None
    try:
        yield
    finally:
        inner.fcn_autocast = previous


def _median_seconds(timer: StepTimer, candidates: dict[str, tuple[torch.nn.Module, bool, bool]],
                    rounds: int, settle_after: int | None = None) -> dict[str, float]:
    """Median seconds per candidate: one warm-up each, then ``rounds`` interleaved rounds, or
    fewer once ``settled`` after at least ``settle_after`` rounds (None: all rounds)."""
    for net, cl, bf in candidates.values():
        timer(net, cl, bf)
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for done in range(1, rounds + 1):
        for name, (net, cl, bf) in candidates.items():
            times[name].append(timer(net, cl, bf))
        if settle_after is not None and done >= settle_after and settled(times):
            break
    return {name: statistics.median(values) for name, values in times.items()}


def settled(times: dict[str, list[float]]) -> bool:
    """Whether more rounds are not needed: the candidate with the lowest median has its slowest
    round below ``KEEP_FACTOR`` x every other candidate's fastest. Then its median is too,
    so the choice and the keep rule (against all-off, or all-off against the rest) are decided
    by margins wider than the spread of the rounds."""
    medians = {name: statistics.median(values) for name, values in times.items()}
    best = min(medians, key=medians.get)
    return all(max(times[best]) < KEEP_FACTOR * min(values)
               for name, values in times.items() if name != best)


def choose_compute_levers(cfg: TrainConfig, net: torch.nn.Module, timer: StepTimer,
                          device: torch.device, *, remaining_steps: int, rounds: int = 5,
                          settle_after: int = 3,
                          flags: frozenset[str] | None = None) -> LeverChoice:
    """Resolve ``channels_last``, ``bf16`` and ``compile`` (``auto`` by timing copies of ``net``).

    The channels-last / bf16 candidates run up to ``rounds`` rounds and stop after
    ``settle_after`` once the result is ``settled`` (each round of the 4 candidates is about a
    second of a stage's start on the edge profiles).

    Torch's global RNG is saved and restored around the probe (dropout in the timed passes
    must not shift the training run's random stream).
    """
    reasons: dict[str, str] = {}
    bf16_options = [bool(cfg.bf16)] if cfg.bf16 != "auto" else [False, True]
    if cfg.bf16 == "auto" and not native_bf16(device, flags):
        bf16_options = [False]
        reasons["bf16"] = "auto: off, the CPU has no AVX512_BF16 or AMX (bf16 would be emulated)"
    cl_options = [bool(cfg.channels_last)] if cfg.channels_last != "auto" else [False, True]
    candidates = {}
    for cl in cl_options:
        base = copy.deepcopy(net).train()
        if cl:
            base = base.to(memory_format=torch.channels_last)
        for bf in bf16_options:
            candidates[f"channels_last={cl}, bf16={bf}"] = (base, cl, bf)
    seconds: dict[str, float] = {}
    with preserved_rng():
        if len(candidates) > 1:
            seconds = _median_seconds(timer, candidates, rounds, settle_after)
            best = min(seconds, key=seconds.get)
            off = seconds[next(iter(candidates))]  # every auto lever off comes first
            if seconds[best] > KEEP_FACTOR * off:
                best = next(iter(candidates))
            _, channels_last, bf16 = candidates[best]
        else:
            _, channels_last, bf16 = next(iter(candidates.values()))
        for name, value in (("channels_last", channels_last), ("bf16", bf16)):
            setting = getattr(cfg, name)
            if setting != "auto":
                reasons[name] = f"profile: {str(setting).lower()}"
            elif name not in reasons:
                reasons[name] = (f"auto: {'on' if value else 'off'}, measured "
                                 + ", ".join(f"{k} {v:.3f} s" for k, v in seconds.items()))
        use_compile, reasons["compile"], compiled_seconds = _choose_compile(
            cfg, net, timer, channels_last, bf16, remaining_steps, rounds)
    seconds.update(compiled_seconds)
    return LeverChoice(channels_last=channels_last, bf16=bf16, compile=use_compile,
                       reasons=reasons, seconds=seconds)


def _choose_compile(cfg: TrainConfig, net: torch.nn.Module, timer: StepTimer, channels_last: bool,
                    bf16: bool, remaining_steps: int, rounds: int) -> tuple[bool, str, dict[str, float]]:
    """``compile``: the profile's value, or ``auto``: compile a copy, keep it when its step time
    saves more than its compile time over the stage's remaining steps."""
    if cfg.compile is not True and cfg.compile != "auto":
        return False, "profile: false", {}
    eager = copy.deepcopy(net).train()
    compiled = copy.deepcopy(net).train()
    if channels_last:
        eager = eager.to(memory_format=torch.channels_last)
        compiled = compiled.to(memory_format=torch.channels_last)
    start = time.perf_counter()
    try:
        compiled.fcn.compile()
        timer(compiled, channels_last, bf16)  # the first call compiles forward and backward
    except Exception as err:  # inductor raises many types (no compiler, unsupported op, …)
        return False, (f"{'auto' if cfg.compile == 'auto' else 'profile: true'}: torch.compile "
                       f"failed here ({type(err).__name__}: {str(err).splitlines()[0][:120]}); "
                       "eager"), {}
    compile_seconds = time.perf_counter() - start
    seconds = _median_seconds(timer, {"eager": (eager, channels_last, bf16),
                                      "compiled": (compiled, channels_last, bf16)}, rounds)
    saved = (seconds["eager"] - seconds["compiled"]) * remaining_steps
    numbers = (f"{seconds['compiled']:.3f} vs {seconds['eager']:.3f} s/step eager, compiling took "
               f"{compile_seconds:.0f} s, {remaining_steps} steps left")
    result = {"compiled": seconds["compiled"], "compile_seconds": compile_seconds}
    if cfg.compile is True:
        return True, f"profile: true ({numbers})", result
    keep = saved > compile_seconds and seconds["compiled"] < KEEP_FACTOR * seconds["eager"]
    return keep, f"auto: {'on' if keep else 'off'}, {numbers}", result


def choose_num_workers(cfg: TrainConfig, run_steps: Callable[[int], float], *,
                       steps: int = 4) -> tuple[int, str, dict[str, float]]:
    """``num_workers``: the profile's count, or ``auto``: ``run_steps(workers)`` (the seconds of
    ``steps`` training steps read through a DataLoader with that many workers) for 0 and 1,
    keeping 1 only where it measured faster.

    Two interleaved rounds, the second one measured. The first round warms up what both share
    (the frame cache, the allocator) while 0 workers runs: it favours the worker, which runs
    second. A worker that is not faster even there cannot win, so the second round is skipped
    (it costs 8 steps and a worker start, about 2 s of a stage's start on the edge profiles).
    """
    if cfg.num_workers != "auto":
        return int(cfg.num_workers), f"profile: {cfg.num_workers}", {}
    timed: dict[int, float] = {}
    rounds = 0
    with preserved_rng():
        for rounds in (1, 2):
            for workers in (0, 1):
                timed[workers] = run_steps(workers) / steps
            if rounds == 1 and timed[1] >= timed[0]:
                break
    keep = timed[1] < KEEP_FACTOR * timed[0]
    workers = 1 if keep else 0
    note = "" if rounds == 2 else " (first round: a worker slower even there is not measured again)"
    return workers, (f"auto: {workers}, measured {timed[0]:.3f} s/step without a worker, "
                     f"{timed[1]:.3f} with one{note}"), {"workers=0": timed[0], "workers=1": timed[1]}


# Seconds of one optimiser step (the gradients already in place).
OptimizerTimer = Callable[[torch.optim.Optimizer], float]


def time_optimizer_step(optimizer: torch.optim.Optimizer) -> float:
    """Seconds of ``optimizer.step()`` (CUDA synchronised around it)."""
    cuda = any(p.is_cuda for group in optimizer.param_groups for p in group["params"])
    if cuda:
        torch.cuda.synchronize()
    start = time.perf_counter()
    optimizer.step()
    if cuda:
        torch.cuda.synchronize()
    return time.perf_counter() - start


def choose_fused_optimizer(cfg: TrainConfig, net: torch.nn.Module,
                           build: Callable[[torch.nn.Module, bool], torch.optim.Optimizer], *,
                           rounds: int = 5, timer: OptimizerTimer = time_optimizer_step
                           ) -> tuple[bool, str, dict[str, float]]:
    """``fused_optimizer``: the profile's value, or ``auto``: ``build(copy of net, fused)``
    with and without the fused kernel, random gradients on every trainable parameter, one
    warm-up step each (it allocates the optimiser's state), then ``rounds`` interleaved steps;
    fused is kept only where its median is below ``KEEP_FACTOR`` x the loop's. A kernel torch
    does not have for this optimiser or device is off, with torch's reason."""
    if cfg.fused_optimizer != "auto":
        return bool(cfg.fused_optimizer), f"profile: {str(cfg.fused_optimizer).lower()}", {}
    optimizers: dict[bool, torch.optim.Optimizer] = {}
    with preserved_rng():
        for fused in (False, True):
            copied = copy.deepcopy(net)
            for param in copied.parameters():
                if param.requires_grad:
                    param.grad = torch.randn_like(param) * 1e-3
            try:
                optimizers[fused] = build(copied, fused)
            except (RuntimeError, ValueError) as err:  # torch refuses fused= it has no kernel for
                return False, f"auto: off, no fused kernel here ({str(err).splitlines()[0][:120]})", {}
        for optimizer in optimizers.values():
            timer(optimizer)
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(rounds):
            for fused, optimizer in optimizers.items():
                times[fused].append(timer(optimizer))
    loop, fused_s = statistics.median(times[False]), statistics.median(times[True])
    keep = fused_s < KEEP_FACTOR * loop
    return keep, (f"auto: {'on' if keep else 'off'}, measured {fused_s * 1e3:.1f} ms per step "
                  f"fused, {loop * 1e3:.1f} ms without"), {"optimizer fused": fused_s,
                                                            "optimizer loop": loop}


@contextmanager
def preserved_rng() -> Iterator[None]:
    """Torch's CPU random state restored after the block."""
    state = torch.random.get_rng_state()
    try:
        yield
    finally:
        torch.random.set_rng_state(state)


def resolved(choice: LeverChoice, **changes: Any) -> LeverChoice:
    """``choice`` with some fields replaced (reasons merged)."""
    reasons = {**choice.reasons, **changes.pop("reasons", {})}
    seconds = {**choice.seconds, **changes.pop("seconds", {})}
    return replace(choice, reasons=reasons, seconds=seconds, **changes)
