"""The thesis network's inference at 960x540 on each engine and precision (random weights).

The full-width VGG16 FCN-8s RGB-H of ``profiles/thesis.yaml`` with the reduced fc6
(``--set model.fc6=reduced``: 3x3 x 1024, DeepLab-LargeFOV style) and, beside it, the
original 7x7 x 4096 fc6; FCN alone (the CRF is the runtime's stage). Weights are random:
latency does not depend on them. Rows, all in one run on the same frame:

- ONNX Runtime FP32 (reduced fc6, and original fc6);
- ONNX Runtime INT8 QDQ: the export's quantizer (``edgeseg.compress.int8``: uint8
  activations, int8 per-channel weights), calibrated on a few realistic inputs;
- OpenVINO bf16 and OpenVINO on the same INT8 QDQ file (with the ``[openvino]`` extra).

``edgeseg bench thesis-net --out DIR [--resolution 960x540] [--repeats 3]`` prints the table
and writes ``thesis_net.json`` / ``.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_bytes, atomic_write_text
from edgeseg.benchmarks.timing import median_seconds
from edgeseg.reports.report import environment_info, markdown_table, write_json


def _time(fn: Callable[[], Any], repeats: int) -> float:
    """Median ms of ``fn`` over ``repeats`` calls after one warm-up call."""
    return median_seconds(fn, repeats)[1] * 1e3


def _realistic_feed(width: int, height: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Network input of a realistic synthetic frame (runtime_profile's frames)."""
    from edgeseg.benchmarks.runtime_profile import synthetic_frames
    from edgeseg.config.schema import Profile
    from edgeseg.preprocess.pipeline import FramePreprocessor

    profile = Profile()
    frame = synthetic_frames(1, width, height, seed)[0]
    net_input = FramePreprocessor(profile.ground, profile.encoding).network_input(frame)
    return {"rgb": net_input.rgb[None], "depth": net_input.depth[None]}


def export_thesis_nets(out: Path) -> dict[str, Path]:
    """ONNX files (FCN only) of the thesis net with reduced and with original fc6."""
    import torch

    from edgeseg.config.loader import load_profile
    from edgeseg.export.onnx_graph import export_onnx
    from edgeseg.model import build_model_from_profile

    paths = {}
    for fc6 in ("reduced", "original"):
        path = out / f"thesis_{fc6}_fp32.onnx"
        if not path.is_file():
            profile = load_profile("thesis", [f"model.fc6={fc6}"])
            torch.manual_seed(0)
            net = build_model_from_profile(profile).eval()
            export_onnx(net, profile, path, crf="stage", variant=f"thesis_{fc6}_fp32",
                        example_size=(64, 96))
            del net
        paths[fc6] = path
    return paths


def quantize_int8(fp32: Path, out: Path, width: int, height: int) -> Path:
    """The export's INT8 QDQ graph (``edgeseg.compress.int8``: uint8 activations, int8
    per-channel weights) of ``fp32``, calibrated on 4 realistic inputs of width x height."""
    import onnx

    from edgeseg.compress.int8 import quantize_int8 as quantize
    from edgeseg.export.parity import NetFrame

    path = out / fp32.name.replace("_fp32", "_int8")
    if not path.is_file():
        frames = []
        for seed in range(4):
            feed = _realistic_feed(width, height, seed)
            frames.append(NetFrame(f"calib_{seed}", feed["rgb"][0], feed["depth"][0],
                                   np.zeros((height, width), np.uint8)))
        atomic_write_bytes(path, quantize(onnx.load(str(fp32)), frames).SerializeToString())
    return path


def run_benchmark(out: Path, *, width: int = 960, height: int = 540, repeats: int = 3,
                  threads: int = 2) -> dict[str, Any]:
    """Export, quantize and time every row; returns the report."""
    from edgeseg.runtime.engines import (
        OnnxRuntimeEngine,
        OpenVinoEngine,
        openvino_available,
        openvino_has_bf16,
    )

    out.mkdir(parents=True, exist_ok=True)
    nets = export_thesis_nets(out)
    calibration = (max(64, width // 3), max(64, height // 3))  # calibration at 1/3 size: faster
    int8 = quantize_int8(nets["reduced"], out, *calibration)
    feed = _realistic_feed(width, height)
    rows = []

    def add(name: str, path: Path, engine: Any) -> None:
        ms = _time(lambda: engine.run(feed), repeats)
        scores = engine.run(feed)
        rows.append({"name": name, "file": path.name, "size_mb": path.stat().st_size / 1e6,
                     "p50_ms": ms, "labels": scores[0].argmax(0)})

    add("reduced fc6, ONNX Runtime FP32", nets["reduced"], OnnxRuntimeEngine(nets["reduced"], threads))
    add("reduced fc6, ONNX Runtime INT8 QDQ", int8, OnnxRuntimeEngine(int8, threads))
    if openvino_available():
        if openvino_has_bf16():  # elsewhere OpenVINO would run f32 under the bf16 hint
            add("reduced fc6, OpenVINO bf16", nets["reduced"],
                OpenVinoEngine(nets["reduced"], threads, "bf16"))
        add("reduced fc6, OpenVINO INT8 QDQ", int8, OpenVinoEngine(int8, threads, "fp32"))
    add("original fc6, ONNX Runtime FP32", nets["original"],
        OnnxRuntimeEngine(nets["original"], threads))
    reference = rows[0]["labels"]
    for row in rows:
        labels = row.pop("labels")
        row["argmax_agreement_vs_fp32"] = (float(np.mean(labels == reference))
                                           if row["file"] != nets["original"].name else None)
    report = {"benchmark": "thesis_net", "resolution": [width, height], "threads": threads,
              "repeats": repeats, "weights": "random (seed 0)",
              "int8": "edgeseg.compress.int8 (QDQ, uint8 activations, int8 per-channel weights), 4 frames",
              "rows": rows, "environment": environment_info()}
    write_json(out / "thesis_net.json", report)
    atomic_write_text(out / "thesis_net.md", thesis_markdown(report))
    return report


def thesis_markdown(report: dict[str, Any]) -> str:
    """The rows as a Markdown table."""
    fmt = lambda v: "n/a" if v is None else f"{v:.4f}"  # noqa: E731
    return (f"Thesis net (VGG16 FCN-8s RGB-H, full width, random weights), FCN only, "
            f"{report['resolution'][0]}x{report['resolution'][1]}, {report['threads']} threads, "
            f"median of {report['repeats']}; CPU {report['environment']['cpu']}\n\n"
            + markdown_table(["variant", "file MB", "p50 ms", "argmax agreement vs FP32"],
                             [[r["name"], r["size_mb"], r["p50_ms"],
                               fmt(r["argmax_agreement_vs_fp32"])] for r in report["rows"]]))
