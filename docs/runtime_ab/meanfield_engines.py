"""The CRF stage's grid mean field in numpy against the same loop as an ONNX graph run by ONNX
Runtime and OpenVINO, interleaved in one process; and the batched products it is made of.

    python docs/runtime_ab/meanfield_engines.py ITERATIONS ROUNDS

The graph repeats ``SeparableCRF._grid_pairwise``'s iteration with its own operators
(clamp, exp, normalise, the row and column products of the bilateral pass, the mix) for
ITERATIONS iterations, static shapes, the line kernels given as inputs (computed by numpy).
Inputs: the bundled stage model's first synthetic 960x540 profile frame (grid 80x45, 6
classes; its spatial filter is an identity, so the graph has none). Prints the medians of
numpy's loop (its time with the kernels less the kernels' alone) and of each engine's run,
every runner once per round, and the largest difference of the pairwise term. Then one
iteration's two batched products in their layout and others, against one product of the
same size: where the loop's time goes. Needs the ``train`` extra (onnx); ``openvino``
optional.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime.crf import SeparableCRF, _block_mean, _line_kernels, _planes_block_mean


def grid_inputs(iterations: int):
    """(crf, unary_g (C, h, w), feats (h, w, K)) of the first profile frame."""
    seg = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=2, engine="onnxruntime"))
    frame = next(iter(synthetic_frames(1, 960, 540, seed=0)))
    work = seg._infer(seg._prepare(frame))
    crf = SeparableCRF(replace(seg.metadata.crf.config, iterations_infer=iterations),
                       seg.metadata.crf.parameters)
    cfg, f = crf.config, crf.config.downsample
    unary_g = _planes_block_mean(work.scores, f)
    feats = _block_mean(work.small.rgb.astype(np.float32), f) / np.float32(cfg.theta_beta)
    if cfg.use_height:
        height = work.net_input.preprocessed.encoded.image_u8[..., 0].astype(np.float32)
        scaled = _block_mean(height, f) / np.float32(cfg.theta_height)
        feats = np.concatenate([feats, scaled[..., None]], -1)
    return crf, unary_g, np.ascontiguousarray(feats, np.float32)


def kernels(crf: SeparableCRF, feats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The row kernels (h, w, w) and the normalised column kernels (w, h, h), as the stage."""
    theta = crf.config.grid_theta_alpha
    rows = _line_kernels(feats, theta)
    cols = _line_kernels(np.ascontiguousarray(feats.transpose(1, 0, 2)), theta)
    row_sums = np.matmul(np.ones((1, rows.shape[1]), np.float32), rows)
    cols /= np.matmul(np.ascontiguousarray(row_sums.transpose(2, 1, 0)), cols)
    return rows, cols


def meanfield_graph(c: int, h: int, w: int, iterations: int, bias: np.ndarray) -> bytes:
    """The iteration loop as ONNX: inputs first, base (C, h, w), rows, cols, mix (C, 2(C−1))."""
    k = c - 1
    init = [numpy_helper.from_array(np.asarray(v), n) for n, v in (
        ("floor", np.float32(-27.6)), ("k0", np.array([0], np.int64)), ("k1", np.array([k], np.int64)),
        ("axis0", np.array([0], np.int64)), ("flat", np.array([2 * k, -1], np.int64)),
        ("chw", np.array([c, h, w], np.int64)), ("bias", bias[:, None, None].astype(np.float32)))]
    nodes = []
    for i in range(iterations):
        p = f"i{i}_"
        logits = "first"
        if i:
            nodes.append(helper.make_node("Sub", ["base", f"pairwise{i - 1}"], [p + "logits"]))
            logits = p + "logits"
        nodes += [helper.make_node("Max", [logits, "floor"], [p + "clamped"]),
                  helper.make_node("Exp", [p + "clamped"], [p + "e"]),
                  helper.make_node("ReduceSum", [p + "e", "axis0"], [p + "total"], keepdims=1),
                  helper.make_node("Slice", [p + "e", "k0", "k1", "axis0"], [p + "ek"]),
                  helper.make_node("Div", [p + "ek", p + "total"], [p + "q"]),
                  helper.make_node("Transpose", [p + "q"], [p + "q_rows"], perm=[1, 0, 2]),
                  helper.make_node("MatMul", [p + "q_rows", "rows"], [p + "across"]),
                  helper.make_node("Transpose", [p + "across"], [p + "across_t"], perm=[2, 1, 0]),
                  helper.make_node("MatMul", [p + "across_t", "cols"], [p + "down"]),
                  helper.make_node("Transpose", [p + "down"], [p + "bilateral"], perm=[1, 2, 0]),
                  helper.make_node("Concat", [p + "bilateral", p + "q"], [p + "messages"], axis=0),
                  helper.make_node("Reshape", [p + "messages", "flat"], [p + "messages2d"]),
                  helper.make_node("MatMul", ["mix", p + "messages2d"], [p + "mixed"]),
                  helper.make_node("Reshape", [p + "mixed", "chw"], [f"pairwise{i}"])]
    nodes.append(helper.make_node("Add", [f"pairwise{iterations - 1}", "bias"], ["pairwise"]))
    shapes = {"first": [c, h, w], "base": [c, h, w], "rows": [h, w, w], "cols": [w, h, h], "mix": [c, 2 * k]}
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, s) for n, s in shapes.items()]
    graph = helper.make_graph(nodes, "meanfield", inputs,
                              [helper.make_tensor_value_info("pairwise", TensorProto.FLOAT, [c, h, w])], init)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    onnx.checker.check_model(model)
    return model.SerializeToString()


def median_ms(fn, rounds: int) -> float:
    fn()
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1e3


def main() -> int:
    iterations, rounds = int(sys.argv[1]), int(sys.argv[2])
    crf, unary_g, feats = grid_inputs(iterations)
    if not crf._spatial_identity:
        raise SystemExit("this model's spatial filter acts; the graph has none")
    c, h, w = unary_g.shape
    rows, cols = kernels(crf, feats)
    first = unary_g - unary_g.max(axis=0, keepdims=True)
    feed = {"first": first, "base": first - crf._mix_bias[:, None, None], "rows": rows, "cols": cols,
            "mix": crf._mix}
    reference = crf._grid_pairwise(unary_g, feats)
    graph = meanfield_graph(c, h, w, iterations, crf._mix_bias)
    runners = {}
    import onnxruntime as ort
    for threads in (1, 2):
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
        session = ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])
        runners[f"ONNX Runtime, {threads} thread(s)"] = lambda s=session: s.run(None, feed)[0]
    try:
        import openvino as ov
        path = Path(tempfile.mkdtemp()) / "meanfield.onnx"
        path.write_bytes(graph)
        core = ov.Core()
        for threads in (1, 2):
            compiled = core.compile_model(str(path), "CPU", {"INFERENCE_NUM_THREADS": threads,
                                                             "INFERENCE_PRECISION_HINT": "f32"})
            request = compiled.create_infer_request()
            values = [feed[n] for n in ("first", "base", "rows", "cols", "mix")]
            runners[f"OpenVINO f32, {threads} thread(s)"] = (
                lambda r=request, v=values: (r.infer(v), r.get_output_tensor(0).data.copy())[1])
    except ImportError:
        print("openvino not installed: its rows skipped")
    runners = {"numpy (with the kernels)": lambda: crf._grid_pairwise(unary_g, feats),
               "numpy kernels alone": lambda: kernels(crf, feats), **runners}
    print(f"load average {os.getloadavg()}; grid {w}x{h}, {c} classes, {iterations} iterations")
    for run in runners.values():
        run()
    times = np.zeros((len(runners), rounds))
    for r in range(rounds):  # interleaved: every runner once per round
        for i, run in enumerate(runners.values()):
            t = time.perf_counter()
            run()
            times[i, r] = time.perf_counter() - t
    medians = dict(zip(runners, np.median(times, axis=1) * 1e3))
    loop = medians["numpy (with the kernels)"] - medians["numpy kernels alone"]
    print(f"numpy: {loop:.3f} ms the loop ({medians['numpy (with the kernels)']:.3f} with the kernels)")
    for name, run in list(runners.items())[2:]:
        diff = float(np.abs(run() - reference).max())
        print(f"{name}: {medians[name]:.3f} ms the loop ({loop / medians[name]:.2f}x numpy's), "
              f"largest difference {diff:.1e}")
    print(f"load average {os.getloadavg()}")
    k = c - 1
    rng = np.random.default_rng(0)
    q_rows, across_t = rng.random((h, k, w), np.float32), rng.random((w, k, h), np.float32)
    one = rng.random((h * k, w), np.float32)
    q_t = np.ascontiguousarray(q_rows.transpose(0, 2, 1))
    down_t = np.ascontiguousarray(across_t.transpose(0, 2, 1))
    q8 = rng.random((h, 8, w), np.float32)
    products = {f"row products {h} x ({k}x{w})@({w}x{w})": lambda: np.matmul(q_rows, rows),
                f"the same as ({w}x{w})@({w}x{k})": lambda: np.matmul(rows, q_t),
                "the same with the classes padded to 8": lambda: np.matmul(q8, rows),
                f"column products {w} x ({k}x{h})@({h}x{h})": lambda: np.matmul(across_t, cols),
                f"the same as ({h}x{h})@({h}x{k})": lambda: np.matmul(cols, down_t),
                f"one ({h * k}x{w})@({w}x{w}), the row products' size": lambda: np.matmul(one, rows[0])}
    for name, run in products.items():
        print(f"{name}: {median_ms(run, rounds * 10) * 1e3:.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
