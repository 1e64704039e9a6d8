"""Fine-tuning of a compressed network with the training recipe, until the validation loss
stops falling (thesis § 4.5 stages; issue 23).

Compression changes a trained net (decimated fc6, pruned or hashed weights, removed filters);
fine-tuning with the training loop's own pieces — the profile's augmentation, random crops,
loss and optimiser — recovers what it costs. The recipe is the profile's last stage (``crf``
for a net with a CRF: unbalanced where the profile says so), at its learning rate unless
given, with the poly/step schedule over the step budget. The training loop's data and
optimiser levers apply (``edgeseg.train.levers``): ``train.data_cache`` (decoded frames kept;
an export's variants and rounds share one store, ``frame_cache``), ``train.augment_crop_only``
(the augmentation lands straight in the crop) and ``train.fused_optimizer``. The compute
levers are the ``compress`` section's ``channels_last`` and ``bf16`` (``auto``: timed
on copies of the variant's net by the training loop's probe, ``choose_compute_levers``), not
the checkpoint's ``train`` ones (the training machine's), and off in quantisation-aware
fine-tuning (``compute_levers=False``): it emulates INT8 rounding in float32, which a bf16 FCN
would round again. Validation runs in FP32 whatever the levers. ``torch.compile`` is not used:
compression changes the net between calls. With a ``TeacherCache`` the loss is
label loss + per-pixel distillation from the FP32 parent (``profile.compress``:
``distill_weight``, ``distill_temperature``; ``edgeseg.compress.distill``).

Stopping: every ``compress.validate_every`` steps the label loss on the validation frames is
measured (the curve goes in the manifest); from ``stop_from_step`` on, ``compress.patience``
validations without a relative fall of ``compress.min_improvement`` end the run, and the
weights of the best validation are restored. ``steps`` is the budget, never exceeded.

Resume: with ``state_path`` the whole state (weights, optimiser, schedule, curve, best
weights, the caller's ``Resumable`` such as pruning masks) is written atomically at every
validation and when the run is interrupted (Ctrl-C included); a later call with the same
fingerprint continues from it and reaches the weights an uninterrupted run reaches (samples
and dropout masks are functions of the stream position). A finished run leaves its final
state, so re-running a multi-variant export skips the variants already done.

``after_step(step)`` runs after every optimiser step: pruning re-applies its masks there
(pruned weights stay zero) and raises the sparsity on its schedule.
"""

from __future__ import annotations

import contextlib
import copy
import io
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from edgeseg.atomic import atomic_write_bytes
from edgeseg.compress.distill import TeacherCache, combined_loss, student_scores
from edgeseg.config.schema import Profile
from edgeseg.config.train import STAGE_ORDER
from edgeseg.errors import InputError

AfterStep = Callable[[int], None]
STATE_FORMAT = 2  # 2: samples of ``augment_crop_only`` streams; 1 is not resumed
STOP_BUDGET = "step budget reached"
STOP_PLATEAU = "validation loss stopped falling"
_OFF_REASON = ("off: quantisation-aware fine-tuning emulates INT8 rounding in float32 (a bf16 FCN "
               "would round it again)")
_OLD_STATE = "off: resumed from a state saved before the compute levers (it ran without them)"


class Resumable(Protocol):
    """Caller state that must survive an interruption with the net (e.g. pruning masks)."""

    def state(self) -> dict[str, Any]: ...

    def load_state(self, state: dict[str, Any]) -> None: ...


@dataclass
class FinetuneResult:
    """What a fine-tuning run did: per-step training loss, the validation curve
    ([{step, train_loss, val_loss}]), steps run, the restored best step, why it stopped,
    the step it resumed from (0 = fresh) and the teacher's cache counts."""

    losses: list[float] = field(default_factory=list)
    curve: list[dict[str, float]] = field(default_factory=list)
    steps_run: int = 0
    best_step: int | None = None
    best_val_loss: float | None = None
    stop_reason: str = STOP_BUDGET
    resumed_from: int = 0
    distillation: dict[str, Any] | None = None
    levers: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The manifest's ``finetune`` entry (the per-step losses are summarised by the curve)."""
        return {"steps_run": self.steps_run, "best_step": self.best_step,
                "best_val_loss": self.best_val_loss, "stop_reason": self.stop_reason,
                "resumed_from": self.resumed_from, "curve": self.curve,
                "first_loss": self.losses[0] if self.losses else None,
                "last_loss": self.losses[-1] if self.losses else None,
                "distillation": self.distillation, "levers": self.levers}


def validation_loss(net: torch.nn.Module, frames: list[Any], ignore_index: int) -> float:
    """Unweighted log-loss of ``net`` (eval mode, CRF included) over the labelled pixels of
    ``NetFrame``s (rgb (3, H, W), depth (D, H, W) or None, labels (H, W)); leaves ``net`` in
    the mode it was in."""
    import torch.nn.functional as F

    was_training = net.training
    net.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for frame in frames:
            rgb = torch.from_numpy(frame.rgb)[None]
            depth = torch.from_numpy(frame.depth)[None] if (frame.depth is not None and
                                                            net.depth_channels) else None
            labels = torch.from_numpy(frame.labels.astype(np.int64))[None]
            log_probs = F.log_softmax(net(rgb, depth), dim=1)
            total += float(F.nll_loss(log_probs, labels, ignore_index=ignore_index, reduction="sum"))
            count += int((labels != ignore_index).sum())
    net.train(was_training)
    return total / max(count, 1)


def finetune(net: torch.nn.Module, profile: Profile, data_dir: str | Path, *, steps: int,
             learning_rate: float | None = None, after_step: AfterStep | None = None,
             progress: bool = False, seed: int = 0, teacher: TeacherCache | None = None,
             val_frames: list[Any] | None = None, stop_from_step: int = 0,
             first_step: int = 0, state_path: str | Path | None = None,
             resumable: Resumable | None = None, fingerprint: str = "",
             desc: str = "fine-tune", frame_cache: dict[int, Any] | None = None,
             compute_levers: bool = True) -> FinetuneResult:
    """Train ``net`` (a ``SegmentationNet``, modified in place) for at most ``steps`` optimiser
    steps on the train split of ``data_dir``; leaves it in eval mode with the best validated
    weights (the last ones without ``val_frames``).

    teacher: distil from the parent (None: label loss only). val_frames: ``NetFrame``s of the
    validation split (None: no validation, run the whole budget). first_step: the stream step
    the run starts reading at (iterative rounds read on where the last round stopped, so
    the teacher's cached positions stay shared). after_step(step): after each step, 1-based.
    frame_cache: where the decoded training frames are kept when ``train.data_cache`` is on,
    shared by the calls that pass the same dict (an export's variants: each frame decoded
    once per export); None: a store of this call's own. compute_levers: False keeps the FCN
    in float32 and contiguous (quantisation-aware fine-tuning); True applies the profile's
    ``compress.channels_last`` / ``compress.bf16`` (``auto`` measured). The net leaves in
    float32, contiguous.
    """
    from edgeseg.data.reader import DatasetReader
    from edgeseg.data.torch_dataset import SegmentationDataset
    from edgeseg.train.levers import (
        autocast_fcn,
        choose_fused_optimizer,
        data_cache_choice,
        frame_bytes,
        to_device,
    )
    from edgeseg.train.loss import segmentation_loss
    from edgeseg.train.optim import build_optimizer, build_scheduler, uses_fused_kernel
    from edgeseg.train.samples import PositionSampler, SampleStream, dropout_seed

    if steps < 1:
        raise InputError(f"--finetune-steps: expected at least 1, got {steps}")
    cfg, kd = profile.train, profile.compress
    stage = "crf" if getattr(net, "crf", None) is not None else cfg.stages[-1]
    stage_cfg = cfg.stage(stage)
    if learning_rate is not None:
        stage_cfg = replace(stage_cfg, learning_rate=learning_rate)
    stage_cfg = replace(stage_cfg, iterations=steps)
    reader = DatasetReader(data_dir, split=cfg.train_split, validate=False)
    if len(reader) == 0:
        raise InputError(f"--data {data_dir}: expected frames in split {cfg.train_split!r}, got none")
    profile.classes.require(reader.info.class_names, reader.info.root)
    balance = profile.balance if stage_cfg.balance else replace(profile.balance, method="none")
    frames = SegmentationDataset(reader, profile, augment=cfg.augment,
                                 balance_labels=stage_cfg.balance, seed=seed)
    class_pixels = reader.class_pixels() if balance.method == "median_frequency" else None
    size = frame_bytes(frames.load_frame(0)) if cfg.data_cache == "auto" else 0
    cache, cache_reason = data_cache_choice(cfg, len(frames), size)
    if cache:  # the frames are a function of the split and the profile's ground settings only
        frames.share_cache(frame_cache if frame_cache is not None else {})
    # A stage index past the training stages: fine-tuning draws samples the training did not.
    stage_index = len(STAGE_ORDER) + 1
    stream = SampleStream(frames, seed=seed, stage_index=stage_index, crop_size=cfg.crop_size,
                          ignore_index=profile.classes.ignore_index,
                          augment_crop_only=cfg.augment_crop_only)
    fused, fused_reason, _ = choose_fused_optimizer(
        cfg, net, lambda copied, fused: build_optimizer(copied, train=cfg, stage=stage_cfg,
                                                        fused=fused))
    optimizer = build_optimizer(net, train=cfg, stage=stage_cfg, fused=fused)
    scheduler = build_scheduler(optimizer, train=cfg, iterations=steps)
    # A saved state is resumed only by a run of the same options on a net of the same shapes.
    key = (f"v{STATE_FORMAT} {fingerprint} steps={steps} lr={stage_cfg.learning_rate} seed={seed} "
           f"first={first_step} kd={teacher is not None}:{kd.distill_weight}:{kd.distill_temperature} "
           f"val={len(val_frames or [])} stop_from={stop_from_step} "
           f"shapes={[tuple(p.shape) for p in net.parameters()]}")
    run = _RunState()
    result = FinetuneResult(distillation=None if teacher is None else {
        "weight": kd.distill_weight, "temperature": kd.distill_temperature},
        levers={"data_cache": cache_reason, "fused_optimizer": fused_reason,
                "augment_crop_only": f"profile: {str(cfg.augment_crop_only).lower()}"})
    state_file = None if state_path is None else Path(state_path)
    if state_file is not None and state_file.is_file():
        saved = torch.load(state_file, map_location="cpu", weights_only=True)
        if saved.get("fingerprint") == key:
            net.load_state_dict(saved["net"])
            optimizer.load_state_dict(saved["optimizer"])
            scheduler.load_state_dict(saved["scheduler"])
            run.load(saved)
            if resumable is not None:
                resumable.load_state(saved["resumable"])
            result.resumed_from = run.step
            if uses_fused_kernel(optimizer) != fused:  # the saved kernel steps on
                result.levers["fused_optimizer"] = "resumed: the kernel of the saved optimiser state"
    result.losses, result.curve = run.losses, run.curve

    def label_loss(scores: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        return segmentation_loss(scores, labels, balance=balance,
                                 ignore_index=profile.classes.ignore_index,
                                 dataset_class_pixels=class_pixels)

    if run.compute is None:  # fresh, or a state saved before the compute levers (they were off)
        compute_cfg = replace(cfg, channels_last=kd.channels_last, bf16=kd.bf16, compile=False)
        run.compute = (_choose_compute(net, compute_cfg, stream,
                                       first_step + run.step, label_loss, steps - run.step)
                       if compute_levers and result.resumed_from == 0 else
                       _levers_off(_OFF_REASON if not compute_levers else _OLD_STATE))
    channels_last, bf16 = bool(run.compute["channels_last"]), bool(run.compute["bf16"])
    result.levers.update(run.compute["reasons"])
    if channels_last:
        net.to(memory_format=torch.channels_last)

    def save() -> None:
        if state_file is not None:
            buffer = io.BytesIO()
            torch.save({"fingerprint": key, "net": net.state_dict(),
                        "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                        "resumable": {} if resumable is None else resumable.state(), **run.dump()},
                       buffer)
            atomic_write_bytes(state_file, buffer.getvalue())

    sampler = PositionSampler(start_step=first_step + run.step, end_step=first_step + steps,
                              batch_size=cfg.batch_size, accumulate_steps=cfg.accumulate_steps)
    loader = torch.utils.data.DataLoader(stream, batch_size=cfg.batch_size, sampler=sampler,
                                         num_workers=0)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, initial=run.step, desc=desc, unit="step", dynamic_ncols=True)
    net.train()
    batches = iter(loader)
    try:
        with _deferred_interrupt() as interrupted:
            while not run.done and run.step < steps:
                step = run.step + 1
                optimizer.zero_grad(set_to_none=True)
                step_losses = []
                for _ in range(cfg.accumulate_steps):
                    batch = next(batches)
                    torch.manual_seed(dropout_seed(seed, stage_index, int(batch["position"][0])))
                    depth = batch["depth"] if net.depth_channels else None
                    rgb_in, depth_in, _ = to_device(batch, torch.device("cpu"), channels_last)
                    with autocast_fcn(net, bf16):
                        fcn_scores, scores = student_scores(
                            net, rgb_in, depth_in if net.depth_channels else None)
                    label = label_loss(scores, batch["labels"])
                    soft = None if teacher is None else teacher.scores(batch["position"].tolist(),
                                                                       batch["rgb"], depth)
                    loss = combined_loss(label, fcn_scores, soft, weight=kd.distill_weight,
                                         temperature=kd.distill_temperature)
                    (loss / cfg.accumulate_steps).backward()
                    step_losses.append(float(loss.detach()))
                optimizer.step()
                scheduler.step()
                loss_value = float(np.mean(step_losses))
                if not np.isfinite(loss_value):
                    raise InputError(f"fine-tuning: expected a finite loss, got {loss_value} at step "
                                     f"{step} (lower --finetune-lr)")
                if after_step is not None:
                    with torch.no_grad():
                        after_step(step)
                run.losses.append(loss_value)
                run.step = step
                if val_frames and (step % kd.validate_every == 0 or step == steps):
                    with autocast_fcn(net, False):
                        value = validation_loss(net, val_frames, profile.classes.ignore_index)
                    since = run.losses[-min(kd.validate_every, len(run.losses)):]
                    run.curve.append({"step": step, "train_loss": float(np.mean(since)), "val_loss": value})
                    if step >= stop_from_step:
                        run.judge(value, step, net, kd.min_improvement, kd.patience)
                if step % kd.validate_every == 0:
                    save()
                if bar is not None:
                    bar.update(1)
                    postfix = {"loss": f"{run.losses[-1]:.4f}"}
                    if run.curve:
                        postfix["val"] = f"{run.curve[-1]['val_loss']:.4f}"
                    bar.set_postfix(postfix)
                if interrupted():
                    save()  # at a step boundary: the next call resumes here
                    raise KeyboardInterrupt
    finally:
        if bar is not None:
            bar.close()
    if run.best_state is not None:
        net.load_state_dict(run.best_state)
    if channels_last:  # the exporters and the next variant get the net as it came
        net.to(memory_format=torch.contiguous_format)
    if not run.done:
        run.done = True
        save()
    net.eval()
    result.steps_run, result.best_step, result.best_val_loss = run.step, run.best_step, run.best_val
    result.stop_reason = STOP_PLATEAU if run.stopped else STOP_BUDGET
    if teacher is not None and result.distillation is not None:
        result.distillation.update(teacher.summary())
    return result


def _levers_off(reason: str) -> dict[str, Any]:
    """Both compute levers off, for ``reason``."""
    return {"channels_last": False, "bf16": False,
            "reasons": {"channels_last": reason, "bf16": reason}}


def _choose_compute(net: torch.nn.Module, cfg: Any, stream: Any, position: int,
                    loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                    remaining_steps: int) -> dict[str, Any]:
    """``channels_last`` / ``bf16`` of a fresh run (``cfg``: the train section with the compress
    section's values of both): the profile's values, ``auto`` timed by the
    training loop's probe on copies of ``net`` with the batch at stream ``position`` (a
    function of the position: reading it early changes no later sample)."""
    from edgeseg.train.levers import choose_compute_levers, make_step_timer
    from edgeseg.train.samples import PositionSampler

    if "auto" not in (cfg.channels_last, cfg.bf16):  # nothing to time: no batch to read
        return {"channels_last": bool(cfg.channels_last), "bf16": bool(cfg.bf16), "reasons": {
            k: f"compress.{k}: {str(getattr(cfg, k)).lower()}" for k in ("channels_last", "bf16")}}
    device = torch.device("cpu")
    sampler = PositionSampler(start_step=position, end_step=position + 1,
                              batch_size=cfg.batch_size, accumulate_steps=1)
    batch = next(iter(torch.utils.data.DataLoader(stream, batch_size=cfg.batch_size,
                                                  sampler=sampler, num_workers=0)))
    choice = choose_compute_levers(cfg, net, make_step_timer(batch, loss, device), device,
                                   remaining_steps=remaining_steps)
    return {"channels_last": choice.channels_last, "bf16": choice.bf16,
            "reasons": {k: choice.reasons[k].replace("profile: ", f"compress.{k}: ")
                        for k in ("channels_last", "bf16")}}


@contextlib.contextmanager
def _deferred_interrupt() -> Iterator[Callable[[], bool]]:
    """Hold Ctrl-C (SIGINT) until the loop asks, so the state is saved between steps, never
    halfway through an optimiser update; yields "was it pressed?". Outside the main thread
    (where handlers cannot be set) Ctrl-C behaves as usual."""
    pressed = [False]
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return

    def hold(signum: int, frame: Any) -> None:
        pressed[0] = True

    previous = signal.signal(signal.SIGINT, hold)
    try:
        yield lambda: pressed[0]
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class _RunState:
    """The resumable progress of one fine-tuning run."""

    step: int = 0
    losses: list[float] = field(default_factory=list)
    curve: list[dict[str, float]] = field(default_factory=list)
    best_val: float | None = None
    best_step: int | None = None
    best_state: dict[str, torch.Tensor] | None = None
    bad: int = 0
    stopped: bool = False
    done: bool = False
    # {"channels_last", "bf16", "reasons"}: chosen once, so a resumed run takes the same path.
    compute: dict[str, Any] | None = None

    def judge(self, value: float, step: int, net: torch.nn.Module, min_improvement: float,
              patience: int) -> None:
        """Keep the best weights; stop after ``patience`` validations without improvement."""
        if self.best_val is None or value < self.best_val * (1.0 - min_improvement):
            self.best_val, self.best_step, self.bad = value, step, 0
            self.best_state = copy.deepcopy(net.state_dict())
        else:
            self.bad += 1
            if self.bad >= patience:
                self.stopped = self.done = True

    def dump(self) -> dict[str, Any]:
        return {"step": self.step, "losses": list(self.losses), "curve": list(self.curve),
                "best_val": self.best_val, "best_step": self.best_step, "best_state": self.best_state,
                "bad": self.bad, "stopped": self.stopped, "done": self.done,
                "compute": self.compute}

    def load(self, saved: dict[str, Any]) -> None:
        for key in ("step", "losses", "curve", "best_val", "best_step", "best_state", "bad",
                    "stopped", "done"):
            setattr(self, key, saved[key])
        self.compute = saved.get("compute")
