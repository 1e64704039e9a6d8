"""``edgeseg bench memory``: the runtime's resident memory over frames of random sizes.

A robot process sees one camera, but a tool that serves several, or frames with wrong
intrinsics, feeds the engine many input shapes. This runs a ``Segmenter`` on ``count`` frames
of random size (32x32 … 1920x1080) and random focal length (``random_size_frames``: some hit
the scale stage's area cap, small ones are enlarged), once per ONNX Runtime memory
setting, each in a fresh process (RSS is per process), and records RSS after every frame. It
also times the network at fixed sizes with every setting, interleaved in one process, so the
latency ratios are side by side. Writes ``memory.json`` (schema below), ``memory.md`` and
``memory.png`` (RSS traces, with matplotlib).

memory.json: {"settings": {NAME: {"rss_before_mb", "rss_mb": [per frame], "rss_first_mb", "rss_at_50_mb",
"rss_peak_mb", "growth_after_50_mb", "frames", "capped_frames", "largest_model_size": [w, h],
"seconds"}}, "latency_ms": {"WxH": {NAME: median ms}}, "count", "seed", "model", "threads",
"crf_iterations", "versions", "cpu_flags", "load_average"}.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane

MAX_SIZE = (1080, 1920)  # (height, width) of the largest frame drawn
MIN_SIDE = 32
MAX_SCALE_DRAWN = 6.0
# ONNX Runtime memory settings compared: CPU arena on (ORT's default and the runtime's) / off.
SETTINGS = {"arena": True, "no_arena": False}


def base_frame(size: tuple[int, int] = MAX_SIZE, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An organized floor-and-wall cloud float32 (H, W, 3) (camera 1 m above the floor, wall at
    6 m) and a random uint8 (H, W, 3) image of ``size``, to crop frames from (cheap)."""
    h, w = size
    f = 0.5 * w
    dx, dy = np.meshgrid((np.arange(w, dtype=np.float32) - (w - 1) / 2) / f,
                         (np.arange(h, dtype=np.float32) - (h - 1) / 2) / f)
    z = np.where(dy > 1 / 6, 1.0 / np.maximum(dy, 1e-6), 6.0).astype(np.float32)
    points = np.stack([dx * z, dy * z, z], -1)
    rgb = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    return points, rgb


def random_size_frames(count: int, train_fx: float, seed: int = 0) -> Iterator[Frame]:
    """``count`` frames of random (height, width) in [32, 1080] x [32, 1920], crops of
    ``base_frame``, with a random focal length fx = width x U(0.3, 2), the scale factor
    train_fx / fx kept from what brings the short side to 32 px up to 6x (big wide-angle frames
    hit the area cap, small ones are enlarged). The floor plane is given (no fit): the engine,
    not RANSAC, is what is measured."""
    points, rgb = base_frame(seed=seed)
    rng = np.random.default_rng(seed)
    plane = GroundPlane.from_coefficients([0.0, -1.0, 0.0, 1.0])
    for index in range(count):
        h = int(rng.integers(MIN_SIDE, MAX_SIZE[0] + 1))
        w = int(rng.integers(MIN_SIDE, MAX_SIZE[1] + 1))
        # A lens of 28°–118° horizontal field of view, kept within what the runtime accepts
        # (32 px a side at the model's scale, at most 6x enlarged).
        fx = w * float(rng.uniform(0.3, 2.0))
        low = 1.05 * MIN_SIDE / min(h, w)
        fx = train_fx / min(max(train_fx / fx, low), MAX_SCALE_DRAWN)
        yield Frame(points=np.ascontiguousarray(points[:h, :w]),
                    rgb=np.ascontiguousarray(rgb[:h, :w]),
                    intrinsics=Intrinsics(fx, fx, (w - 1) / 2, (h - 1) / 2, w, h),
                    ground_plane=plane, name=f"random{index:04d}")


def open_segmenter(model: str | Path, *, memory_arena: bool, threads: int | None,
                   crf_iterations: int | None) -> Any:
    """A ``Segmenter`` on ONNX Runtime with the CPU arena on or off (nearest upsampling: the
    engine is what is measured)."""
    from edgeseg.runtime.config import RuntimeConfig
    from edgeseg.runtime.engines import OnnxRuntimeEngine
    from edgeseg.runtime.model_file import metadata_from_map
    from edgeseg.runtime.segmenter import Segmenter

    engine = OnnxRuntimeEngine(model, threads, memory_arena=memory_arena)
    config = RuntimeConfig(engine="onnxruntime", threads=threads, crf_iterations=crf_iterations,
                           upsample="nearest")
    return Segmenter(engine, metadata_from_map(engine.metadata_map(), model), config, path=model)


def rss_trace(segmenter: Any, count: int, seed: int = 0) -> dict[str, Any]:
    """RSS (MB) after each of ``count`` random-size frames, and what the scale stage did."""
    from edgeseg.benchmarks.runtime_profile import rss_mb

    camera = segmenter.metadata.train_camera
    train_fx = camera.fx if camera is not None else 180.0
    trace, capped, largest = [], 0, (0, 0)
    before = round(rss_mb(), 1)
    start = time.perf_counter()
    for frame in random_size_frames(count, train_fx, seed):
        result = segmenter(frame)
        capped += bool(result.warnings)
        if result.model_size[0] * result.model_size[1] > largest[0] * largest[1]:
            largest = result.model_size
        trace.append(round(rss_mb(), 1))
    return {"rss_before_mb": before, "rss_mb": trace, "capped_frames": capped,
            "largest_model_size": [largest[1], largest[0]],
            "seconds": round(time.perf_counter() - start, 1)}


def summarize_trace(trace: list[float], warmup: int = 50) -> dict[str, float]:
    """First, at-``warmup``, peak RSS and the growth after the warm-up frames (MB)."""
    at = trace[min(warmup, len(trace)) - 1]
    after = trace[warmup:] or [at]
    return {"rss_first_mb": trace[0], "rss_at_50_mb": at, "rss_peak_mb": max(trace),
            "growth_after_50_mb": round(max(after) - at, 1), "frames": len(trace)}


def _child(model: str, memory_arena: bool, threads: int | None, crf_iterations: int | None,
           count: int, seed: int, queue: Any) -> None:
    segmenter = open_segmenter(model, memory_arena=memory_arena, threads=threads,
                               crf_iterations=crf_iterations)
    queue.put(rss_trace(segmenter, count, seed))


def fixed_size_latency(model: str | Path, sizes: tuple[tuple[int, int], ...], *,
                       threads: int | None, rounds: int = 30) -> dict[str, dict[str, float]]:
    """Median network ms per (width, height) and setting, interleaved round by round."""
    segmenters = {name: open_segmenter(model, memory_arena=arena, threads=threads,
                                       crf_iterations=0) for name, arena in SETTINGS.items()}
    depth_channels = next(iter(segmenters.values())).profile.encoding.num_depth_channels
    rng = np.random.default_rng(0)
    out: dict[str, dict[str, float]] = {}
    for w, h in sizes:
        rgb = rng.normal(0, 50, (3, h, w)).astype(np.float32)
        depth = rng.normal(0, 50, (depth_channels, h, w)).astype(np.float32)
        times: dict[str, list[float]] = {name: [] for name in segmenters}
        for seg in segmenters.values():  # warm-up: first-run allocation and planning
            seg.run_network(rgb, depth)
        order = list(segmenters.items())
        for _ in range(rounds):
            order.reverse()  # alternate who runs first: no position bias
            for name, seg in order:
                t0 = time.perf_counter()
                seg.run_network(rgb, depth)
                times[name].append((time.perf_counter() - t0) * 1e3)
        out[f"{w}x{h}"] = {name: round(float(np.median(v)), 2) for name, v in times.items()}
    return out


def run_memory_benchmark(model: str | Path, out_dir: str | Path, *, count: int = 300,
                         seed: int = 0, threads: int | None = 1, crf_iterations: int | None = 0,
                         latency_sizes: tuple[tuple[int, int], ...] = ((320, 180), (640, 360)),
                         rounds: int = 30) -> dict[str, Any]:
    """Measure, write memory.json / memory.md / memory.png to ``out_dir``, return the report."""
    import onnxruntime as ort

    from edgeseg.benchmarks.runtime_profile import FLAGS_OF_INTEREST
    from edgeseg.reports.report import cpu_flags

    out_dir = Path(out_dir)
    context = multiprocessing.get_context("spawn")
    settings: dict[str, Any] = {}
    for name, arena in SETTINGS.items():
        queue = context.Queue()
        child = context.Process(target=_child, args=(str(model), arena, threads, crf_iterations,
                                                     count, seed, queue))
        child.start()
        result = queue.get()
        child.join()
        settings[name] = {**result, **summarize_trace(result["rss_mb"])}
    flags = cpu_flags()
    report = {"model": str(model), "count": count, "seed": seed, "threads": threads,
              "crf_iterations": crf_iterations, "settings": settings,
              "latency_ms": fixed_size_latency(model, latency_sizes, threads=threads, rounds=rounds),
              "versions": {"onnxruntime": ort.__version__, "numpy": np.__version__,
                           "python": platform.python_version()},
              "cpu_flags": sorted(f for f in FLAGS_OF_INTEREST if f in flags),
              "load_average": [round(x, 2) for x in os.getloadavg()]}
    atomic_write(out_dir / "memory.json",
                 lambda tmp: tmp.write_text(json.dumps(report, indent=2) + "\n"))
    text = memory_markdown(report)
    atomic_write(out_dir / "memory.md", lambda tmp: tmp.write_text(text))
    _plot(report, out_dir / "memory.png")
    return report


def memory_markdown(report: dict[str, Any]) -> str:
    """The report as two Markdown tables (RSS per setting; fixed-size latency, side by side)."""
    lines = [f"Runtime RSS (MB; before = the segmenter opened, no frame yet) over "
             f"{report['count']} frames of random size (32x32 … 1920x1080, seed {report['seed']}), "
             f"{report['threads']} thread(s), CRF iterations "
             f"{report['crf_iterations']}; CPU flags {', '.join(report['cpu_flags'])}; load "
             f"average {report['load_average']}.", "",
             "| ORT memory | before | after frame 1 | at 50 | peak | growth after 50 | capped "
             "frames | largest model size | s |", "|---|---|---|---|---|---|---|---|---|"]
    for name, s in report["settings"].items():
        lines.append(f"| {name} | {s['rss_before_mb']:.0f} | {s['rss_first_mb']:.0f} | "
                     f"{s['rss_at_50_mb']:.0f} | {s['rss_peak_mb']:.0f} | {s['growth_after_50_mb']:+.0f} | "
                     f"{s['capped_frames']} | {s['largest_model_size'][0]}x"
                     f"{s['largest_model_size'][1]} | {s['seconds']:.0f} |")
    names = list(report["settings"])
    lines += ["", "| size | " + " | ".join(f"{n} ms" for n in names) + f" | {names[-1]} / "
              f"{names[0]} |", "|---" * (len(names) + 2) + "|"]
    for size, row in report["latency_ms"].items():
        lines.append(f"| {size} | " + " | ".join(f"{row[n]:.1f}" for n in names)
                     + f" | {row[names[-1]] / row[names[0]]:.3f} |")
    return "\n".join(lines) + "\n"


def _plot(report: dict[str, Any], path: Path) -> None:
    try:
        import matplotlib
    except ImportError:  # the runtime core has no matplotlib: JSON and Markdown only
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, s in report["settings"].items():
        ax.plot(np.arange(1, len(s["rss_mb"]) + 1), s["rss_mb"], label=name, lw=1)
    ax.set_xlabel("frame (random size)")
    ax.set_ylabel("RSS, MB")
    ax.legend()
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
