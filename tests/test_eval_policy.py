"""Nothing silently wrong, and one bad frame does not stop an evaluation: the per-frame policy
of ``edgeseg eval`` (frames without depth or without a fittable plane are skipped and listed,
or use the fallback plane) and points no camera can measure (±inf, z ≤ 0) as no return."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgeseg.cli.main import main
from edgeseg.config import load_profile
from edgeseg.data.reader import DatasetReader
from edgeseg.geometry.camera import mask_invalid_points
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.pretrained import default_model_path

WAREHOUSE = Path(__file__).parent / "data" / "warehouse"


@pytest.fixture()
def damaged(tmp_path: Path) -> tuple[Path, list[float]]:
    """The bundled frames with frame 0's depth gone (all 0 = no return) and frame 1's floor
    replaced by a wall 3 m ahead; neither has a recorded plane. Returns (folder, frame 1's
    true plane)."""
    root = tmp_path / "data"
    shutil.copytree(WAREHOUSE, root)
    meta = yaml.safe_load((root / "dataset.yaml").read_text())
    plane = meta["frames"][1]["ground_plane"]
    for entry in meta["frames"][:2]:
        entry.pop("ground_plane")
    (root / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    depth = cv2.imread(str(root / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(root / "depth" / "000000.png"), np.zeros_like(depth))
    cv2.imwrite(str(root / "depth" / "000001.png"), np.full_like(depth, 3000))
    return root, plane


def _eval(data: Path, out: Path, *extra: str) -> dict:
    assert main(["eval", "--model", str(default_model_path()), "--data", str(data), "--out",
                 str(out), "--overlays", "0", "--max-frames", "3", "--no-progress",
                 *extra]) == 0
    return json.loads((out / "metrics.json").read_text())


def test_frames_without_depth_or_plane_are_skipped_and_listed(
        damaged: tuple[Path, list[float]], tmp_path: Path) -> None:
    data, _ = damaged
    report = _eval(data, tmp_path / "eval")
    skipped = {f["name"]: f["reason"] for f in report["skipped_frames"]}
    assert set(skipped) == {"000000", "000001"} and report["frames"] == 1
    assert "valid" in skipped["000000"]  # no return anywhere
    assert "mount prior" in skipped["000001"]  # the only plane is a wall
    assert report["fallback_plane_frames"] == []
    markdown = (tmp_path / "eval" / "metrics.md").read_text()
    assert "Skipped 2 frame(s)" in markdown and "`000001`" in markdown
    assert (tmp_path / "eval" / "profile.resolved.yaml").is_file()


def test_the_fallback_plane_scores_a_frame_whose_plane_cannot_be_fitted(
        damaged: tuple[Path, list[float]], tmp_path: Path) -> None:
    data, plane = damaged
    report = _eval(data, tmp_path / "eval", "--fallback-plane", ",".join(map(str, plane)))
    assert [f["name"] for f in report["skipped_frames"]] == ["000000"]
    assert report["fallback_plane_frames"] == ["000001"] and report["frames"] == 2


def test_unmeasurable_points_count_as_no_return() -> None:
    frame = DatasetReader(WAREHOUSE, split="test")[0]
    profile = load_profile("edge")
    points = frame.points.copy()
    points[10:20, 10:20, 2] = np.inf  # a driver's "out of range"
    points[30:40, 30:40] *= -1  # behind the camera
    points[50, 50, 0] = -np.inf
    cleaned, count = mask_invalid_points(points)
    assert count == 100 + 100 + 1
    assert np.isnan(cleaned[10:20, 10:20]).all() and np.isnan(cleaned[30:40, 30:40]).all()
    assert mask_invalid_points(cleaned)[0] is cleaned  # nothing left to change: no copy
    ours = FramePreprocessor(profile.ground, profile.encoding).process(replace(frame, points=points))
    nan = FramePreprocessor(profile.ground, profile.encoding).process(replace(frame, points=cleaned))
    assert ours.invalid_points == 201
    np.testing.assert_array_equal(ours.encoded.image_u8, nan.encoded.image_u8)
    assert not ours.encoded.valid[10:20, 10:20].any() and not ours.encoded.valid[30:40, 30:40].any()
