"""``edgeseg profile``: the latency report's schema and arithmetic, and --accuracy over an
export folder (a table with one row per variant × CRF setting and a Pareto front)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from edgeseg.benchmarks.runtime_profile import THESIS_TOTAL_MS
from edgeseg.cli.main import main
from edgeseg.pretrained import default_model_path
from edgeseg.runtime.model_file import METADATA_KEY

onnx = pytest.importorskip("onnx")

DATA = Path(__file__).parent / "data" / "warehouse"


def test_profile_reports_stages_against_the_thesis(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["profile", "--out", str(out), "--resolution", "320x180", "--frames", "4",
                 "--warmup", "1", "--threads", "1", "--engine", "onnxruntime",
                 "--crf-iters", "3"]) == 0, capsys.readouterr().err
    report = json.loads((out / "profile.json").read_text())
    stages = report["stages_ms"]
    assert list(stages) == ["scale", "preprocess", "infer", "crf", "upsample", "total"]
    assert all(stages[s]["p50"] <= stages[s]["p90"] <= stages[s]["p99"] for s in stages)
    assert report["crf"] == "stage" and report["crf_iterations"] == 3
    assert report["model_size"] == [320, 180] and report["input_size"] == [320, 180]
    assert abs(report["thesis"]["speedup_total"] - THESIS_TOTAL_MS / stages["total"]["p50"]) < 1e-9
    assert abs(sum(report["share"].values()) - 1.0) < 1e-6
    assert report["rss_mb"]["peak"] > 0 and report["environment"]["cpu_count"] >= 1
    names = [b["name"] for b in report["baselines"]]
    assert any("ONNX Runtime FP32, input size" in n for n in names)
    assert any("SeparableCRF" in n for n in names)
    assert (out / "stages.png").stat().st_size > 1000 and "p50" in (out / "profile.md").read_text()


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
    assert any(r["pareto"] for r in rows)
    assert (out / "pareto.png").is_file()
    assert main(["profile", "--accuracy", "--model", str(models), "--out", str(tmp_path / "b")]) == 2
    assert "expected --data" in capsys.readouterr().err
