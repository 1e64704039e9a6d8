"""Engine ``auto`` by measurement: time every engine and precision on a few frames, keep the
fastest whose labels agree with the file as stored on ONNX Runtime.

CPU flags only guess which engine is fastest (OpenVINO bf16 is 3x faster than ONNX Runtime
on a CPU with native bf16), so ``RuntimeConfig(engine="auto")`` measures instead: each
candidate (ONNX Runtime as stored; OpenVINO fp32, and bf16 where OpenVINO has bf16 kernels
for the CPU, when the ``[openvino]`` extra is installed) runs the same network inputs,
interleaved round by round so a busy machine slows all of them alike; the labels (argmax of
the scores) of each are compared with ONNX Runtime's, and the fastest candidate with
agreement >= 0.99 wins.
ONNX Runtime is always a candidate and agrees with itself, so ``auto`` never keeps an engine
that measured slower than it.

The choice is cached per model file (its SHA-256), CPU (model name and flags), library
versions and thread count in ``engine_choice.json`` under ``$EDGESEG_CACHE_DIR`` (default
``$XDG_CACHE_HOME/edgeseg``, else ``~/.cache/edgeseg``); a damaged cache is ignored.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from edgeseg.atomic import atomic_write_text
from edgeseg.errors import InputError
from edgeseg.reports.report import cpu_flags
from edgeseg.runtime.engines import Engine, openvino_capabilities, openvino_precisions
from edgeseg.runtime.model_file import INPUT_DEPTH, INPUT_RGB, PipelineMetadata

MIN_AGREEMENT = 0.99
REFERENCE = ("onnxruntime", "as stored")
CACHE_FILE = "engine_choice.json"
CACHE_VERSION = 2

Feed = dict[str, np.ndarray]


@dataclass(frozen=True)
class EngineTiming:
    """One candidate's measurement: the fastest and the median ms per network call over the
    timed rounds, and label agreement (0..1) with the reference over the sample frames (0
    where its scores were not all finite)."""

    engine: str
    precision: str
    best_ms: float
    median_ms: float
    agreement: float


@dataclass(frozen=True)
class EngineChoice:
    """The kept candidate (engine, precision), why (``reason``), and every measurement."""

    engine: str
    precision: str
    reason: str
    timings: tuple[EngineTiming, ...]
    cache_key: str = ""  # where it is cached ("" = not cached); not part of the cached data

    def to_dict(self) -> dict:
        """Plain JSON data."""
        return {"engine": self.engine, "precision": self.precision, "reason": self.reason,
                "timings": [asdict(t) for t in self.timings]}

    @classmethod
    def from_dict(cls, data: Mapping) -> EngineChoice:
        """Inverse of ``to_dict``; ``KeyError``/``TypeError`` for other data."""
        return cls(str(data["engine"]), str(data["precision"]), str(data["reason"]),
                   tuple(EngineTiming(**t) for t in data["timings"]))


def measure_engines(factories: Mapping[tuple[str, str], Callable[[], Engine]],
                    feeds: Sequence[Feed], *, repeats: int = 5,
                    min_agreement: float = MIN_AGREEMENT,
                    choosable: Callable[[tuple[str, str]], bool] = lambda key: True,
                    clock: Callable[[], float] = time.perf_counter) -> EngineChoice:
    """Time every engine of ``factories`` ((engine, precision) → a function that opens it) on
    ``feeds`` (network inputs: {"rgb": float32 (1, 3, h, w), …}) and keep the fastest whose
    labels agree with ``REFERENCE``'s on at least ``min_agreement`` of the pixels.

    ``REFERENCE`` must be among the factories. choosable: which candidates may be kept (the
    reference is measured for agreement either way; e.g. ``engine="openvino"`` with precision
    ``auto`` chooses between OpenVINO's precisions only). Each engine runs every feed once
    untimed first (compilation, thread pools; these runs give the labels); then ``repeats``
    rounds run every candidate in turn on the first feed; candidates are ranked by their
    fastest round (the median is reported beside it).
    """
    if REFERENCE not in factories:
        raise InputError(f"engine candidates: expected {REFERENCE} among them, got {list(factories)}")
    if not feeds or repeats < 1:
        raise InputError(f"expected at least one feed and one repeat, got {len(feeds)} and {repeats}")
    engines = {key: open_engine() for key, open_engine in factories.items()}
    labels, finite = {}, {}
    for key, engine in engines.items():
        scores = [engine.run(feed)[0] for feed in feeds]
        # NaN/inf scores (e.g. a CRF graph overflowing in bf16) argmax to class 0: never kept.
        finite[key] = all(bool(np.isfinite(s).all()) for s in scores)
        labels[key] = [np.argmax(s, axis=0) for s in scores]
    times: dict[tuple[str, str], list[float]] = {key: [] for key in engines}
    for _ in range(repeats):  # the agreement runs above were the warm-up
        for key, engine in engines.items():
            start = clock()
            engine.run(feeds[0])
            times[key].append((clock() - start) * 1e3)
    reference = labels[REFERENCE]
    timings = tuple(
        EngineTiming(key[0], key[1], min(times[key]), statistics.median(times[key]),
                     float(np.mean([np.mean(a == b) for a, b in zip(labels[key], reference)]))
                     if finite[key] else 0.0)
        for key in engines)
    if not finite[REFERENCE]:  # nothing to compare against: the run itself will refuse it
        reason = (f"{REFERENCE[0]} {REFERENCE[1]} (auto: its scores on the sample frames are not "
                  f"all finite, so no engine could be compared; measured: {_describe(timings)})")
        return EngineChoice(REFERENCE[0], REFERENCE[1], reason, timings)
    eligible = [t for t in timings if t.agreement >= min_agreement and choosable((t.engine, t.precision))]
    if not eligible:
        raise InputError(f"engine auto: expected a candidate whose labels agree with {REFERENCE[0]} "
                         f"on >= {min_agreement:.2f} of the pixels, got {_describe(timings)}")
    # By the fastest round: other processes on the cores only ever add time.
    best = min(eligible, key=lambda t: t.best_ms)
    reason = (f"{best.engine} {best.precision} (auto, labels on {len(feeds)} frame(s), measured: "
              f"{_describe(timings)}; fastest with labels agreeing >= {min_agreement:.2f})")
    return EngineChoice(best.engine, best.precision, reason, timings)


def _describe(timings: Sequence[EngineTiming]) -> str:
    return ", ".join(f"{t.engine} {t.precision} {t.best_ms:.1f} ms (median {t.median_ms:.1f}, "
                     f"agreement {t.agreement:.3f})" for t in timings)


def cache_dir() -> Path:
    """Where measured choices are cached (see the module docstring)."""
    if os.environ.get("EDGESEG_CACHE_DIR"):
        return Path(os.environ["EDGESEG_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "edgeseg"


def cache_key(path: str | Path, threads: int | None, candidates: Sequence[tuple[str, str]],
              spin_wait: bool = True) -> str:
    """The cache key of a measurement: file content, CPU, library versions, threads, candidates
    and whether ONNX Runtime's threads spin (it moves the reference's time)."""
    from importlib.metadata import PackageNotFoundError, version

    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    versions = []
    for package in ("onnxruntime", "openvino"):
        try:
            versions.append(f"{package}={version(package)}")
        except PackageNotFoundError:
            versions.append(f"{package}=none")
    # The kernel's flag list and what OpenVINO reads from CPUID (they differ where CPUID is
    # masked, as docs/runtime_ab/avx2_only.c does).
    cpu = hashlib.sha256((platform.processor() + _cpu_model() + " ".join(sorted(cpu_flags()))
                          + " ".join(sorted(openvino_capabilities())))
                         .encode()).hexdigest()[:16]
    parts = [digest, cpu, *versions, f"threads={threads}", "|".join("/".join(c) for c in candidates)]
    if not spin_wait:  # (spinning keys stay as they were: earlier caches remain valid)
        parts.append("spin_wait=False")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def load_cached(key: str, directory: Path | None = None) -> EngineChoice | None:
    """The cached choice for ``key``, or None (no cache, no entry, or an unreadable file)."""
    path = (directory or cache_dir()) / CACHE_FILE
    try:
        data = json.loads(path.read_text())
        if data.get("version") != CACHE_VERSION or key not in data["choices"]:
            return None
        return EngineChoice.from_dict(data["choices"][key])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def store_cached(key: str, choice: EngineChoice, directory: Path | None = None) -> Path | None:
    """Add ``choice`` under ``key`` to the cache (atomic write); None where it cannot be written
    (a read-only home is no reason to fail a robot's start-up)."""
    path = (directory or cache_dir()) / CACHE_FILE
    try:
        data = json.loads(path.read_text())
        choices = data["choices"] if data.get("version") == CACHE_VERSION else {}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        choices = {}
    choices[key] = choice.to_dict()
    try:
        return atomic_write_text(path, json.dumps({"version": CACHE_VERSION, "choices": choices},
                                                  indent=1) + "\n")
    except OSError:
        return None


def sample_feeds(metadata: PipelineMetadata, count: int = 2) -> list[Feed]:
    """``count`` network inputs at the training camera's size: ray-cast warehouse clouds with
    drawn aisle images (the profile's synthetic scenes), through the model's preprocessing
    with the scene's true plane (a fresh preprocessor: no plane is cached for the robot)."""
    from edgeseg.frame import Frame
    from edgeseg.geometry.camera import Intrinsics
    from edgeseg.preprocess.pipeline import FramePreprocessor
    from edgeseg.scenes.cloud import render_box_scene, warehouse_boxes
    from edgeseg.scenes.frames import draw_aisle_frame

    camera = metadata.train_camera
    width, height = (camera.width, camera.height) if camera is not None else (320, 180)
    fx, fy = (camera.fx, camera.fy) if camera is not None else (0.56 * width, 0.56 * width)
    k = Intrinsics(fx, fy, (width - 1) / 2, (height - 1) / 2, width, height)
    profile = metadata.profile
    pre = FramePreprocessor(profile.ground, profile.encoding, plane_policy="per_frame")
    feeds = []
    for seed in range(count):
        scene = render_box_scene(k, camera_height_m=1.3, pitch_deg=12.0 + seed,
                                 boxes=warehouse_boxes(), depth_noise_m=0.004,
                                 hole_fraction=0.03, seed=seed)
        rgb, _ = draw_aisle_frame(width=width, height=height, seed=seed)
        net_input = pre.network_input(Frame(points=scene.points, rgb=rgb, intrinsics=k,
                                            ground_plane=scene.plane))
        feed = {INPUT_RGB: net_input.rgb[None].astype(np.float32, copy=False)}
        if profile.model.input != "rgb":
            feed[INPUT_DEPTH] = net_input.depth[None].astype(np.float32, copy=False)
        feeds.append(feed)
    return feeds


def measured_engine(path: str | Path, metadata: PipelineMetadata, reference: Engine, *,
                    engine: str, precision: str, threads: int | None,
                    use_cache: bool = True) -> tuple[Engine, EngineChoice]:
    """Resolve ``engine``/``precision`` ("auto" in either) by measurement for the file ``path``
    (``reference``: it already open on ONNX Runtime, an ``OnnxRuntimeEngine``, whose
    ``spin_wait`` goes into the cache key); (the engine to use, the choice)."""
    from edgeseg.runtime.engines import OpenVinoEngine, openvino_available

    if not openvino_available():
        if engine == "openvino":
            raise InputError("engine 'openvino': expected the openvino package (pip install "
                             "'edgeseg[openvino]'), got none installed")
        choice = EngineChoice("onnxruntime", REFERENCE[1], "onnxruntime (auto: openvino is not "
                              "installed, nothing to measure against)", ())
        return reference, choice
    precisions = openvino_precisions() if precision == "auto" else (precision,)
    if precision == "auto" and metadata.crf.placement == "graph":
        # The in-graph CRF's mean-field softmaxes overflow in bf16: the bundled model gave NaN
        # scores on real frames (OpenVINO 2026.5, AVX512-BF16) while finite on the probe's.
        precisions = ("fp32",)
    opened: dict[str, Engine] = {}  # the measured OpenVINO engines, compiled: kept for use

    def open_openvino(p: str) -> Engine:
        opened[p] = OpenVinoEngine(path, threads, p)
        return opened[p]

    factories: dict[tuple[str, str], Callable[[], Engine]] = {REFERENCE: lambda: reference}
    for p in precisions:
        factories[("openvino", p)] = lambda p=p: open_openvino(p)

    def choosable(key: tuple[str, str]) -> bool:
        return engine == "auto" or key[0] == engine

    key = cache_key(path, threads, [k for k in factories if choosable(k)], reference.spin_wait)
    choice = load_cached(key) if use_cache else None
    if choice is None:
        choice = measure_engines(factories, sample_feeds(metadata), choosable=choosable)
        if use_cache:
            store_cached(key, choice)
    else:
        choice = EngineChoice(choice.engine, choice.precision,
                              choice.reason.replace("(auto, labels", "(auto, cached: labels", 1),
                              choice.timings)
    choice = replace(choice, cache_key=key if use_cache else "")
    if choice.engine == "onnxruntime":
        return reference, choice
    return opened.get(choice.precision) or OpenVinoEngine(path, threads, choice.precision), choice


def fall_back_to_reference(choice: EngineChoice, failed: str) -> EngineChoice:
    """The choice after the kept engine gave non-finite scores on a real frame (the sample
    frames did not show it): ONNX Runtime as stored, re-cached so the next start keeps it."""
    reason = (f"onnxruntime {REFERENCE[1]} (auto: {failed} gave non-finite scores on a frame, "
              f"so it was dropped; measured: {_describe(choice.timings)})")
    demoted = EngineChoice(REFERENCE[0], REFERENCE[1], reason, choice.timings, choice.cache_key)
    if choice.cache_key:
        store_cached(choice.cache_key, demoted)
    return demoted
