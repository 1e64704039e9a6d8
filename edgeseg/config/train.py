"""The ``train`` profile section: the training recipe of thesis § 4.3 and § 4.5.

SGD with momentum, L2 weight decay 5e-4, one image per batch with gradients accumulated over
10 iterations (thesis § 4.3), and the three stages of thesis § 4.5: ``rgb`` (the FCN on
colour only), ``rgbh`` (its weights transplanted into the RGB-H net, fine-tuned on colour and
height) and ``crf`` (the CRF-RNN added, fine-tuned end to end). Iteration counts are
optimiser steps; one step consumes ``batch_size x accumulate_steps`` crops.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from edgeseg.config.checks import check_range
from edgeseg.errors import ConfigError

# contract: the stage names, in the only order they chain (edgeseg.train.stages relies on it).
STAGE_ORDER = ("rgb", "rgbh", "crf")

# A speed lever of the training loop: on, off, or "auto" (measured at the start of a stage and
# kept only where it is faster on the CPU at hand: edgeseg.train.levers).
Lever = bool | Literal["auto"]


@dataclass(frozen=True)
class StageConfig:
    """One stage: optimiser steps and base learning rate (of a per-pixel mean loss).

    balance: apply the profile's ``balance`` section in this stage (the thesis: every stage).
        False trains on the natural class frequencies: a last stage run that way undoes the
        over-prediction of rare classes that ignore-label subsampling teaches (docs/training.md).
    crop_schedule / warmup_steps: this stage's own ``train.crop_schedule`` / ``train.warmup_steps``
        (None: the section's). The CRF stage learns the CRF's few kernel weights from messages
        that cross the crop: ``[]`` trains it on full crops from its first step.
    """

    iterations: int = 1000
    learning_rate: float = 1e-4
    balance: bool = True
    crop_schedule: tuple[tuple[float, int, int], ...] | None = None
    warmup_steps: int | None = None

    def __post_init__(self) -> None:
        check_range("iterations", self.iterations, 1, 100_000_000)
        check_range("learning_rate", self.learning_rate, 0.0, 10.0)
        if self.warmup_steps is not None:
            check_range("warmup_steps", self.warmup_steps, 0, 100_000_000)


@dataclass(frozen=True)
class TrainConfig:
    """How to train (thesis § 4.3, § 4.5); see docs/training.md.

    stages: what ``edgeseg train --stage all`` runs, a chain out of rgb → rgbh → crf.
    optimizer: "sgd" (the thesis: SGD with ``momentum``, L2 ``weight_decay`` on kernels) or
        "adam" (``momentum`` is β₁, decoupled weight decay as in AdamW): not in the thesis;
        thin nets trained from scratch without ImageNet weights converge far faster with it
        (docs/training.md has the comparison).
    lr_schedule: "poly" (lr · (1 − step/iterations)^lr_power), "step" (× lr_gamma every
        lr_step_every steps), "cosine" (half a cosine from lr to 0 over the stage) or "constant".
    warmup_steps: a linear ramp from 0 to the schedule's rate over the first steps (any schedule;
        with "cosine" it is the one-cycle shape: warm-up, then cosine decay).
    crop_size: (width, height) random training crop in pixels; None = whole frames.
    crop_schedule: progressive crops, ((until_fraction, width, height), ...): steps before
        until_fraction x iterations use that crop (the first matching entry), later steps use
        ``crop_size``. Small crops early make early steps cheap; the net ends at the full crop.
    augment_crop_only: augment the training crop alone: the augmentation's warp lands straight
        in the crop window (its corner uniform over the scaled frame), so colour jitter,
        degradation and the height encoding skip the pixels the crop drops; False augments the
        whole frame, then crops (the arithmetic of runs before this key, bit for bit).
    ema_decay: an exponential moving average of the weights (and BatchNorm statistics) with this
        decay per step, used for validation and written as the stage's model; 0 = off.
    validate_every / checkpoint_every: in optimiser steps; 0 = only at the end of a stage.
    val_max_frames: frames of ``val_split`` used per validation; 0 = all.
    height_init_std: the RGB → RGB-H transplant's initial height weights (thesis § 4.5).
    num_workers: DataLoader processes that prepare samples (0 = in the training process);
        "auto" measures 0 and 1 on the first steps and keeps the faster.
    data_cache: keep each decoded frame (with its ground plane) in memory after its first read,
        so later epochs skip PNG decoding and plane fitting; "auto" = on when the split fits
        in ``data_cache_max_gb`` per process.
    channels_last / bf16 / compile: channels-last memory format; bfloat16 autocast of the FCN
        (FP32 master weights, loss and CRF; "auto" only on CPUs with native bf16, AVX512_BF16
        or AMX, and only if measured faster); ``torch.compile`` of the FCN ("auto": measured,
        with a fallback to eager when compiling fails). edgeseg.train.levers measures them.
    fused_optimizer: the optimiser's fused kernel (one pass over each parameter for the whole
        update, instead of a dozen tensor operations each); "auto": timed against the loop
        implementation on copies of the stage's parameters, kept only where faster. It moves
        the weights by rounding (a few float32 ulps), so runs before this key need it off.
    crf_lr_multiplier: the CRF parameters' learning rate relative to the stage's.
    """

    stages: tuple[str, ...] = STAGE_ORDER
    rgb: StageConfig = field(default_factory=lambda: StageConfig(4000, 1e-4))
    rgbh: StageConfig = field(default_factory=lambda: StageConfig(2000, 1e-4))
    crf: StageConfig = field(default_factory=lambda: StageConfig(1000, 1e-5))
    optimizer: Literal["sgd", "adam"] = "sgd"
    momentum: float = 0.9
    weight_decay: float = 5e-4
    batch_size: int = 1
    accumulate_steps: int = 10
    lr_schedule: Literal["poly", "step", "cosine", "constant"] = "poly"
    warmup_steps: int = 0
    lr_power: float = 0.9
    lr_step_every: int = 1000
    lr_gamma: float = 0.1
    crop_size: tuple[int, int] | None = (768, 432)
    crop_schedule: tuple[tuple[float, int, int], ...] = ()
    ema_decay: float = 0.0
    augment: bool = True
    augment_crop_only: bool = False
    train_split: str = "train"
    val_split: str = "val"
    validate_every: int = 200
    val_max_frames: int = 50
    checkpoint_every: int = 100
    trimap_width_px: float = 20.0
    height_init_std: float = 1e-3
    num_workers: int | Literal["auto"] = 0
    data_cache: Lever = False
    data_cache_max_gb: float = 4.0
    channels_last: Lever = False
    bf16: Lever = False
    compile: Lever = False
    fused_optimizer: Lever = False
    seed: int = 0
    # The CRF-RNN's parameters (kernel weights, compatibility) train with the stage's learning
    # rate times this. They are a handful of O(1) numbers next to a million small kernels: at
    # the net's rate (Adam moves a parameter by about lr per step) 600 steps at 2e-4 move
    # them by < 0.1, so the CRF stays at its Potts initialisation (issue 14).
    crf_lr_multiplier: float = 1.0

    def __post_init__(self) -> None:
        if not self.stages:
            raise ConfigError(f"stages: expected a chain out of {list(STAGE_ORDER)}, got []")
        unknown = [s for s in self.stages if s not in STAGE_ORDER]
        if unknown:
            raise ConfigError(f"stages: expected names from {list(STAGE_ORDER)}, got {unknown}")
        if self.optimizer not in ("sgd", "adam"):
            raise ConfigError(f"optimizer: expected 'sgd' or 'adam', got {self.optimizer!r}")
        check_range("momentum", self.momentum, 0.0, 0.999)
        check_range("weight_decay", self.weight_decay, 0.0, 1.0)
        check_range("batch_size", self.batch_size, 1, 1024)
        check_range("accumulate_steps", self.accumulate_steps, 1, 10_000)
        if self.lr_schedule not in ("poly", "step", "cosine", "constant"):
            raise ConfigError(f"lr_schedule: expected poly, step, cosine or constant, got "
                              f"{self.lr_schedule!r}")
        check_range("warmup_steps", self.warmup_steps, 0, 100_000_000)
        self._check_crop_schedule(self.crop_schedule, "crop_schedule")
        for name in STAGE_ORDER:
            schedule = getattr(self, name).crop_schedule
            if schedule is not None:
                self._check_crop_schedule(schedule, f"{name}.crop_schedule")
        check_range("ema_decay", self.ema_decay, 0.0, 0.99999)
        for name in ("data_cache", "channels_last", "bf16", "compile", "fused_optimizer"):
            if getattr(self, name) not in (True, False, "auto"):
                raise ConfigError(f"{name}: expected true, false or auto, got {getattr(self, name)!r}")
        check_range("data_cache_max_gb", self.data_cache_max_gb, 0.0, 1e6)
        check_range("lr_power", self.lr_power, 0.0, 10.0)
        check_range("lr_step_every", self.lr_step_every, 1, 100_000_000)
        check_range("lr_gamma", self.lr_gamma, 0.0, 1.0)
        if self.crop_size is not None:
            w, h = self.crop_size
            if not (16 <= w <= 8192 and 16 <= h <= 8192):
                raise ConfigError(f"crop_size: expected [width, height] in 16..8192 or null, got "
                                  f"{[w, h]}")
        for name in ("train_split", "val_split"):
            if not getattr(self, name):
                raise ConfigError(f"{name}: expected a split name, got ''")
        check_range("validate_every", self.validate_every, 0, 100_000_000)
        check_range("val_max_frames", self.val_max_frames, 0, 100_000_000)
        check_range("checkpoint_every", self.checkpoint_every, 0, 100_000_000)
        check_range("trimap_width_px", self.trimap_width_px, 1.0, 1000.0)
        check_range("height_init_std", self.height_init_std, 0.0, 1.0)
        if self.num_workers != "auto":
            check_range("num_workers", self.num_workers, 0, 64)
        check_range("seed", self.seed, 0, 2**32 - 1)
        check_range("crf_lr_multiplier", self.crf_lr_multiplier, 0.0, 1e6)

    def _check_crop_schedule(self, schedule: tuple[tuple[float, int, int], ...],
                             where: str) -> None:
        previous = 0.0
        for i, entry in enumerate(schedule):
            until, w, h = entry
            if not previous < until <= 1.0:
                raise ConfigError(f"{where}[{i}]: expected until_fraction rising in (0, 1], "
                                  f"got {until} after {previous}")
            if not (16 <= w <= 8192 and 16 <= h <= 8192):
                raise ConfigError(f"{where}[{i}]: expected width and height in 16..8192, "
                                  f"got {[w, h]}")
            if self.crop_size is not None and (w > self.crop_size[0] or h > self.crop_size[1]):
                raise ConfigError(f"{where}[{i}]: expected crops no larger than crop_size "
                                  f"{list(self.crop_size)}, got {[w, h]}")
            previous = until
        if schedule and self.crop_size is None:
            raise ConfigError(f"{where}: expected a crop_size to end at, got crop_size null")

    def for_stage(self, name: str) -> TrainConfig:
        """This section with stage ``name``'s own ``crop_schedule`` / ``warmup_steps`` (where
        set) in place of the section's: what that stage trains with."""
        stage = self.stage(name)
        changes = {key: getattr(stage, key) for key in ("crop_schedule", "warmup_steps")
                   if getattr(stage, key) is not None}
        return replace(self, **changes) if changes else self

    def stage(self, name: str) -> StageConfig:
        """The ``StageConfig`` of stage ``name`` (rgb, rgbh or crf)."""
        if name not in STAGE_ORDER:
            raise ConfigError(f"stage: expected one of {list(STAGE_ORDER)}, got {name!r}")
        return getattr(self, name)
