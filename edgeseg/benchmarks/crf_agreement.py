"""How closely a CRF reproduces a reference CRF's decisions, and how much of its gain it keeps.

Used by the CRF benchmark (full size) and the tests (small images). For frames with ground
truth, unary labels, reference-CRF labels and our labels it accumulates:
- agreement on the pixels where the reference changes the unary's label (overall pixel
  agreement is no bar: the unaries alone agree with the reference on ~96% of pixels);
- dataset mIU (confusions summed over frames; ``edgeseg.evaluation.metrics``) of unary, reference and
  ours, and the fraction of the reference's gain over the unary that ours recovers; the same
  inside the trimap band (``band_px`` wide around ground-truth boundaries, thesis "trimap 20px").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from edgeseg.evaluation.metrics import confusion_matrix, scores_from_confusion, trimap_band


def mean_iou(matrix: np.ndarray) -> float:
    """mIU (thesis eq. 4.7, classes present in the ground truth) of a (C, C) confusion."""
    value = scores_from_confusion(matrix, [str(i) for i in range(len(matrix))])["mIU"]
    return float("nan") if value is None else value


@dataclass
class AgreementAccumulator:
    """Add frames with ``add``; read the figures with ``summary``."""

    num_classes: int
    band_px: float = 20.0
    _cm: dict[str, np.ndarray] = field(default_factory=dict)
    changed: int = 0
    agreed: int = 0
    per_frame: list[float] = field(default_factory=list)
    pixels: int = 0
    same: int = 0

    def add(self, *, ours: np.ndarray, reference: np.ndarray, unary: np.ndarray,
            truth: np.ndarray) -> float:
        """Accumulate one frame (uint8 (H, W) label maps); returns its changed-pixel agreement."""
        band = trimap_band(truth, self.band_px)
        for key, pred in (("unary", unary), ("reference", reference), ("ours", ours)):
            for suffix, mask in (("", None), ("_band", band)):
                m = confusion_matrix(truth, pred, self.num_classes, mask=mask)
                self._cm[key + suffix] = self._cm.get(key + suffix, 0) + m
        changed = reference != unary
        agreed = int((ours[changed] == reference[changed]).sum())
        self.changed += int(changed.sum())
        self.agreed += agreed
        frame = agreed / max(1, int(changed.sum()))
        self.per_frame.append(frame)
        self.pixels += ours.size
        self.same += int((ours == reference).sum())
        return frame

    def summary(self) -> dict[str, float]:
        """Agreement, mIoUs and gain recoveries (see the module docstring)."""
        miou = {k: mean_iou(v) for k, v in self._cm.items()}

        def recovered(suffix: str) -> float:
            gain = miou["reference" + suffix] - miou["unary" + suffix]
            return (miou["ours" + suffix] - miou["unary" + suffix]) / gain if gain else float("nan")

        return {
            "changed_pixel_agreement": self.agreed / max(1, self.changed),
            "changed_pixel_agreement_min_frame": min(self.per_frame) if self.per_frame else 0.0,
            "changed_pixels": self.changed,
            "overall_agreement": self.same / max(1, self.pixels),
            "miou_unary": miou["unary"], "miou_reference": miou["reference"], "miou_ours": miou["ours"],
            "miou_gain_recovered": recovered(""),
            "band_miou_unary": miou["unary_band"], "band_miou_reference": miou["reference_band"],
            "band_miou_ours": miou["ours_band"], "band_gain_recovered": recovered("_band"),
        }
