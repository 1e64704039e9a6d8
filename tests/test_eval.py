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
from edgeseg.evaluation.metrics import scores_from_confusion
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
    onnx_path = root / "model.onnx"
    assert main(["export", "--model", str(model), "--out", str(onnx_path)]) == 0
    return data, model, onnx_path


def test_export_writes_a_self_describing_graph_and_never_overwrites(
        trained: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _, model, onnx_path = trained
    from edgeseg.runtime.model_file import read_pipeline_metadata

    metadata = read_pipeline_metadata(onnx_path)
    assert metadata.profile == load_checkpoint(model)["profile"]
    before = onnx_path.read_bytes()
    assert main(["export", "--model", str(model), "--out", str(onnx_path)]) == 2
    assert "existing" in capsys.readouterr().err and onnx_path.read_bytes() == before
    assert main(["export", "--model", str(model), "--out", str(tmp_path / "model.bin")]) == 2
    assert ".onnx" in capsys.readouterr().err
    assert main(["export", "--model", str(tmp_path / "none.pt"), "--out",
                 str(tmp_path / "m.onnx")]) == 2
    assert not (tmp_path / "m.onnx").exists()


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


def test_ablation_table_compares_models_on_one_split(trained: tuple[Path, Path, Path],
                                                     tmp_path: Path) -> None:
    from edgeseg.benchmarks.ablation import main as ablation_main
    from edgeseg.benchmarks.ablation import parse_named_models
    from edgeseg.errors import InputError

    data, model, onnx_path = trained
    out = tmp_path / "ablation"
    assert ablation_main([f"torch={model}", f"onnx={onnx_path}", "--data", str(data), "--out",
                          str(out)]) == 0
    rows = json.loads((out / "ablation.json").read_text())["rows"]
    assert [r["name"] for r in rows] == ["torch", "onnx"]
    reference = _eval(model, data, tmp_path / "eval")
    assert rows[0]["mIU"] == pytest.approx(reference["mIU"])
    assert rows[1]["mIU"] == pytest.approx(rows[0]["mIU"], abs=0.01)
    table = (out / "ablation.md").read_text()
    assert "| torch |" in table and "IU ground" in table and (out / "ablation.png").stat().st_size
    with pytest.raises(InputError, match="NAME=PATH"):
        parse_named_models(["model.pt"])
    with pytest.raises(InputError, match="unique"):
        parse_named_models(["a=x.pt", "a=y.pt"])
