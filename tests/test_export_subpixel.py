"""The ConvTranspose → Conv + DepthToSpace rewrite of export/subpixel.py against torch's
conv_transpose2d (an independent implementation of the same map), the nodes it must leave
alone, the exported FCN's graph, and the INT8 rule that keeps the first layer and the
rewritten upsamplers FP32 in both the ONNX quantiser and the QAT simulation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F
from onnx import TensorProto, helper, numpy_helper

from edgeseg.compress.int8 import MIN_INT8_INPUT_CHANNELS, fp32_convs
from edgeseg.compress.qat import quantised_convs
from edgeseg.config.loader import load_profile
from edgeseg.export.onnx_graph import export_onnx
from edgeseg.export.subpixel import rewrite_conv_transposes, subpixel_kernel
from edgeseg.model import build_model_from_profile


@pytest.fixture
def tiny_net():
    """An RGB-H FCN + CRF at 1/8 width: conv1_1 has 3 input channels, conv1_2 8."""
    profile = load_profile("net_i", ["model.width_multiplier=0.125"])
    torch.manual_seed(0)
    return build_model_from_profile(profile).eval(), profile


def _conv_transpose_model(weight: np.ndarray, bias: np.ndarray | None, h: int, w: int,
                          **attributes) -> onnx.ModelProto:
    inputs = ["x", "w"] + (["b"] if bias is not None else [])
    inits = [numpy_helper.from_array(weight, "w")]
    if bias is not None:
        inits.append(numpy_helper.from_array(bias, "b"))
    graph = helper.make_graph(
        [helper.make_node("ConvTranspose", inputs, ["y"], name="/up/ConvTranspose", **attributes)],
        "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, weight.shape[0], h, w])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", "c", "h", "w"])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def _run(model: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    onnx.checker.check_model(model, full_check=True)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(None, {"x": x})[0]


@pytest.mark.parametrize("stride, multiple, pad, bias, c_in, c_out, h, w", [
    (8, 2, 4, False, 6, 6, 5, 7),    # FCN-8s' upscore8
    (2, 2, 1, False, 6, 6, 3, 4),    # upscore2 / upscore_pool4
    (2, 2, 0, True, 3, 5, 4, 3),     # no padding: the whole axis kept
    (4, 3, 5, True, 2, 3, 2, 6),     # three taps per phase, pad past one stride
    (3, 1, 1, False, 4, 2, 6, 5),    # kernel = stride: each output from one input
    (2, 2, (1, 0, 2, 1), True, 3, 2, 4, 5),  # pads differ per axis and end (y0, x0, y1, x1)
])
def test_rewrite_matches_torch_conv_transpose(stride, multiple, pad, bias, c_in, c_out, h, w):
    rng = np.random.default_rng(stride * 10 + multiple)
    k = multiple * stride
    weight = rng.normal(size=(c_in, c_out, k, k)).astype(np.float32)
    b = rng.normal(size=c_out).astype(np.float32) if bias else None
    x = rng.normal(size=(1, c_in, h, w)).astype(np.float32)
    pads = list(pad) if isinstance(pad, tuple) else [pad] * 4
    model = _conv_transpose_model(weight, b, h, w, strides=[stride, stride], pads=pads,
                                  kernel_shape=[k, k])
    rewritten, count = rewrite_conv_transposes(model)
    assert count == 1
    assert {n.op_type for n in rewritten.graph.node} == {"Conv", "DepthToSpace", "Slice"}
    assert "w" not in {i.name for i in rewritten.graph.initializer}  # the old kernel is gone
    # torch pads symmetrically: the unpadded map, cropped by the pads (ONNX: y0, x0, y1, x1)
    full = F.conv_transpose2d(torch.from_numpy(x), torch.from_numpy(weight),
                              None if b is None else torch.from_numpy(b), stride=stride).numpy()
    expected = full[:, :, pads[0]:full.shape[2] - pads[2], pads[1]:full.shape[3] - pads[3]]
    got = _run(rewritten, x)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(_run(model, x), expected, rtol=1e-5, atol=1e-5)  # the graph itself


def test_subpixel_kernel_by_hand():
    """One input and one output channel, stride 2, kernel 4: phase r of the output takes taps
    (w[r + 2], w[r]) from inputs (q − 1, q), so K[(r_y, r_x)] is w's [r + 2, r] rows and
    columns in that order."""
    w = np.arange(16, dtype=np.float32).reshape(1, 1, 4, 4)
    k = subpixel_kernel(w, (2, 2))
    assert k.shape == (4, 1, 2, 2)
    np.testing.assert_array_equal(k[0, 0], [[10, 8], [2, 0]])    # r = (0, 0): rows/cols (2, 0)
    np.testing.assert_array_equal(k[1, 0], [[11, 9], [3, 1]])    # r = (0, 1): cols (3, 1)
    np.testing.assert_array_equal(k[2, 0], [[14, 12], [6, 4]])   # r = (1, 0): rows (3, 1)
    np.testing.assert_array_equal(k[3, 0], [[15, 13], [7, 5]])


def test_rewrite_matches_torch_with_a_kernel_of_other_taps_per_axis():
    """Kernel 4x2 at stride 2: two taps per phase down, one across (m_y 2, m_x 1)."""
    rng = np.random.default_rng(11)
    weight = rng.normal(size=(3, 2, 4, 2)).astype(np.float32)
    x = rng.normal(size=(1, 3, 5, 4)).astype(np.float32)
    model = _conv_transpose_model(weight, None, 5, 4, strides=[2, 2], pads=[1, 0, 1, 0],
                                  kernel_shape=[4, 2])
    rewritten, count = rewrite_conv_transposes(model)
    assert count == 1
    expected = F.conv_transpose2d(torch.from_numpy(x), torch.from_numpy(weight), stride=2,
                                  padding=(1, 0)).numpy()
    np.testing.assert_allclose(_run(rewritten, x), expected, rtol=1e-5, atol=1e-5)


def _graph(nodes, inits, inputs=(), outputs=("y",)):
    value = [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 2, 3, 3])]
    value += [helper.make_tensor_value_info(n, TensorProto.FLOAT, list("abcd")) for n in inputs]
    outs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, list("abcd")) for n in outputs]
    return helper.make_model(helper.make_graph(nodes, "g", value, outs, inits),
                             opset_imports=[helper.make_opsetid("", 17)])


def _up(weight_name, bias_name=None, out="y"):
    inputs = ["x", weight_name] + ([bias_name] if bias_name else [])
    return helper.make_node("ConvTranspose", inputs, [out], strides=[2, 2], pads=[1] * 4,
                            kernel_shape=[4, 4])


W = numpy_helper.from_array(np.ones((2, 2, 4, 4), np.float32), "w0")


def test_rewrite_resolves_identity_chains_and_removes_them_with_the_old_weight():
    model = _graph([helper.make_node("Identity", ["w0"], ["w1"]),
                    helper.make_node("Identity", ["w1"], ["w2"]), _up("w2")], [W])
    rewritten, count = rewrite_conv_transposes(model)
    assert count == 1
    assert [n.op_type for n in rewritten.graph.node] == ["Conv", "DepthToSpace", "Slice"]
    assert "w0" not in {i.name for i in rewritten.graph.initializer}


def test_rewrite_keeps_what_something_else_still_reads():
    """An Identity of the weight that is also a graph output, or read inside an If branch,
    stays with its initializer."""
    branch = helper.make_graph([helper.make_node("Identity", ["w1"], ["b"])], "branch", [],
                               [helper.make_tensor_value_info("b", TensorProto.FLOAT, list("abcd"))])
    condition = numpy_helper.from_array(np.array(True), "cond")
    as_output = _graph([helper.make_node("Identity", ["w0"], ["w1"]), _up("w1")], [W],
                       outputs=("y", "w1"))
    in_branch = _graph([helper.make_node("Identity", ["w0"], ["w1"]), _up("w1"),
                        helper.make_node("If", ["cond"], ["z"], then_branch=branch,
                                         else_branch=branch)], [W, condition], outputs=("y", "z"))
    for model in (as_output, in_branch):
        rewritten, count = rewrite_conv_transposes(model)
        assert count == 1
        assert "Identity" in [n.op_type for n in rewritten.graph.node]
        assert "w0" in {i.name for i in rewritten.graph.initializer}
        onnx.checker.check_model(rewritten, full_check=True)


def test_rewrite_leaves_weights_and_biases_that_are_graph_inputs_alone():
    """An initializer listed as a graph input is a default the caller may override, and a
    bias fed at run time is no constant: neither node is rewritten (nor refused)."""
    weight_input = _graph([_up("w0")], [W], inputs=("w0",))
    bias_input = _graph([_up("w0", "bias")], [W], inputs=("bias",))
    for model in (weight_input, bias_input):
        rewritten, count = rewrite_conv_transposes(model)
        assert count == 0 and rewritten.SerializeToString() == model.SerializeToString()


@pytest.mark.parametrize("attributes, kernel", [
    ({"strides": [2, 2], "pads": [1] * 4, "group": 2}, 4),
    ({"strides": [2, 2], "pads": [1] * 4, "dilations": [2, 2]}, 4),
    ({"strides": [2, 2], "pads": [1] * 4, "output_padding": [1, 1]}, 4),
    ({"strides": [2, 2], "pads": [1] * 4}, 3),             # kernel not a multiple of the stride
    ({"strides": [2, 3], "pads": [1] * 4}, 6),             # unequal strides
    ({"strides": [1, 1], "pads": [1] * 4}, 3),             # no upsampling
    ({"strides": [2, 2], "auto_pad": "SAME_UPPER"}, 4),    # implicit pads
    ({"strides": [2, 2], "pads": [1] * 4, "output_shape": [6, 6]}, 4),
])
def test_rewrite_leaves_other_conv_transposes_alone(attributes, kernel):
    groups = attributes.get("group", 1)
    weight = np.ones((4, 4 // groups, kernel, kernel), np.float32)
    model = _conv_transpose_model(weight, None, 3, 3, kernel_shape=[kernel, kernel], **attributes)
    rewritten, count = rewrite_conv_transposes(model)
    assert count == 0
    assert rewritten.SerializeToString() == model.SerializeToString()


def test_exported_fcn_has_no_conv_transpose_and_matches_torch(tmp_path: Path, tiny_net):
    net, profile = tiny_net
    report = export_onnx(net, profile, tmp_path / "net.onnx", crf="stage", verify=True,
                         frames=_frames(net))
    model = onnx.load(str(report.path))
    ops = [n.op_type for n in model.graph.node]
    assert "ConvTranspose" not in ops and ops.count("DepthToSpace") == 3
    read = {name for node in model.graph.node for name in node.input}
    assert all(i.name in read for i in model.graph.initializer)  # nothing left dangling
    assert all(o in read or o == "scores" for n in model.graph.node for o in n.output)
    assert report.parity is not None and report.parity.argmax_agreement == 1.0
    assert report.parity.max_rel_diff < 1e-5


def _frames(net):
    from edgeseg.export.parity import NetFrame

    rng = np.random.default_rng(3)
    depth = (rng.normal(size=(net.depth_channels, 37, 53)) * 50).astype(np.float32) \
        if net.depth_channels else None
    return [NetFrame("r", (rng.normal(size=(3, 37, 53)) * 50).astype(np.float32), depth,
                     np.zeros((37, 53), np.uint8))]


def test_int8_keeps_the_first_layer_and_the_upsamplers_fp32_as_qat_simulates(tmp_path: Path,
                                                                               tiny_net):
    """The ONNX quantiser's FP32 list and QAT's simulated convolutions are one rule: the
    convolutions quantised in the graph are exactly the modules QAT fake-quantises."""
    net, profile = tiny_net
    report = export_onnx(net, profile, tmp_path / "net.onnx", crf="stage")
    model = onnx.load(str(report.path))
    kept = set(fp32_convs(model))
    convs = [n for n in model.graph.node if n.op_type == "Conv"]
    quantised = {n.name for n in convs} - kept
    simulated = {f"/fcn/{name.replace('.', '/')}/Conv" for name, _ in quantised_convs(net, net.num_classes)}
    assert quantised == simulated and quantised
    kernels = {i.name: list(i.dims) for i in model.graph.initializer}
    first = [n.name for n in convs if kernels[n.input[1]][1] < MIN_INT8_INPUT_CHANNELS]
    assert first and set(first) <= kept  # the 3-channel first layer
    upsamplers = [n.name for n in convs if "subpixel" in n.name]
    assert len(upsamplers) == 3 and set(upsamplers) <= kept


def test_fp32_convs_by_hand():
    """A hand-built graph with 12 classes, so that no rule stands in for another: the 3-channel
    first conv and the 12-channel sub-pixel conv that feeds DepthToSpace stay FP32 (the latter
    has ≥ 8 inputs: only the DepthToSpace rule keeps it), the classifier into the 12 classes
    stays FP32, the 16 → 16 conv is quantised."""
    def conv(name, x, y, c_out, c_in):
        return helper.make_node("Conv", [x, f"{name}.w"], [y], name=f"/fcn/{name}/Conv",
                                kernel_shape=[1, 1]), numpy_helper.from_array(
            np.ones((c_out, c_in, 1, 1), np.float32), f"{name}.w")
    parts = [conv("first", "x", "a", 16, 3), conv("middle", "a", "b", 16, 16),
             conv("classifier", "b", "c", 12, 16), conv("subpixel", "c", "d", 48, 12)]
    nodes = [p[0] for p in parts] + [helper.make_node("DepthToSpace", ["d"], ["scores"], blocksize=2,
                                                      mode="CRD")]
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 4, 4])
    scores = helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 12, 8, 8])
    graph = helper.make_graph(nodes, "g", [x], [scores], [p[1] for p in parts])
    kept = fp32_convs(helper.make_model(graph))
    assert sorted(kept) == ["/fcn/classifier/Conv", "/fcn/first/Conv", "/fcn/subpixel/Conv"]
