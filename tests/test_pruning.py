import numpy as np
import pytest

from edgeseg.compress import apply_masks, magnitude_prune_masks, sparsity_of
from edgeseg.errors import InputError


def _weights():
    rng = np.random.default_rng(0)
    return {"conv": rng.normal(0, 1.0, (8, 4, 3, 3)).astype(np.float32),
            "fc": rng.normal(0, 0.1, (16, 32)).astype(np.float32)}


def test_global_pruning_removes_the_smallest_weights():
    weights = _weights()
    masks = magnitude_prune_masks(weights, 0.5, scope="global")
    pruned = apply_masks(weights, masks)
    total = sum(w.size for w in weights.values())
    assert sparsity_of(pruned) == pytest.approx(np.floor(0.5 * total) / total)
    kept = np.concatenate([np.abs(w[m]) for w, m in zip(weights.values(), masks.values())])
    dropped = np.concatenate([np.abs(w[~m]) for w, m in zip(weights.values(), masks.values())])
    assert kept.min() > dropped.max()
    assert masks["fc"].mean() < masks["conv"].mean()  # the small-valued layer loses more


def test_layer_pruning_gives_each_tensor_the_same_sparsity():
    masks = magnitude_prune_masks(_weights(), 0.75, scope="layer")
    for mask in masks.values():
        assert 1 - mask.mean() == pytest.approx(0.75, abs=1 / mask.size)


def test_bad_arguments():
    with pytest.raises(InputError, match=r"expected a fraction in \[0, 1\)"):
        magnitude_prune_masks(_weights(), 1.0)
    for bad in (1.5, -0.1):
        with pytest.raises(InputError, match=r"expected a fraction in \[0, 1\)"):
            magnitude_prune_masks(_weights(), bad)
    with pytest.raises(InputError, match="expected masks for exactly the weights"):
        apply_masks(_weights(), {"conv": np.ones((8, 4, 3, 3), bool)})


def test_sparsity_of_counts_exact_zeros_of_any_size():
    assert sparsity_of({"w": np.zeros(1, np.float32)}) == 1.0  # one element, zero
    assert sparsity_of({"w": np.array([0.0, 2.0, 0.0, -1e-30], np.float32)}) == 0.5
    assert sparsity_of({"a": np.zeros((2, 2)), "b": np.ones(4)}) == 0.5
    assert sparsity_of({}) == 0.0  # nothing to count
