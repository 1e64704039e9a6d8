"""Strided ConvTranspose nodes of an ONNX graph rewritten as Conv → DepthToSpace → Slice.

FCN-8s upsamples its scores by learned transposed convolutions (2x, 2x and the final 8x,
kernel 2·stride). ONNX Runtime's ConvTranspose is a GEMM followed by a col2im scatter over
every output pixel and kernel tap; at 320x180 the final 8x layer alone was about a quarter of
the default model's FP32 time and half the time left in its INT8 graph (ORT node profile,
docs/export.md), and it does not shrink when the FCN is pruned. The same linear map is a
plain convolution at the input's resolution followed by a pixel shuffle (the "sub-pixel"
form of Shi et al. 2016), which both engines run as one dense GEMM and a copy.

The identity, per axis (stride s, kernel k = m·s, padding p, output padding 0): output
o = i·s + t − p of input i and tap t. Writing o + p = q·s + r with 0 ≤ r < s, the taps that
reach o are t = r + j·s for input i = q − j, j = 0 … m−1. So with the input padded by m−1 on
both sides, phase r of output block q is a cross-correlation with the taps
K[a] = w[r + (m−1−a)·s] (a = 0 … m−1) at position q; DepthToSpace (mode CRD) interleaves
the s² phases of every channel, and the ConvTranspose output is the slice [p_begin, end − p_end)
of that, because the padded result has (n + m − 1)·s samples against the ConvTranspose's
(n − 1)·s + m·s − p_begin − p_end. Exact in real arithmetic; in float32 each output is
the same m² products summed in another order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from edgeseg.errors import InputError


def _attributes(node: Any) -> dict[str, Any]:
    import onnx

    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def _constant_tensors(graph: Any) -> dict[str, Any]:
    """name → TensorProto of the initializers that are not graph inputs (a graph input may be
    fed another value), and of the outputs of Identity nodes over them (the tracer shares equal
    weights that way, e.g. two bilinear upsamplers before training). Not converted to arrays:
    only the rewritten nodes' weights are (fc6 of the thesis network alone is 58 MB)."""
    inputs = {i.name for i in graph.input}
    values = {i.name: i for i in graph.initializer if i.name not in inputs}
    for node in graph.node:  # topological order: a chain of Identities resolves in one pass
        if node.op_type == "Identity" and node.input[0] in values:
            values[node.output[0]] = values[node.input[0]]
    return values


def _names_read(graph: Any) -> set[str]:
    """Every tensor name a node of ``graph`` reads, subgraphs (If/Loop bodies) included."""
    read: set[str] = set()
    for node in graph.node:
        read.update(name for name in node.input if name)
        for attribute in node.attribute:
            subgraphs = ([attribute.g] if attribute.HasField("g") else []) + list(attribute.graphs)
            for sub in subgraphs:
                read |= _names_read(sub)
    return read


def rewritable(node: Any, weights: dict[str, Any]) -> bool:
    """Whether ``node`` is a 2-D ConvTranspose this module rewrites: weight (and bias, if any)
    constant, group 1, dilation 1, no output padding or output shape, explicit pads, one stride
    s ≥ 2 for both axes and kernel = m · s per axis (m ≥ 1)."""
    if node.op_type != "ConvTranspose" or node.input[1] not in weights:
        return False
    if len(node.input) > 2 and node.input[2] and node.input[2] not in weights:
        return False
    kernel = list(weights[node.input[1]].dims)
    att = _attributes(node)
    implicit_pads = att.get("auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET")
    if len(kernel) != 4 or att.get("group", 1) != 1 or implicit_pads:
        return False
    if any(d != 1 for d in att.get("dilations", [1, 1])) or any(att.get("output_padding", [0, 0])):
        return False
    if "output_shape" in att:
        return False
    strides = att.get("strides", [1, 1])
    if strides[0] != strides[1]:  # DepthToSpace has one block size
        return False
    for axis in range(2):
        s, k = strides[axis], kernel[2 + axis]
        if s < 2 or k % s:
            return False
    return all(p >= 0 for p in att.get("pads", [0, 0, 0, 0]))


def subpixel_kernel(weight: np.ndarray, strides: tuple[int, int]) -> np.ndarray:
    """ConvTranspose weight (C_in, C_out, m_y·s_y, m_x·s_x) → Conv weight
    (C_out·s_y·s_x, C_in, m_y, m_x), output channel c·s_y·s_x + r_y·s_x + r_x (CRD order):
    K[(c, r_y, r_x), i, a, b] = w[i, c, r_y + (m_y−1−a)·s_y, r_x + (m_x−1−b)·s_x]."""
    if weight.ndim != 4:
        raise InputError(f"subpixel_kernel: expected a (C_in, C_out, kh, kw) weight, got shape "
                         f"{weight.shape}")
    c_in, c_out, kh, kw = weight.shape
    sy, sx = strides
    if kh % sy or kw % sx:
        raise InputError(f"subpixel_kernel: expected kernel {kh}x{kw} to be a multiple of the "
                         f"stride {sy}x{sx}")
    my, mx = kh // sy, kw // sx
    # tap t = r + j·s with j = m−1−a: split each kernel axis as (j, r), then reverse j
    w = weight.reshape(c_in, c_out, my, sy, mx, sx)[:, :, ::-1, :, ::-1, :]
    # (i, c, a, r_y, b, r_x) → (c, r_y, r_x, i, a, b)
    return np.ascontiguousarray(w.transpose(1, 3, 5, 0, 2, 4).reshape(c_out * sy * sx, c_in, my, mx))


def rewrite_conv_transposes(model: Any) -> tuple[Any, int]:
    """A copy of ``model`` (onnx.ModelProto) with every ``rewritable`` ConvTranspose replaced
    by Conv (pads m−1) → DepthToSpace (CRD) → Slice, and the number rewritten. Other nodes,
    the metadata and the opset are kept (DepthToSpace CRD needs opset ≥ 11)."""
    import onnx
    from onnx import helper, numpy_helper

    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), 0)
    if opset < 11:
        raise InputError(f"rewrite_conv_transposes: expected opset ≥ 11 (DepthToSpace CRD), got {opset}")
    out = onnx.ModelProto()
    out.CopyFrom(model)
    graph = out.graph
    weights = _constant_tensors(graph)
    new_nodes = []
    replaced: set[str] = set()  # the weight and bias names the rewritten nodes read
    count = 0
    for node in graph.node:
        if not rewritable(node, weights):
            new_nodes.append(node)
            continue
        count += 1
        replaced.update(name for name in node.input[1:] if name)
        att = _attributes(node)
        strides = tuple(att.get("strides", [1, 1]))
        pads = att.get("pads", [0, 0, 0, 0])
        w = numpy_helper.to_array(weights[node.input[1]])
        sy, sx = strides
        my, mx = w.shape[2] // sy, w.shape[3] // sx
        base = node.name or node.output[0]
        kernel_name = f"{base}/subpixel_weight"
        graph.initializer.append(numpy_helper.from_array(
            subpixel_kernel(w, strides).astype(w.dtype), kernel_name))
        conv_inputs = [node.input[0], kernel_name]
        if len(node.input) > 2 and node.input[2]:
            bias = numpy_helper.to_array(weights[node.input[2]])
            bias_name = f"{base}/subpixel_bias"
            graph.initializer.append(numpy_helper.from_array(np.repeat(bias, sy * sx), bias_name))
            conv_inputs.append(bias_name)
        phases, shuffled = f"{base}/subpixel_phases", f"{base}/subpixel_shuffled"
        new_nodes.append(helper.make_node(
            "Conv", conv_inputs, [phases], name=f"{base}/subpixel_Conv",
            kernel_shape=[my, mx], pads=[my - 1, mx - 1, my - 1, mx - 1], strides=[1, 1]))
        new_nodes.append(helper.make_node("DepthToSpace", [phases], [shuffled],
                                          name=f"{base}/subpixel_DepthToSpace", blocksize=sy, mode="CRD"))
        # [p_begin, −p_end) on H and W; p_end = 0 keeps the axis to its end (INT64 max)
        big = np.iinfo(np.int64).max
        starts = np.array([pads[0], pads[1]], np.int64)
        ends = np.array([-pads[2] if pads[2] else big, -pads[3] if pads[3] else big], np.int64)
        names = [f"{base}/subpixel_{n}" for n in ("starts", "ends", "axes")]
        for name, value in zip(names, (starts, ends, np.array([2, 3], np.int64))):
            graph.initializer.append(numpy_helper.from_array(value, name))
        new_nodes.append(helper.make_node("Slice", [shuffled, *names], [node.output[0]],
                                          name=f"{base}/subpixel_Slice"))
    if not count:
        return out, 0
    del graph.node[:]
    graph.node.extend(new_nodes)
    _drop_unread(graph, replaced)
    return out, count


def _drop_unread(graph: Any, candidates: set[str]) -> None:
    """Remove the Identity nodes and initializers among the rewritten weights' producers
    (``candidates`` and what they were made of) that nothing reads any more — subgraphs and
    graph outputs count as readers; anything else in the graph stays as it was."""
    outputs = {o.name for o in graph.output}
    while True:
        read = _names_read(graph) | outputs
        dead = [n for n in graph.node if n.op_type == "Identity" and n.output[0] in candidates
                and n.output[0] not in read]
        if not dead:
            break
        for node in dead:
            candidates.add(node.input[0])  # its source may be unread now: the next round sees it
            graph.node.remove(node)
    read = _names_read(graph) | outputs
    keep = [i for i in graph.initializer if i.name in read or i.name not in candidates]
    del graph.initializer[:]
    graph.initializer.extend(keep)
