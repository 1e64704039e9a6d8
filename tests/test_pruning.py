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


def _oracle_masks(weights, sparsity):
    """Brute force: sort every magnitude (distinct here) and drop the floor(sparsity · n)
    smallest, written without partition or thresholds."""
    names = list(weights)
    flat = np.concatenate([np.abs(weights[n]).ravel() for n in names])
    k = int(np.floor(sparsity * flat.size))
    keep = np.ones(flat.size, bool)
    keep[np.argsort(flat, kind="stable")[:k]] = False
    out, start = {}, 0
    for n in names:
        out[n] = keep[start:start + weights[n].size].reshape(weights[n].shape)
        start += weights[n].size
    return out


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.longdouble])
@pytest.mark.parametrize("scope", ["global", "layer"])
def test_pruning_drops_exactly_the_k_smallest_as_a_sorted_copy_does(scope, dtype):
    """3000 distinct magnitudes: only the exact k-th smallest as threshold removes exactly k;
    sparsity 0 and a sparsity under one weight remove none, one weight's worth removes one.
    Several dtypes: numpy partitions each with another algorithm, so a threshold read from
    the wrong position of a partition shows on one of them."""
    rng = np.random.default_rng(5)
    values = (rng.permutation(np.arange(1, 3001)) * rng.choice([-1, 1], 3000)).astype(dtype) / 1000
    weights = {"a": values[:1200].reshape(30, 40), "b": values[1200:].reshape(6, 300)}
    for sparsity in (0.0, 0.0003, 1 / 1200, 0.1, 0.37, 0.5, 0.9, 0.999):
        masks = magnitude_prune_masks(weights, sparsity, scope=scope)
        assert set(masks) == {"a", "b"}
        for name, array in weights.items():
            expected = (_oracle_masks({name: array}, sparsity)[name] if scope == "layer"
                        else _oracle_masks(weights, sparsity)[name])
            assert masks[name].dtype == bool and masks[name].shape == array.shape
            np.testing.assert_array_equal(masks[name], expected, err_msg=f"{scope} {sparsity} {name}")
    assert all(m.all() for m in magnitude_prune_masks(weights, 0.0, scope=scope).values())
    one = magnitude_prune_masks({"a": weights["a"]}, 1 / 1200, scope=scope)["a"]
    assert np.count_nonzero(~one) == 1 and np.abs(weights["a"][~one])[0] == np.abs(weights["a"]).min()
    # All but one pruned (k = n − 1, by hand): only the largest magnitude, −0.4, stays.
    last = magnitude_prune_masks({"w": np.array([0.3, -0.1, -0.4, 0.2], dtype)}, 0.75, scope=scope)
    np.testing.assert_array_equal(last["w"], [False, False, True, False])


def test_apply_masks_rejects_other_names_and_shapes_in_either_direction():
    weights = {"conv": np.ones((4, 4), np.float32), "fc": np.ones(3, np.float32)}
    good = {"conv": np.ones((4, 4), bool), "fc": np.array([True, False, True])}
    pruned = apply_masks(weights, good)
    np.testing.assert_array_equal(pruned["fc"], [1.0, 0.0, 1.0])
    for masks in ({"conv": good["conv"]},  # one missing
                  {**good, "extra": np.ones(2, bool)},  # one too many
                  {"conv": good["conv"], "fcc": good["fc"]}):  # as many, another name
        with pytest.raises(InputError, match="expected masks for exactly the weights"):
            apply_masks(weights, masks)
    # (4,) would broadcast over (4, 4) and (4, 4, 1) over nothing: both must be refused.
    for shape in ((4,), (4, 4, 1), (1, 4), (4, 5)):
        with pytest.raises(InputError, match=r"conv: expected a mask of shape \(4, 4\), got"):
            apply_masks(weights, {"conv": np.ones(shape, bool), "fc": good["fc"]})
