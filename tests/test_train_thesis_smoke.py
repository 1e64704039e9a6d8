"""The thesis profile (full-width VGG16, fc6 7x7x4096, RGB-H, CRF) trains: 2 steps at a small crop."""

from __future__ import annotations

from pathlib import Path

import pytest

from edgeseg.config import load_profile
from edgeseg.train.checkpoint import load_checkpoint
from edgeseg.train.loop import RunSpec, train_run
from tests.train_data import make_dataset


@pytest.mark.slow
def test_thesis_profile_two_steps(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "ds", frames=5)
    profile = load_profile("thesis", ["train.stages=[crf]", "train.crf.iterations=2",
                                      "train.accumulate_steps=1", "train.crop_size=[64, 64]",
                                      "train.validate_every=0", "train.val_max_frames=1",
                                      "augment.cut_paste_max_objects=1"])
    model = train_run(RunSpec(profile=profile, data_dir=data, out_dir=tmp_path / "run",
                              stages=("crf",), progress=False))
    payload = load_checkpoint(tmp_path / "run/crf/last.pt")
    assert payload["step"] == 2 and payload["extra"]["complete"]
    rows = payload["extra"]["log"]["train"]
    assert len(rows) == 2 and all(r["loss"] > 0 for r in rows)
    final = load_checkpoint(model)
    assert final["profile"].model.width_multiplier == 1.0 and final["profile"].crf.enabled
    assert final["model"]["fcn.head.fc6.weight"].shape == (4096, 512, 7, 7)
    assert final["model"]["fcn.decoder.score_fr.weight"].shape[1] == 4096 + 1  # RGB-H fusion
