"""Class balancing, both thesis variants (thesis § 4.1 "Class Balancing") plus median frequency.

- Per-batch inverse-frequency loss weights (eq. 4.4): each pixel's log-loss is weighted by
  1 / f_l, f_l = share of the batch's labelled pixels with label l, so every class present
  contributes equally: E = -(1/N) Σ_n f_{l_n}^-1 · log p_{n, l_n}.
- Ignore-label subsampling (table 4.3): labels of over-represented classes are randomly set
  to the ignore label, keeping a per-class fraction.
- Median-frequency weights (Eigen & Fergus 2015): w_c = median(freq) / freq_c, where freq_c
  is class c's pixel share over the images in which c appears.

numpy only; training code turns the weights into a torch loss (``weighted_log_loss`` is the
reference it can be tested against).
"""

from __future__ import annotations

import numpy as np

from edgeseg.config.data import BalanceConfig
from edgeseg.data.statistics import class_frequencies, class_pixel_counts
from edgeseg.errors import ConfigError, InputError

# Thesis tables 4.2 (train column) and 4.3: class shares before and after subsampling, in
# the order ground, pallet, person, forklift, marker, void. Table 4.3 lists the person and
# forklift rows swapped against table 4.2 (its parenthesised "original" values show it);
# they are given here in table 4.2's order.
THESIS_TRAIN_FREQUENCIES = (0.328, 0.043, 0.022, 0.045, 0.009, 0.553)
THESIS_BALANCED_FREQUENCIES = (0.249, 0.157, 0.084, 0.162, 0.034, 0.315)


def inverse_frequency_weights(labels: np.ndarray, num_classes: int, ignore_index: int = 255,
                              max_weight: float | None = None) -> np.ndarray:
    """Eq. 4.4 weights of one batch, float32 (num_classes,): 1 / f_l, 0 for absent classes.

    labels: integer (B, H, W) or (H, W), ``ignore_index`` = unlabelled. With these weights,
    Σ_n w_{l_n} = N · (number of classes present): each present class weighs N in total.
    """
    counts = class_pixel_counts(labels, num_classes, ignore_index)
    total = counts.sum()
    weights = np.zeros(num_classes, np.float64)
    present = counts > 0
    weights[present] = total / counts[present]
    if max_weight is not None:
        np.minimum(weights, max_weight, out=weights)
    return weights.astype(np.float32)


def median_frequency_weights(class_pixels: np.ndarray, max_weight: float | None = None
                             ) -> np.ndarray:
    """Median-frequency weights, float32 (C,), from per-image class pixel counts (F, C).

    freq_c = pixels of c / pixels of the images where c appears; w_c = median(freq) / freq_c
    (median over the classes that appear at all); classes never seen get weight 0.
    """
    counts = np.asarray(class_pixels, np.float64)
    if counts.ndim != 2:
        raise InputError(f"class_pixels: expected (frames, classes) counts, got shape "
                         f"{counts.shape}")
    image_totals = counts.sum(axis=1, keepdims=True)
    appears = counts > 0
    denom = (image_totals * appears).sum(axis=0)
    seen = denom > 0
    freq = np.zeros(counts.shape[1])
    freq[seen] = counts.sum(axis=0)[seen] / denom[seen]
    weights = np.zeros_like(freq)
    if seen.any():
        weights[seen] = np.median(freq[seen]) / freq[seen]
    if max_weight is not None:
        np.minimum(weights, max_weight, out=weights)
    return weights.astype(np.float32)


def keep_fractions_for_target(frequencies: np.ndarray | tuple[float, ...],
                              target: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Per-class keep fractions that turn ``frequencies`` into ``target`` by subsampling.

    keep_c ∝ target_c / freq_c, scaled so the largest is 1 (the rarest class keeps all of
    its pixels). For the thesis's tables 4.2 → 4.3 this gives about
    ground 0.20, pallet 0.95, person 1.0, forklift 0.94, marker 0.99, void 0.15 — the
    defaults of ``BalanceConfig.keep_fractions`` (rounded: ground 0.2, void 0.15, rest 1).
    """
    f = np.asarray(frequencies, np.float64)
    t = np.asarray(target, np.float64)
    if f.shape != t.shape:
        raise InputError(f"expected frequencies and target of one length, got {f.shape} and "
                         f"{t.shape}")
    ratio = np.where(f > 0, t / np.where(f > 0, f, 1.0), 0.0)
    return ratio / ratio.max() if ratio.max() > 0 else ratio


def subsample_ignore(labels: np.ndarray, keep_fractions: np.ndarray | tuple[float, ...],
                     rng: np.random.Generator, ignore_index: int = 255) -> np.ndarray:
    """A copy of ``labels`` (uint8) with each pixel of class c kept with probability
    ``keep_fractions[c]`` and otherwise set to ``ignore_index`` (thesis table 4.3)."""
    keep = np.ones(256, np.float32)
    fractions = np.asarray(keep_fractions, np.float32)
    keep[: fractions.shape[0]] = fractions
    keep[ignore_index] = 1.0
    drop = rng.random(labels.shape, dtype=np.float32) >= keep[labels]
    out = labels.copy()
    out[drop] = ignore_index
    return out


def weighted_log_loss(log_probs: np.ndarray, labels: np.ndarray, weights: np.ndarray,
                      ignore_index: int = 255) -> float:
    """Eq. 4.4: E = -(1/N) Σ_n w_{l_n} log p_{n, l_n} over the N labelled pixels.

    log_probs: float (C, H, W) log-softmax scores; labels: (H, W). A reference for the
    training loss (torch: ``nll_loss(..., weight=w, reduction="sum") / N``).
    """
    valid = labels != ignore_index
    n = int(valid.sum())
    if n == 0:
        return 0.0
    lab = labels[valid].astype(np.int64)
    picked = log_probs.reshape(log_probs.shape[0], -1)[lab, np.flatnonzero(valid.reshape(-1))]
    return float(-(np.asarray(weights, np.float64)[lab] * picked).sum() / n)


def check_balance_config(config: BalanceConfig, num_classes: int) -> None:
    """``ConfigError`` unless ``keep_fractions`` has one entry per class."""
    if config.method == "ignore_subsample" and len(config.keep_fractions) != num_classes:
        raise ConfigError(f"balance.keep_fractions: expected {num_classes} fractions (one per "
                          f"class), got {len(config.keep_fractions)}")


def loss_class_weights(labels: np.ndarray, config: BalanceConfig, num_classes: int,
                       ignore_index: int = 255, dataset_class_pixels: np.ndarray | None = None
                       ) -> np.ndarray | None:
    """The loss weights the profile asks for, float32 (C,), or None for an unweighted loss.

    labels: the batch's labels (for ``inverse_frequency``); dataset_class_pixels: (F, C)
    counts of the training set (for ``median_frequency``).
    """
    if config.method == "inverse_frequency":
        return inverse_frequency_weights(labels, num_classes, ignore_index, config.max_weight)
    if config.method == "median_frequency":
        if dataset_class_pixels is None:
            raise InputError("balance.method median_frequency: expected the training set's class "
                             "pixel counts, got none")
        return median_frequency_weights(dataset_class_pixels, config.max_weight)
    return None


__all__ = [
    "THESIS_BALANCED_FREQUENCIES",
    "THESIS_TRAIN_FREQUENCIES",
    "check_balance_config",
    "class_frequencies",
    "inverse_frequency_weights",
    "keep_fractions_for_target",
    "loss_class_weights",
    "median_frequency_weights",
    "subsample_ignore",
    "weighted_log_loss",
]
