"""Dataset reader: frames from generated and general folders, per-file validation reports."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgeseg.atomic import atomic_write_png
from edgeseg.data.format import read_dataset_info
from edgeseg.data.reader import DatasetReader, read_image_header, validate_dataset
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.io.depth_png import write_depth_png
from edgeseg.synth.dataset_writer import SynthJob, generate_dataset
from edgeseg.synth.scene_config import load_scene


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reader") / "ds"
    generate_dataset(SynthJob(out_dir=out, frames=5, seed=1, scene=load_scene("warehouse"),
                              width=160, height=90), progress=False)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_reader_returns_frames_with_everything_recorded(generated: Path) -> None:
    reader = DatasetReader(generated)
    assert len(reader) == 5 and reader.report is not None and reader.report.ok
    frame = reader[0]
    assert isinstance(frame, Frame) and frame.size == (90, 160)
    assert frame.rgb.dtype == np.uint8 and frame.labels.dtype == np.uint8
    kinect = Intrinsics(1081.37, 1081.37, 959.5, 539.5, 1920, 1080).scaled(160, 90)
    assert frame.intrinsics.to_dict() == pytest.approx(kinect.to_dict())
    assert frame.ground_plane is not None and 0.9 < frame.ground_plane.camera_height_m < 1.6
    # Points come from the depth PNG: 0 mm = no return = NaN, and z matches the file.
    raw = cv2.imread(str(generated / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(np.isnan(frame.points[..., 2]), raw == 0)
    assert np.allclose(frame.points[..., 2][raw > 0], raw[raw > 0] / 1000.0)
    # Ground pixels sit near height 0 even after sensor noise and mm quantisation.
    h = frame.ground_plane.height_of(frame.points)
    ground = (frame.labels == 0) & np.isfinite(h)
    assert np.median(np.abs(h[ground])) < 0.02
    splits = {s: len(DatasetReader(generated, split=s, validate=False))
              for s in reader.info.split_names()}
    assert sum(splits.values()) == 5 and "train" in splits
    counts = reader.class_pixels()
    assert counts.shape == (5, 6) and (counts.sum(axis=1) == 160 * 90).all()
    # A reader opened on the folder's already-read info is the same reader.
    info = read_dataset_info(generated)
    again = DatasetReader(info, split="train", validate=False)
    assert again.info is info and len(again) == splits["train"]
    first = DatasetReader(generated, split="train", validate=False)[0]
    assert np.array_equal(again[0].rgb, first.rgb)
    assert np.array_equal(again[0].points, first.points, equal_nan=True)


def test_unknown_split_is_an_error(generated: Path) -> None:
    with pytest.raises(InputError, match="expected frames in split 'holdout'"):
        DatasetReader(generated, split="holdout")


def test_validation_reports_every_bad_file(generated: Path, tmp_path: Path) -> None:
    root = _copy(generated, tmp_path / "bad")
    (root / "depth" / "000001.png").unlink()                       # missing
    small = cv2.imread(str(root / "rgb" / "000002.png"))
    cv2.imwrite(str(root / "rgb" / "000002.png"), small[:80, :150])  # size mismatch
    label = cv2.imread(str(root / "label" / "000003.png"), cv2.IMREAD_UNCHANGED)
    label[0, :3] = (9, 17, 255)
    cv2.imwrite(str(root / "label" / "000003.png"), label)           # values outside the classes
    cv2.imwrite(str(root / "depth" / "000004.png"), np.zeros((90, 160), np.uint8))  # 8-bit depth
    report = validate_dataset(root)
    text = report.summary()
    assert not report.ok and report.frames_checked == 5
    assert "000001: depth/000001.png: missing" in text
    assert "000002" in text and "rgb 150x80" in text and "depth 160x90" in text
    assert "000003: label/000003.png: expected label values 0..5 or 255" in text and "[9, 17]" in text
    assert "000004: depth/000004.png: expected a 16-bit single-channel depth image" in text
    assert "000000" not in text
    with pytest.raises(InputError, match="4 problem"):
        DatasetReader(root)
    DatasetReader(root, validate=False)  # explicitly skipped: no error until read


def test_general_folder_without_frame_list(tmp_path: Path) -> None:
    """Any folder of RGB + 16-bit depth + label PNGs with a minimal dataset.yaml."""
    root = tmp_path / "general"
    rng = np.random.default_rng(0)
    for name in ("a", "b"):
        atomic_write_png(root / "rgb" / f"{name}.png", rng.integers(0, 255, (30, 40, 3), np.uint8))
        depth = np.full((30, 40), 2.0)
        depth[0, 0] = 0.0
        write_depth_png(root / "depth" / f"{name}.png", depth, 0.0001)
        atomic_write_png(root / "label" / f"{name}.png", rng.integers(0, 3, (30, 40), np.uint8))
    (root / "dataset.yaml").write_text(yaml.safe_dump({
        "classes": ["floor", "thing", "other"], "depth_scale_m": 0.0001,
        "intrinsics": {"fx": 40.0, "fy": 40.0, "cx": 19.5, "cy": 14.5},
        "splits": {"train": ["a"], "test": ["b"]}}))
    info = read_dataset_info(root)
    assert [f.name for f in info.frames] == ["a", "b"] and info.class_names == ("floor", "thing",
                                                                                "other")
    reader = DatasetReader(root, split="test")
    frame = reader[0]
    assert frame.name == "b" and frame.ground_plane is None and frame.intrinsics.width == 40
    assert np.isnan(frame.points[0, 0, 2]) and frame.points[5, 5, 2] == pytest.approx(2.0)
    (root / "label" / "a.png").unlink()
    atomic_write_png(root / "rgb" / "c.png", np.zeros((30, 40, 3), np.uint8))  # no depth/label
    text = validate_dataset(root).summary()
    assert "a: label/a.png: missing" in text
    assert "c: depth/c.png: missing" in text and "c: label/c.png: missing" in text


def test_png_header_and_intrinsics_size_checks(generated: Path, tmp_path: Path) -> None:
    header = read_image_header(generated / "depth" / "000000.png")
    assert (header.width, header.height, header.bit_depth, header.channels) == (160, 90, 16, 1)
    root = _copy(generated, tmp_path / "k")
    meta = yaml.safe_load((root / "dataset.yaml").read_text())
    meta["intrinsics"]["width"] = 320
    (root / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    assert "expected intrinsics for the image size 160x90, got 320x90" in validate_dataset(
        root).summary()
    (root / "dataset.yaml").write_text("classes: [only]\n")
    with pytest.raises(InputError, match="at least 2 class names"):
        read_dataset_info(root)
    with pytest.raises(InputError, match="expected a dataset folder with dataset.yaml"):
        read_dataset_info(tmp_path / "nothing")


def test_dataset_yaml_parses_as_pythons_safe_loader_does(generated: Path) -> None:
    """load_dataset_yaml (libyaml's C parser where present) against PyYAML's pure-Python
    SafeLoader on a written dataset.yaml plus the scalars YAML resolves by their looks."""
    from edgeseg.data.format import load_dataset_yaml

    text = (generated / "dataset.yaml").read_text(encoding="utf-8")
    tricky = ("\nextra:\n  a: 1e3\n  b: 0x1F\n  c: '007'\n  d: ~\n  e: yes\n  f: 2026-12-20\n"
              "  g: [1.5, -0, .inf, .nan]\n  h: 12:30\n")
    for source in (text, text + tricky):
        expected = yaml.load(source, Loader=yaml.SafeLoader)
        got = load_dataset_yaml(source)
        assert repr(got) == repr(expected)  # repr: NaN != NaN, but both print nan
    assert len(load_dataset_yaml(text)["frames"]) == len(read_dataset_info(generated).frames)
    with pytest.raises(yaml.YAMLError):  # read_dataset_info turns it into an InputError
        load_dataset_yaml("a: [1, 2")
