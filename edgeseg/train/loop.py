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

import json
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
from edgeseg.train.logs import TrainLog, validation_row
from edgeseg.train.loss import segmentation_loss
from edgeseg.train.optim import build_optimizer, build_scheduler
from edgeseg.train.preflight import TrainingData, check_training_inputs
from edgeseg.train.samples import PositionSampler, SampleStream, dropout_seed
from edgeseg.train.stages import initialize_from, initialize_from_file, stage_profile
from edgeseg.train.validation import validate

RUN_FILE = "run.json"
CHECKPOINT_NAME = "last.pt"
MODEL_NAME = "model.pt"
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
    device: str = "auto"
    progress: bool = True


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
    return RunSpec(profile=profile, data_dir=Path(info["data"]), out_dir=run_dir,
                   stages=tuple(stages), init_path=Path(init) if init else None, device=device,
                   progress=progress)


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
                                 world_size=ctx.world_size)
    out = spec.out_dir
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        write_resolved_profile(spec.profile, out)
        atomic_write_text(out / RUN_FILE, json.dumps({
            "stages": list(spec.stages), "init": str(spec.init_path) if spec.init_path else None,
            "data": str(Path(spec.data_dir).resolve()), "world_size": ctx.world_size}, indent=2))
    ctx.barrier()
    init_state = load_state_dict_file(spec.init_path) if spec.init_path else None
    previous: StageResult | None = None
    for stage in spec.stages:
        checkpoint = out / stage / CHECKPOINT_NAME
        if checkpoint.is_file():
            payload = load_checkpoint(checkpoint)
            if payload["extra"].get("complete"):
                previous = StageResult(stage, payload["model"], payload["step"])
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
    from tqdm import tqdm

    profile = stage_profile(spec.profile, stage)
    cfg = profile.train
    stage_cfg = cfg.stage(stage)
    stage_index = STAGE_ORDER.index(stage)
    folder = spec.out_dir / stage
    checkpoint_path = folder / CHECKPOINT_NAME
    names = tuple(profile.classes.names)

    net = build_model_from_profile(profile, seed=cfg.seed + stage_index)
    resume = load_checkpoint(checkpoint_path) if checkpoint_path.is_file() else None
    how = "initialised per model.init"
    if resume is not None:
        load_weights(net, resume["model"], what=f"{checkpoint_path}")
        how = resume["extra"].get("init", how)
    elif previous is not None:
        how = initialize_from(net, previous.state, stage=stage, height_init_std=cfg.height_init_std,
                              seed=cfg.seed, what=f"stage {previous.stage} → {stage}")
    elif init_state is not None:
        how = initialize_from_file(net, init_state, str(spec.init_path), stage=stage,
                                   height_init_std=cfg.height_init_std, seed=cfg.seed)
    net.to(ctx.device).train()
    model: torch.nn.Module = net
    if ctx.distributed:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(
            net, device_ids=[ctx.local_rank] if ctx.device.type == "cuda" else None)
    optimizer = build_optimizer(net, train=cfg, stage=stage_cfg)
    scheduler = build_scheduler(optimizer, train=cfg, iterations=stage_cfg.iterations)
    step, seconds_before = 0, 0.0
    log = TrainLog(names)
    if resume is not None:
        optimizer.load_state_dict(resume["optimizer"])
        scheduler.load_state_dict(resume["scheduler"])
        step = int(resume["step"])
        seconds_before = float(resume["extra"].get("seconds", 0.0))
        rows = resume["extra"].get("log", {})
        log = TrainLog(names, rows.get("train"), rows.get("val"))
        restore_rng_state(resume["rng"])

    # A stage with ``balance: false`` sees the natural class frequencies (loss and labels).
    balance = profile.balance if stage_cfg.balance else replace(profile.balance, method="none")
    frames = SegmentationDataset(data.train, profile, augment=cfg.augment,
                                 balance_labels=stage_cfg.balance, seed=cfg.seed)
    val_frames = None if data.val is None else SegmentationDataset(data.val, profile, seed=cfg.seed)
    class_pixels = data.train.class_pixels() if balance.method == "median_frequency" else None
    stream = SampleStream(frames, seed=cfg.seed, stage_index=stage_index, crop_size=cfg.crop_size,
                          ignore_index=profile.classes.ignore_index)
    sampler = PositionSampler(start_step=step, end_step=stage_cfg.iterations,
                              batch_size=cfg.batch_size, accumulate_steps=cfg.accumulate_steps,
                              rank=ctx.rank, world_size=ctx.world_size)
    loader = torch.utils.data.DataLoader(stream, batch_size=cfg.batch_size, sampler=sampler,
                                         num_workers=cfg.num_workers)
    micro_steps = cfg.accumulate_steps // ctx.world_size
    loss_scale = ctx.world_size / cfg.accumulate_steps
    last_validation: dict[str, Any] | None = log.val_rows[-1] if log.val_rows else None

    def save(complete: bool, plot: bool = True) -> None:
        if not ctx.is_main:
            return
        save_checkpoint(checkpoint_path, profile=profile, model=net.state_dict(), step=step,
                        optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(),
                        extra={"stage": stage, "complete": complete, "init": how,
                               "seconds": seconds_before + time.perf_counter() - started,
                               "log": log.state(), "world_size": ctx.world_size,
                               "iterations": stage_cfg.iterations})
        log.write(folder)
        if plot:  # matplotlib costs a fraction of a second: at validations and at the end
            log.plot(folder / "curves.png", f"{profile.name}: stage {stage}")

    def run_validation() -> None:
        nonlocal last_validation
        if ctx.is_main and val_frames is not None:
            scores = validate(net, val_frames, class_names=names,
                              ignore_index=profile.classes.ignore_index,
                              trimap_widths_px=(cfg.trimap_width_px,),
                              max_frames=cfg.val_max_frames, device=ctx.device)
            last_validation = validation_row(step, scores, names, cfg.trimap_width_px)
            log.val_rows.append(last_validation)
        ctx.barrier()

    started = time.perf_counter()
    if ctx.is_main:
        folder.mkdir(parents=True, exist_ok=True)
        print(f"train: stage {stage}: {type(net.fcn).__name__}"
              f"{' + CRF' if net.crf is not None else ''}, {how}; steps {step}/"
              f"{stage_cfg.iterations}, {cfg.batch_size}x{cfg.accumulate_steps} crops per step, "
              f"{ctx.world_size} process(es) on {ctx.device}", flush=True)
    bar = tqdm(total=stage_cfg.iterations, initial=step, desc=f"train {stage}", unit="step",
               disable=not (ctx.is_main and spec.progress), dynamic_ncols=True)
    batches = iter(loader)
    try:
        while step < stage_cfg.iterations:
            optimizer.zero_grad(set_to_none=True)
            losses = []
            stop = False
            for micro in range(micro_steps):
                requested = flag.is_set() or (should_stop is not None and should_stop(stage, step))
                if ctx.any_true(requested):
                    stop = True
                    break
                batch = next(batches)
                torch.manual_seed(dropout_seed(cfg.seed, stage_index, int(batch["position"][0])))
                rgb = batch["rgb"].to(ctx.device)
                depth = batch["depth"].to(ctx.device) if net.depth_channels else None
                labels = batch["labels"].to(ctx.device)
                sync = micro == micro_steps - 1 or not ctx.distributed
                with nullcontext() if sync else model.no_sync():
                    scores = model(rgb, depth)
                    loss = segmentation_loss(scores, labels, balance=balance,
                                             ignore_index=profile.classes.ignore_index,
                                             dataset_class_pixels=class_pixels)
                    (loss * loss_scale).backward()
                losses.append(float(loss.detach()))
            if stop:
                optimizer.zero_grad(set_to_none=True)  # a partial accumulation is dropped
                save(complete=False)
                ctx.barrier()
                if ctx.is_main:
                    print(f"train: stage {stage} interrupted at step {step}; checkpoint "
                          f"{checkpoint_path} (continue with --resume {spec.out_dir})", flush=True)
                raise TrainingInterrupted
            optimizer.step()
            lr = optimizer.param_groups[0]["lr"]
            scheduler.step()
            step += 1
            loss_value = ctx.mean(float(np.mean(losses)))
            log.train_rows.append({"step": step, "lr": lr, "loss": loss_value,
                                   "seconds": round(seconds_before + time.perf_counter() - started, 3)})
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}", lr=f"{lr:.2e}")
            if not np.isfinite(loss_value):
                save(complete=False)
                raise InputError(f"stage {stage}: expected a finite loss, got {loss_value} at step "
                                 f"{step} (lower train.{stage}.learning_rate); checkpoint kept")
            done = step == stage_cfg.iterations
            validated = bool(cfg.validate_every and step % cfg.validate_every == 0) or done
            if validated:
                run_validation()
                if last_validation is not None and ctx.is_main:
                    bar.write(f"train: {stage} step {step}: val mIU "
                              f"{_fmt(last_validation['mIU'])}, mPA {_fmt(last_validation['mPA'])}, "
                              f"trimap mIU {_fmt(last_validation['trimap_mIU'])}")
            if done or (cfg.checkpoint_every and step % cfg.checkpoint_every == 0):
                save(complete=done, plot=validated)
            elif ctx.is_main:
                log.write(folder)
            ctx.barrier()
    finally:
        bar.close()
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    return StageResult(stage, state, step, last_validation)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"
