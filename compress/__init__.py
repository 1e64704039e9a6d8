"""Compression (installed as ``edgeseg.compress``): weight-level transforms on numpy arrays.

Magnitude pruning masks over plain ``{name: ndarray}`` weights, framework-free.
"""

from edgeseg.compress.pruning import apply_masks, magnitude_prune_masks, sparsity_of

__all__ = ["apply_masks", "magnitude_prune_masks", "sparsity_of"]
