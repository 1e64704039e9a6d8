"""What the manifest measures about one exported graph: sizes, stored sparsity, latency in
ONNX Runtime and OpenVINO, OpenCV DNN compatibility, and segmentation scores on a split.

Latency: median of ``repeats`` runs after one warm-up on zero inputs of the given size, batch
1, ``threads`` intra-op threads, wall clock. On a shared machine the load changes while a long
export runs, so the manifest measures all its graphs at the end in interleaved rounds
(``interleaved_latency``).
"""

from __future__ import annotations

import gzip
import re
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.benchmarks.timing import median_seconds
from edgeseg.export.parity import NetFrame, compare_scores, onnx_scores, ort_session
from edgeseg.runtime.model_file import INPUT_DEPTH, INPUT_RGB, OUTPUT_SCORES


def file_sizes(path: str | Path) -> dict[str, int]:
    """File size and gzip (level 6) size in bytes: gzip shows what zeros or repeats would save."""
    data = Path(path).read_bytes()
    return {"bytes": len(data), "gzip_bytes": len(gzip.compress(data, compresslevel=6))}


def stored_zero_fraction(model: Any) -> float:
    """Fraction of exactly-zero values over the float32 initializers as stored."""
    from onnx import TensorProto, numpy_helper

    total = zeros = 0
    for init in model.graph.initializer:
        if init.data_type == TensorProto.FLOAT:
            array = numpy_helper.to_array(init)
            total += array.size
            zeros += int(np.count_nonzero(array == 0))
    return zeros / max(total, 1)


def op_types(model: Any) -> set[str]:
    """The op types of a ModelProto's main graph."""
    return {node.op_type for node in model.graph.node}


def _zero_feed(input_names: list[str], depth_channels: int, height: int, width: int
               ) -> dict[str, np.ndarray]:
    feed = {INPUT_RGB: np.zeros((1, 3, height, width), np.float32)}
    if INPUT_DEPTH in input_names:
        feed[INPUT_DEPTH] = np.zeros((1, depth_channels, height, width), np.float32)
    return feed


def ort_latency_ms(path: str | Path, height: int, width: int, *, threads: int = 1,
                   repeats: int = 3, session: Any = None) -> float:
    """Median milliseconds of one ONNX Runtime CPU run at (height, width) (``session``: an open
    session of ``path`` with ``threads`` threads, to save opening it again)."""
    run = _ort_runner(Path(path), height, width, threads, session)
    return median_seconds(run, repeats)[1] * 1e3


def opencv_check(path: str | Path, frame: NetFrame) -> dict[str, Any]:
    """Load the graph in OpenCV DNN (``cv2.dnn.readNetFromONNX``), run one frame and compare
    with ONNX Runtime; or name what OpenCV could not handle (the op types in its error)."""
    import cv2
    import onnx

    try:
        net = cv2.dnn.readNetFromONNX(str(path))
        net.setInput(frame.rgb[None], INPUT_RGB)
        if frame.depth is not None:
            net.setInput(frame.depth[None], INPUT_DEPTH)
        ours = net.forward(OUTPUT_SCORES)[0]
    except cv2.error as err:
        message = str(err).strip().splitlines()
        text = " ".join(message)
        model_ops = op_types(onnx.load(str(path), load_external_data=False))
        named = sorted({op for op in model_ops if re.search(rf"\b{op}\b", text)})
        return {"loads": False, "missing_ops": named,
                "error": (message[-1] if message else "cv2.error")[:300]}
    parity = compare_scores([ours], onnx_scores(ort_session(path), [frame]), "ONNX Runtime")
    return {"loads": True, "max_abs_diff_vs_ort": parity.max_abs_diff,
            "argmax_agreement_vs_ort": parity.argmax_agreement}


def split_scores(path: str | Path, frames: list[NetFrame], class_names: tuple[str, ...],
                 ignore_index: int, session: Any = None) -> dict[str, Any]:
    """PA, mIU and per-class IU of an ONNX graph on labelled frames (ONNX Runtime argmax)."""
    predictions = [s.argmax(0) for s in onnx_scores(session or ort_session(path), frames)]
    return scores_of(predictions, frames, class_names, ignore_index)


def scores_of(predictions: list[np.ndarray], frames: list[NetFrame], class_names: tuple[str, ...],
              ignore_index: int) -> dict[str, Any]:
    """PA, mIU and per-class IU of (H, W) class-index predictions against the frames' labels."""
    from edgeseg.evaluation.metrics import ConfusionAccumulator

    accumulator = ConfusionAccumulator(class_names, ignore_index, ())
    for predicted, frame in zip(predictions, frames):
        accumulator.add(frame.labels, predicted.astype(np.uint8))
    scores = accumulator.scores()
    return {"frames": len(frames), "PA": scores["PA"], "mIU": scores["mIU"],
            "IU": {n: scores["per_class"][n]["IU"] for n in class_names}}


def interleaved_latency(paths: dict[str, Path], sizes: tuple[tuple[int, int], ...], *,
                        threads: int = 1, repeats: int = 3, openvino: bool = True
                        ) -> dict[str, dict[str, dict[str, Any]]]:
    """Latency of several graphs measured in interleaved rounds (A B C A B C …), so load
    changes on a shared machine hit every graph alike; {name: {"ort"|"openvino": {"WxH": ms}}}.

    Per graph and size: one warm-up run, then the median of ``repeats`` rounds. OpenVINO
    entries are the reason instead of a number where it cannot run the graph.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {n: {"ort": {}, "openvino": {}} for n in paths}
    for width, height in sizes:
        key = f"{width}x{height}"
        runners: dict[tuple[str, str], Callable[[], None]] = {}
        for name, path in paths.items():
            runners[(name, "ort")] = _ort_runner(path, height, width, threads)
            if openvino:
                runner = _openvino_runner(path, height, width, threads)
                if isinstance(runner, str):
                    out[name]["openvino"][key] = runner
                else:
                    runners[(name, "openvino")] = runner
            else:
                out[name]["openvino"][key] = "not measured"
        times: dict[tuple[str, str], list[float]] = {k: [] for k in runners}
        for run in runners.values():
            run()  # warm-up
        for _ in range(repeats):
            for k, run in runners.items():
                start = time.perf_counter()
                run()
                times[k].append((time.perf_counter() - start) * 1e3)
        for (name, engine), values in times.items():
            out[name][engine][key] = float(statistics.median(values))
        runners.clear()
    return out


def _ort_runner(path: Path, height: int, width: int, threads: int,
                session: Any = None) -> Callable[[], None]:
    session = session or ort_session(path, threads)
    inputs = {i.name: i for i in session.get_inputs()}
    depth_channels = int(inputs[INPUT_DEPTH].shape[1]) if INPUT_DEPTH in inputs else 0
    feed = _zero_feed(list(inputs), depth_channels, height, width)
    return lambda: session.run([OUTPUT_SCORES], feed)


def _openvino_runner(path: Path, height: int, width: int, threads: int) -> Callable[[], None] | str:
    try:
        import openvino as ov
    except ImportError:
        return "not installed"
    try:
        core = ov.Core()
        model = core.read_model(str(path))
        shapes = {}
        for port in model.inputs:
            name = port.get_any_name()
            channels = 3 if name == INPUT_RGB else port.get_partial_shape()[1].get_length()
            shapes[name] = [1, channels, height, width]
        model.reshape(shapes)
        compiled = core.compile_model(model, "CPU", {"INFERENCE_NUM_THREADS": threads})
        feed = {name: np.zeros(shape, np.float32) for name, shape in shapes.items()}
        request = compiled.create_infer_request()
        return lambda: request.infer(feed)
    except Exception as err:  # OpenVINO raises RuntimeError subclasses of its own
        return "error: " + " ".join(str(err).split())[:300]
