"""The training loop: stages of thesis § 4.5, resumable bit-for-bit, single process or DDP.

Run folder layout (``docs/training.md``)::

    RUN/profile.resolved.yaml   the run's profile (the preprocessing spec included)
    RUN/run.json                stages, --init, data folder, world size
    RUN/<stage>/last.pt         the stage's checkpoint (``complete`` in its extra when done)
    RUN/<stage>/train_log.csv, val_log.csv, curves.png
    RUN/model.pt                the last stage's weights and profile, no optimiser (for eval
                                and export)

One optimiser step = ``batch_size x accumulate_steps`` crops, gradients accumulated (thesis
§ 4.3). Samples and dropout masks are functions of the stream position
(``edgeseg.train.samples``), so an interrupted-and-resumed run and a DDP run with the same
global batch end with the weights of an uninterrupted single-process run (up to float
summation order across processes).
"""

from __future__ import annotations

import copy
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from edgeseg.atomic import atomic_write_text
from edgeseg.config.loader import write_resolved_profile
from edgeseg.config.schema import Profile
from edgeseg.config.train import STAGE_ORDER
from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.errors import InputError
from edgeseg.model import build_model_from_profile
from edgeseg.model.weights import load_state_dict_file, load_weights
from edgeseg.train.checkpoint import load_checkpoint, restore_rng_state, save_checkpoint
from edgeseg.train.distributed import DistContext, setup_distributed, teardown_distributed
from edgeseg.train.ema import WeightEMA
from edgeseg.train.levers import (
    LeverChoice,
    autocast_fcn,
    choose_compute_levers,
    choose_fused_optimizer,
    choose_num_workers,
    data_cache_choice,
    frame_bytes,
    make_step_timer,
    resolved,
    to_device,
)
from edgeseg.train.logs import TrainLog, validation_row
from edgeseg.train.loss import segmentation_loss
from edgeseg.train.optim import build_optimizer, build_scheduler, uses_fused_kernel
from edgeseg.train.preflight import TrainingData, check_training_inputs
from edgeseg.train.samples import PositionSampler, SampleStream, StreamSource, dropout_seed
from edgeseg.train.stages import initialize_from, initialize_from_file, stage_profile
from edgeseg.train.validation import frames_validated, validate

RUN_FILE = "run.json"
CHECKPOINT_NAME = "last.pt"
MODEL_NAME = "model.pt"
# Between checkpoints the CSV logs are rewritten at most this often (seconds). A rewrite costs
# time in proportion to the stage's rows (11 ms at 1,800), so one per step grew quadratically:
# minutes over a 10,000-step stage. Validations, checkpoints, stops and the end always write.
LOG_REFRESH_S = 2.0
# A should_stop hook: (stage, step) → True to stop before that step (tests use it to interrupt).
StopHook = Callable[[str, int], bool]


class TrainingInterrupted(KeyboardInterrupt):
    """Raised after Ctrl-C / SIGTERM (or a stop hook) once the checkpoint has been written."""


@dataclass(frozen=True)
class RunSpec:
    """What to train: profile, data folder, run folder, stages, optional initial weights."""

    profile: Profile
    data_dir: Path
    out_dir: Path
    stages: tuple[str, ...]
    init_path: Path | None = None
    class_map: str | None = None  # --init is a model of other classes: its class map (or "voc")
    device: str = "auto"
    progress: bool = True
    # {name: folder} of the profile's data.resampled_sources (``--data MAIN NAME=DIR``).
    resampled_dirs: tuple[tuple[str, Path], ...] = ()


@dataclass
class StageResult:
    """The trained weights of one stage and its last validation scores."""

    stage: str
    state: dict[str, torch.Tensor]
    step: int
    validation: dict[str, Any] | None = field(default=None)


@contextmanager
def stop_on_signals(flag: threading.Event) -> Iterator[None]:
    """SIGINT / SIGTERM set ``flag`` (the loop checkpoints and stops); a second Ctrl-C aborts."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        if flag.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def read_run_spec(run_dir: Path, *, device: str = "auto", progress: bool = True) -> RunSpec:
    """The ``RunSpec`` of an existing run folder (for ``--resume``)."""
    from edgeseg.config.loader import RESOLVED_PROFILE_NAME, load_profile, read_utf8

    path = run_dir / RUN_FILE
    if not path.is_file():
        raise InputError(f"--resume {run_dir}: expected a run folder with {RUN_FILE}, got none")
    try:
        info = json.loads(read_utf8(path, InputError))
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: expected the JSON that edgeseg train writes, got {err}") from None
    if not isinstance(info, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(info).__name__}")
    missing = [key for key in ("stages", "data") if key not in info]
    if missing:
        raise InputError(f"{path}: expected keys stages and data, missing {missing}")
    stages = info["stages"]
    if not (isinstance(stages, list) and stages and all(s in STAGE_ORDER for s in stages)):
        raise InputError(f"{path}: stages: expected a list of stages among {list(STAGE_ORDER)}, got "
                         f"{stages!r}")
    if not isinstance(info["data"], str) or not info["data"]:
        raise InputError(f"{path}: data: expected the dataset folder's path, got {info['data']!r}")
    init = info.get("init")
    if init is not None and not isinstance(init, str):
        raise InputError(f"{path}: init: expected a path or null, got {init!r}")
    profile_path = run_dir / RESOLVED_PROFILE_NAME
    if not profile_path.is_file():
        raise InputError(f"--resume {run_dir}: expected the run's {RESOLVED_PROFILE_NAME}, got none")
    profile = load_profile(profile_path)
    resampled = info.get("resampled_data", {})
    if not (isinstance(resampled, dict) and all(isinstance(v, str) for v in resampled.values())):
        raise InputError(f"{path}: resampled_data: expected {{name: folder}}, got {resampled!r}")
    return RunSpec(profile=profile, data_dir=Path(info["data"]), out_dir=run_dir,
                   stages=tuple(stages), init_path=Path(init) if init else None,
                   class_map=info.get("class_map"), device=device, progress=progress,
                   resampled_dirs=tuple((k, Path(v)) for k, v in resampled.items()))


def train_run(spec: RunSpec, *, should_stop: StopHook | None = None) -> Path:
    """Train ``spec.stages`` in order (continuing whatever the run folder holds); returns the
    path of ``RUN/model.pt``. Raises ``TrainingInterrupted`` after checkpointing on a stop."""
    ctx = setup_distributed(spec.device)
    try:
        flag = threading.Event()
        with stop_on_signals(flag):
            return _train_run(spec, ctx, flag, should_stop)
    finally:
        teardown_distributed()


def _train_run(spec: RunSpec, ctx: DistContext, flag: threading.Event,
               should_stop: StopHook | None) -> Path:
    data = check_training_inputs(spec.profile, spec.data_dir, stages=spec.stages,
                                 world_size=ctx.world_size, resampled_dirs=dict(spec.resampled_dirs))
    out = spec.out_dir
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        write_resolved_profile(spec.profile, out)
        atomic_write_text(out / RUN_FILE, json.dumps({
            "stages": list(spec.stages), "init": str(spec.init_path) if spec.init_path else None,
            "class_map": spec.class_map,
            "data": str(Path(spec.data_dir).resolve()), "world_size": ctx.world_size,
            "resampled_data": {k: str(Path(v).resolve()) for k, v in spec.resampled_dirs}},
            indent=2))
    ctx.barrier()
    init_state = load_state_dict_file(spec.init_path) if spec.init_path else None
    previous: StageResult | None = None
    for stage in spec.stages:
        checkpoint = out / stage / CHECKPOINT_NAME
        if checkpoint.is_file():
            payload = load_checkpoint(checkpoint)
            if payload["extra"].get("complete"):
                state = payload.get("ema") or payload["model"]  # a stage's model is its average
                previous = StageResult(stage, state, payload["step"])
                continue
        previous = train_stage(spec, ctx, data, stage=stage, previous=previous,
                               init_state=init_state if previous is None else None,
                               flag=flag, should_stop=should_stop)
    assert previous is not None
    model_path = out / MODEL_NAME
    if ctx.is_main:
        final = stage_profile(spec.profile, previous.stage)
        save_checkpoint(model_path, profile=final, model=previous.state, step=previous.step,
                        extra={"stage": previous.stage, "stages": list(spec.stages),
                               "validation": previous.validation})
    ctx.barrier()
    return model_path


def train_stage(spec: RunSpec, ctx: DistContext, data: TrainingData, *, stage: str,
                previous: StageResult | None, init_state: dict[str, torch.Tensor] | None,
                flag: threading.Event, should_stop: StopHook | None) -> StageResult:
    """Train one stage to its iteration count (resuming ``RUN/<stage>/last.pt`` if present)."""
    run = StageRun(spec, ctx, data, stage=stage, previous=previous, init_state=init_state)
    batches = run.batches()
    run.announce()
    with run.progress_bar() as bar:
        while run.step < run.iterations:
            losses = run.accumulate(batches, lambda: flag.is_set() or (
                should_stop is not None and should_stop(stage, run.step)))
            if losses is None:
                run.save_interrupted()
                raise TrainingInterrupted
            run.optimizer_step(losses, bar)
            run.validate_and_save(bar)
    return run.result()


class StageRun:
    """One stage's training state: the net (resumed or initialised), its optimiser, scheduler,
    log and data, and the three things a step does (accumulate, step, validate and save)."""

    def __init__(self, spec: RunSpec, ctx: DistContext, data: TrainingData, *, stage: str,
                 previous: StageResult | None,
                 init_state: dict[str, torch.Tensor] | None) -> None:
        self.spec, self.ctx, self.stage = spec, ctx, stage
        self.profile = stage_profile(spec.profile, stage)
        self.cfg = self.profile.train
        self.stage_cfg = self.cfg.stage(stage)
        self.iterations = self.stage_cfg.iterations
        self.stage_index = STAGE_ORDER.index(stage)
        self.folder = spec.out_dir / stage
        self.checkpoint_path = self.folder / CHECKPOINT_NAME
        self.names = tuple(self.profile.classes.names)
        resume = load_checkpoint(self.checkpoint_path) if self.checkpoint_path.is_file() else None
        self.net, self.how = self._build_net(resume, previous, init_state)
        self.optimizer = build_optimizer(self.net, train=self.cfg, stage=self.stage_cfg)
        self.scheduler = build_scheduler(self.optimizer, train=self.cfg, iterations=self.iterations)
        self.step, self.seconds_before = 0, 0.0
        self.log = TrainLog(self.names)
        self.log_written = -math.inf  # perf_counter of the last CSV rewrite: the first step writes
        self.ema: WeightEMA | None = None
        if resume is not None:
            self._restore(resume)
        elif self.cfg.ema_decay > 0:
            self.ema = WeightEMA(self.net, self.cfg.ema_decay)
        self.last_validation: dict[str, Any] | None = (self.log.val_rows[-1] if self.log.val_rows
                                                       else None)
        self._data(data, resume)
        self.model = self._wrap(self.net)
        self.started = time.perf_counter()

    # --- setup -------------------------------------------------------------------------------
    def _build_net(self, resume: dict[str, Any] | None, previous: StageResult | None,
                   init_state: dict[str, torch.Tensor] | None) -> tuple[Any, str]:
        cfg, stage = self.cfg, self.stage
        net = build_model_from_profile(self.profile, seed=cfg.seed + self.stage_index)
        how = "initialised per model.init"
        if resume is not None:
            load_weights(net, resume["model"], what=f"{self.checkpoint_path}")
            how = resume["extra"].get("init", how)
        elif previous is not None:
            how = initialize_from(net, previous.state, stage=stage,
                                  height_init_std=cfg.height_init_std, seed=cfg.seed,
                                  what=f"stage {previous.stage} → {stage}")
        elif init_state is not None:
            how = initialize_from_file(net, init_state, str(self.spec.init_path), stage=stage,
                                       height_init_std=cfg.height_init_std, seed=cfg.seed,
                                       class_map=self.spec.class_map, class_names=self.names)
        net.to(self.ctx.device).train()
        return net, how

    def _wrap(self, net: Any) -> torch.nn.Module:
        if not self.ctx.distributed:
            return net
        from torch.nn.parallel import DistributedDataParallel

        return DistributedDataParallel(
            net, device_ids=[self.ctx.local_rank] if self.ctx.device.type == "cuda" else None)

    def _restore(self, resume: dict[str, Any]) -> None:
        if self.cfg.ema_decay > 0:
            self.ema = WeightEMA(self.net, self.cfg.ema_decay, state=resume.get("ema"),
                                 updates=int(resume["extra"].get("ema_updates", 0)))
        self.optimizer.load_state_dict(resume["optimizer"])
        self.scheduler.load_state_dict(resume["scheduler"])
        self.step = int(resume["step"])
        self.seconds_before = float(resume["extra"].get("seconds", 0.0))
        rows = resume["extra"].get("log", {})
        self.log = TrainLog(self.names, rows.get("train"), rows.get("val"))
        restore_rng_state(resume["rng"])

    def _data(self, data: TrainingData, resume: dict[str, Any] | None) -> None:
        profile, cfg, stage_cfg = self.profile, self.cfg, self.stage_cfg
        # A stage with ``balance: false`` sees the natural class frequencies (loss and labels).
        self.balance = (profile.balance if stage_cfg.balance
                        else replace(profile.balance, method="none"))
        self.frames = SegmentationDataset(data.train, profile, augment=cfg.augment,
                                          balance_labels=stage_cfg.balance, seed=cfg.seed)
        self.val_frames = (None if data.val is None
                           else SegmentationDataset(data.val, profile, seed=cfg.seed))
        self.class_pixels = (data.train.class_pixels()
                             if self.balance.method == "median_frequency" else None)
        sources = [StreamSource(r.name, r.fraction, SegmentationDataset(
            r.reader, profile, augment=cfg.augment, balance_labels=stage_cfg.balance,
            seed=cfg.seed + i + 1, target_focal_px=r.target_focal_px))
            for i, r in enumerate(data.resampled)]
        self.stream = SampleStream(self.frames, seed=cfg.seed, stage_index=self.stage_index,
                                   crop_size=cfg.crop_size, ignore_index=profile.classes.ignore_index,
                                   crop_schedule=cfg.crop_schedule, iterations=self.iterations,
                                   positions_per_step=cfg.batch_size * cfg.accumulate_steps,
                                   sources=sources, augment_crop_only=cfg.augment_crop_only)
        self.micro_steps = cfg.accumulate_steps // self.ctx.world_size
        self.loss_scale = self.ctx.world_size / cfg.accumulate_steps
        saved = resume["extra"].get("levers") if resume is not None else None
        # A resumed stage keeps the levers it started with: the same arithmetic, bit for bit.
        resumed = LeverChoice.from_state(saved) if saved else None
        # One frame cache for the run, so a later stage does not decode the PNGs again; shared
        # before the probe (whose reads then count) and dropped if the lever turns out off.
        # The validation frames are cached too: every validation reads the same ones.
        named = [("train", self.frames)] + [(f"source {source.name}", source.frames)
                                            for source in self.stream.sources]
        if self.val_frames is not None:
            named.append(("val", self.val_frames))
        caches = {f"{name}|{self.profile.ground}|{frames.target_focal_px}": frames
                  for name, frames in named}
        maybe = resumed.data_cache if resumed is not None else self.cfg.data_cache is not False
        for key, frames in caches.items():
            frames.share_cache(data.frame_caches.setdefault(key, {}) if maybe else None)
        self.levers = resumed if resumed is not None else self._choose_levers()
        self._optimizer_kernel(resume)
        if maybe and not self.levers.data_cache:
            for key, frames in caches.items():
                frames.share_cache(None)
                data.frame_caches.pop(key, None)
        self.net.fcn_autocast = torch.bfloat16 if self.levers.bf16 else None
        if self.levers.channels_last:
            self.net.to(memory_format=torch.channels_last)
        if self.levers.compile:
            self.net.fcn.compile()
        self.loader = self._loader(self.step, self.iterations, self.levers.num_workers)

    def _loader(self, start_step: int, end_step: int, workers: int) -> torch.utils.data.DataLoader:
        cfg = self.cfg
        sampler = PositionSampler(start_step=start_step, end_step=end_step,
                                  batch_size=cfg.batch_size, accumulate_steps=cfg.accumulate_steps,
                                  rank=self.ctx.rank, world_size=self.ctx.world_size)
        return torch.utils.data.DataLoader(self.stream, batch_size=cfg.batch_size, sampler=sampler,
                                           num_workers=workers)

    def _loss(self, scores: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        return segmentation_loss(scores, labels, balance=self.balance,
                                 ignore_index=self.profile.classes.ignore_index,
                                 dataset_class_pixels=self.class_pixels)

    def _choose_levers(self) -> LeverChoice:
        """Resolve the profile's levers, measuring the ``auto`` ones (edgeseg.train.levers)."""
        cfg, device = self.cfg, self.ctx.device
        size = frame_bytes(self.frames.load_frame(0)) if cfg.data_cache == "auto" else 0
        # The validation frames a validation reads are cached too.
        val = 0 if self.val_frames is None else frames_validated(len(self.val_frames),
                                                                 cfg.val_max_frames)
        cache, cache_reason = data_cache_choice(cfg, len(self.frames) + val, size)
        # The probe times the stage's next step (its crop size), or its last when it is done.
        step = min(self.step, self.iterations - 1)
        batch = next(iter(self._loader(step, step + 1, 0)))
        timer = make_step_timer(batch, self._loss, device)
        choice = choose_compute_levers(cfg, self.net, timer, device,
                                       remaining_steps=self.iterations - self.step)

        def run_steps(workers: int) -> float:
            # A copy: the probe's passes must not move the net's BatchNorm statistics.
            net = copy.deepcopy(self.net)
            if choice.channels_last:
                net = net.to(memory_format=torch.channels_last)
            start = time.perf_counter()
            for _ in self._loader(step, step + 4, workers):  # read a batch, then compute, as the
                timer(net, choice.channels_last, choice.bf16)  # loop does
            return time.perf_counter() - start

        workers, reason, seconds = choose_num_workers(cfg, run_steps, steps=4 * self.micro_steps)
        fused, fused_reason, fused_seconds = choose_fused_optimizer(
            cfg, self.net, lambda net, fused: build_optimizer(net, train=cfg, stage=self.stage_cfg,
                                                              fused=fused))
        return resolved(choice, num_workers=workers, data_cache=cache, fused_optimizer=fused,
                        reasons={"num_workers": reason, "data_cache": cache_reason,
                                 "fused_optimizer": fused_reason},
                        seconds={**seconds, **fused_seconds})

    def _optimizer_kernel(self, resume: dict[str, Any] | None) -> None:
        """Give the optimiser the kernel the levers chose (``fused_optimizer``)."""
        if resume is None:
            if self.levers.fused_optimizer:  # a fresh stage: no state to carry over yet
                self.optimizer = build_optimizer(self.net, train=self.cfg, stage=self.stage_cfg,
                                                 fused=True)
                self.scheduler = build_scheduler(self.optimizer, train=self.cfg,
                                                 iterations=self.iterations)
            return
        # Torch restores each group's ``fused`` with the saved state, so a resumed stage steps
        # with the kernel it was saved with; the record follows it (a checkpoint older than
        # the lever has none, and its probe may have chosen otherwise).
        fused = uses_fused_kernel(self.optimizer)
        if fused != self.levers.fused_optimizer:
            self.levers = resolved(self.levers, fused_optimizer=fused, reasons={
                "fused_optimizer": "resumed: the kernel of the checkpoint's optimiser state"})

    def batches(self) -> Iterator[dict[str, Any]]:
        """The stage's remaining batches, in stream order."""
        return iter(self.loader)

    def announce(self) -> None:
        """Create the stage folder and print what is about to train."""
        if not self.ctx.is_main:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        cfg, net = self.cfg, self.net
        print(f"train: stage {self.stage}: {type(net.fcn).__name__}"
              f"{' + CRF' if net.crf is not None else ''}, {self.how}; steps {self.step}/"
              f"{self.iterations}, {cfg.batch_size}x{cfg.accumulate_steps} crops per step, "
              f"{self.ctx.world_size} process(es) on {self.ctx.device}", flush=True)
        print(f"train: {self.levers.summary()}", flush=True)

    @contextmanager
    def progress_bar(self) -> Iterator[Any]:
        """A tqdm bar over the stage's steps (silent on other ranks or without progress)."""
        from tqdm import tqdm

        bar = tqdm(total=self.iterations, initial=self.step, desc=f"train {self.stage}",
                   unit="step", disable=not (self.ctx.is_main and self.spec.progress),
                   dynamic_ncols=True)
        try:
            yield bar
        finally:
            bar.close()

    # --- steps -------------------------------------------------------------------------------
    def accumulate(self, batches: Iterator[dict[str, Any]],
                   stop_requested: Callable[[], bool]) -> list[float] | None:
        """Forward and backward ``micro_steps`` batches into the gradients; their losses, or
        None when a stop was requested (on any rank) before a micro-step."""
        ctx, net, cfg = self.ctx, self.net, self.cfg
        self.optimizer.zero_grad(set_to_none=True)
        losses = []
        for micro in range(self.micro_steps):
            if ctx.any_true(stop_requested()):
                self.optimizer.zero_grad(set_to_none=True)  # a partial accumulation is dropped
                return None
            batch = next(batches)
            torch.manual_seed(dropout_seed(cfg.seed, self.stage_index, int(batch["position"][0])))
            rgb, depth, labels = to_device(batch, ctx.device, self.levers.channels_last)
            sync = micro == self.micro_steps - 1 or not ctx.distributed
            with nullcontext() if sync else self.model.no_sync():
                scores = self.model(rgb, depth if net.depth_channels else None)
                loss = self._loss(scores, labels)  # float32 scores: the loss is never bf16
                (loss * self.loss_scale).backward()
            losses.append(float(loss.detach()))
        return losses

    def optimizer_step(self, losses: list[float], bar: Any) -> None:
        """Apply the accumulated gradients; log the step; a non-finite loss stops the run."""
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update(self.net)
        lr = self.optimizer.param_groups[0]["lr"]
        self.scheduler.step()
        self.step += 1
        loss_value = self.ctx.mean(float(np.mean(losses)))
        self.log.train_rows.append({"step": self.step, "lr": lr, "loss": loss_value,
                                    "seconds": round(self._seconds(), 3)})
        bar.update(1)
        bar.set_postfix(loss=f"{loss_value:.4f}", lr=f"{lr:.2e}")
        if not np.isfinite(loss_value):
            self.save(complete=False)
            raise InputError(f"stage {self.stage}: expected a finite loss, got {loss_value} at "
                             f"step {self.step} (lower train.{self.stage}.learning_rate); "
                             "checkpoint kept")

    def validate_and_save(self, bar: Any) -> None:
        """Validate every ``validate_every`` steps and at the end; checkpoint as configured."""
        cfg, ctx = self.cfg, self.ctx
        done = self.step == self.iterations
        validated = bool(cfg.validate_every and self.step % cfg.validate_every == 0) or done
        if validated:
            self._validate()
            if self.last_validation is not None and ctx.is_main:
                v = self.last_validation
                bar.write(f"train: {self.stage} step {self.step}: val mIU {_fmt(v['mIU'])}, "
                          f"mPA {_fmt(v['mPA'])}, trimap mIU {_fmt(v['trimap_mIU'])}")
        if done or (cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0):
            self.save(complete=done, plot=validated)
        elif ctx.is_main and time.perf_counter() - self.log_written >= LOG_REFRESH_S:
            self.log.write(self.folder)
            self.log_written = time.perf_counter()
        ctx.barrier()

    def _validate(self) -> None:
        if self.ctx.is_main and self.val_frames is not None:
            cfg = self.cfg
            # The average is what the stage exports, so it is what validation scores.
            with (self.ema.applied(self.net) if self.ema is not None else nullcontext()), \
                    autocast_fcn(self.net, False):
                scores = validate(self.net, self.val_frames, class_names=self.names,
                                  ignore_index=self.profile.classes.ignore_index,
                                  trimap_widths_px=(cfg.trimap_width_px,),
                                  max_frames=cfg.val_max_frames, device=self.ctx.device)
            self.last_validation = validation_row(self.step, scores, self.names,
                                                  cfg.trimap_width_px)
            self.log.val_rows.append(self.last_validation)
        self.ctx.barrier()

    # --- save --------------------------------------------------------------------------------
    def _seconds(self) -> float:
        return self.seconds_before + time.perf_counter() - self.started

    def save(self, complete: bool, plot: bool = True) -> None:
        """Write ``RUN/<stage>/last.pt`` and the logs (main process only)."""
        if not self.ctx.is_main:
            return
        extra = {"stage": self.stage, "complete": complete, "init": self.how,
                 "seconds": self._seconds(), "log": self.log.state(),
                 "world_size": self.ctx.world_size, "iterations": self.iterations,
                 "levers": self.levers.state()}
        if self.ema is not None:
            extra["ema_updates"] = self.ema.updates
        save_checkpoint(self.checkpoint_path, profile=self.profile, model=self._plain_state(),
                        step=self.step, optimizer=self.optimizer.state_dict(),
                        scheduler=self.scheduler.state_dict(), extra=extra,
                        ema=self.ema.state_dict() if self.ema is not None else None)
        self.log.write(self.folder)
        self.log_written = time.perf_counter()
        if plot:  # matplotlib costs a fraction of a second: at validations and at the end
            self.log.plot(self.folder / "curves.png", f"{self.profile.name}: stage {self.stage}")

    def save_interrupted(self) -> None:
        """Checkpoint after a stop request and say how to continue."""
        self.save(complete=False)
        self.ctx.barrier()
        if self.ctx.is_main:
            print(f"train: stage {self.stage} interrupted at step {self.step}; checkpoint "
                  f"{self.checkpoint_path} (continue with --resume {self.spec.out_dir})",
                  flush=True)

    def _plain_state(self) -> dict[str, torch.Tensor]:
        """The net's weights on the CPU in the default memory format (what export expects)."""
        return {k: v.detach().cpu().contiguous().clone() for k, v in self.net.state_dict().items()}

    def result(self) -> StageResult:
        """The stage's trained weights (its EMA when configured, on the CPU) and last validation."""
        if self.ema is not None:
            state = {k: v.contiguous() for k, v in self.ema.state_dict().items()}
        else:
            state = self._plain_state()
        return StageResult(self.stage, state, self.step, self.last_validation)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"
