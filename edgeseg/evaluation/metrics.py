"""Segmentation metrics of thesis § 4.2.1, from confusion matrices (numpy/OpenCV only).

``C[i, j]`` counts pixels labelled ``i`` and predicted ``j``; ``t_i = Σ_j C[i, j]``.

- PA   = Σ_i C_ii / Σ_i t_i                                   (eq. 4.5)
- mPA  = mean_i C_ii / t_i                                    (eq. 4.6)
- mIU  = mean_i C_ii / (t_i + Σ_j C_ji − C_ii)                (eq. 4.7)
- fwIU = Σ_i t_i · IU_i / Σ_k t_k                              (eq. 4.8)
- mFP  = mean_i FP_i / (N − t_i), FP_i = Σ_j C_ji − C_ii: the mean false-positive rate (the
  thesis's "mFP" / "fp-rate", table 4.4).

Means follow the standard convention (FCN's ``score.py``, scikit-learn's macro Jaccard): a
class takes part when it occurs in the ground truth or in the predictions. A class absent
from the ground truth but predicted has IU 0 (its false positives cost the mean); a class
absent from both stays out (IU ``None``). PA_i is defined only where t_i > 0, so mPA runs
over the ground-truth classes; mFP, like mIU, over the classes in either. The trimap
(Kohli et al.; thesis fig. 4.4) restricts evaluation to a band of ``width_px`` pixels
centred on class boundaries.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array

# The accuracy-over-band-width curve of Kohli et al. around the thesis's one width, 20 px
# (thesis § 4.2.1): the trimap widths `edgeseg eval` reports by default.
DEFAULT_TRIMAP_WIDTHS_PX = (2, 5, 10, 20, 40, 80)


def confusion_matrix(labels: np.ndarray, predictions: np.ndarray, num_classes: int,
                     ignore_index: int = 255, mask: np.ndarray | None = None) -> np.ndarray:
    """int64 (K, K) confusion of one label map; pixels labelled ``ignore_index`` (or outside
    ``mask``) are not counted. Labels other than 0…K-1 and ``ignore_index`` are an error.
    """
    if labels.shape != predictions.shape:
        raise InputError(f"expected labels and predictions of one shape, got {labels.shape} and "
                         f"{predictions.shape}")
    keep = labels != ignore_index
    if mask is not None:
        if mask.shape != labels.shape:
            raise InputError(f"expected a mask of shape {labels.shape}, got {describe_array(mask)}")
        keep &= mask
    truth = labels[keep].astype(np.int64)
    guess = predictions[keep].astype(np.int64)
    if truth.size and (truth.min() < 0 or truth.max() >= num_classes):
        bad = np.unique(truth[(truth < 0) | (truth >= num_classes)])
        raise InputError(f"expected labels in 0…{num_classes - 1} or {ignore_index}, got "
                         f"{bad[:10].tolist()}")
    if guess.size and (guess.min() < 0 or guess.max() >= num_classes):
        raise InputError(f"expected predictions in 0…{num_classes - 1}, got values up to "
                         f"{int(guess.max())}")
    return np.bincount(truth * num_classes + guess, minlength=num_classes ** 2).reshape(
        num_classes, num_classes)


def scores_from_confusion(confusion: np.ndarray, class_names: Sequence[str]) -> dict[str, Any]:
    """PA, mPA, mIU, fwIU, mFP and per-class PA / IU / FPR from a (K, K) confusion matrix."""
    c = np.asarray(confusion, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] != len(class_names):
        raise InputError(f"expected a square confusion matrix of {len(class_names)} classes, got "
                         f"{describe_array(confusion)}")
    total = c.sum()
    truth = c.sum(axis=1)
    predicted = c.sum(axis=0)
    hits = np.diag(c)
    present = truth > 0
    seen = present | (predicted > 0)  # in the ground truth or predicted: part of mIU
    with np.errstate(invalid="ignore", divide="ignore"):
        pa_i = hits / truth
        iu_i = hits / (truth + predicted - hits)
        fpr_i = (predicted - hits) / (total - truth)

    def mean(values: np.ndarray, among: np.ndarray) -> float | None:
        chosen = values[among & np.isfinite(values)]
        return float(chosen.mean()) if chosen.size else None

    per_class = {}
    for i, name in enumerate(class_names):
        per_class[name] = {
            "PA": float(pa_i[i]) if present[i] else None,
            "IU": float(iu_i[i]) if seen[i] else None,
            "FPR": float(fpr_i[i]) if np.isfinite(fpr_i[i]) else None,
            "pixels": int(truth[i]),
        }
    return {
        "PA": float(hits.sum() / total) if total else None,
        "mPA": mean(pa_i, present),
        "mIU": mean(iu_i, seen),
        "fwIU": float(np.nansum(truth * np.nan_to_num(iu_i)) / total) if total else None,
        "mFP": mean(fpr_i, seen),
        "pixels": int(total),
        "per_class": per_class,
    }


def trimap_band(labels: np.ndarray, width_px: float) -> np.ndarray:
    """bool (H, W): pixels within ``width_px / 2`` of a class boundary (a band width_px wide).

    A boundary lies between 4-neighbours with different labels; the ignore label counts as a
    region of its own (its own pixels are dropped later by the confusion matrix).
    """
    if labels.ndim != 2:
        raise InputError(f"expected a label map (H, W), got {describe_array(labels)}")
    if width_px <= 0:
        raise InputError(f"width_px: expected a positive band width, got {width_px}")
    edge = np.zeros(labels.shape, bool)
    horizontal = labels[:, 1:] != labels[:, :-1]
    vertical = labels[1:, :] != labels[:-1, :]
    edge[:, 1:] |= horizontal
    edge[:, :-1] |= horizontal
    edge[1:, :] |= vertical
    edge[:-1, :] |= vertical
    if not edge.any():
        return edge
    # distanceTransform measures the distance to the nearest zero pixel: zeros on the edge
    # pixels, which sit half a pixel from the boundary line between them.
    distance = cv2.distanceTransform((~edge).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return distance + 0.5 <= width_px / 2.0


class ConfusionAccumulator:
    """Sums confusion matrices over frames: whole images and trimap bands of several widths."""

    def __init__(self, class_names: Sequence[str], ignore_index: int = 255,
                 trimap_widths_px: Sequence[float] = DEFAULT_TRIMAP_WIDTHS_PX) -> None:
        self.class_names = tuple(class_names)
        self.ignore_index = ignore_index
        self.widths = tuple(float(w) for w in trimap_widths_px)
        k = len(self.class_names)
        self.full = np.zeros((k, k), np.int64)
        self.bands = {w: np.zeros((k, k), np.int64) for w in self.widths}
        self.frames = 0

    def add(self, labels: np.ndarray, predictions: np.ndarray) -> None:
        """Add one frame: labels and predictions uint8/int (H, W)."""
        k = len(self.class_names)
        self.full += confusion_matrix(labels, predictions, k, self.ignore_index)
        for width in self.widths:
            band = trimap_band(labels, width)
            self.bands[width] += confusion_matrix(labels, predictions, k, self.ignore_index, band)
        self.frames += 1

    def merge(self, other: ConfusionAccumulator) -> None:
        """Add the counts of ``other`` (other frames, same classes and band widths): confusion
        matrices sum exactly, so merged parts score as one pass over all their frames."""
        if (other.class_names, other.ignore_index, other.widths) != (
                self.class_names, self.ignore_index, self.widths):
            raise InputError(f"expected confusion counts of classes {list(self.class_names)} and "
                             f"trimap widths {list(self.widths)}, got {list(other.class_names)} "
                             f"and {list(other.widths)}")
        # New arrays, not +=: counts that came from another process may be read-only views.
        self.full = self.full + other.full
        for width in self.widths:
            self.bands[width] = self.bands[width] + other.bands[width]
        self.frames += other.frames

    def scores(self) -> dict[str, Any]:
        """Whole-image scores plus ``trimap``: {width: {mPA, mIU, PA}} per band width."""
        result = scores_from_confusion(self.full, self.class_names)
        result["frames"] = self.frames
        result["confusion"] = self.full.tolist()
        result["trimap"] = {}
        for width, confusion in self.bands.items():
            band = scores_from_confusion(confusion, self.class_names)
            result["trimap"][f"{width:g}"] = {key: band[key] for key in ("PA", "mPA", "mIU")}
        return result
