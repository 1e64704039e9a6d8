"""Bad input stops training before the first step, with every problem listed."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from edgeseg.cli.main import main
from edgeseg.config import load_profile
from edgeseg.errors import ConfigError, InputError
from edgeseg.model import build_model_from_profile
from edgeseg.train.loop import RunSpec, train_run
from tests.train_data import TINY_RGBH, make_dataset, tiny_rgbh_profile


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("trainerr") / "ds", frames=6)


def _run(profile, data: Path, out: Path, stages=None, init=None) -> None:
    train_run(RunSpec(profile=profile, data_dir=data, out_dir=out,
                      stages=stages or profile.train.stages, init_path=init, progress=False))


def test_all_problems_are_listed_before_the_first_step(data_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(data_dir, bad)
    label_path = sorted((bad / "label").glob("*.png"))[0]
    labels = cv2.imread(str(label_path), cv2.IMREAD_UNCHANGED)
    labels[:2, :2] = 9
    cv2.imwrite(str(label_path), labels)
    # tiny's HHA late-fusion net cannot take the RGB → RGB-H transplant.
    profile = load_profile("tiny", ["train.stages=[rgb, rgbh]", "train.crop_size=[512, 512]",
                                    "train.augment=false"])
    with pytest.raises(InputError) as info:
        _run(profile, bad, tmp_path / "run")
    text = str(info.value)
    assert "transplant expects model.input 'rgb_h'" in text
    assert "crop_size 512x512" in text
    assert "expected label values 0..5 or 255" in text and "[9]" in text
    assert not (tmp_path / "run" / "rgb").exists()


def test_empty_split_and_foreign_classes(data_dir: Path, tmp_path: Path) -> None:
    profile = tiny_rgbh_profile("train.train_split=nope", "train.validate_every=5",
                                "train.val_split=missing", "classes.names=[a, b]",
                                "balance.keep_fractions=[1.0, 1.0]")
    with pytest.raises(InputError) as info:
        _run(profile, data_dir, tmp_path / "run")
    text = str(info.value)
    assert "training split 'nope', got none" in text
    assert "validation split 'missing'" in text
    assert "expected the classes ['a', 'b']" in text


def test_init_of_another_architecture(data_dir: Path, tmp_path: Path) -> None:
    other = build_model_from_profile(load_profile("tiny", [*TINY_RGBH, "model.width_multiplier=0.0625",
                                                           "crf.enabled=false"]))
    path = tmp_path / "other.pt"
    torch.save(other.state_dict(), path)
    profile = tiny_rgbh_profile("train.stages=[rgbh]")
    with pytest.raises(InputError, match="got another architecture") as info:
        _run(profile, data_dir, tmp_path / "run", init=path)
    assert "shape mismatches" in str(info.value)
    assert not (tmp_path / "run" / "rgbh" / "last.pt").exists()


def test_init_from_an_rgb_state_dict_is_transplanted(data_dir: Path, tmp_path: Path) -> None:
    rgb = build_model_from_profile(load_profile("tiny", ["model.input=rgb", "model.fusion=none",
                                                         "crf.enabled=false"]), seed=5)
    path = tmp_path / "rgb.pt"
    torch.save(rgb.state_dict(), path)
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.rgbh.iterations=1",
                                "train.validate_every=0", "train.rgbh.learning_rate=0.0")
    _run(profile, data_dir, tmp_path / "run", stages=("rgbh",), init=path)
    from edgeseg.train.checkpoint import load_checkpoint

    done = load_checkpoint(tmp_path / "run" / "model.pt")
    key = "fcn.features.conv1_1.weight"
    assert torch.equal(done["model"][key], rgb.state_dict()[key])  # lr 0: weights as loaded


def test_init_from_a_net_with_crf_starts_the_rgbh_stage_with_its_fcn(data_dir: Path,
                                                                     tmp_path: Path) -> None:
    # Fine-tuning a trained model (e.g. the bundled one): its FCN starts a longer rgbh stage.
    trained = build_model_from_profile(tiny_rgbh_profile("crf.enabled=true"), seed=9)
    assert any(k.startswith("crf.") for k in trained.state_dict())
    path = tmp_path / "with_crf.pt"
    torch.save(trained.state_dict(), path)
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.rgbh.iterations=1",
                                "train.validate_every=0", "train.rgbh.learning_rate=0.0")
    _run(profile, data_dir, tmp_path / "run", stages=("rgbh",), init=path)
    from edgeseg.train.checkpoint import load_checkpoint

    done = load_checkpoint(tmp_path / "run" / "rgbh" / "last.pt")
    assert "CRF tensors not used" in done["extra"]["init"]
    fcn = {k: v for k, v in trained.state_dict().items() if not k.startswith("crf.")}
    assert set(done["model"]) == set(fcn)
    for key, value in fcn.items():  # lr 0: every FCN tensor as loaded (BatchNorm stats aside)
        if "running_" not in key and "num_batches" not in key:
            assert torch.equal(done["model"][key], value), key


def test_init_with_a_class_map_transfers_the_classifier_rows(data_dir: Path,
                                                             tmp_path: Path) -> None:
    # A source model of three other classes; ours: person ← human, void ← background.
    source_profile = tiny_rgbh_profile("crf.enabled=false", "classes.names=[background, human, car]",
                                       "balance.keep_fractions=[1.0, 1.0, 1.0]")
    source = build_model_from_profile(source_profile, seed=7)
    path = tmp_path / "foreign.pt"
    torch.save(source.state_dict(), path)
    class_map = tmp_path / "map.yaml"
    class_map.write_text("source_classes: [background, human, car]\n"
                         "map: {person: human, void: background}\n")
    run = tmp_path / "run"
    assert main(["train", "--profile", "tiny", *[a for o in TINY_RGBH for a in ("--set", o)],
                 "--set", "crf.enabled=false", "--set", "train.validate_every=0",
                 "--stage", "rgbh", "--set", "train.rgbh.iterations=1",
                 "--set", "train.rgbh.learning_rate=0.0",
                 "--data", str(data_dir), "--out", str(run), "--init", str(path),
                 "--class-map", str(class_map), "--no-progress"]) == 0
    from edgeseg.train.checkpoint import load_checkpoint

    done = load_checkpoint(run / "rgbh" / "last.pt")
    assert "full weight transfer" in done["extra"]["init"] and "person←human" in done["extra"]["init"]
    key = next(k for k in done["model"] if k.endswith("score_fr.weight"))
    ours, theirs = done["model"][key], source.state_dict()[key]
    assert torch.equal(ours[2], theirs[1]) and torch.equal(ours[5], theirs[0])  # person, void
    assert not torch.equal(ours[0], theirs[0])  # ground has no source: its own initialisation
    other = next(k for k in done["model"] if k.endswith("conv1_1.weight"))
    assert torch.equal(done["model"][other], source.state_dict()[other])
    assert main(["train", "--data", str(data_dir), "--out", str(tmp_path / "r2"),
                 "--class-map", "voc"]) == 2  # --class-map without --init


def test_cli_reports_one_line_and_exit_2(data_dir: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["train", "--profile", "tiny", "--set", "train.crop_size=[4000, 4000]",
                 "--data", str(data_dir), "--out", str(tmp_path / "run"), "--no-progress"])
    assert code == 2
    assert "edgeseg train: error: training cannot start" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    assert main(["train", "--data", str(data_dir), "--out", str(tmp_path / "full")]) == 2


def test_train_section_checks() -> None:
    with pytest.raises(ConfigError, match="stages: expected names"):
        load_profile("tiny", ["train.stages=[rgb, depth]"])
    with pytest.raises(ConfigError, match="accumulate_steps"):
        load_profile("tiny", ["train.accumulate_steps=0"])
    assert np.isclose(load_profile("thesis").train.weight_decay, 5e-4)
    assert load_profile("thesis").train.crop_size == (768, 432)
