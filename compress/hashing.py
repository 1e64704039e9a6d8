"""HashedNets (Chen et al. 2015; thesis ch. 5 "Runtime"): random weight sharing by hashing.

A hashed layer of n weights keeps ``ceil(n / ratio)`` real values (buckets). Weight i (its
position in the flattened kernel, C-order) is ``bucket[h(i)] · ξ(i)`` with two universal hash
functions of the position, h(i) = ((a·i + b) mod P) mod B and the sign hash
ξ(i) = 1 − 2·(((c·i + d) mod P) mod 2), P = 2³¹ − 1. Only the buckets and the four integers
are stored: the exported graph recomputes the indices and signs with Range, Mul, Add, Mod,
Gather and Cast (ONNX Runtime folds them at session start), so the file shrinks ~ratio-fold for
those layers. Training happens in hashed form: gradients reach each bucket as the signed sum
over its positions. The buckets start at the least-squares fit of the trained dense kernel,
mean(ξ·w) over each bucket, then brief fine-tuning recovers the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from edgeseg.errors import InputError

PRIME = 2**31 - 1
DEFAULT_LAYERS = ("fc6", "fc7")


@dataclass(frozen=True)
class HashSpec:
    """A hashed kernel: its shape, bucket count B and hash constants (a, b) and (c, d)."""

    shape: tuple[int, ...]
    buckets: int
    a: int
    b: int
    c: int
    d: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def as_dict(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "buckets": self.buckets, "a": self.a, "b": self.b,
                "c": self.c, "d": self.d, "prime": PRIME}


def hash_spec(shape: tuple[int, ...], ratio: float, seed: int) -> HashSpec:
    """The spec of a kernel of ``shape`` keeping ceil(n / ratio) buckets; constants from ``seed``:
    a, c uniform on [1, P), then b, d uniform on [0, P), drawn from ``np.random.default_rng(seed)``
    (the universal family; the same seed gives the same hash on every run)."""
    if not ratio >= 1.0:
        raise InputError(f"--hash-ratio: expected a compression ratio ≥ 1, got {ratio}")
    rng = np.random.default_rng(seed)
    a, c = (int(x) for x in rng.integers(1, PRIME, 2))
    b, d = (int(x) for x in rng.integers(0, PRIME, 2))
    n = int(np.prod(shape))
    return HashSpec(tuple(int(s) for s in shape), max(1, math.ceil(n / ratio)), a, b, c, d)


def hash_indices(spec: HashSpec) -> tuple[np.ndarray, np.ndarray]:
    """(bucket index int64 (n,), sign float32 (n,) of ±1) for every kernel position."""
    i = np.arange(spec.size, dtype=np.int64)
    # a, c < 2^31 and i < 2^32: every product fits in int64, as in the ONNX graph.
    index = ((spec.a * i + spec.b) % PRIME) % spec.buckets
    sign = 1.0 - 2.0 * (((spec.c * i + spec.d) % PRIME) % 2).astype(np.float32)
    return index, sign.astype(np.float32)


class HashedConv2d(nn.Module):
    """A Conv2d whose kernel is ``buckets[h(i)] · ξ(i)`` (same geometry as the conv it replaces).

    forward(x (N, C_in, H, W)) → (N, C_out, H', W') as the original convolution.
    """

    def __init__(self, conv: nn.Conv2d, spec: HashSpec) -> None:
        super().__init__()
        if tuple(conv.weight.shape) != spec.shape:
            raise InputError(f"expected a kernel of shape {spec.shape}, got {tuple(conv.weight.shape)}")
        self.spec = spec
        self.stride, self.padding = conv.stride, conv.padding
        self.dilation, self.groups = conv.dilation, conv.groups
        index, sign = hash_indices(spec)
        self.register_buffer("index", torch.from_numpy(index), persistent=False)
        self.register_buffer("sign", torch.from_numpy(sign), persistent=False)
        dense = conv.weight.detach().reshape(-1).float()
        sums = torch.zeros(spec.buckets).index_add_(0, self.index, dense * self.sign)
        counts = torch.bincount(self.index, minlength=spec.buckets).clamp_min(1).float()
        self.buckets = nn.Parameter(sums / counts)
        self.bias = None if conv.bias is None else nn.Parameter(conv.bias.detach().clone())

    def kernel(self) -> torch.Tensor:
        """The dense (C_out, C_in/groups, kh, kw) kernel the buckets stand for."""
        return (self.buckets[self.index] * self.sign).view(self.spec.shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.conv2d(x, self.kernel(), self.bias, self.stride, self.padding, self.dilation,
                        self.groups)


def hash_layers(net: nn.Module, ratio: float, layers: tuple[str, ...] = DEFAULT_LAYERS,
                seed: int = 0) -> dict[str, HashSpec]:
    """Replace ``net.fcn.head.<layer>`` (fc6, fc7) by ``HashedConv2d`` in place; returns the
    specs by layer name. Other layers: any Conv2d of ``net.fcn`` by its dotted path."""
    specs = {}
    for k, layer in enumerate(layers):
        path = f"head.{layer}" if layer in ("fc6", "fc7") else layer
        parent_path, _, attr = path.rpartition(".")
        try:
            parent = net.fcn.get_submodule(parent_path)
            conv = getattr(parent, attr)
        except AttributeError:
            raise InputError(f"--hash-layers: expected layers of the FCN such as fc6, fc7, got "
                             f"{layer!r}") from None
        if type(conv) is not nn.Conv2d:
            raise InputError(f"--hash-layers: expected {layer} to be a Conv2d, got "
                             f"{type(conv).__name__}")
        spec = hash_spec(tuple(conv.weight.shape), ratio, seed + k)
        setattr(parent, attr, HashedConv2d(conv, spec))
        specs[layer] = spec
    return specs


def dense_copy(net: nn.Module) -> nn.Module:
    """``net`` with every ``HashedConv2d`` turned back into a plain Conv2d holding its dense
    kernel (for tracing: the ONNX rewrite ``hashed_graph`` then puts the hashing back)."""
    import copy

    out = copy.deepcopy(net)
    for name, module in list(out.named_modules()):
        if isinstance(module, HashedConv2d):
            parent_path, _, attr = name.rpartition(".")
            parent = out.get_submodule(parent_path)
            shape = module.spec.shape
            conv = nn.Conv2d(shape[1] * module.groups, shape[0], tuple(shape[2:]),
                             stride=module.stride, padding=module.padding,
                             dilation=module.dilation, groups=module.groups,
                             bias=module.bias is not None)
            with torch.no_grad():
                conv.weight.copy_(module.kernel())
                if module.bias is not None:
                    conv.bias.copy_(module.bias)
            setattr(parent, attr, conv)
    return out


def hashed_graph(model: Any, specs: dict[str, HashSpec], buckets: dict[str, np.ndarray]) -> Any:
    """Rewrite an ``onnx.ModelProto`` traced from ``dense_copy(net)``: each hashed kernel's
    initializer becomes buckets + hash constants + in-graph reconstruction; returns the model.

    The exporter folds BatchNorm into the kernel (w' = s_c · w per output channel): the fold
    is kept as a separate per-channel Mul, so the stored buckets are the trained values.
    Kernels are found by shape (fc6 and fc7 shapes are unique in an FCN-8s).
    """
    from onnx import TensorProto, helper, numpy_helper

    graph = model.graph
    for layer, spec in specs.items():
        found = [i for i in graph.initializer if tuple(i.dims) == spec.shape
                 and i.data_type == TensorProto.FLOAT]
        if len(found) != 1:
            raise InputError(f"hashed {layer}: expected one kernel of shape {spec.shape} in the graph, "
                             f"got {len(found)}")
        init = found[0]
        folded = numpy_helper.to_array(init).reshape(spec.shape[0], -1)
        index, sign = hash_indices(spec)
        base = (buckets[layer][index] * sign).reshape(spec.shape[0], -1)
        scale = (folded * base).sum(1) / np.maximum((base * base).sum(1), 1e-30)
        if not np.allclose(folded, base * scale[:, None], rtol=1e-3, atol=1e-6):
            raise InputError(f"hashed {layer}: expected the traced kernel to be the hashed one up "
                             "to a per-channel scale, got another kernel")
        p, name = f"{layer}__hash", init.name
        const = {"buckets": buckets[layer].astype(np.float32),
                 "n": np.array(spec.size, np.int64), "zero": np.array(0, np.int64),
                 "one": np.array(1, np.int64), "a": np.array(spec.a, np.int64),
                 "b": np.array(spec.b, np.int64), "c": np.array(spec.c, np.int64),
                 "d": np.array(spec.d, np.int64), "prime": np.array(PRIME, np.int64),
                 "count": np.array(spec.buckets, np.int64), "two": np.array(2, np.int64),
                 "minus2": np.array(-2.0, np.float32), "onef": np.array(1.0, np.float32),
                 "shape": np.array(spec.shape, np.int64),
                 "scale": scale.astype(np.float32).reshape(-1, 1, 1, 1)}
        graph.initializer.remove(init)
        graph.initializer.extend(numpy_helper.from_array(v, f"{p}_{k}") for k, v in const.items())

        def node(op: str, inputs: list[str], output: str, p: str = p, **attrs: Any) -> Any:
            return helper.make_node(op, [f"{p}_{x}" for x in inputs], [output], **attrs)

        nodes = [
            node("Range", ["zero", "n", "one"], f"{p}_i"),
            node("Mul", ["i", "a"], f"{p}_ai"), node("Add", ["ai", "b"], f"{p}_aib"),
            node("Mod", ["aib", "prime"], f"{p}_h1"), node("Mod", ["h1", "count"], f"{p}_idx"),
            node("Gather", ["buckets", "idx"], f"{p}_values", axis=0),
            node("Mul", ["i", "c"], f"{p}_ci"), node("Add", ["ci", "d"], f"{p}_cid"),
            node("Mod", ["cid", "prime"], f"{p}_s1"), node("Mod", ["s1", "two"], f"{p}_bit"),
            node("Cast", ["bit"], f"{p}_bitf", to=TensorProto.FLOAT),
            node("Mul", ["bitf", "minus2"], f"{p}_m2"), node("Add", ["m2", "onef"], f"{p}_sign"),
            node("Mul", ["values", "sign"], f"{p}_signed"),
            node("Reshape", ["signed", "shape"], f"{p}_kernel"),
            node("Mul", ["kernel", "scale"], name),
        ]
        existing = list(graph.node)
        del graph.node[:]
        graph.node.extend(nodes + existing)
    return model


def distinct_magnitudes(net: nn.Module) -> dict[str, int]:
    """Distinct |weight| values of each hashed layer's dense kernel (≤ its bucket count)."""
    return {name: int(torch.unique(m.kernel().detach().abs()).numel())
            for name, m in net.named_modules() if isinstance(m, HashedConv2d)}


def hashed_buckets(net: nn.Module) -> dict[str, np.ndarray]:
    """The trained buckets of each hashed layer, by layer name (fc6, fc7 or dotted path)."""
    out = {}
    for name, m in net.named_modules():
        if isinstance(m, HashedConv2d):
            short = name.removeprefix("fcn.head.").removeprefix("fcn.")
            out[short] = m.buckets.detach().cpu().numpy().astype(np.float32)
    return out
