"""Distillation from the FP32 parent (Hinton et al. 2015; per pixel, Liu et al. 2019).

Teacher and student are compared on their CRF-free FCN scores: the CRF's mean-field output
is a sharpened version of them and carries no extra knowledge to transfer, and the FCN is
what compression changes. ``TeacherCache`` runs the parent once per training sample: every
variant fine-tunes on the same sample stream (samples are a pure function of seed, stage and
position, ``edgeseg.train.samples``), so the teacher's scores of position p are computed the
first time any variant reads p and looked up afterwards (float16, within a byte budget;
beyond it they are recomputed, never dropped silently: ``hits`` / ``runs`` count both).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from edgeseg.errors import InputError

DEFAULT_CACHE_BYTES = 1024**3


def distillation_kl(student: torch.Tensor, teacher: torch.Tensor, temperature: float) -> torch.Tensor:
    """T² · mean over pixels of KL(softmax(teacher/T) ‖ softmax(student/T)).

    student, teacher: (N, C, H, W) float logits of the same shape; every pixel counts (the
    teacher has an opinion on unlabelled pixels too). Returns a scalar.
    """
    if student.shape != teacher.shape:
        raise InputError(f"distillation: expected teacher scores of shape {tuple(student.shape)}, "
                         f"got {tuple(teacher.shape)}")
    if not temperature > 0:
        raise InputError(f"distillation: expected a temperature > 0, got {temperature}")
    log_p_student = F.log_softmax(student / temperature, dim=1)
    log_p_teacher = F.log_softmax(teacher.to(student.dtype) / temperature, dim=1)
    kl = (log_p_teacher.exp() * (log_p_teacher - log_p_student)).sum(dim=1)
    return kl.mean() * temperature**2


def combined_loss(label_loss: torch.Tensor, student_fcn: torch.Tensor, teacher_fcn: torch.Tensor | None,
                  *, weight: float, temperature: float) -> torch.Tensor:
    """(1 − weight) · label_loss + weight · ``distillation_kl``; label_loss alone without a
    teacher or at weight 0."""
    if teacher_fcn is None or weight == 0.0:
        return label_loss
    return (1.0 - weight) * label_loss + weight * distillation_kl(student_fcn, teacher_fcn, temperature)


def student_scores(net: nn.Module, rgb: torch.Tensor, depth: torch.Tensor | None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(FCN scores, final scores) of a ``SegmentationNet`` in one forward pass: the final ones
    are the CRF's output where the net has a CRF (as ``net.forward``), else the FCN's; the FCN
    under the net's ``fcn_autocast`` (the bf16 lever), its scores float32."""
    fcn = net.fcn_scores(rgb, depth)
    if net.crf is None:
        return fcn, fcn
    height = depth[:, :1] if net.crf_config.use_height and depth is not None else None
    return fcn, net.crf(fcn, rgb, height)


class TeacherCache:
    """The parent's FCN scores by sample position, computed at most once while they fit.

    teacher: a ``SegmentationNet`` (not changed; run in eval mode without gradients).
    max_bytes: memory for cached scores (float16); positions past it are recomputed.
    """

    def __init__(self, teacher: nn.Module, *, max_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        self.teacher = teacher.eval()
        for param in self.teacher.parameters():
            param.requires_grad_(False)
        self.max_bytes = max_bytes
        self.stored: dict[int, torch.Tensor] = {}
        self.bytes = 0
        self.hits = 0
        self.runs = 0

    @torch.no_grad()
    def scores(self, positions: Sequence[int], rgb: torch.Tensor, depth: torch.Tensor | None) -> torch.Tensor:
        """(N, C, H, W) float32 teacher scores of the batch whose samples are at ``positions``.

        The crops of one position are the same in every variant's stream, so the position is
        the key; a cached entry of another crop size is an error, not a silent mismatch.
        """
        keys = [int(p) for p in positions]
        if all(k in self.stored for k in keys):
            out = torch.stack([self.stored[k] for k in keys]).float()
            if out.shape[-2:] != rgb.shape[-2:]:
                raise InputError(f"teacher cache: expected crops of {tuple(out.shape[-2:])} at "
                                 f"positions {keys[:3]}…, got {tuple(rgb.shape[-2:])}")
            self.hits += len(keys)
            return out
        # Rounded as the cache stores them: a hit and a fresh run give the same targets.
        scores = self.teacher.forward_fcn(rgb, depth).half()
        self.runs += len(keys)
        for key, one in zip(keys, scores):
            size = one.numel() * 2
            if key not in self.stored and self.bytes + size <= self.max_bytes:
                self.stored[key] = one
                self.bytes += size
        return scores.float()

    def summary(self) -> dict[str, int]:
        """Counts for the manifest: teacher samples computed, looked up, cached, bytes held."""
        return {"teacher_runs": self.runs, "teacher_cache_hits": self.hits,
                "cached_samples": len(self.stored), "cached_bytes": self.bytes}
