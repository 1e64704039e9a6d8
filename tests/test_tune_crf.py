"""``edgeseg tune-crf``: the search beats a deliberately bad start, the written file scores in
``edgeseg eval`` exactly what the search reported, the FCN runs once per frame, and bad inputs
are one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest

from edgeseg.cli.main import main
from edgeseg.evaluation.job import evaluate_model
from edgeseg.export.crf_tuning import CRFValues, tune_crf, with_crf_values, write_crf_model
from edgeseg.pretrained import default_model_path
from edgeseg.runtime.model_file import read_pipeline_metadata
from edgeseg.train.checkpoint import load_checkpoint

DATA = Path(__file__).parent / "data"
WAREHOUSE = DATA / "warehouse"  # six generator frames; their one split is named "test"
STAGE_MODEL = Path(__file__).parents[1] / "edgeseg" / "pretrained" / "edge_rgbh_crf_stage.onnx"
# Deliberately bad: kernels 200 px wide that ignore colour (θβ 80) and a wide spatial kernel
# smear every label across its neighbours, so small objects (people, markers) are lost.
BAD = CRFValues(theta_alpha_px=200.0, theta_beta=80.0, theta_gamma_px=10.0)


@pytest.fixture(scope="module")
def bad_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tune") / "bad_start.onnx"
    write_crf_model(STAGE_MODEL, path, with_crf_values(read_pipeline_metadata(STAGE_MODEL), BAD))
    return path


def test_search_beats_a_bad_start_and_writes_what_eval_measures(bad_model: Path,
                                                                tmp_path: Path) -> None:
    meta = read_pipeline_metadata(bad_model)  # the fixture holds the bad values (read back)
    assert (meta.crf.config.theta_alpha_px, meta.profile.crf.theta_beta) == (200.0, 80.0)
    result = tune_crf(bad_model, WAREHOUSE, tmp_path, split="test", trials=6, seed=0)
    report = result.report
    start, best = report["start"], report["best"]
    assert (start["theta_alpha_px"], start["theta_beta"], start["theta_gamma_px"]) == (200, 80, 10)
    assert report["network_runs"] == 6 and report["network_replays"] == 5 * 6  # FCN once a frame

    # Independent: edgeseg eval's own path on the two files.
    evaluated_bad = evaluate_model(bad_model, WAREHOUSE, tmp_path / "eval_bad", split="test",
                                   overlay_frames=0)
    evaluated_best = evaluate_model(result.model_out, WAREHOUSE, tmp_path / "eval_best",
                                    split="test", overlay_frames=0)
    assert evaluated_bad.report["mIU"] == start["mIU"]
    assert evaluated_best.report["mIU"] == best["mIU"]
    assert evaluated_best.report["trimap_mIU"] == best["trimap_mIU"]
    # The 2026-12-25 default model measured 0.720 → 0.739 in 6 trials (its trained CRF is
    # near Potts, so the bad widths cost it less than they cost the 2026-12-20 model).
    assert best["mIU"] > start["mIU"] + 0.01

    written = read_pipeline_metadata(result.model_out)
    for key in ("theta_alpha_px", "theta_beta", "theta_gamma_px"):
        assert getattr(written.crf.config, key) == pytest.approx(best[key])
        assert getattr(written.profile.crf, key) == pytest.approx(best[key])
    assert (written.crf.parameters.spatial_weight == meta.crf.parameters.spatial_weight).all()
    assert onnx.load(str(result.model_out)).graph == onnx.load(str(bad_model)).graph

    on_disk = json.loads((tmp_path / "tune_crf.json").read_text())
    assert [t["trial"] for t in on_disk["trials"]] == list(range(6)) and on_disk["written"]
    assert max(t["mIU"] for t in on_disk["trials"]) == best["mIU"]
    assert "| trial |" in (tmp_path / "tune_crf.md").read_text()
    assert (tmp_path / "tune_crf.png").stat().st_size > 5000


def test_in_place_replaces_the_model_file(bad_model: Path, tmp_path: Path, capsys) -> None:
    model = tmp_path / "m.onnx"
    model.write_bytes(bad_model.read_bytes())
    code = main(["tune-crf", "--model", str(model), "--data", str(WAREHOUSE), "--split", "test",
                 "--trials", "3", "--max-frames", "2", "--tune-weights", "--in-place",
                 "--checkpoint", str(default_model_path("checkpoint")),
                 "--out", str(tmp_path / "out")])
    assert code == 0 and "tune-crf: 3 trial(s) on 2 frame(s)" in capsys.readouterr().out
    best = json.loads((tmp_path / "out/tune_crf.json").read_text())["best"]
    written = read_pipeline_metadata(model)
    assert written.crf.config.theta_alpha_px == pytest.approx(best["theta_alpha_px"])
    assert not (tmp_path / "out/m.onnx").exists()
    # The checkpoint copy: the same values in its profile, its CRF weights scaled alike.
    copy = load_checkpoint(tmp_path / "out" / default_model_path("checkpoint").name)
    original = load_checkpoint(default_model_path("checkpoint"))
    assert copy["profile"].crf.theta_beta == pytest.approx(best["theta_beta"])
    assert copy["extra"]["crf_tuned"]["theta_gamma_px"] == pytest.approx(best["theta_gamma_px"])
    ratio = copy["model"]["crf.bilateral_weight"] / original["model"]["crf.bilateral_weight"]
    assert ratio.numpy() == pytest.approx(best["bilateral_scale"], rel=1e-5)
    assert written.crf.parameters.bilateral_weight == pytest.approx(
        copy["model"]["crf.bilateral_weight"].numpy(), rel=1e-6)


@pytest.mark.parametrize("args, needle", [
    (["--model", "{graph}"], "exported with --crf stage (its CRF parameters in the metadata), got CRF "
                             "placement 'graph'"),
    (["--model", "{pt}"], "expected an ONNX file exported with --crf stage, got"),
    (["--model", "{tmp}/missing.onnx"], "got missing path"),
    (["--trials", "0"], "--trials: expected at least 1, got 0"),
    (["--split", "val"], "val"),
    (["--max-frames", "-1"], "--max-frames: expected 0 (all) or more"),
    (["--checkpoint", "{tmp}/none.pt"], "--checkpoint: expected the edgeseg checkpoint"),
])
def test_bad_inputs_are_one_line_errors(args: list[str], needle: str, tmp_path: Path,
                                        capsys) -> None:
    names = {"graph": str(default_model_path()), "pt": str(default_model_path("checkpoint")),
             "tmp": str(tmp_path)}
    argv = ["tune-crf", "--model", str(STAGE_MODEL), "--data", str(WAREHOUSE), "--split", "test",
            "--out", str(tmp_path / "out")]
    argv += [a.format(**names) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_a_checkpoint_of_another_model_is_refused(tmp_path: Path, capsys) -> None:
    from edgeseg.train.checkpoint import save_checkpoint

    original = load_checkpoint(default_model_path("checkpoint"))
    model = dict(original["model"])
    model["crf.spatial_weight"] = model["crf.spatial_weight"] + 0.5  # not the exported weights
    other = save_checkpoint(tmp_path / "other.pt", profile=original["profile"], model=model,
                            step=original["step"])
    argv = ["tune-crf", "--model", str(STAGE_MODEL), "--data", str(WAREHOUSE), "--split", "test",
            "--trials", "1", "--max-frames", "1", "--checkpoint", str(other),
            "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "expected the checkpoint the ONNX file was exported" in err
    assert not (tmp_path / "out" / "tune_crf.json").exists()  # refused before the first trial
