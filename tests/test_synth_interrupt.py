"""Ctrl-C during ``edgeseg synth`` with workers: it stops at once, leaves a dataset.yaml of the
frames it finished that the reader accepts, and ``--resume`` completes the folder to the same
bytes an uninterrupted run writes."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest

from edgeseg.cli.main import main
from edgeseg.data.reader import DatasetReader
from tests.interruptible import edgeseg_argv

ARGS = ["--frames", "48", "--resolution", "160x90", "--seed", "5", "--no-progress"]
# Stopping is bounded by terminating the pool, not by the frames in flight; the margin over
# the 2 s is for a loaded 2-core CI machine (measured: 0.2-0.3 s).
STOP_WITHIN_S = 3.0


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "synth.json"}


def _synth_until(out: Path, workers: int, frames: int) -> subprocess.Popen:
    """``edgeseg synth`` in a child, returned once it has finished ``frames`` frames and is
    still running."""
    command = edgeseg_argv("synth", "--out", str(out), *ARGS, "--workers", str(workers))
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if len(list((out / "label").glob("0*.png"))) >= frames:
            break
        time.sleep(0.05)
    # A frame counts as finished once the parent has its record: a worker writes the PNGs,
    # then hands the record over (the parent polls every 0.2 s). Give the hand-over time.
    time.sleep(0.5)
    assert process.poll() is None, process.communicate()
    return process


def test_sigint_stops_fast_and_leaves_a_readable_dataset_that_resumes(tmp_path: Path) -> None:
    out = tmp_path / "cut"
    process = _synth_until(out, workers=2, frames=3)
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    stopped_s = time.monotonic() - sent
    assert process.returncode == 130, err
    assert stopped_s < STOP_WITHIN_S, stopped_s
    assert "Traceback" not in err and "--resume" in err

    reader = DatasetReader(out, validate=True)  # raises if any listed frame is damaged
    generator = reader.info.extra["generator"]
    assert generator["complete"] is False and 1 <= len(reader) < 48
    assert generator["frames_done"] == len(reader)
    assert not [p for p in out.rglob(".*tmp*")]
    reader[len(reader) - 1]  # the last listed frame loads

    assert main(["synth", "--out", str(out), *ARGS, "--workers", "2", "--resume"]) == 0
    fresh = tmp_path / "fresh"
    assert main(["synth", "--out", str(fresh), *ARGS, "--workers", "1"]) == 0
    assert _files(out) == _files(fresh)


def test_resume_refuses_other_options_and_complete_folders(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "done"
    small = ["--frames", "2", "--resolution", "64x48", "--seed", "1", "--no-progress",
             "--workers", "1"]
    assert main(["synth", "--out", str(out), *small]) == 0
    assert main(["synth", "--out", str(out), *small, "--resume"]) == 2
    assert "complete dataset" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "none"), *small, "--resume"]) == 2
    assert "dataset.yaml" in capsys.readouterr().err


def test_sigterm_takes_the_ctrl_c_path(tmp_path: Path) -> None:
    """``kill`` (SIGTERM) of the edgeseg command unwinds like Ctrl-C (edgeseg.cli.main):
    exit 130, a readable partial dataset, no temporary files. Python's default SIGTERM would
    end the process on the spot, leaving neither."""
    out = tmp_path / "killed"
    process = _synth_until(out, workers=1, frames=2)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    reader = DatasetReader(out, validate=True)
    assert reader.info.extra["generator"]["complete"] is False and 1 <= len(reader) < 48
    assert not [p for p in out.rglob(".*tmp*")]
