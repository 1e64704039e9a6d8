"""The training loop: the loss falls, stages chain, resume ends with the same weights, SIGTERM
checkpoints, logs and curves are written."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from edgeseg.data.balance import weighted_log_loss
from edgeseg.train.checkpoint import load_checkpoint
from edgeseg.train.loop import RunSpec, TrainingInterrupted, read_run_spec, train_run
from edgeseg.train.loss import segmentation_loss
from edgeseg.train.samples import PositionSampler
from tests.train_data import TINY_RGBH, make_dataset, tiny_rgbh_profile


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("trainloop") / "ds")


def _spec(profile, data_dir: Path, out: Path) -> RunSpec:
    return RunSpec(profile=profile, data_dir=data_dir, out_dir=out, stages=profile.train.stages,
                   progress=False)


def test_loss_decreases(data_dir: Path, tmp_path: Path) -> None:
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.accumulate_steps=1",
                                "train.rgbh.iterations=30", "train.rgbh.learning_rate=0.01",
                                "train.augment=false", "train.crop_size=null", "balance.method=none")
    train_run(_spec(profile, data_dir, tmp_path / "run"))
    losses = [r["loss"] for r in load_checkpoint(tmp_path / "run/rgbh/last.pt")["extra"]["log"]["train"]]
    assert len(losses) == 30
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_logs_are_rewritten_at_most_every_refresh_interval(data_dir: Path, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Between checkpoints the CSVs are rewritten by time, not per step (a per-step rewrite
    grows with the rows: quadratic over a stage), and the final CSV still has every step."""
    from edgeseg.train import loop
    from edgeseg.train.logs import TrainLog

    clock = {"t": 0.0}
    monkeypatch.setattr(loop.time, "perf_counter", lambda: clock["t"])
    writes: list[int] = []
    original_write, original_step = TrainLog.write, loop.StageRun.optimizer_step

    def counting_write(self, folder: Path) -> None:
        writes.append(len(self.train_rows))
        original_write(self, folder)

    def slow_step(self, losses, bar) -> None:
        clock["t"] += 0.5  # each step "takes" half a second
        original_step(self, losses, bar)

    monkeypatch.setattr(TrainLog, "write", counting_write)
    monkeypatch.setattr(loop.StageRun, "optimizer_step", slow_step)
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.accumulate_steps=1",
                                "train.rgbh.iterations=12", "train.validate_every=0",
                                "train.checkpoint_every=0", "train.augment=false")
    train_run(_spec(profile, data_dir, tmp_path / "run"))
    # step 1 writes (t 0 → 0.5); then every LOG_REFRESH_S = 2 s of fake time, i.e. every
    # fourth step; the end writes once more (save)
    assert writes == [1, 5, 9, 12], writes
    with open(tmp_path / "run/rgbh/train_log.csv") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == list(range(1, 13))


def test_a_stage_without_balancing_trains_on_natural_frequencies(data_dir: Path,
                                                                   tmp_path: Path) -> None:
    common = ("train.stages=[rgbh]", "train.accumulate_steps=1", "train.rgbh.iterations=3",
              "train.rgbh.learning_rate=0.01")
    weights = {}
    for name, extra in (("none", ["balance.method=none"]),
                        ("off", ["balance.method=ignore_subsample", "train.rgbh.balance=false"]),
                        ("on", ["balance.method=ignore_subsample"])):
        train_run(_spec(tiny_rgbh_profile(*common, *extra), data_dir, tmp_path / name))
        weights[name] = load_checkpoint(tmp_path / name / "rgbh/last.pt")["model"]
    for key, value in weights["none"].items():
        assert torch.equal(value, weights["off"][key]), key
    assert any(not torch.equal(v, weights["on"][k]) for k, v in weights["none"].items())


STAGED = ("train.rgb.iterations=3", "train.rgbh.iterations=3", "train.crf.iterations=2",
          "train.validate_every=2", "train.checkpoint_every=1", "balance.method=inverse_frequency")


def test_three_stages_chain_and_resume_matches_uninterrupted(data_dir: Path, tmp_path: Path) -> None:
    profile = tiny_rgbh_profile(*STAGED)
    reference = train_run(_spec(profile, data_dir, tmp_path / "a"))
    run_b = tmp_path / "b"
    with pytest.raises(TrainingInterrupted):
        train_run(_spec(profile, data_dir, run_b),
                  should_stop=lambda stage, step: (stage, step) == ("rgbh", 1))
    partial = load_checkpoint(run_b / "rgbh/last.pt")
    assert partial["step"] == 1 and partial["extra"]["complete"] is False
    assert load_checkpoint(run_b / "rgb/last.pt")["extra"]["complete"] is True
    assert not (run_b / "model.pt").exists()
    resumed = train_run(read_run_spec(run_b, progress=False))

    a, b = load_checkpoint(reference), load_checkpoint(resumed)
    assert a["extra"]["stage"] == "crf" and a["profile"].crf.enabled
    assert set(a["model"]) == set(b["model"]) and any(k.startswith("crf.") for k in a["model"])
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    for stage in ("rgb", "rgbh", "crf"):
        log_a = load_checkpoint(tmp_path / "a" / stage / "last.pt")["extra"]["log"]
        log_b = load_checkpoint(run_b / stage / "last.pt")["extra"]["log"]
        assert [r["loss"] for r in log_a["train"]] == [r["loss"] for r in log_b["train"]]
        assert log_a["val"] == log_b["val"]
        assert (run_b / stage / "curves.png").stat().st_size > 1000
    # The rgb stage's net has no depth input; the transplant gave rgbh its height column.
    rgb_state = load_checkpoint(tmp_path / "a/rgb/last.pt")
    assert rgb_state["profile"].model.input == "rgb"
    assert load_checkpoint(tmp_path / "a/rgbh/last.pt")["extra"]["init"] == "RGB → RGB-H transplant"
    with open(tmp_path / "a/rgbh/val_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [2, 3]
    assert {"PA_pallet", "IU_pallet", "IU_marker", "trimap_mIU", "mFP"} <= set(rows[0])
    assert 0.0 <= float(rows[-1]["mIU"]) <= 1.0


def test_sigterm_writes_a_valid_checkpoint(data_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    sets = [f"--set={s}" for s in (*TINY_RGBH, "train.stages=[rgbh]", "train.rgbh.iterations=100000",
                                   "train.accumulate_steps=1", "train.augment=false")]
    cmd = [sys.executable, "-m", "edgeseg", "train", "--profile", "tiny", *sets, "--data",
           str(data_dir), "--out", str(run), "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    log = run / "rgbh" / "train_log.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if log.is_file() and len(log.read_text().splitlines()) > 3:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    checkpoint = load_checkpoint(run / "rgbh/last.pt")
    assert checkpoint["step"] >= 3 and checkpoint["extra"]["complete"] is False
    assert len(checkpoint["extra"]["log"]["train"]) == checkpoint["step"]


def test_loss_matches_the_numpy_reference_of_eq_4_4() -> None:
    from edgeseg.config.data import BalanceConfig

    generator = torch.Generator().manual_seed(0)
    scores = torch.randn(1, 4, 5, 6, generator=generator)
    labels = torch.randint(0, 4, (1, 5, 6), generator=generator)
    labels[0, 0, :3] = 255
    balance = BalanceConfig(method="inverse_frequency", keep_fractions=(1.0,) * 4)
    ours = float(segmentation_loss(scores, labels, balance=balance))
    from edgeseg.data.balance import inverse_frequency_weights

    weights = inverse_frequency_weights(labels.numpy(), 4)
    log_probs = torch.log_softmax(scores, 1)[0].numpy()
    assert ours == pytest.approx(weighted_log_loss(log_probs, labels[0].numpy(), weights), rel=1e-5)


def test_ranks_read_the_single_process_positions() -> None:
    single = list(PositionSampler(start_step=2, end_step=4, batch_size=2, accumulate_steps=4))
    ranks = [list(PositionSampler(start_step=2, end_step=4, batch_size=2, accumulate_steps=4,
                                  rank=r, world_size=2)) for r in range(2)]
    assert single == list(range(16, 32))
    assert sorted(ranks[0] + ranks[1]) == single
    assert ranks[0][:2] == [16, 17] and ranks[1][:2] == [18, 19]
