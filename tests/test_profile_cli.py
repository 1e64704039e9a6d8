"""``edgeseg profile``: the latency report's schema and arithmetic, and --accuracy over an
export folder (a table with one row per variant × CRF setting and a Pareto front)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from edgeseg.benchmarks.runtime_accuracy import pareto_flags
from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.blas import blas_summary
from edgeseg.cli.main import main
from edgeseg.pretrained import default_model_path
from edgeseg.reports.report import cpu_flags
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime.model_file import METADATA_KEY

onnx = pytest.importorskip("onnx")

DATA = Path(__file__).parent / "data" / "warehouse"


def test_profile_reports_stages_against_the_thesis(tmp_path, capsys):
    """At 640x360, twice the bundled model's 320x180 training camera, so the scale stage runs;
    the thesis numbers are its own (§ 4.5: 1170 ms per frame, 690 ms of it the CRF)."""
    out = tmp_path / "p"
    assert main(["profile", "--out", str(out), "--resolution", "640x360", "--frames", "4",
                 "--warmup", "1", "--threads", "1", "--engine", "onnxruntime",
                 "--crf-iters", "3"]) == 0, capsys.readouterr().err
    report = json.loads((out / "profile.json").read_text())
    stages = report["stages_ms"]
    assert list(stages) == ["scale", "preprocess", "infer", "crf", "upsample", "total"]
    assert all(stages[s]["p50"] <= stages[s]["p90"] <= stages[s]["p99"] for s in stages)
    assert report["crf"] == "stage" and report["crf_iterations"] == 3
    assert report["input_size"] == [640, 360] and report["model_size"] == [320, 180]
    assert report["frames"] == 4 and report["warmup"] == 1
    # The warm-up frame is not among the timed ones: the RSS trace samples frames 0..3.
    assert [frame for frame, _ in report["rss_mb"]["trace"]] == [0, 1, 2, 3]
    total, crf = stages["total"]["p50"], stages["crf"]["p50"]
    thesis = report["thesis"]
    assert (thesis["total_ms"], thesis["crf_ms"]) == (1170.0, 690.0)
    assert thesis["speedup_total"] == pytest.approx(1170.0 / total, rel=1e-9)
    assert thesis["speedup_crf"] == pytest.approx(690.0 / crf, rel=1e-9)
    assert thesis["speedup_rest"] == pytest.approx(480.0 / (total - crf), rel=1e-9)
    p50 = {s: stages[s]["p50"] for s in ("scale", "preprocess", "infer", "crf", "upsample")}
    assert report["share"] == pytest.approx({s: v / sum(p50.values()) for s, v in p50.items()})
    assert report["rss_mb"]["peak"] > 0 and report["environment"]["cpu_count"] >= 1
    sizes = {b["name"]: b["size"] for b in report["baselines"]}
    assert sizes["FCN, ONNX Runtime FP32, input size (no scale stage)"] == "640x360"
    assert sizes["FCN, ONNX Runtime FP32, model scale"] == "320x180"
    assert any("SeparableCRF" in n for n in sizes)
    text = (out / "profile.md").read_text()
    assert "input 640x360, net at 320x180" in text and "p50" in text
    # numpy's BLAS kernels beside the CPU flags, and the forced-kernel note exactly where this
    # machine forces AVX2 kernels on an AVX-512 CPU (the shells of some of ours do)
    blas = report["environment"]["blas"]
    assert f"with {blas_summary(blas)}, opencv" in text
    forced = os.environ.get("OPENBLAS_CORETYPE")
    if forced and blas and blas["library"] == "openblas":
        assert blas["kernels"].lower() == forced.lower()
    note = forced in ("Haswell", "Zen", "Sandybridge") and "avx512f" in cpu_flags()
    assert ("**BLAS:** OPENBLAS_CORETYPE=" in text) == (note and bool(blas) and blas["library"] == "openblas")
    assert (out / "stages.png").stat().st_size > 1000
    # objects() and overlay() per result, outside the total; the objects counted again on the
    # same frames (5 distinct synthetic frames, warm-up 0, timed 1..4) by a segmenter of our own
    demand = report["on_demand_ms"]
    assert set(demand) == {"objects", "overlay"}
    assert all(0 < demand[c]["p50"] <= demand[c]["p90"] <= demand[c]["p99"] for c in demand)
    seg = Segmenter.from_onnx(default_model_path("runtime"),
                              RuntimeConfig(engine="onnxruntime", threads=1, crf_iterations=3))
    pool = synthetic_frames(5, 640, 360)
    results = [seg(frame) for frame in pool]  # in the profile's order: its plane cache too
    counts = [len(result.objects()) for result in results[1:]]
    assert max(counts) > 0 and report["objects_per_frame"] == pytest.approx(np.mean(counts))
    assert "On demand, per result" in text and "`objects()`" in text


def test_profile_runs_the_crf_iterations_the_runtime_runs_by_default(tmp_path, capsys):
    """Without --crf-iters the profile times what `edgeseg segment` runs: the CRF-RNN's
    training unroll, at most the file's inference iterations (read here from the file's own
    metadata: 5 trained, 10 for inference in the bundled model)."""
    graph = onnx.load(str(default_model_path("runtime")), load_external_data=False)
    crf = json.loads(next(p.value for p in graph.metadata_props if p.key == METADATA_KEY))["crf"]
    expected = min(crf["config"]["iterations_train"], crf["config"]["iterations_infer"])
    assert expected != 10  # else the old fixed default of 10 would pass too
    out = tmp_path / "p"
    assert main(["profile", "--out", str(out), "--resolution", "320x180", "--frames", "1",
                 "--warmup", "0", "--threads", "1", "--engine", "onnxruntime",
                 "--no-baselines"]) == 0, capsys.readouterr().err
    assert json.loads((out / "profile.json").read_text())["crf_iterations"] == expected


def test_pareto_flags_on_a_hand_made_front():
    # (latency ms, mIU): a and b are the front; c is slower and worse than a; d ties b's
    # latency with less mIU; e equals a (neither beats the other); f ties b's mIU, slower.
    points = [(10.0, 0.50), (20.0, 0.60), (15.0, 0.40), (20.0, 0.55), (10.0, 0.50), (25.0, 0.60)]
    assert pareto_flags(points) == [True, True, False, False, True, False]
    assert pareto_flags([(5.0, 0.9)]) == [True]
    assert pareto_flags([(5.0, 0.9), (6.0, 0.95), (4.0, 0.8)]) == [True, True, True]


def test_profile_accuracy_over_an_export_folder(tmp_path, capsys):
    models = tmp_path / "exports"
    models.mkdir()
    shutil.copy(default_model_path("runtime"), models / "stage.onnx")
    # No variant in its metadata: the row is named after the file.
    graph = onnx.load(str(default_model_path("onnx")))
    for prop in graph.metadata_props:
        if prop.key == METADATA_KEY:
            payload = json.loads(prop.value)
            payload["variant"] = None
            prop.value = json.dumps(payload)
    onnx.save(graph, str(models / "graph.onnx"))
    out = tmp_path / "a"
    assert main(["profile", "--accuracy", "--model", str(models), "--data", str(DATA),
                 "--max-frames", "3", "--crf-iters", "0,5", "--threads", "1", "--out",
                 str(out)]) == 0, capsys.readouterr().err
    rows = json.loads((out / "accuracy.json").read_text())["rows"]
    assert [(r["file"], r["crf"]) for r in rows] == [
        ("graph.onnx", "in graph"), ("stage.onnx", "off"), ("stage.onnx", "stage, 5 it.")]
    assert rows[1]["variant"] == "fp32_crf_stage" and rows[0]["variant"] == "graph"  # else stem
    assert all(0.5 < r["mIU"] <= 1.0 for r in rows)
    # The CRF stage raises trimap mIU (thesis § 4.5), here on three bundled frames.
    assert rows[2]["trimap_mIU"] > rows[1]["trimap_mIU"] + 0.005, rows
    front = pareto_flags([(r["p50_ms"], r["mIU"]) for r in rows])
    assert [r["pareto"] for r in rows] == front and any(front)
    table = (out / "accuracy.md").read_text()
    assert table.count("| yes |") == sum(front)
    assert (out / "pareto.png").is_file()
    assert main(["profile", "--accuracy", "--model", str(models), "--out", str(tmp_path / "b")]) == 2
    assert "expected --data" in capsys.readouterr().err
