"""``edgeseg profile``: per-stage latency of the edge runtime against the thesis, and accuracy
against latency over the variants of an export folder.

Latency (``profile_runtime``): realistic synthetic frames (a ray-cast warehouse cloud with a
drawn aisle image, not zeros; or the frames of a dataset folder), all without a recorded
plane so the plane cache works as on a robot. After ``warmup`` untimed frames, every frame's
stage times are recorded: p50/p90/p99 per stage and in total, frames/s, RSS at the start and
end and its peak, CPU model and flags, threads, library versions, and the speed-up against
the thesis (§ 4.5: 1170 ms per 960x540 frame, of which the CRF was 690 ms). What a robot
asks of a result now and then, ``objects()`` and ``overlay()``, is timed after each frame
(p50/p90/p99, outside the pipeline's total) with the number of objects found. Baselines in
the same run: the FCN on ONNX Runtime FP32 at the input size (no scale stage), each engine
and precision at the model's size, pydensecrf as the CRF and the network in torch eager
(with a checkpoint), so every claim is a ratio measured side by side.

Reports: ``profile.json`` / ``profile.md`` / ``stages.png``. Accuracy against latency is
``runtime_accuracy``.
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write, atomic_write_text
from edgeseg.benchmarks.timing import median_seconds
from edgeseg.blas import blas_hint, blas_summary
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.reports.report import cpu_flags, environment_info, markdown_table, write_json
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.engines import (
    OnnxRuntimeEngine,
    OpenVinoEngine,
    openvino_available,
    openvino_capabilities,
    openvino_precisions,
)
from edgeseg.runtime.model_file import INPUT_DEPTH, INPUT_RGB
from edgeseg.runtime.result import STAGES, summarize_timings
from edgeseg.runtime.segmenter import Segmenter

THESIS_TOTAL_MS = 1170.0  # thesis § 4.5: one 960x540 frame on the robot's CPU
THESIS_CRF_MS = 690.0  # … of which the CRF-RNN
THESIS_REST_MS = THESIS_TOTAL_MS - THESIS_CRF_MS
KINECT = Intrinsics(1081.37, 1081.37, 959.5, 539.5, 1920, 1080)
FLAGS_OF_INTEREST = ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "avx_vnni", "amx_bf16",
                     "amx_int8", "amx_tile", "fma")


def rss_mb() -> float:
    """Resident set size of this process now, MB (Linux /proc), else the peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return peak_rss_mb()


def peak_rss_mb() -> float:
    """Peak resident set size of this process, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def synthetic_frames(count: int, width: int, height: int, seed: int = 0) -> list[Frame]:
    """``count`` realistic frames: a ray-cast warehouse cloud (floor, wall, boxes, ToF-like
    noise and holes) with a drawn aisle image, Kinect v2 intrinsics scaled to the size; no
    recorded plane (the runtime fits and caches it)."""
    from edgeseg.scenes.cloud import render_box_scene, warehouse_boxes
    from edgeseg.scenes.frames import draw_aisle_frame

    k = KINECT.scaled(width, height)
    frames = []
    for i in range(count):
        scene = render_box_scene(k, camera_height_m=1.3, pitch_deg=12.0 + (i % 3),
                                 boxes=warehouse_boxes(), depth_noise_m=0.004,
                                 hole_fraction=0.03, seed=seed + i)
        rgb, _ = draw_aisle_frame(width=width, height=height, seed=seed + i)
        frames.append(Frame(points=scene.points, rgb=rgb, intrinsics=k, name=f"synthetic_{i:04d}"))
    return frames


def dataset_frames(root: str | Path, count: int, split: str | None = None) -> list[Frame]:
    """Up to ``count`` frames of a dataset folder, with their recorded planes removed."""
    from edgeseg.data.reader import DatasetReader

    reader = DatasetReader(root, split=split)
    if len(reader) == 0:
        raise InputError(f"{root}: expected frames in split {split!r}, got none")
    return [replace(reader[i % len(reader)], ground_plane=None)
            for i in range(min(count, len(reader)))]


def _time(fn: Callable[[], Any], repeats: int) -> float:
    """Median ms of ``fn`` over ``repeats`` calls after one warm-up call."""
    return median_seconds(fn, repeats)[1] * 1e3


def _feed(segmenter: Segmenter, frame: Frame, size: tuple[int, int] | None) -> dict[str, Any]:
    """The network input of ``frame`` resized to ``size`` (None: the model's scale)."""
    from edgeseg.runtime.scale import frame_intrinsics, model_scale_size, resize_frame

    k = frame_intrinsics(frame, None)
    camera = segmenter.metadata.train_camera
    if size is None:
        size = model_scale_size(frame.size, k, camera) if camera is not None else frame.size
    small = resize_frame(frame, size, k)
    net_input = segmenter.preprocessor.network_input(small)
    feed = {INPUT_RGB: net_input.rgb[None]}
    if INPUT_DEPTH in segmenter.engine.input_names:
        feed[INPUT_DEPTH] = net_input.depth[None]
    return {"feed": feed, "rgb": small.rgb, "size": size}


def baselines(model: Path, frame: Frame, *, threads: int | None, crf_iterations: int,
              repeats: int = 5, checkpoint: Path | None = None) -> list[dict[str, Any]]:
    """Side-by-side timings (median ms) of the network and CRF alternatives on one frame."""
    seg = Segmenter.from_onnx(model, RuntimeConfig(engine="onnxruntime", threads=threads))
    small = _feed(seg, frame, None)
    full = _feed(seg, frame, frame.size)
    rows = []

    def add(name: str, size: tuple[int, int], ms: float, note: str = "") -> None:
        rows.append({"name": name, "size": f"{size[1]}x{size[0]}", "p50_ms": ms, "note": note})

    ort = OnnxRuntimeEngine(model, threads)
    add("FCN, ONNX Runtime FP32, input size (no scale stage)", full["size"],
        _time(lambda: ort.run(full["feed"]), max(2, repeats // 2)))
    add("FCN, ONNX Runtime FP32, model scale", small["size"],
        _time(lambda: ort.run(small["feed"]), repeats))
    if openvino_available():
        precisions = openvino_precisions()
        for precision in precisions:
            ov = OpenVinoEngine(model, threads, precision)
            add(f"FCN, OpenVINO {precision}, model scale", small["size"],
                _time(lambda ov=ov: ov.run(small["feed"]), repeats),
                "" if "bf16" in precisions else "no bf16 row: OpenVINO has no bf16 kernels on "
                f"this CPU (capabilities {', '.join(sorted(openvino_capabilities()))})")
    if seg.metadata.crf.placement == "stage" and crf_iterations > 0:
        crf = seg.crf_stage(crf_iterations)
        scores = ort.run(small["feed"])[0]
        add(f"CRF, SeparableCRF (numpy/OpenCV), {crf_iterations} iterations", small["size"],
            _time(lambda: crf.refine_labels(scores, small["rgb"]), repeats))
        try:
            import pydensecrf.densecrf as dcrf
        except ImportError:
            dcrf = None
        if dcrf is not None:
            cfg = crf.config
            h, w = small["size"]

            def dense() -> np.ndarray:
                d = dcrf.DenseCRF2D(w, h, scores.shape[0])
                z = scores - scores.max(0, keepdims=True)
                p = np.exp(z) / np.exp(z).sum(0, keepdims=True)
                d.setUnaryEnergy(np.ascontiguousarray(-np.log(np.maximum(p, 1e-12)).reshape(
                    scores.shape[0], -1), np.float32))
                d.addPairwiseGaussian(sxy=cfg.theta_gamma_px, compat=3)
                d.addPairwiseBilateral(sxy=cfg.theta_alpha_px, srgb=cfg.theta_beta,
                                       rgbim=np.ascontiguousarray(small["rgb"]), compat=4)
                return np.argmax(d.inference(crf_iterations), axis=0)

            add(f"CRF, pydensecrf (permutohedral), {crf_iterations} iterations", small["size"],
                _time(dense, max(2, repeats // 2)))
    if checkpoint is not None:
        import torch

        from edgeseg.train.checkpoint import load_trained_net

        net, _, _ = load_trained_net(checkpoint)
        net.eval()
        if threads is not None:
            torch.set_num_threads(threads)
        rgb_t = torch.from_numpy(small["feed"][INPUT_RGB])
        depth_t = torch.from_numpy(small["feed"][INPUT_DEPTH]) if INPUT_DEPTH in small["feed"] \
            else None

        def eager() -> Any:
            with torch.no_grad():
                return net.forward_fcn(rgb_t, depth_t)

        add("FCN, torch eager FP32, model scale", small["size"], _time(eager, repeats))
    return rows


def profile_runtime(model: str | Path, *, resolution: tuple[int, int] = (960, 540),
                    frames: int = 100, warmup: int = 10, crf_iterations: int | None = None,
                    threads: int | None = 2, engine: str = "auto", precision: str = "auto",
                    data: str | Path | None = None, with_baselines: bool = True,
                    checkpoint: str | Path | None = None, zoom: float = 1.0,
                    progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Profile ``model`` on ``frames`` frames of ``resolution`` (width, height); see the module
    docstring. Returns the report (JSON-ready)."""
    if frames < 1 or warmup < 0:
        raise InputError(f"expected frames >= 1 and warmup >= 0, got {frames} and {warmup}")
    model = Path(model)
    config = RuntimeConfig(engine=engine, threads=threads, precision=precision,
                           crf_iterations=crf_iterations, zoom=zoom)
    seg = Segmenter.from_onnx(model, config)
    width, height = resolution
    distinct = min(frames + warmup, 8)  # a handful of distinct frames, cycled
    pool = (dataset_frames(data, distinct) if data is not None
            else synthetic_frames(distinct, width, height))
    rss_start = rss_mb()
    timings: list[dict[str, float]] = []
    on_demand: list[dict[str, float]] = []
    objects_found: list[int] = []
    rss_trace = []
    cpu_start = wall_start = 0.0
    for i in range(warmup + frames):
        if i == warmup:  # CPU time of the timed frames: robust to other processes on the cores
            cpu_start, wall_start = time.process_time(), time.perf_counter()
        result = seg(pool[i % len(pool)])
        if i >= warmup:
            timings.append(result.timings_ms)
            demand_ms, found = _on_demand_ms(result)
            on_demand.append(demand_ms)
            objects_found.append(found)
            if (i - warmup) % max(1, frames // 10) == 0:
                rss_trace.append([i - warmup, round(rss_mb(), 1)])
        if progress is not None:
            progress(i)
    cpu_ms = (time.process_time() - cpu_start) * 1e3 / frames
    wall_ms = (time.perf_counter() - wall_start) * 1e3 / frames
    stats = summarize_timings(timings)
    total = stats["total"]["p50"]
    crf_ms = stats["crf"]["p50"]
    rest = total - crf_ms
    env = runtime_environment()
    meta = seg.metadata
    sample = pool[0]
    report: dict[str, Any] = {
        "command": "profile", "model": str(model), "variant": meta.variant or model.stem,
        "engine": seg.engine.name, "engine_reason": seg.engine_reason,
        "precision": getattr(seg.engine, "precision", "as stored"),
        "threads": threads, "crf": meta.crf.placement, "crf_iterations": seg.crf_iterations,
        "zoom": zoom,
        "input_size": [sample.size[1], sample.size[0]],
        "model_size": [result.model_size[1], result.model_size[0]],
        "frames": frames, "warmup": warmup, "source": str(data) if data else "synthetic",
        "stages_ms": stats, "frames_per_s": 1000.0 / stats["total"]["mean"],
        # what a robot asks of a result now and then, timed after each frame, outside "total"
        "on_demand_ms": summarize_timings(on_demand),
        "objects_per_frame": float(np.mean(objects_found)),
        # Process CPU time (all threads) per frame against wall time: on cores shared with
        # other work, wall time inflates and CPU time much less (cpu/threads bounds the wall
        # time the same work needs on idle cores from below).
        "cpu_ms_per_frame": cpu_ms, "wall_ms_per_frame": wall_ms,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "share": {s: stats[s]["p50"] / max(sum(stats[k]["p50"] for k in STAGES), 1e-9)
                  for s in STAGES},
        "thesis": {"total_ms": THESIS_TOTAL_MS, "crf_ms": THESIS_CRF_MS,
                   "speedup_total": THESIS_TOTAL_MS / total,
                   "speedup_crf": THESIS_CRF_MS / crf_ms if crf_ms > 0.01 else None,
                   "speedup_rest": THESIS_REST_MS / rest},
        "rss_mb": {"start": round(rss_start, 1), "end": round(rss_mb(), 1),
                   "peak": round(peak_rss_mb(), 1), "trace": rss_trace},
        "environment": env,
    }
    if with_baselines:
        report["baselines"] = baselines(model, sample, threads=threads,
                                        crf_iterations=seg.crf_iterations or 10,
                                        checkpoint=Path(checkpoint) if checkpoint else None)
    return report


def _on_demand_ms(result: Any) -> tuple[dict[str, float], int]:
    """Wall ms of a result's ``objects()`` and ``overlay()`` (each computed once: the result
    caches objects), and how many objects it found."""
    t0 = time.perf_counter()
    found = result.objects()
    t1 = time.perf_counter()
    result.overlay()
    t2 = time.perf_counter()
    return {"objects": (t1 - t0) * 1e3, "overlay": (t2 - t1) * 1e3}, len(found)


def profile_markdown(report: dict[str, Any]) -> str:
    """The profile report as Markdown: stage table with thesis comparison, then baselines."""
    s, t = report["stages_ms"], report["thesis"]
    rows = [[stage, s[stage]["p50"], s[stage]["p90"], s[stage]["p99"],
             f"{100 * report['share'][stage]:.0f} %"] for stage in STAGES]
    rows.append(["**total**", s["total"]["p50"], s["total"]["p90"], s["total"]["p99"], "100 %"])
    env = report["environment"]
    fmt = lambda v: "n/a" if v is None else f"{v:.1f}x"  # noqa: E731
    text = (f"# edgeseg profile: {report['variant']}\n\n"
            f"`{report['model']}` on {report['engine_reason']} ({report['precision']}), "
            f"{report['threads']} thread(s); input {report['input_size'][0]}x"
            f"{report['input_size'][1]}, net at {report['model_size'][0]}x"
            f"{report['model_size'][1]}; CRF {report['crf']} "
            f"({report['crf_iterations']} stage iterations); {report['frames']} frames after "
            f"{report['warmup']} warm-up ({report['source']}).\n\n"
            + markdown_table(["stage", "p50 ms", "p90 ms", "p99 ms", "share of p50"], rows)
            + f"\n{report['frames_per_s']:.1f} frames/s; CPU time {report['cpu_ms_per_frame']:.1f} ms "
            f"per frame (all threads) against {report['wall_ms_per_frame']:.1f} ms wall, load "
            f"average {_load(report)}. Against the thesis (1170 ms per 960x540 "
            f"frame, CRF 690 ms): total {fmt(t['speedup_total'])}, CRF {fmt(t['speedup_crf'])}, "
            f"the rest {fmt(t['speedup_rest'])}. RSS {report['rss_mb']['start']:.0f} → "
            f"{report['rss_mb']['end']:.0f} MB (peak {report['rss_mb']['peak']:.0f} MB).\n\n"
            f"CPU: {env['cpu']} ({env['cpu_count']} cores; flags {', '.join(env['cpu_flags'])}); "
            f"onnxruntime {env.get('onnxruntime')}, openvino {env.get('openvino')}, numpy "
            f"{env['numpy']} with {blas_summary(env.get('blas'))}, opencv {env['opencv']}.\n"
            + _blas_note(env))
    demand = report.get("on_demand_ms")
    if demand:
        text += ("\n## On demand, per result (outside the total)\n\n" + markdown_table(
            ["call", "p50 ms", "p90 ms", "p99 ms"],
            [[f"`{name}()`", demand[name]["p50"], demand[name]["p90"], demand[name]["p99"]]
             for name in ("objects", "overlay")])
            + f"\n{report['objects_per_frame']:.1f} objects per frame; `objects()` is "
            "computed once per result (cached), `overlay()` at the input size.\n")
    if report.get("baselines"):
        text += "\n## Baselines (same run, median ms)\n\n" + markdown_table(
            ["what", "size", "p50 ms", "note"],
            [[b["name"], b["size"], b["p50_ms"], b["note"]] for b in report["baselines"]])
    return text


def _load(report: dict[str, Any]) -> str:
    load = report.get("load_average")
    return "n/a" if not load else "/".join(f"{v:.1f}" for v in load)


def plot_stages(report: dict[str, Any], path: Path) -> Path:
    """Horizontal bars: p50 per stage (this runtime) beside the thesis's CRF and the rest."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report["stages_ms"]
    fig, ax = plt.subplots(figsize=(7, 2.8))
    left = 0.0
    colours = ("tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:purple")
    for stage, colour in zip(STAGES, colours):
        ax.barh(1, s[stage]["p50"], left=left, color=colour, label=f"{stage} {s[stage]['p50']:.1f}")
        left += s[stage]["p50"]
    ax.barh(0, THESIS_REST_MS, color="tab:blue", alpha=0.4, label="thesis FCN + rest 480")
    ax.barh(0, THESIS_CRF_MS, left=THESIS_REST_MS, color="tab:green", alpha=0.4,
            label="thesis CRF 690")
    ax.set_yticks([0, 1])
    ax.set_yticklabels(["thesis (§ 4.5)", f"{report['variant']}\n{report['engine']}"])
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("p50 latency per 960x540 frame [ms] (log scale above 10)")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.grid(alpha=0.3, axis="x")
    return save_png(fig, path)


def save_png(fig: Any, path: Path) -> Path:
    """Lay out, write atomically (100 dpi) and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path


def write_report(out: Path, stem: str, report: dict[str, Any],
                 markdown: Callable[[dict[str, Any]], str],
                 plot: tuple[str, Callable[[dict[str, Any], Path], Path]]) -> list[Path]:
    """``stem``.json, ``stem``.md and the plot's PNG (only where matplotlib is installed)."""
    paths = [write_json(out / f"{stem}.json", report),
             atomic_write_text(out / f"{stem}.md", markdown(report))]
    if has_matplotlib():
        paths.append(plot[1](report, out / plot[0]))
    return paths


def write_profile(out: Path, report: dict[str, Any]) -> list[Path]:
    """profile.json, profile.md and stages.png (the PNG only where matplotlib is installed)."""
    return write_report(out, "profile", report, profile_markdown, ("stages.png", plot_stages))


def runtime_environment() -> dict[str, Any]:
    """``environment_info()`` with the engines' versions (read without importing them: RSS)
    and the CPU flags that decide engine speed."""
    flags = cpu_flags()
    env = environment_info()
    env["openvino"] = _package_version("openvino")
    env["onnxruntime"] = _package_version("onnxruntime")
    env["cpu_flags"] = [f for f in FLAGS_OF_INTEREST if f in flags]
    env["blas_hint"] = blas_hint(env["blas"], flags)
    return env


def _blas_note(env: dict[str, Any]) -> str:
    """The report's paragraph on forced BLAS kernels (``edgeseg.blas.blas_hint``), or ""."""
    hint = env.get("blas_hint")
    return f"\n**BLAS:** {hint}\n" if hint else ""


def _package_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def has_matplotlib() -> bool:
    """Whether matplotlib (the dev extra) is installed, for the PNGs."""
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def profile_stream(model: str | Path, *, resolution: tuple[int, int] = (960, 540),
                   frames: int = 300, warmup: int = 10, crf_iterations: int | None = None,
                   threads: int | None = 2, engine: str = "auto", precision: str = "auto",
                   data: str | Path | None = None, zoom: float = 1.0, queue_size: int = 1,
                   check_frames: int = 16, progress: Callable[[int], None] | None = None,
                   spin_wait: bool = False) -> dict[str, Any]:
    """``Segmenter.stream`` on ``warmup + frames`` frames (a pool of 8 distinct ones, cycled):
    sustained frames/s after the warm-up, latency per frame (read from the input → result
    out) p50/p90/p99, RSS along the run; beside it in the same run, sequential calls on the
    same frames (frames/s, measured before and after the stream), and whether the first
    ``check_frames`` labels of the stream equal those of sequential calls (a fresh segmenter
    each, so both see the same plane cache). spin_wait: ONNX Runtime's threads busy-wait
    (``RuntimeConfig.spin_wait``; off by default here, as on the robot paths that stream)."""
    from collections import deque

    if frames < 1 or warmup < 0:
        raise InputError(f"expected frames >= 1 and warmup >= 0, got {frames} and {warmup}")
    model = Path(model)
    config = RuntimeConfig(engine=engine, threads=threads, precision=precision,
                           crf_iterations=crf_iterations, zoom=zoom, spin_wait=spin_wait)
    width, height = resolution
    pool = (dataset_frames(data, 8) if data is not None else synthetic_frames(8, width, height))
    total = warmup + frames
    check = min(check_frames, total)
    sequential = Segmenter.from_onnx(model, config)
    reference = [sequential(pool[i % len(pool)]).labels for i in range(check)]
    timed_sequential = min(frames, 100)

    def sequential_fps() -> float:
        start = time.perf_counter()
        for i in range(timed_sequential):
            sequential(pool[i % len(pool)])
        return timed_sequential / (time.perf_counter() - start)

    # Sequential calls before and after the stream: the same machine state brackets it.
    sequential_before = sequential_fps()
    seg = Segmenter.from_onnx(model, config)
    pulled: deque[float] = deque()

    def source():
        for i in range(total):
            pulled.append(time.perf_counter())
            yield pool[i % len(pool)]

    rss_start = rss_mb()
    latencies, timings, rss_trace, same = [], [], [], []
    t_warm = time.perf_counter()
    for i, result in enumerate(seg.stream(source(), queue_size=queue_size)):
        now = time.perf_counter()
        latency = (now - pulled.popleft()) * 1e3
        if i < check:
            same.append(bool(np.array_equal(result.labels, reference[i])))
        if i == warmup - 1:
            t_warm = now
        if i >= warmup:
            latencies.append(latency)
            timings.append(result.timings_ms)
            if (i - warmup) % max(1, frames // 20) == 0:
                rss_trace.append([i - warmup, round(rss_mb(), 1)])
        if progress is not None:
            progress(i)
    wall_s = time.perf_counter() - t_warm
    sequential_after = sequential_fps()
    sequential_mean = 0.5 * (sequential_before + sequential_after)
    lat = np.asarray(latencies)
    p50, p90, p99 = (float(v) for v in np.percentile(lat, [50, 90, 99]))
    env = runtime_environment()
    return {
        "command": "profile --stream", "model": str(model),
        "variant": seg.metadata.variant or model.stem, "engine": seg.engine.name,
        "engine_reason": seg.engine_reason, "precision": getattr(seg.engine, "precision", "as stored"),
        "threads": threads, "spin_wait": spin_wait, "crf_iterations": seg.crf_iterations,
        "queue_size": queue_size,
        "input_size": [pool[0].size[1], pool[0].size[0]], "frames": frames, "warmup": warmup,
        "source": str(data) if data else "synthetic",
        "frames_per_s": frames / wall_s, "sequential_frames_per_s": sequential_mean,
        "sequential_frames_per_s_before_after": [sequential_before, sequential_after],
        "speedup_over_sequential": frames / wall_s / sequential_mean,
        "latency_ms": {"p50": p50, "p90": p90, "p99": p99, "mean": float(lat.mean()),
                       "max": float(lat.max())},
        "p99_over_p50": p99 / p50,
        "stages_ms": summarize_timings(timings),
        "labels_identical_to_sequential": all(same), "frames_checked": len(same),
        "rss_mb": {"start": round(rss_start, 1), "end": round(rss_mb(), 1),
                   "peak": round(peak_rss_mb(), 1), "trace": rss_trace},
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "environment": env,
    }


def stream_markdown(report: dict[str, Any]) -> str:
    """The ``profile --stream`` report as Markdown."""
    lat, env, rss = report["latency_ms"], report["environment"], report["rss_mb"]
    rows = [["stream (sustained)", report["frames_per_s"], lat["p50"], lat["p90"], lat["p99"]],
            ["sequential calls, same run (mean of before/after)",
             report["sequential_frames_per_s"], "", "", ""]]
    return (f"# edgeseg profile --stream: {report['variant']}\n\n"
            f"`{report['model']}` on {report['engine_reason']}, {report['threads']} thread(s) "
            f"({'spinning' if report.get('spin_wait') else 'not spinning'}); "
            f"input {report['input_size'][0]}x{report['input_size'][1]}, CRF "
            f"{report['crf_iterations']} iterations; {report['frames']} frames after "
            f"{report['warmup']} warm-up ({report['source']}), queues of {report['queue_size']}.\n\n"
            + markdown_table(["mode", "frames/s", "latency p50 ms", "p90 ms", "p99 ms"], rows)
            + f"\nStream / sequential: {report['speedup_over_sequential']:.2f}x; p99 / p50 latency "
            f"{report['p99_over_p50']:.2f}; labels identical to sequential calls: "
            f"{'yes' if report['labels_identical_to_sequential'] else 'NO'} (first "
            f"{report['frames_checked']} frames); RSS {rss['start']:.0f} → {rss['end']:.0f} MB "
            f"(peak {rss['peak']:.0f} MB); load average {_load(report)}.\n\n"
            f"CPU: {env['cpu']} ({env['cpu_count']} cores; flags {', '.join(env['cpu_flags'])}); "
            f"onnxruntime {env.get('onnxruntime')}, openvino {env.get('openvino')}, numpy with "
            f"{blas_summary(env.get('blas'))}.\n" + _blas_note(env))


def plot_stream(report: dict[str, Any], path: Path) -> Path:
    """RSS over the stream's frames (flat = no leak)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trace = np.asarray(report["rss_mb"]["trace"], np.float64).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(6, 2.6))
    ax.plot(trace[:, 0], trace[:, 1], marker=".")
    ax.set_xlabel("frame (after warm-up)")
    ax.set_ylabel("RSS [MB]")
    ax.set_title(f"stream: {report['frames_per_s']:.1f} frames/s, p50 {report['latency_ms']['p50']:.0f}"
                 f" ms, p99 {report['latency_ms']['p99']:.0f} ms", fontsize=9)
    ax.grid(alpha=0.3)
    return save_png(fig, path)


def write_stream(out: Path, report: dict[str, Any]) -> list[Path]:
    """stream.json, stream.md and stream.png (the PNG only where matplotlib is installed)."""
    return write_report(out, "stream", report, stream_markdown, ("stream.png", plot_stream))
