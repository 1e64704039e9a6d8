"""The ``compress`` profile section: how compressed variants are fine-tuned (docs/export.md).

Distillation (Hinton et al. 2015, per pixel as in Liu et al. 2019 "Structured knowledge
distillation for semantic segmentation"): the student's loss is
``(1 − distill_weight) · label loss + distill_weight · T² · KL(softmax(t/T) ‖ softmax(s/T))``
averaged over pixels, t and s the FP32 parent's and the student's CRF-free FCN scores,
T = ``distill_temperature``. The T² keeps the soft term's gradient scale independent of T.
``distill_weight`` 0 is label-only fine-tuning.

Fine-tuning runs until the validation loss stops falling: every ``validate_every`` steps the
label loss on ``val_frames`` frames of the profile's ``train.val_split`` is measured; after
``patience`` validations without a relative improvement of ``min_improvement`` it stops (the
step budget is the ``--finetune-steps`` argument) and the best weights are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from edgeseg.config.checks import check_range
from edgeseg.errors import ConfigError


@dataclass(frozen=True)
class CompressConfig:
    """Fine-tuning of compressed variants (``edgeseg export --finetune-steps``).

    distill_temperature: T of the soft targets (> 0); distill_weight: α in [0, 1] of the
        distillation term (0 = label loss only).
    validate_every: steps between validations; val_frames: frames of ``train.val_split``
        per validation; patience: validations without improvement before stopping;
        min_improvement: the relative fall of the validation loss that counts as one.
    structured_rounds: iterative structured pruning in this many rounds (prune a share,
        fine-tune, repeat), the learning-rate schedule rewound at each round.
    channel_multiple: kept filter counts of structured pruning are rounded to a multiple
        of this (at least one multiple); 1 = no rounding.
    min_filters: structured pruning leaves convolutions with at most this many filters whole
        (0 = prune every layer). Whether a thin layer is worth pruning is measured per network
        (``python -m edgeseg.export.channel_bench … --min-filters N``): on the default model
        pruning its 32-filter half-resolution block removed 13 % of the MACs for 3 % of the
        INT8 time and cost accuracy, so the edge profiles set 32; on the thesis-width network
        the same floor made structured pruning 2.26x → 1.73x, so it stays 0 there
        (docs/export.md, "Thin layers").
    prune_ramp_fraction: gradual magnitude pruning reaches its sparsity after this fraction
        of the step budget; the rest fine-tunes at the final masks.
    qat_above_points: INT8 is fine-tuned quantisation-aware (within the same step budget)
        when static calibration loses more than this many mIU points against its FP32 parent
        (a negative value: always).
    channels_last / bf16: the fine-tuning's compute levers (as ``train.channels_last`` /
        ``train.bf16``: true, false or ``auto``, timed on copies of the variant's net; bf16
        ``auto`` only on CPUs with AVX512_BF16 or AMX; the edge and thesis_cpu profiles set
        ``auto``, the default is off as for the training levers). Keys of their own, not the training
        run's: a checkpoint's ``train`` levers say what was fastest on the machine it was
        trained on, and quantisation-aware fine-tuning keeps both off whatever they say.
    """

    # From the sweep of docs/export.md ("The distillation sweep"): T 1/2/4 x α 0.3/0.5/0.8,
    # then T 4/8 x α 0.15/0.3, structured pruning of the default model, 600 steps; the best
    # on val (α 0.3 interior, T rising by ever smaller steps to 8). A checkpoint keeps the
    # values it was trained with: the bundled model of 2026-12-25 carries T 4 / α 0.3.
    distill_temperature: float = 8.0
    distill_weight: float = 0.3
    validate_every: int = 25
    val_frames: int = 20
    patience: int = 8
    min_improvement: float = 0.002
    structured_rounds: int = 3
    channel_multiple: int = 16
    min_filters: int = 0
    prune_ramp_fraction: float = 0.5
    qat_above_points: float = 0.5
    channels_last: bool | Literal["auto"] = False
    bf16: bool | Literal["auto"] = False

    def __post_init__(self) -> None:
        for name in ("channels_last", "bf16"):
            if getattr(self, name) not in (True, False, "auto"):
                raise ConfigError(f"{name}: expected true, false or auto, got {getattr(self, name)!r}")
        check_range("distill_temperature", self.distill_temperature, 1e-3, 100.0)
        check_range("distill_weight", self.distill_weight, 0.0, 1.0)
        check_range("validate_every", self.validate_every, 1, 1_000_000)
        check_range("val_frames", self.val_frames, 1, 100_000)
        check_range("patience", self.patience, 1, 1000)
        check_range("min_improvement", self.min_improvement, 0.0, 1.0)
        check_range("structured_rounds", self.structured_rounds, 1, 100)
        check_range("channel_multiple", self.channel_multiple, 1, 256)
        check_range("min_filters", self.min_filters, 0, 65536)
        check_range("prune_ramp_fraction", self.prune_ramp_fraction, 0.0, 1.0)
        check_range("qat_above_points", self.qat_above_points, -100.0, 100.0)
