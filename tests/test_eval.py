"""``edgeseg eval``: the report files and schema, and the same numbers for a checkpoint (torch)
and its ONNX export (ONNX Runtime, through the torch-free runtime segmenter)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edgeseg.cli.main import main
from edgeseg.metrics import scores_from_confusion
from edgeseg.train.checkpoint import load_checkpoint
from edgeseg.train.loop import RunSpec, train_run
from tests.train_data import make_dataset, tiny_rgbh_profile


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(data folder, model.pt, model.onnx) of a few-step RGB-H + CRF run."""
    root = tmp_path_factory.mktemp("eval")
    data = make_dataset(root / "ds", frames=10)
    profile = tiny_rgbh_profile("train.stages=[rgbh, crf]", "train.rgbh.iterations=8",
                                "train.rgbh.learning_rate=0.01", "train.accumulate_steps=1",
                                "train.validate_every=0")
    model = train_run(RunSpec(profile=profile, data_dir=data, out_dir=root / "run",
                              stages=profile.train.stages, progress=False))
    from edgeseg.export.onnx_graph import export_onnx
    from edgeseg.model import build_model_from_profile
    from edgeseg.model.weights import load_weights

    payload = load_checkpoint(model)
    net = build_model_from_profile(payload["profile"])
    load_weights(net, payload["model"])
    onnx_path = export_onnx(net, payload["profile"], root / "model.onnx", example_size=(64, 96))
    return data, model, onnx_path


def _eval(model: Path, data: Path, out: Path) -> dict:
    code = main(["eval", "--model", str(model), "--data", str(data), "--split", "test", "--out",
                 str(out), "--overlays", "2", "--no-progress"])
    assert code == 0
    return json.loads((out / "metrics.json").read_text())


def test_checkpoint_and_onnx_give_the_same_numbers(trained: tuple[Path, Path, Path],
                                                   tmp_path: Path) -> None:
    data, model, onnx_path = trained
    torch_report = _eval(model, data, tmp_path / "torch")
    onnx_report = _eval(onnx_path, data, tmp_path / "onnx")
    assert torch_report["model_kind"] == "checkpoint" and onnx_report["model_kind"] == "onnx"
    confusion_t = np.asarray(torch_report["confusion"])
    confusion_o = np.asarray(onnx_report["confusion"])
    assert confusion_t.sum() == confusion_o.sum() > 0
    # Float differences may flip an argmax tie; anything more is a preprocessing mismatch.
    assert np.abs(confusion_t - confusion_o).sum() <= 0.001 * confusion_t.sum()
    for key in ("PA", "mPA", "mIU", "fwIU", "mFP", "trimap_mIU"):
        assert onnx_report[key] == pytest.approx(torch_report[key], abs=2e-3), key


def test_report_schema_and_files(trained: tuple[Path, Path, Path], tmp_path: Path) -> None:
    data, model, _ = trained
    report = _eval(model, data, tmp_path / "out")
    names = ["ground", "pallet", "person", "forklift", "marker", "void"]
    assert report["schema"] == "edgeseg-eval/1" and report["class_names"] == names
    for key in ("mIU", "mPA", "PA", "fwIU", "mFP", "per_class", "trimap", "trimap_mIU",
                "trimap_mPA", "trimap_per_class", "confusion", "frames", "environment"):
        assert key in report, key
    assert set(report["per_class"]) == set(names)
    assert set(report["trimap"]) == {"2", "5", "10", "20", "40", "80"}
    recomputed = scores_from_confusion(np.asarray(report["confusion"]), names)
    assert report["mIU"] == pytest.approx(recomputed["mIU"])
    assert report["PA"] == pytest.approx(recomputed["PA"])
    # A wider band holds more pixels: at 80 px (wider than the 64x96 frames) it is the image.
    assert report["trimap"]["80"]["PA"] == pytest.approx(report["PA"])
    out = tmp_path / "out"
    csv_lines = (out / "metrics.csv").read_text().splitlines()
    assert csv_lines[0].startswith("class,PA,IU,FPR,pixels,trimap20_PA") and len(csv_lines) == 8
    assert "| PA | mPA | mIU |" in (out / "metrics.md").read_text()
    assert (out / "trimap.png").stat().st_size > 1000
    overlays = sorted((out / "overlays").glob("*.png"))
    assert len(overlays) == 2


def test_runtime_segmenter_and_eval_stay_free_of_torch() -> None:
    code = ("import sys, edgeseg.runtime, edgeseg.runtime.segmenter, edgeseg.evaluation.runner, "
            "edgeseg.evaluation.outputs, edgeseg.evaluation.predictors, edgeseg.cli.evaluate; "
            "print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
