"""Inference engines behind one small interface: ONNX Runtime (default) and OpenVINO (optional).

An engine runs one exported graph: ``run({"rgb": (1, 3, h, w), "depth": (1, c, h, w)})`` →
``scores`` float32 (1, C, h, w). Both read the same ONNX files (INT8 QDQ included) and are
safe to call from several threads at once: ONNX Runtime sessions are; the OpenVINO engine
keeps one infer request per thread and input shape.
"""

from __future__ import annotations

import functools
import importlib.util
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Protocol

import numpy as np

from edgeseg.errors import InputError, ModelError
from edgeseg.runtime.model_file import OUTPUT_SCORES, open_session


class Engine(Protocol):
    """What the infer stage needs."""

    name: str
    input_names: tuple[str, ...]

    def run(self, feed: dict[str, np.ndarray]) -> np.ndarray:
        """scores float32 (1, C, h, w) for float32 inputs (1, 3|c, h, w) named as the graph's."""
        ...


@functools.lru_cache(maxsize=1)
def openvino_capabilities() -> frozenset[str]:
    """OpenVINO's CPU plugin's ``OPTIMIZATION_CAPABILITIES`` (e.g. FP32, INT8, BF16), empty
    where the ``openvino`` package is not installed or its CPU plugin cannot be queried.

    The plugin reads them from the CPUID instruction, as its kernels do: "BF16" appears only
    where it has bf16 kernels for this CPU (AVX512_BF16 or AMX, and on some newer AVX2 CPUs
    AVX-NE-CONVERT). Under a bf16 hint on a CPU without them it runs f32, so this, not the
    kernel's flag list, decides whether bf16 is worth asking for (or measuring). Read once
    per process (``openvino_capabilities.cache_clear()`` reads again)."""
    if not openvino_available():
        return frozenset()
    try:
        import openvino as ov

        return frozenset(ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))
    except Exception:  # a broken plugin install: no capabilities, so no bf16 (OpenVINO's own types)
        return frozenset()


def openvino_has_bf16() -> bool:
    """Whether OpenVINO has bf16 kernels on this CPU (``openvino_capabilities``)."""
    return "BF16" in openvino_capabilities()


def openvino_precisions() -> tuple[str, ...]:
    """The precisions worth running on OpenVINO here: fp32, and bf16 where it has bf16
    kernels (elsewhere it runs f32 under the bf16 hint: a second fp32 under another name)."""
    return ("fp32", "bf16") if openvino_has_bf16() else ("fp32",)


def openvino_available() -> bool:
    """Whether the ``openvino`` package is importable (the ``[openvino]`` extra)."""
    return importlib.util.find_spec("openvino") is not None


class OnnxRuntimeEngine:
    """ONNX Runtime on the CPU: one session, intra-op ``threads`` (None: its default).

    memory_arena: ONNX Runtime's CPU memory arena (on, ORT's default; off only to measure
    it, ``edgeseg bench memory``). spin_wait: idle intra-op threads busy-wait (ORT's default)
    or sleep (``RuntimeConfig.spin_wait``).
    """

    name = "onnxruntime"

    def __init__(self, path: str | Path, threads: int | None = None, *,
                 memory_arena: bool = True, spin_wait: bool = True) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        if threads is not None:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        if not spin_wait:  # idle threads sleep: the cores go to a stream's other stages
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            options.add_session_config_entry("session.inter_op.allow_spinning", "0")
        self.spin_wait = spin_wait
        # The CPU arena keeps the buffers of the largest input it has run for the session's
        # life; the scale stage's area cap (scale.py) bounds that input, so the arena stays
        # bounded on mixed sizes. Off, RSS over 1,000 random-size frames was the same (peak
        # 253 vs 255 MB) and 320x180 ran 13–31 % slower (docs/runtime.md, "Memory over frame
        # sizes").
        options.enable_cpu_mem_arena = memory_arena
        self.session = open_session(path, options)
        self.path = Path(path)
        self.input_names = tuple(i.name for i in self.session.get_inputs())
        self.output_names = tuple(o.name for o in self.session.get_outputs())
        self.version = ort.__version__

    def metadata_map(self) -> dict[str, str]:
        """The file's ``metadata_props`` as a dict."""
        return dict(self.session.get_modelmeta().custom_metadata_map)

    def input_channels(self) -> dict[str, int | None]:
        """Static channel count of each input (None where it is symbolic)."""
        return {i.name: i.shape[1] if isinstance(i.shape[1], int) else None
                for i in self.session.get_inputs()}

    def output_channels(self) -> int | None:
        """Static channel count of ``scores`` (None where symbolic)."""
        for o in self.session.get_outputs():
            if o.name == OUTPUT_SCORES and len(o.shape) == 4 and isinstance(o.shape[1], int):
                return o.shape[1]
        return None

    def run(self, feed: dict[str, np.ndarray]) -> np.ndarray:
        try:
            return self.session.run([OUTPUT_SCORES], feed)[0]
        except Exception as err:  # onnxruntime's own exception types
            shapes = {k: v.shape for k, v in feed.items()}
            raise ModelError(f"{self.path.name}: expected the graph to run on inputs {shapes}, got "
                             f"an ONNX Runtime error: {str(err).splitlines()[0][:200]}") from None


# Input shapes an OpenVINO engine keeps compiled (least recently used dropped first): a robot's
# camera needs one; frames of many sizes must not keep a compiled model each for ever.
MAX_COMPILED_SHAPES = 8


class OpenVinoEngine:
    """OpenVINO on the CPU, compiled per input shape (the ``MAX_COMPILED_SHAPES`` most recently
    used kept, per engine and per thread); precision "bf16" (where ``openvino_has_bf16``,
    else an ``InputError``), "fp32" or "auto" (bf16 where OpenVINO has it).

    INT8 QDQ graphs run as INT8 whatever the precision (OpenVINO folds the Q/DQ pairs).
    """

    name = "openvino"

    def __init__(self, path: str | Path, threads: int | None = None,
                 precision: str = "auto") -> None:
        if not openvino_available():
            raise InputError("engine 'openvino': expected the openvino package (pip install "
                             "'edgeseg[openvino]'), got none installed")
        import openvino as ov

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"expected an ONNX file, got missing path {self.path}")
        self.core = ov.Core()
        try:
            self.model = self.core.read_model(str(self.path))
        except Exception as err:  # OpenVINO's own exception types
            raise InputError(f"{self.path}: expected a valid ONNX model, got {err}") from None
        if precision == "auto":
            precision = "bf16" if openvino_has_bf16() else "fp32"
        elif precision == "bf16" and not openvino_has_bf16():
            # OpenVINO would run f32 under the bf16 hint, and every report would call it bf16.
            raise InputError(
                "precision 'bf16': expected a CPU on which OpenVINO has bf16 kernels (BF16 among "
                "its CPU capabilities), got one whose capabilities are "
                f"{', '.join(sorted(openvino_capabilities())) or 'unreadable'}; use fp32 or auto")
        self.precision = precision
        self.config = {"PERFORMANCE_HINT": "LATENCY",
                       "INFERENCE_PRECISION_HINT": "bf16" if precision == "bf16" else "f32"}
        if threads is not None:
            self.config["INFERENCE_NUM_THREADS"] = threads
        self.input_names = tuple(p.get_any_name() for p in self.model.inputs)
        self.version = ov.get_version()
        self._compiled: OrderedDict[tuple, object] = OrderedDict()
        self._lock = threading.Lock()
        self._local = threading.local()

    def _compiled_for(self, shapes: tuple) -> object:
        with self._lock:
            compiled = self._compiled.get(shapes)
            if compiled is None:
                model = self.model.clone()
                model.reshape({name: list(shape) for name, shape in shapes})
                compiled = self.core.compile_model(model, "CPU", self.config)
                self._compiled[shapes] = compiled
            _keep_recent(self._compiled, shapes)
            return compiled

    def run(self, feed: dict[str, np.ndarray]) -> np.ndarray:
        shapes = tuple(sorted((k, tuple(v.shape)) for k, v in feed.items()))
        requests = getattr(self._local, "requests", None)
        if requests is None:
            requests = self._local.requests = OrderedDict()
        request = requests.get(shapes)
        try:
            if request is None:
                request = requests[shapes] = self._compiled_for(shapes).create_infer_request()
            _keep_recent(requests, shapes)  # an evicted request frees its compiled model too
            result = request.infer(feed)
        except Exception as err:  # OpenVINO's own exception types
            raise ModelError(f"{self.path.name}: expected the graph to run on inputs "
                             f"{dict(shapes)}, got an OpenVINO error: "
                             f"{str(err).splitlines()[0][:200]}") from None
        for port, value in result.items():
            if OUTPUT_SCORES in port.get_names():
                return np.asarray(value, np.float32)
        raise ModelError(f"{self.path.name}: expected an output named {OUTPUT_SCORES!r}, got "
                         f"{[sorted(p.get_names()) for p in result.keys()]}")


def _keep_recent(cache: OrderedDict, key: tuple) -> None:
    """Mark ``key`` most recently used and drop the least recent beyond MAX_COMPILED_SHAPES."""
    cache.move_to_end(key)
    while len(cache) > MAX_COMPILED_SHAPES:
        cache.popitem(last=False)

