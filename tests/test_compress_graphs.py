"""The graph rewrites of edgeseg.compress run by ONNX Runtime against references built here:
sparse storage (packed keep-bits + values) rebuilds the exact dense tensor, the in-graph
HashedNets kernel equals the one written out with Python integers from the paper's formula,
and the INT8 accuracy guard on hand-computed IU tables. Tiny graphs, milliseconds each."""

from __future__ import annotations

import math

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper

from edgeseg.compress.hashing import PRIME, HashedConv2d, hash_spec, hashed_graph
from edgeseg.compress.int8 import accuracy_guard
from edgeseg.compress.magnitude import store_sparse
from edgeseg.errors import InputError


def _identity_model(tensor: np.ndarray, name: str = "w") -> onnx.ModelProto:
    """A graph whose only output is the initializer ``name`` (through Identity)."""
    graph = helper.make_graph([helper.make_node("Identity", [name], ["out"])], "g", [],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, tensor.shape)],
                              [numpy_helper.from_array(tensor.astype(np.float32), name)])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def _run(model: onnx.ModelProto) -> np.ndarray:
    onnx.checker.check_model(model, full_check=True)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(["out"], {})[0]


@pytest.mark.parametrize("shape, zero_fraction", [((16, 8, 5, 7), 0.8), ((4099,), 0.5),
                                                  ((64, 70), 0.95)])
def test_store_sparse_rebuilds_the_dense_tensor_exactly(shape, zero_fraction):
    """Odd sizes (4099 = 512 bytes of bits + 3) catch a misaligned tail; 80-95 % zeros."""
    rng = np.random.default_rng(7)
    dense = rng.normal(0, 1, shape).astype(np.float32)
    dense[rng.random(shape) < zero_fraction] = 0.0
    dense.reshape(-1)[-1] = 2.5  # a kept last element: the last partial byte counts
    model = store_sparse(_identity_model(dense))
    assert not [i for i in model.graph.initializer if list(i.dims) == list(shape)]  # no dense copy
    np.testing.assert_array_equal(_run(model), dense)
    kept = int(np.count_nonzero(dense))
    stored = sum(len(numpy_helper.to_array(i).tobytes()) for i in model.graph.initializer)
    assert stored <= dense.size / 8 + 4 * kept + 200  # bits + values + a few constants


def test_store_sparse_leaves_dense_and_small_tensors_alone():
    rng = np.random.default_rng(0)
    dense = rng.normal(0, 1, (64, 80)).astype(np.float32)  # no zeros
    small = np.zeros((8, 8), np.float32)
    small[0, 0] = 1.0
    for tensor in (dense, small):
        model = store_sparse(_identity_model(tensor))
        assert [list(i.dims) for i in model.graph.initializer] == [list(tensor.shape)]
        np.testing.assert_array_equal(_run(model), tensor)
    with pytest.raises(TypeError):  # the options are keyword-only: a bare 0.5 could mean either
        store_sparse(_identity_model(dense), 0.5)


def _hashed_kernel(spec, buckets: np.ndarray) -> np.ndarray:
    """HashedNets (Chen et al. 2015) written out with Python integers: w_i = bucket[h(i)] ξ(i),
    h(i) = ((a i + b) mod P) mod B, ξ(i) = 1 − 2 (((c i + d) mod P) mod 2)."""
    out = np.empty(spec.size, np.float64)
    for i in range(spec.size):
        h = ((spec.a * i + spec.b) % PRIME) % spec.buckets
        xi = 1 - 2 * (((spec.c * i + spec.d) % PRIME) % 2)
        out[i] = buckets[h] * xi
    return out.reshape(spec.shape)


def test_hashed_graph_computes_the_hashed_kernel_in_onnx_runtime():
    spec = hash_spec((6, 4, 3, 3), 4.0, seed=3)
    assert spec.buckets == 54 and PRIME == 2**31 - 1  # ceil(216 / 4)
    buckets = np.random.default_rng(1).normal(0, 1, spec.buckets).astype(np.float32)
    scale = np.linspace(0.5, 2.0, 6)  # a folded BatchNorm: one factor per output channel
    folded = _hashed_kernel(spec, buckets) * scale[:, None, None, None]
    model = hashed_graph(_identity_model(folded), {"fc6": spec}, {"fc6": buckets})
    assert {i.name for i in model.graph.initializer} >= {"fc6__hash_buckets", "fc6__hash_scale"}
    assert not [i for i in model.graph.initializer if tuple(i.dims) == spec.shape]
    np.testing.assert_allclose(_run(model), folded, rtol=1e-5, atol=1e-6)
    stored = numpy_helper.to_array(next(i for i in model.graph.initializer
                                        if i.name == "fc6__hash_buckets"))
    np.testing.assert_array_equal(stored, buckets)  # the trained values, not the folded ones
    other = np.random.default_rng(2).normal(0, 1, spec.shape)
    with pytest.raises(InputError, match="up to a per-channel scale"):
        hashed_graph(_identity_model(other), {"fc6": spec}, {"fc6": buckets})


def test_hashed_conv_starts_at_the_least_squares_buckets_and_convolves_with_them():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(3, 5, 3, padding=1)
    spec = hash_spec(tuple(conv.weight.shape), 3.0, seed=0)
    hashed = HashedConv2d(conv, spec)
    dense = conv.weight.detach().numpy().astype(np.float64).ravel()
    index = np.array([((spec.a * i + spec.b) % PRIME) % spec.buckets for i in range(spec.size)])
    sign = np.array([1 - 2 * (((spec.c * i + spec.d) % PRIME) % 2) for i in range(spec.size)])
    expected = np.array([np.mean(sign[index == k] * dense[index == k]) if np.any(index == k) else 0.0
                         for k in range(spec.buckets)])
    np.testing.assert_allclose(hashed.buckets.detach().numpy(), expected, rtol=1e-5, atol=1e-7)
    x = torch.randn(1, 3, 8, 9)
    kernel = torch.from_numpy(_hashed_kernel(spec, expected)).float()
    reference = torch.nn.functional.conv2d(x, kernel, conv.bias, padding=1)
    torch.testing.assert_close(hashed(x), reference, rtol=1e-4, atol=1e-5)


def test_accuracy_guard_warns_for_person_and_pallet_drops_over_two_points():
    parent = {"ground": 0.90, "pallet": 0.50, "person": 0.40, "forklift": 0.30, "void": None}
    child = {"ground": 0.70, "pallet": 0.485, "person": 0.37, "forklift": 0.10, "void": 0.2}
    result = accuracy_guard(parent, child)
    # person −3 points (over the limit), pallet −1.5 (within), ground/forklift unguarded.
    assert result.iu_change_points == pytest.approx({"ground": -20.0, "pallet": -1.5,
                                                     "person": -3.0, "forklift": -20.0})
    assert result.warnings == ("person IU dropped 3.00 points (limit 2.0)",) and not result.ok
    worse = accuracy_guard(parent, {**child, "pallet": 0.47})
    assert [w.split()[0] for w in worse.warnings] == ["person", "pallet"]
    assert accuracy_guard(parent, {**child, "person": 0.381}).ok  # −1.9 points
    assert accuracy_guard(parent, {**child, "person": 0.38}).ok  # exactly −2: at the limit
    assert accuracy_guard(parent, {**child, "person": 0.45, "pallet": 0.6}).ok  # gains


def test_store_sparse_thresholds_size_zeros_and_all_zero_tensors():
    rng = np.random.default_rng(3)
    at_limit = rng.normal(0, 1, 4096).astype(np.float32)  # exactly MIN_SPARSE_ELEMENTS
    at_limit[:2048] = 0.0
    below = at_limit[:4095].copy()
    few_zeros = rng.normal(0, 1, 5000).astype(np.float32)
    few_zeros[:1400] = 0.0  # 28 % zeros: under the 30 % worth packing
    enough = few_zeros.copy()
    enough[:1600] = 0.0  # 32 %
    zeros = np.zeros(5000, np.float32)  # nothing to keep: stays a plain tensor
    for tensor, packed in ((at_limit, True), (below, False), (few_zeros, False), (enough, True),
                           (zeros, False)):
        model = store_sparse(_identity_model(tensor))
        names = {i.name for i in model.graph.initializer}
        assert ("w__sparse_bits" in names) == packed and ("w" in names) != packed
        np.testing.assert_array_equal(_run(model), tensor)


def test_hash_spec_and_hashed_conv_reject_what_they_cannot_hash():
    with pytest.raises(InputError, match="expected a compression ratio ≥ 1"):
        hash_spec((4, 4), 0.5, seed=0)
    assert hash_spec((3,), 8.0, seed=0).buckets == 1  # at least one bucket
    assert hash_spec((3,), math.inf, seed=0).buckets == 1  # ceil(3 / inf) = 0: still one
    assert hash_spec((10, 10), 1.0, seed=0).buckets == 100
    a, b = hash_spec((8,), 2.0, seed=1), hash_spec((8,), 2.0, seed=2)
    assert (a.a, a.b, a.c, a.d) != (b.a, b.b, b.c, b.d)  # the seed picks the constants
    conv = torch.nn.Conv2d(2, 3, 3, bias=False, stride=2, dilation=2, padding=2)
    spec = hash_spec(tuple(conv.weight.shape), 2.0, seed=0)
    hashed = HashedConv2d(conv, spec)
    assert hashed.bias is None
    x = torch.randn(1, 2, 11, 12)
    reference = torch.nn.functional.conv2d(x, hashed.kernel().detach(), None, stride=2, padding=2,
                                           dilation=2)
    torch.testing.assert_close(hashed(x), reference)
    assert hashed(x).shape == conv(x).shape
    assert set(hashed.state_dict()) == {"buckets"}  # index and sign are recomputed, not stored
    for other in (torch.nn.Conv2d(2, 4, 3), torch.nn.Conv2d(2, 2, 3), torch.nn.Conv2d(3, 3, 3)):
        with pytest.raises(InputError, match=r"expected a kernel of shape \(3, 2, 3, 3\), got"):
            HashedConv2d(other, spec)
    with pytest.raises(InputError, match="expected one kernel of shape"):
        hashed_graph(_identity_model(np.zeros((2, 2), np.float32)), {"fc6": spec},
                     {"fc6": np.zeros(spec.buckets, np.float32)})


def test_store_sparse_packs_every_eligible_tensor_whatever_comes_before_it():
    """Small, non-float and barely-zero tensors first, then two sparse ones: each of the latter
    is packed, everything rebuilds exactly (one graph output per initializer)."""
    rng = np.random.default_rng(11)
    small = np.zeros(100, np.float32)
    small[0] = 1.0
    ints = np.zeros(6000, np.int64)
    ints[:10] = 3
    dense = rng.normal(0, 1, 5000).astype(np.float32)
    sparse_a = rng.normal(0, 1, (50, 100)).astype(np.float32)
    sparse_a[rng.random(sparse_a.shape) < 0.7] = 0.0
    sparse_b = sparse_a[::-1].T.copy()
    tensors = {"small": small, "ints": ints, "dense": dense, "sparse_a": sparse_a, "sparse_b": sparse_b}
    graph = helper.make_graph(
        [helper.make_node("Identity", [n], [f"out_{n}"]) for n in tensors], "g", [],
        [helper.make_tensor_value_info(f"out_{n}", helper.np_dtype_to_tensor_dtype(t.dtype), t.shape)
         for n, t in tensors.items()],
        [numpy_helper.from_array(t, n) for n, t in tensors.items()])
    model = store_sparse(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]))
    names = {i.name for i in model.graph.initializer}
    assert {"small", "ints", "dense"} <= names and not {"sparse_a", "sparse_b"} & names
    assert {"sparse_a__sparse_bits", "sparse_b__sparse_bits"} <= names
    onnx.checker.check_model(model, full_check=True)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    for (name, tensor), got in zip(tensors.items(), session.run(None, {})):
        np.testing.assert_array_equal(got, tensor, err_msg=name)


def test_store_sparse_packs_a_zero_fraction_exactly_at_the_minimum():
    tensor = np.arange(1, 8193, dtype=np.float32)
    tensor[::4] = 0.0  # exactly 25 % zeros (a binary fraction: no rounding in the mean)
    for minimum, packed in ((0.25, True), (0.2500001, False)):
        model = store_sparse(_identity_model(tensor), min_zero_fraction=minimum)
        assert ("w__sparse_bits" in {i.name for i in model.graph.initializer}) == packed
        np.testing.assert_array_equal(_run(model), tensor)


def test_hashed_graph_refuses_two_kernels_of_the_hashed_shape():
    spec = hash_spec((4, 2, 3, 3), 2.0, seed=5)
    buckets = np.random.default_rng(0).normal(0, 1, spec.buckets).astype(np.float32)
    kernel = _hashed_kernel(spec, buckets).astype(np.float32)
    graph = helper.make_graph([helper.make_node("Add", ["w", "v"], ["out"])], "g", [],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, spec.shape)],
                              [numpy_helper.from_array(kernel, "w"), numpy_helper.from_array(kernel, "v")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    with pytest.raises(InputError, match=r"expected one kernel of shape \(4, 2, 3, 3\) in the graph, got 2"):
        hashed_graph(model, {"fc6": spec}, {"fc6": buckets})


def test_hash_spec_draws_its_constants_as_documented():
    """a, c uniform on [1, P), then b, d uniform on [0, P), from numpy's default_rng(seed): the
    manifest records them, and a seed must give the same hash on every run."""
    for seed in (0, 1, 2, 3, 7):  # seeds 2 and 3: every other bound draws other constants
        spec = hash_spec((5, 3), 1.5, seed=seed)
        rng = np.random.default_rng(seed)
        a, c = rng.integers(1, 2**31 - 1, 2)
        b, d = rng.integers(0, 2**31 - 1, 2)
        assert (spec.a, spec.b, spec.c, spec.d) == (a, b, c, d)
        assert spec.buckets == 10 and spec.as_dict()["prime"] == 2**31 - 1  # ceil(15 / 1.5)


def test_accuracy_guard_reports_changes_rounded_to_a_thousandth_of_a_point():
    result = accuracy_guard({"person": 0.5, "pallet": 0.5}, {"person": 0.4876544, "pallet": 0.5000049})
    # −1.23456 points → −1.235; +0.00049 points → 0.0
    assert result.iu_change_points["person"] == pytest.approx(-1.235, abs=1e-12)
    assert result.iu_change_points["pallet"] == pytest.approx(0.0, abs=1e-12)
    assert result.ok


def test_hashed_graph_rewrites_only_the_float_kernel_of_the_hashed_shape():
    """Beside the kernel: float tensors of other shapes (shorter, longer, lexicographically
    larger) and an int64 tensor of the kernel's shape, all kept. Small buckets (‖row‖² < 1)
    and a folded scale: the least-squares scale must be exact, not clamped."""
    spec = hash_spec((3, 2, 2, 2), 2.0, seed=4)
    buckets = np.random.default_rng(3).normal(0, 0.01, spec.buckets).astype(np.float32)
    scale = np.array([0.5, 3.0, 1.5])
    kernel = (_hashed_kernel(spec, buckets) * scale[:, None, None, None]).astype(np.float32)
    extra = {"bias": np.ones(3, np.float32), "wide": np.ones((4,), np.float32),
             "deep": np.ones((3, 2, 2, 2, 1), np.float32), "ints": np.ones(spec.shape, np.int64)}
    model = _identity_model(kernel)
    model.graph.initializer.extend(numpy_helper.from_array(v, k) for k, v in extra.items())
    model = hashed_graph(model, {"fc7": spec}, {"fc7": buckets})
    names = {i.name for i in model.graph.initializer}
    assert set(extra) | {"fc7__hash_buckets"} <= names and "w" not in names
    np.testing.assert_allclose(_run(model), kernel, rtol=1e-5, atol=1e-9)
    stored = next(i for i in model.graph.initializer if i.name == "fc7__hash_scale")
    np.testing.assert_allclose(numpy_helper.to_array(stored).ravel(), scale, rtol=1e-5)


def test_hashed_graph_tolerates_rounding_but_not_one_weight_off_by_a_percent():
    spec = hash_spec((4, 3, 3, 3), 3.0, seed=6)
    buckets = np.random.default_rng(4).normal(0, 1, spec.buckets).astype(np.float32)
    kernel = _hashed_kernel(spec, buckets)
    rounded = kernel * (1 + 1e-5 * np.random.default_rng(5).choice([-1, 1], kernel.shape))
    np.testing.assert_allclose(_run(hashed_graph(_identity_model(rounded), {"fc6": spec},
                                                 {"fc6": buckets})), kernel, rtol=1e-5, atol=1e-6)
    off = kernel.copy()
    big = np.unravel_index(np.argmax(np.abs(kernel)), kernel.shape)
    off[big] *= 1.01  # |w| ≈ 2: off by ~0.02, far over rtol 1e-3 and atol 1e-6
    with pytest.raises(InputError, match="up to a per-channel scale"):
        hashed_graph(_identity_model(off), {"fc6": spec}, {"fc6": buckets})


def test_hashed_graph_exports_an_all_zero_hashed_kernel():
    """Zero buckets (a dead layer): the scale of a zero row is 0, not 0 / 0."""
    spec = hash_spec((2, 2, 3, 3), 2.0, seed=8)
    zeros = np.zeros(spec.buckets, np.float32)
    model = hashed_graph(_identity_model(np.zeros(spec.shape, np.float32)), {"fc6": spec}, {"fc6": zeros})
    np.testing.assert_array_equal(_run(model), np.zeros(spec.shape, np.float32))


def test_hashed_conv_starts_an_empty_bucket_at_zero():
    """Ratio 1 over 8 weights (seed 1): buckets 3, 4, 5 and 6 get no position by h(i), worked
    out with Python integers; their least-squares start is 0 (no weights), not 0 / 0."""
    conv = torch.nn.Conv2d(1, 2, 2, bias=False)
    spec = hash_spec(tuple(conv.weight.shape), 1.0, seed=1)
    used = {((spec.a * i + spec.b) % PRIME) % spec.buckets for i in range(spec.size)}
    assert spec.buckets == 8 and set(range(8)) - used == {3, 4, 5, 6}
    buckets = HashedConv2d(conv, spec).buckets.detach().numpy()
    assert np.isfinite(buckets).all() and not buckets[[3, 4, 5, 6]].any()
