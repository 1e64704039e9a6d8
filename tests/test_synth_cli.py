"""``edgeseg synth``: output format, determinism, sequences, refusal of non-empty folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgeseg.cli.main import main
from edgeseg.errors import InputError
from edgeseg.synth.dataset_writer import assign_splits, parse_splits

ARGS = ["--frames", "6", "--resolution", "160x90", "--seed", "3", "--no-progress"]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "synth.json"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "a"
    assert main(["synth", "--out", str(out), *ARGS, "--workers", "1"]) == 0
    return out


def test_output_format(dataset: Path, capsys: pytest.CaptureFixture) -> None:
    meta = yaml.safe_load((dataset / "dataset.yaml").read_text())
    assert meta["format"] == "edgeseg-rgbd" and meta["generator"]["seed"] == 3
    assert meta["generator"]["generator_version"] >= 1
    assert meta["classes"]["names"] == ["ground", "pallet", "person", "forklift", "marker", "void"]
    assert len(meta["classes"]["colours"]) == 6 and meta["depth_scale_m"] == 0.001
    assert meta["intrinsics"]["width"] == 160
    assert meta["intrinsics"]["fx"] == pytest.approx(1081.37 / 12)
    assert meta["scene"]["name"] == "warehouse"
    assert sum(len(v) for v in meta["splits"].values()) == 6
    assert set(meta["class_frequencies"]) == {"train", "val", "test", "all"}
    assert sum(meta["class_frequencies"]["all"].values()) == pytest.approx(1.0, abs=1e-4)
    for entry in meta["frames"]:
        rgb = cv2.imread(str(dataset / entry["rgb"]), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(dataset / entry["depth"]), cv2.IMREAD_UNCHANGED)
        label = cv2.imread(str(dataset / entry["label"]), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (90, 160, 3) and rgb.dtype == np.uint8
        assert depth.shape == (90, 160) and depth.dtype == np.uint16
        assert label.shape == (90, 160) and label.dtype == np.uint8 and label.max() <= 5
        assert (depth == 0).any() and depth.max() <= 5000  # mm, 0 = no return, ≤ 5 m range
        assert len(entry["ground_plane"]) == 4 and entry["timestamp_s"] is None
        assert sum(entry["class_pixels"]) == 160 * 90
    assert (dataset / "preview.png").is_file() and (dataset / "class_frequencies.md").is_file()


def test_same_seed_same_bytes_whatever_the_worker_count(dataset: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "b"
    assert main(["synth", "--out", str(out), *ARGS, "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "frames/s" in printed and "| ground |" in printed
    a, b = _files(dataset), _files(out)
    assert a.keys() == b.keys() and len(a) > 18
    assert all(a[k] == b[k] for k in a)
    other = tmp_path / "c"
    assert main(["synth", "--out", str(other), *ARGS[:4], "--seed", "4", "--no-progress",
                 "--workers", "1"]) == 0
    assert _files(other)["rgb/000000.png"] != a["rgb/000000.png"]


def test_non_empty_output_is_refused_unless_overwrite(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["synth", "--out", str(out), *ARGS, "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "expected an empty or new folder" in err and "--overwrite" in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert main(["synth", "--out", str(out), "--frames", "1", "--resolution", "96x54",
                 "--no-progress", "--workers", "1", "--overwrite"]) == 0
    assert (out / "keep.txt").read_text() == "precious" and (out / "dataset.yaml").is_file()


def test_bad_arguments_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad_scene = tmp_path / "scene.yaml"
    bad_scene.write_text("lighting:\n  exposure: [2.0, 1.0]\n")
    assert main(["synth", "--out", str(tmp_path / "x"), *ARGS, "--scene", str(bad_scene)]) == 2
    assert "lighting.exposure: expected [min, max]" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "y"), *ARGS[:2], "--resolution", "big"]) == 2
    assert main(["synth", "--out", str(tmp_path / "z"), *ARGS, "--split", "train=0.9"]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "z").exists()


def test_sequence_has_timestamps_smooth_poses_and_walking_people(tmp_path: Path) -> None:
    out = tmp_path / "seq"
    assert main(["synth", "--out", str(out), "--frames", "5", "--resolution", "160x90",
                 "--seed", "2", "--sequence", "--no-progress", "--workers", "1"]) == 0
    meta = yaml.safe_load((out / "dataset.yaml").read_text())
    fps = meta["scene"]["sequence"]["fps"]
    stamps = [f["timestamp_s"] for f in meta["frames"]]
    assert stamps == pytest.approx([i / fps for i in range(5)])
    planes = np.array([f["ground_plane"] for f in meta["frames"]])
    # One trolley mount: the plane only wobbles by the per-frame jitter.
    assert np.ptp(planes[:, 3]) < 0.1 and np.ptp(planes[:, :3], axis=0).max() < 0.05
    # Contiguous splits (no neighbouring frames across train/test).
    splits = [f["split"] for f in meta["frames"]]
    assert splits == sorted(splits, key=["train", "val", "test"].index)


def test_walkers_move_between_frames() -> None:
    from edgeseg.synth.dataset_writer import _sequence_layout
    from edgeseg.synth.scene_config import load_scene

    layouts = [_sequence_layout(load_scene("warehouse"), seed, 40) for seed in range(6)]
    walking = [lay for lay in layouts if lay.walkers]
    assert len(walking) >= 3 and all(lay.trajectory.speed_m_s > 0 for lay in layouts)
    walker = walking[0].walkers[0]
    x0, y0, _, p0 = walker.pose_at(0.0)
    x1, y1, _, p1 = walker.pose_at(1.0)
    assert np.hypot(x1 - x0, y1 - y0) == pytest.approx(walker.speed_m_s, rel=1e-6)
    assert p1 != p0


def test_split_parsing_and_assignment() -> None:
    assert parse_splits("train=0.7,val=0.1,test=0.2") == (("train", 0.7), ("val", 0.1),
                                                          ("test", 0.2))
    for bad in ("train=0.7,val=0.1", "train", "train=x", "a=0.5,a=0.5"):
        with pytest.raises(InputError):
            parse_splits(bad)
    names = assign_splits(10, (("train", 0.7), ("val", 0.1), ("test", 0.2)), 0, contiguous=False)
    assert sorted(names).count("train") == 7 and names.count("test") == 2
    assert names == assign_splits(10, (("train", 0.7), ("val", 0.1), ("test", 0.2)), 0,
                                  contiguous=False)
