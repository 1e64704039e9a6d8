"""DDP: ``torchrun --nproc_per_node=2 -m edgeseg train`` (gloo, CPU) ends with the weights of a
single-process run with the same global batch (batch 1 x accumulation 4)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from edgeseg.model import build_model_from_profile
from edgeseg.train.checkpoint import load_checkpoint
from edgeseg.train.loop import RunSpec, train_run
from tests.train_data import TINY_RGBH, make_dataset, tiny_rgbh_profile

SETTINGS = ("train.stages=[rgbh]", "train.rgbh.iterations=2", "train.accumulate_steps=4",
            "train.rgbh.learning_rate=0.01", "train.validate_every=0")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("ddp") / "ds", frames=8)


def test_two_processes_match_one(data_dir: Path, tmp_path: Path) -> None:
    single = train_run(RunSpec(profile=tiny_rgbh_profile(*SETTINGS), data_dir=data_dir,
                               out_dir=tmp_path / "single", stages=("rgbh",), progress=False))
    sets = [f"--set={s}" for s in (*TINY_RGBH, *SETTINGS)]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "edgeseg", "train", "--profile", "tiny", *sets, "--data", str(data_dir),
           "--out", str(tmp_path / "ddp"), "--device", "cpu", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "2 process(es)" in done.stdout
    a, b = load_checkpoint(single), load_checkpoint(tmp_path / "ddp/model.pt")
    assert load_checkpoint(tmp_path / "ddp/rgbh/last.pt")["extra"]["world_size"] == 2
    initial = build_model_from_profile(a["profile"], seed=a["profile"].train.seed + 1).state_dict()
    moved = 0
    for key, value in a["model"].items():
        torch.testing.assert_close(b["model"][key], value, rtol=1e-4, atol=1e-6, msg=key)
        moved += int(not torch.equal(value, initial[key]))
    assert moved > 10  # the steps changed the weights, and both runs the same way
    losses_a = [r["loss"] for r in load_checkpoint(tmp_path / "single/rgbh/last.pt")["extra"]["log"]["train"]]
    losses_b = [r["loss"] for r in load_checkpoint(tmp_path / "ddp/rgbh/last.pt")["extra"]["log"]["train"]]
    assert losses_b == pytest.approx(losses_a, rel=1e-5)
