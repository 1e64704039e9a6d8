"""Compression (installed as ``edgeseg.compress``): weight-level transforms on numpy arrays.

Today: magnitude pruning masks. HashedNets weight sharing and INT8 quantisation arrive with
the export issue; all work on plain ``{name: ndarray}`` weights, framework-free.
"""

from edgeseg.compress.pruning import apply_masks, magnitude_prune_masks, sparsity_of

__all__ = ["apply_masks", "magnitude_prune_masks", "sparsity_of"]
