"""``edgeseg bench train-step``: seconds per training step with each speed lever on and off.

Every variant (all levers off, each lever alone, the ``auto`` choice, everything on) trains
its own copy of one stage's network on the same data. The variants run in interleaved rounds
(round r: a block of steps of every variant in turn), so load that drifts over the run hits all
of them alike. A block opens a fresh DataLoader (a worker variant pays no queue filled while
another variant ran), runs ``warmup`` untimed steps, then times ``steps`` steps split into data
wait (blocked on the next batch), forward (net and loss), backward and optimiser. Reported:
medians over all timed steps, crops/s and each variant's factor on crops/s against all-off.

Cached variants read a pre-filled cache (the steady state of every epoch after the first).
"""

from __future__ import annotations

import copy
import os
import statistics
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from edgeseg.config.schema import Profile
from edgeseg.config.train import STAGE_ORDER
from edgeseg.data.reader import DatasetReader
from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.errors import InputError
from edgeseg.model import build_model_from_profile
from edgeseg.reports.report import cpu_flags, environment_info, markdown_table, write_json
from edgeseg.train.levers import (
    LeverChoice,
    autocast_fcn,
    choose_compute_levers,
    choose_fused_optimizer,
    data_cache_choice,
    frame_bytes,
    make_step_timer,
    native_bf16,
    resolved,
    to_device,
)
from edgeseg.train.loss import segmentation_loss
from edgeseg.train.optim import build_optimizer
from edgeseg.train.samples import PositionSampler, SampleStream
from edgeseg.train.stages import stage_profile

PARTS = ("data", "forward", "backward", "optimizer")
FLAGS_OF_INTEREST = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile")


@dataclass(frozen=True)
class Variant:
    """One lever setting of the loop."""

    name: str
    channels_last: bool = False
    bf16: bool = False
    compile: bool = False
    num_workers: int = 0
    data_cache: bool = False
    augment_crop_only: bool = False
    fused_optimizer: bool = False


def lever_variants(with_compile: bool) -> list[Variant]:
    """All levers off first (the reference), each lever alone, then all on."""
    variants = [Variant("all off"), Variant("data_cache", data_cache=True),
                Variant("num_workers=1", num_workers=1),
                Variant("augment_crop_only", augment_crop_only=True),
                Variant("channels_last", channels_last=True), Variant("bf16", bf16=True),
                Variant("fused_optimizer", fused_optimizer=True)]
    if with_compile:
        variants.append(Variant("compile", compile=True))
    variants.append(Variant("all on", channels_last=True, bf16=True, compile=with_compile,
                            num_workers=1, data_cache=True, augment_crop_only=True,
                            fused_optimizer=True))
    return variants


class _VariantRun:
    """A variant's net, optimiser and data, advancing through the sample stream."""

    def __init__(self, variant: Variant, profile: Profile, stream: SampleStream,
                 net: torch.nn.Module, stage: str) -> None:
        cfg = profile.train
        self.variant, self.profile, self.stream, self.cfg = variant, profile, stream, cfg
        self.net = copy.deepcopy(net).train()
        if variant.channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)
        if variant.compile:
            self.net.fcn.compile()
        self.optimizer = build_optimizer(self.net, train=cfg, stage=cfg.stage(stage),
                                         fused=variant.fused_optimizer)
        self.step = 0
        self.times: dict[str, list[float]] = {part: [] for part in PARTS}

    def block(self, warmup: int, steps: int) -> None:
        """``warmup`` untimed then ``steps`` timed optimiser steps from a fresh DataLoader."""
        cfg, v = self.cfg, self.variant
        sampler = PositionSampler(start_step=self.step, end_step=self.step + warmup + steps,
                                  batch_size=cfg.batch_size, accumulate_steps=cfg.accumulate_steps)
        loader = iter(torch.utils.data.DataLoader(self.stream, batch_size=cfg.batch_size,
                                                  sampler=sampler, num_workers=v.num_workers))
        balance = self.profile.balance
        for i in range(warmup + steps):
            part = dict.fromkeys(PARTS, 0.0)
            self.optimizer.zero_grad(set_to_none=True)
            for _ in range(cfg.accumulate_steps):
                t0 = time.perf_counter()
                batch = next(loader)
                t1 = time.perf_counter()
                rgb, depth, labels = to_device(batch, torch.device("cpu"), v.channels_last)
                with autocast_fcn(self.net, v.bf16):
                    scores = self.net(rgb, depth if self.net.depth_channels else None)
                loss = segmentation_loss(scores, labels, balance=balance,
                                         ignore_index=self.profile.classes.ignore_index)
                t2 = time.perf_counter()
                (loss / cfg.accumulate_steps).backward()
                t3 = time.perf_counter()
                part["data"] += t1 - t0
                part["forward"] += t2 - t1
                part["backward"] += t3 - t2
            t4 = time.perf_counter()
            self.optimizer.step()
            part["optimizer"] = time.perf_counter() - t4
            if i >= warmup:
                for name, seconds in part.items():
                    self.times[name].append(seconds)
        del loader  # ends the workers before the next variant's block
        self.step += warmup + steps

    def summary(self, crops_per_step: int) -> dict[str, Any]:
        """Medians of the timed steps: seconds per part, total and crops/s."""
        totals = [sum(parts) for parts in zip(*self.times.values())]
        total = statistics.median(totals)
        return {"name": self.variant.name, "levers": {
                    "channels_last": self.variant.channels_last, "bf16": self.variant.bf16,
                    "compile": self.variant.compile, "num_workers": self.variant.num_workers,
                    "data_cache": self.variant.data_cache,
                    "augment_crop_only": self.variant.augment_crop_only,
                    "fused_optimizer": self.variant.fused_optimizer},
                "steps_timed": len(totals),
                "seconds": {**{p: statistics.median(v) for p, v in self.times.items()},
                            "total": total},
                "crops_per_s": crops_per_step / total}


def bench_train_step(profile: Profile, data_dir: Path, out_dir: Path, *, stage: str = "rgbh",
                     rounds: int = 4, warmup: int = 2, steps: int = 4, with_compile: bool = False,
                     progress: bool = True) -> dict[str, Any]:
    """Measure every lever variant in interleaved rounds; write train_step.json / .md to
    ``out_dir`` and return the report (schema: docs/training.md "Training speed")."""
    if stage not in STAGE_ORDER:
        raise InputError(f"--stage: expected one of {list(STAGE_ORDER)}, got {stage!r}")
    for name, value, low in (("--rounds", rounds, 1), ("--warmup", warmup, 0), ("--steps", steps, 1)):
        if value < low:
            raise InputError(f"{name}: expected at least {low}, got {value}")
    stage_prof = stage_profile(profile, stage)
    cfg = stage_prof.train
    reader = DatasetReader(data_dir, split=cfg.train_split)
    load_start = os.getloadavg()
    # Two datasets share the variants: one decoding every read, one with a filled cache.
    plain = SegmentationDataset(reader, stage_prof, augment=cfg.augment, balance_labels=True,
                                seed=cfg.seed)
    cached = SegmentationDataset(reader, stage_prof, augment=cfg.augment, balance_labels=True,
                                 seed=cfg.seed)
    cached.share_cache({})
    for index in range(len(cached)):
        cached.load_frame(index)
    # Keyed (data_cache, augment_crop_only).
    streams = {(flag, crop_only): SampleStream(
        ds, seed=cfg.seed, stage_index=STAGE_ORDER.index(stage), crop_size=cfg.crop_size,
        ignore_index=stage_prof.classes.ignore_index, augment_crop_only=crop_only)
        for flag, ds in ((False, plain), (True, cached)) for crop_only in (False, True)}
    net = build_model_from_profile(stage_prof, seed=cfg.seed)
    auto = _auto_variant(stage_prof, streams[False, False], net, len(reader), cached, stage)
    variants = lever_variants(with_compile) + [auto[0]]
    runs = [_VariantRun(v, stage_prof, streams[v.data_cache, v.augment_crop_only], net, stage)
            for v in variants]
    from tqdm import tqdm

    with tqdm(total=rounds * len(runs), desc="bench train-step", unit="block",
              disable=not progress) as bar:
        for _ in range(rounds):
            for run in runs:
                run.block(warmup, steps)
                bar.update(1)
    crops = cfg.batch_size * cfg.accumulate_steps
    rows = [run.summary(crops) for run in runs]
    reference = rows[0]["crops_per_s"]
    for row in rows:
        row["factor"] = row["crops_per_s"] / reference
    flags = cpu_flags()
    env = environment_info()
    env.update({"cpu_flags": [f for f in FLAGS_OF_INTEREST if f in flags],
                "torch_threads": torch.get_num_threads(),
                "native_bf16": native_bf16(torch.device("cpu"), flags),
                "load_average_start": [round(x, 2) for x in load_start],
                "load_average_end": [round(x, 2) for x in os.getloadavg()]})
    report = {"command": "bench train-step", "profile": profile.name, "stage": stage,
              "data": str(data_dir), "train_frames": len(reader),
              "batch": {"batch_size": cfg.batch_size, "accumulate_steps": cfg.accumulate_steps,
                        "crop_size": list(cfg.crop_size) if cfg.crop_size else None},
              "rounds": rounds, "warmup_steps": warmup, "timed_steps_per_round": steps,
              "auto": auto[1].state(), "variants": rows, "environment": env}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "train_step.json", report)
    (out_dir / "train_step.md").write_text(train_step_markdown(report), encoding="utf-8")
    return report


def _auto_variant(profile: Profile, stream: SampleStream, net: torch.nn.Module, frames: int,
                  cached: SegmentationDataset, stage: str) -> tuple[Variant, LeverChoice]:
    """What the loop's ``auto`` levers choose here (the worker lever: the loop's own rule is a
    timing of 0 vs 1 worker on the first steps; the bench's num_workers rows show both)."""
    cfg = replace(profile.train, channels_last="auto", bf16="auto", compile=False,
                  fused_optimizer="auto")
    sampler = PositionSampler(start_step=0, end_step=1, batch_size=cfg.batch_size,
                              accumulate_steps=1)
    batch = next(iter(torch.utils.data.DataLoader(stream, batch_size=cfg.batch_size,
                                                  sampler=sampler)))

    def loss(scores: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        return segmentation_loss(scores, labels, balance=profile.balance,
                                 ignore_index=profile.classes.ignore_index)

    choice = choose_compute_levers(cfg, net, make_step_timer(batch, loss, torch.device("cpu")),
                                   torch.device("cpu"), remaining_steps=cfg.stage(stage).iterations)
    size = frame_bytes(cached.load_frame(0))
    cache, cache_reason = data_cache_choice(replace(cfg, data_cache="auto"), frames, size)
    fused, fused_reason, fused_seconds = choose_fused_optimizer(
        cfg, net, lambda copied, on: build_optimizer(copied, train=cfg, stage=cfg.stage(stage),
                                                     fused=on))
    choice = resolved(choice, data_cache=cache, fused_optimizer=fused,
                      reasons={"data_cache": cache_reason, "fused_optimizer": fused_reason},
                      seconds=fused_seconds)
    # augment_crop_only is a recipe key (it changes which samples the net sees), not an auto
    # lever: the auto row takes the profile's.
    return (Variant("auto (channels_last, bf16, data_cache, fused_optimizer)",
                    channels_last=choice.channels_last, bf16=choice.bf16, data_cache=cache,
                    augment_crop_only=profile.train.augment_crop_only, fused_optimizer=fused),
            choice)


def train_step_markdown(report: dict[str, Any]) -> str:
    """The lever table of a ``bench_train_step`` report."""
    env = report["environment"]
    rows = [[r["name"], *(f"{r['seconds'][p]:.3f}" for p in (*PARTS, "total")),
             f"{r['crops_per_s']:.2f}", f"{r['factor']:.2f}x"] for r in report["variants"]]
    batch = report["batch"]
    lines = [f"# Training step levers: profile {report['profile']}, stage {report['stage']}", "",
             f"{report['train_frames']} training frames of `{report['data']}`; "
             f"{batch['batch_size']}x{batch['accumulate_steps']} crops of {batch['crop_size']} "
             f"per step; {report['rounds']} interleaved rounds of {report['warmup_steps']} "
             f"untimed + {report['timed_steps_per_round']} timed steps per variant; medians.", "",
             markdown_table(["variant", "data s", "forward s", "backward s", "optimiser s",
                             "step s", "crops/s", "factor"], rows), "",
             f"auto chose: {', '.join(f'{k}: {v}' for k, v in report['auto']['reasons'].items())}",
             "",
             f"CPU: {env['cpu']} ({env['cpu_count']} cores; flags {', '.join(env['cpu_flags'])}; "
             f"native bf16: {env['native_bf16']}); torch {env.get('torch')} with "
             f"{env['torch_threads']} threads; numpy {env['numpy']}; load average "
             f"{env['load_average_start']} → {env['load_average_end']}.", ""]
    return "\n".join(lines)
