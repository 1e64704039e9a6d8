"""``edgeseg synth --sequence --bag``, the depth + CameraInfo input form of ``edgeseg run``, and
``edgeseg extract`` back into the dataset format."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("open3d")

from edgeseg.cli.main import main  # noqa: E402
from edgeseg.data.reader import DatasetReader  # noqa: E402
from edgeseg.geometry.camera import depth_to_points  # noqa: E402
from edgeseg.robot.messages import (  # noqa: E402
    camera_info_to_intrinsics,
    cloud_to_arrays,
    image_to_depth_m,
    image_to_rgb,
)
from edgeseg.synth.dataset_writer import render_indexed_frame  # noqa: E402
from edgeseg.synth.scene_config import load_scene  # noqa: E402
from tests.robot_bags import read_bag  # noqa: E402

MODEL = Path(__file__).resolve().parents[1] / "edgeseg" / "pretrained" / "edge_rgbh_crf.onnx"
FRAMES, SIZE = 6, (128, 72)
TOPICS = ["--image-topic", "/camera/color/image_raw", "--depth-topic", "/camera/depth/image_raw",
          "--camera-info-topic", "/camera/depth/camera_info"]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def sequence_bag(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("seq")
    code = main(["synth", "--sequence", "--bag", str(root / "seq.bag"), "--frames", str(FRAMES),
                 "--resolution", f"{SIZE[0]}x{SIZE[1]}", "--seed", "3", "--no-progress"])
    assert code == 0
    return root / "seq.bag", read_bag(root / "seq.bag")


def test_synth_bag_holds_the_generator_frames_with_depth_a_few_ms_later(sequence_bag):
    _, bag = sequence_bag
    assert {t: len(m) for t, m in bag.items()} == {
        "/camera/color/image_raw": FRAMES, "/camera/depth/image_raw": FRAMES,
        "/camera/depth/camera_info": FRAMES, "/camera/labels": FRAMES, "/camera/pose": FRAMES}
    frame, t, _ = render_indexed_frame(load_scene("warehouse"), seed=3, index=1, width=SIZE[0],
                                       height=SIZE[1], sequence=True, sequence_frames=FRAMES)
    colour = bag["/camera/color/image_raw"][1][1]
    depth = bag["/camera/depth/image_raw"][1][1]
    np.testing.assert_array_equal(image_to_rgb(colour), frame.rgb)
    np.testing.assert_array_equal(bag["/camera/labels"][1][1].data.reshape(frame.labels.shape),
                                  frame.labels)
    np.testing.assert_allclose(image_to_depth_m(depth), frame.depth_m, atol=0.0005 + 1e-6)
    assert _stamp(depth) - _stamp(colour) == 4_000_000
    assert camera_info_to_intrinsics(bag["/camera/depth/camera_info"][1][1]) == frame.intrinsics
    stamps = [_stamp(m) for _, m in bag["/camera/color/image_raw"]]
    assert np.diff(stamps).min() > 0


def test_run_on_depth_and_camera_info(sequence_bag, tmp_path, capsys):
    path, bag = sequence_bag
    out = tmp_path / "out"  # a ROS 2 output from a ROS 1 input
    code = main(["run", "--model", str(MODEL), "--bag", str(path), "--out", str(out), *TOPICS,
                 "--threads", "1", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    result = read_bag(out)
    assert len(result["/edgeseg/cloud"]) == FRAMES
    for (_, cloud), (_, depth), (_, info) in zip(
            result["/edgeseg/cloud"], bag["/camera/depth/image_raw"],
            bag["/camera/depth/camera_info"]):
        assert (_stamp(cloud), cloud.header.frame_id) == (_stamp(depth), depth.header.frame_id)
        points, _ = cloud_to_arrays(cloud)
        expected = depth_to_points(image_to_depth_m(depth), camera_info_to_intrinsics(info))
        np.testing.assert_array_equal(points, expected)
    labels = [m for _, m in result["/edgeseg/labels"]]
    assert [_stamp(m) for m in labels] == [_stamp(m) for _, m in bag["/camera/color/image_raw"]]


def test_extract_every_nth_frame_with_labels(sequence_bag, tmp_path, capsys):
    path, bag = sequence_bag
    out = tmp_path / "data"
    code = main(["extract", "--bag", str(path), "--out", str(out), "--every", "2",
                 "--label-topic", "/camera/labels", *TOPICS, "--no-progress"])
    assert code == 0 and "kept 3 of 6 frames (3 with labels" in capsys.readouterr().out
    reader = DatasetReader(out)
    assert len(reader) == 3
    for k, source in enumerate((0, 2, 4)):
        sample = reader[k]
        colour = bag["/camera/color/image_raw"][source][1]
        np.testing.assert_array_equal(sample.rgb, image_to_rgb(colour))
        np.testing.assert_array_equal(sample.labels, bag["/camera/labels"][source][1].data
                                      .reshape(sample.labels.shape))
        raw = cv2.imread(str(out / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        depth = bag["/camera/depth/image_raw"][source][1]
        np.testing.assert_array_equal(raw, depth.data.view("<u2").reshape(raw.shape))
        assert reader.info.frames[k].timestamp_s == pytest.approx(_stamp(colour) * 1e-9)


def test_extract_by_camera_motion_and_unlabelled_frames(sequence_bag, tmp_path, capsys):
    path, bag = sequence_bag
    positions = [np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
                 for _, m in bag["/camera/pose"]]
    step = float(np.linalg.norm(positions[1] - positions[0]))
    assert step > 0
    threshold = 1.5 * step  # about every second frame on a smooth trajectory
    kept, last = [], None
    for i, p in enumerate(positions):
        if last is None or np.linalg.norm(p - last) >= threshold:
            kept.append(i)
            last = p
    out = tmp_path / "moved"
    code = main(["extract", "--bag", str(path), "--out", str(out), "--min-motion-m",
                 str(threshold), *TOPICS, "--no-progress"])
    assert code == 0, capsys.readouterr().err
    reader = DatasetReader(out, validate=False)
    assert len(reader) == len(kept) and 1 < len(kept) < FRAMES
    stamps = [round(f.timestamp_s * 1e9) for f in reader.info.frames]
    assert stamps == pytest.approx([_stamp(bag["/camera/color/image_raw"][i][1]) for i in kept],
                                   abs=1000)
    assert (reader[0].labels == 255).all()  # no label topic: to be annotated
    code = main(["extract", "--bag", str(path), "--out", str(tmp_path / "x"), "--every", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == "edgeseg extract: error: --every: expected at least 1, got 0"
    assert not (tmp_path / "x").exists()  # checked before anything is written


def test_extracted_labelled_frames_evaluate_without_editing_dataset_yaml(sequence_bag, tmp_path,
                                                                         capsys):
    # Issue 24's first report: extract wrote split: null, and eval found no frames.
    path, _ = sequence_bag
    out = tmp_path / "data"
    assert main(["extract", "--bag", str(path), "--out", str(out), "--every", "1",
                 "--label-topic", "/camera/labels", *TOPICS, "--split",
                 "train=0.5,val=0.17,test=0.33", "--no-progress"]) == 0
    info = DatasetReader(out).info
    # 6 frames of one recording: contiguous blocks 3 / 1 / 2 (largest remainder, by hand).
    assert [f.split for f in info.frames] == ["train"] * 3 + ["val"] + ["test"] * 2
    assert {f.sequence for f in info.frames} == {"seq"}
    for split, frames in (("test", 2), ("all", 6)):
        assert main(["eval", "--model", str(MODEL), "--data", str(out), "--split", split,
                     "--out", str(tmp_path / split), "--overlays", "0", "--no-progress"]) == 0
        assert f"eval: {frames} frame(s) of {split!r}" in capsys.readouterr().out
