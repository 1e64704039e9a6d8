"""Magnitude pruning: zero the smallest-magnitude weights (Han et al. 2015, "Deep Compression")."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np

from edgeseg.errors import InputError


def magnitude_prune_masks(weights: Mapping[str, np.ndarray], sparsity: float,
                          scope: Literal["global", "layer"] = "global") -> dict[str, np.ndarray]:
    """Boolean keep-masks removing a ``sparsity`` fraction of weights by absolute value.

    scope: "global" ranks all weights together (layers with small weights lose more);
        "layer" prunes each tensor to the same fraction. Ties at the threshold are pruned,
        so exactly ``floor(sparsity · n)`` weights go when magnitudes are distinct.
    """
    if not 0.0 <= sparsity < 1.0:
        raise InputError(f"sparsity: expected a fraction in [0, 1), got {sparsity}")
    if scope not in ("global", "layer"):
        raise InputError(f"scope: expected 'global' or 'layer', got {scope!r}")
    if not weights:
        raise InputError("expected at least one weight tensor to prune, got none")

    def masks_for(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        magnitudes = np.concatenate([np.abs(a).ravel() for a in arrays.values()])
        k = int(np.floor(sparsity * magnitudes.size))
        if k == 0:
            return {n: np.ones(a.shape, bool) for n, a in arrays.items()}
        threshold = np.partition(magnitudes, k - 1)[k - 1]
        return {n: np.abs(a) > threshold for n, a in arrays.items()}

    if scope == "global":
        return masks_for(weights)
    return {name: masks_for({name: array})[name] for name, array in weights.items()}


def apply_masks(weights: Mapping[str, np.ndarray], masks: Mapping[str, np.ndarray]
                ) -> dict[str, np.ndarray]:
    """Weights with pruned entries set to zero; names and shapes must match the masks."""
    if set(weights) != set(masks):
        raise InputError(f"expected masks for exactly the weights {sorted(weights)}, got "
                         f"{sorted(masks)}")
    out = {}
    for name, array in weights.items():
        if masks[name].shape != array.shape:
            raise InputError(f"{name}: expected a mask of shape {array.shape}, got "
                             f"{masks[name].shape}")
        out[name] = np.where(masks[name], array, np.zeros_like(array))
    return out


def sparsity_of(weights: Mapping[str, np.ndarray]) -> float:
    """Fraction of exactly-zero entries over all tensors."""
    total = sum(a.size for a in weights.values())
    zeros = sum(int(np.count_nonzero(a == 0)) for a in weights.values())
    return zeros / max(total, 1)
