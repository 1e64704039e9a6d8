"""Unstructured magnitude pruning with a gradual schedule and fine-tuning (Han et al. 2015),
and its storage: pruned weights as packed keep-bits + the kept values, rebuilt in the graph.

The schedule is Zhu & Gupta's cubic ramp s_t = s · (1 − (1 − t/T_ramp)³), raised every
``T_ramp/10`` steps over the first ``compress.prune_ramp_fraction`` of the step budget, then
held at ``s`` while fine-tuning continues until the validation loss stops falling; the masks
are kept (a weight once pruned stays pruned) and re-applied after every optimiser step. Without fine-tuning
the net is pruned once. Sparsity counts the prunable weights: every ``Conv2d`` kernel of the
FCN (not biases, BatchNorm, the upsamplers or the CRF). The default scope is global: ranked
over all layers together, the small early layers lose less than the big late ones (on the
default model at 80 %: conv1_1 24 %, conv5/fc6 83–84 %), as Han et al. found by sensitivity;
the same 80 % in every layer took the default model from mIU 0.78 to 0.19 after 30
fine-tuning steps.

Storage: a dense zero costs 4 bytes in ONNX. ``store_sparse`` replaces each mostly-zero
initializer by its keep-mask packed 8 per byte and the non-zero float32 values, and rebuilds
the dense tensor in the graph with standard ops (BitShift, Cast, CumSum, Gather, Where); ONNX
Runtime folds them once at session start. It saves file size, not time: the convolutions stay
dense (the manifest measures both).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, Literal

import numpy as np
import torch

from edgeseg.compress.pruning import magnitude_prune_masks
from edgeseg.errors import InputError

Scope = Literal["global", "layer"]


def prunable_weights(net: torch.nn.Module) -> Iterator[tuple[str, torch.nn.Parameter]]:
    """(name, weight) of every Conv2d kernel in ``net.fcn`` (ConvTranspose2d excluded)."""
    for name, module in net.fcn.named_modules():
        if type(module) is torch.nn.Conv2d:
            yield f"fcn.{name}.weight", module.weight


def sparsity(net: torch.nn.Module) -> float:
    """Fraction of exactly-zero entries over the prunable weights."""
    total = zeros = 0
    for _, weight in prunable_weights(net):
        total += weight.numel()
        zeros += int((weight == 0).sum())
    return zeros / max(total, 1)


def cubic_schedule(target: float, ramp_steps: int, every: int | None = None) -> Callable[[int], float]:
    """Sparsity after step t (0-based count of steps done): Zhu & Gupta's cubic ramp
    s(t) = target · (1 − (1 − t/ramp)³), raised every ``every`` steps (default ramp/10),
    reaching ``target`` at ``ramp_steps`` and staying there."""
    ramp = max(1, int(ramp_steps))
    every = max(1, ramp // 10 if every is None else every)

    def at(t: int) -> float:
        if t >= ramp:
            return target
        t = (t // every) * every
        return target * (1.0 - (1.0 - t / ramp) ** 3)

    return at


class MagnitudePruner:
    """Keep-masks for the prunable weights of ``net`` and their application.

    ``prune_to(s)`` recomputes masks at sparsity ``s`` among the weights still kept: a weight
    once pruned stays pruned (the new mask is ANDed with the old one), as in gradual pruning;
    ``apply()`` re-zeroes pruned weights after an optimiser step. ``state()`` /
    ``load_state()`` carry the masks and the current sparsity across an interrupted
    fine-tuning (``edgeseg.compress.finetune.Resumable``).
    """

    def __init__(self, net: torch.nn.Module, scope: Scope = "global") -> None:
        if scope not in ("global", "layer"):
            raise InputError(f"--prune-scope: expected 'global' or 'layer', got {scope!r}")
        self.params = dict(prunable_weights(net))
        self.scope = scope
        self.masks: dict[str, torch.Tensor] = {}
        self.current = 0.0

    @torch.no_grad()
    def prune_to(self, target: float) -> None:
        # Pruned weights count as magnitude 0, the lowest: at a rising target they are the
        # first ones pruned again, and the AND with the old mask makes "stays pruned" exact.
        arrays = {}
        for name, param in self.params.items():
            values = np.abs(param.detach().cpu().numpy())
            if name in self.masks:
                values = np.where(self.masks[name].numpy(), values, 0.0)
            arrays[name] = values
        masks = magnitude_prune_masks(arrays, target, scope=self.scope)
        self.masks = {n: torch.from_numpy(m & self.masks[n].numpy() if n in self.masks else m)
                      for n, m in masks.items()}
        self.current = target
        self.apply()

    @torch.no_grad()
    def apply(self) -> None:
        for name, mask in self.masks.items():
            self.params[name].mul_(mask.to(self.params[name].dtype))

    def state(self) -> dict[str, Any]:
        return {"masks": dict(self.masks), "current": self.current}

    def load_state(self, state: dict[str, Any]) -> None:
        self.masks = dict(state["masks"])
        self.current = float(state["current"])
        self.apply()


def magnitude_prune(net: torch.nn.Module, target: float, *, scope: Scope = "global",
                    finetune: Callable[..., Any] | None = None, steps: int = 0,
                    ramp_fraction: float = 0.5) -> tuple[float, Any]:
    """Prune ``net`` in place to ``target`` sparsity with gradual magnitude pruning over the
    fine-tuning; returns (achieved sparsity, what ``finetune`` returned or None).

    finetune(after_step=…, steps=…, resumable=…, stop_from_step=…): runs the fine-tuning
    (``edgeseg.compress.finetune.finetune`` bound to its data), calling ``after_step(step)``
    after each optimiser step, where the cubic schedule raises the sparsity until
    ``ramp_fraction · steps`` and the masks are re-applied; validation may stop the run only
    after the ramp (``stop_from_step``). Without it (or ``steps == 0``) the net is pruned once.
    """
    if not 0.0 <= target < 1.0:
        raise InputError(f"--prune: expected a sparsity in [0, 1), got {target}")
    pruner = MagnitudePruner(net, scope)
    if finetune is None or steps <= 0:
        pruner.prune_to(target)
        return sparsity(net), None
    ramp = max(1, int(round(ramp_fraction * steps)))
    schedule = cubic_schedule(target, ramp)
    pruner.prune_to(schedule(0))

    def after_step(step: int) -> None:
        wanted = schedule(step)
        if wanted != pruner.current:
            pruner.prune_to(wanted)
        else:
            pruner.apply()

    result = finetune(after_step=after_step, steps=steps, resumable=pruner, stop_from_step=ramp)
    pruner.prune_to(target)  # exact final sparsity whatever the schedule's rounding or the stop
    return sparsity(net), result


# Initializers smaller than this stay dense (the mask and the rebuild ops would cost more).
MIN_SPARSE_ELEMENTS = 4096


def store_sparse(model: Any, *, min_zero_fraction: float = 0.3,
                 min_elements: int = MIN_SPARSE_ELEMENTS) -> Any:
    """Replace mostly-zero float32 initializers of an ``onnx.ModelProto`` by packed keep-bits +
    non-zero values, rebuilt in the graph with standard ops; returns the model (changed in place).

    Per tensor of n elements with k non-zeros: n/8 + 4k bytes instead of 4n.
    """
    from onnx import TensorProto, helper, numpy_helper

    graph = model.graph
    added_nodes, added_inits, removed = [], [], []
    for init in graph.initializer:
        if init.data_type != TensorProto.FLOAT or int(np.prod(init.dims)) < min_elements:
            continue
        dense = numpy_helper.to_array(init)
        keep = dense.reshape(-1) != 0
        if 1.0 - keep.mean() < min_zero_fraction or not keep.any():
            continue
        name, n = init.name, keep.size
        p = f"{name}__sparse"
        # Bit j of byte b is element 8b + j; (byte << (7 - j)) >> 7 extracts it in uint8.
        packed = np.packbits(keep, bitorder="little")
        added_inits += [
            numpy_helper.from_array(packed, f"{p}_bits"),
            numpy_helper.from_array(dense.reshape(-1)[keep].astype(np.float32), f"{p}_values"),
            numpy_helper.from_array(np.arange(7, -1, -1, dtype=np.uint8)[None], f"{p}_shl"),
            numpy_helper.from_array(np.full((1, 8), 7, np.uint8), f"{p}_shr"),
            numpy_helper.from_array(np.array([-1], np.int64), f"{p}_flat"),
            numpy_helper.from_array(np.array([0], np.int64), f"{p}_zero"),
            numpy_helper.from_array(np.array([n], np.int64), f"{p}_n"),
            numpy_helper.from_array(np.array([0], np.int64), f"{p}_axis0"),
            numpy_helper.from_array(np.array(dense.shape, np.int64), f"{p}_shape"),
        ]
        added_nodes += [
            helper.make_node("Unsqueeze", [f"{p}_bits", f"{p}_zero_axis1"], [f"{p}_col"]),
            helper.make_node("BitShift", [f"{p}_col", f"{p}_shl"], [f"{p}_l"], direction="LEFT"),
            helper.make_node("BitShift", [f"{p}_l", f"{p}_shr"], [f"{p}_bit"], direction="RIGHT"),
            helper.make_node("Reshape", [f"{p}_bit", f"{p}_flat"], [f"{p}_bitflat"]),
            helper.make_node("Slice", [f"{p}_bitflat", f"{p}_zero", f"{p}_n", f"{p}_axis0"],
                             [f"{p}_bitn"]),
            helper.make_node("Cast", [f"{p}_bitn"], [f"{p}_mask"], to=TensorProto.BOOL),
            # The k-th kept element is values[k]: its index is the running count of keep-bits
            # minus one (CumSum, not NonZero + ScatterND, which ONNX Runtime does not fold).
            helper.make_node("Cast", [f"{p}_bitn"], [f"{p}_count1"], to=TensorProto.INT64),
            helper.make_node("CumSum", [f"{p}_count1", f"{p}_zero_scalar"], [f"{p}_cum"]),
            helper.make_node("Sub", [f"{p}_cum", f"{p}_one"], [f"{p}_pos"]),
            helper.make_node("Max", [f"{p}_pos", f"{p}_zero"], [f"{p}_pos0"]),
            helper.make_node("Gather", [f"{p}_values", f"{p}_pos0"], [f"{p}_gathered"], axis=0),
            helper.make_node("Where", [f"{p}_mask", f"{p}_gathered", f"{p}_zerof"], [f"{p}_full"]),
            helper.make_node("Reshape", [f"{p}_full", f"{p}_shape"], [name]),
        ]
        added_inits += [numpy_helper.from_array(np.array(0, np.int64), f"{p}_zero_scalar"),
                        numpy_helper.from_array(np.array([1], np.int64), f"{p}_one"),
                        numpy_helper.from_array(np.array([0.0], np.float32), f"{p}_zerof")]
        added_inits.append(numpy_helper.from_array(np.array([1], np.int64), f"{p}_zero_axis1"))
        removed.append(init)
    for init in removed:
        graph.initializer.remove(init)
    graph.initializer.extend(added_inits)
    # Rebuild nodes first: a topologically sorted graph lists producers before consumers.
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(added_nodes + nodes)
    return model
