"""``edgeseg segment``: a dataset folder and a depth PNG + RGB → labels, overlays, clouds,
objects and a timing report; user mistakes are one line and exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgeseg.cli.main import main
from edgeseg.io.depth_png import write_depth_png
from edgeseg.io.pcd import read_pcd

DATA = Path(__file__).parent / "data" / "warehouse"


def test_segment_writes_every_output_for_a_dataset_and_a_depth_image(tmp_path, capsys):
    frame_rgb = DATA / "rgb" / "000000.png"
    depth_png = tmp_path / "depth.png"
    depth_mm = cv2.imread(str(DATA / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    write_depth_png(depth_png, depth_mm.astype(np.float32) / 1000.0)
    out = tmp_path / "out"
    code = main(["segment", str(DATA), str(depth_png), "--rgb", str(frame_rgb), "--split", "test",
                 "--intrinsics", "180.228,180.228,159.5,89.5", "--out", str(out), "--objects",
                 "--threads", "1"])
    assert code == 0, capsys.readouterr().err
    report = json.loads((out / "segment.json").read_text())
    names = [f["frame"] for f in report["frames"]]
    assert len(names) == 7 and names[-1] == "depth"
    # the trained unroll length (5), not the file's iterations_infer (10): docs/runtime.md
    assert report["crf"] == "stage" and report["crf_iterations"] == 5
    assert set(report["stages_ms"]) == {"scale", "preprocess", "infer", "crf", "upsample", "total"}
    labels = cv2.imread(str(out / "labels" / "000000.png"), cv2.IMREAD_UNCHANGED)
    truth = cv2.imread(str(DATA / "label" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert labels.shape == truth.shape and np.mean(labels == truth) > 0.85
    # The depth PNG is the same frame: the same labels (its plane is fitted, not recorded).
    again = cv2.imread(str(out / "labels" / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert np.mean(again == labels) > 0.95
    cloud = read_pcd(out / "clouds" / "000000.pcd")
    np.testing.assert_array_equal(cloud.fields["label"], labels)
    objects = json.loads((out / "objects" / "000000.json").read_text())["objects"]
    assert objects and all(o["class_name"] in ("pallet", "person", "forklift") for o in objects)
    assert all(o["distance_m"] > 0 for o in objects)
    assert (out / "overlays" / "000000.png").is_file() and "p50" in (out / "segment.md").read_text()


def test_segment_user_mistakes_exit_2(tmp_path, capsys):
    assert main(["segment", str(tmp_path / "missing.pcd"), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err
    assert main(["segment", str(DATA), "--model", str(DATA / "dataset.yaml"), "--out",
                 str(tmp_path / "o")]) == 2
    assert "expected a valid ONNX model" in capsys.readouterr().err


def test_export_crf_stage_reproduces_the_bundled_runtime_model(tmp_path, capsys):
    pytest.importorskip("torch")
    from edgeseg.data.reader import DatasetReader
    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime import RuntimeConfig, Segmenter

    out = tmp_path / "stage.onnx"
    assert main(["export", "--model", str(default_model_path("checkpoint")), "--out", str(out),
                 "--crf", "stage", "--variant", "fp32_crf_stage"]) == 0, capsys.readouterr().err
    assert "CRF: stage" in capsys.readouterr().out
    ours = Segmenter.from_onnx(out, RuntimeConfig(threads=1))
    bundled = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=1))
    a, b = ours.metadata, bundled.metadata
    assert a.profile == b.profile and a.train_camera == b.train_camera and a.variant == b.variant
    assert a.crf.config == b.crf.config
    np.testing.assert_array_equal(a.crf.parameters.compatibility, b.crf.parameters.compatibility)
    frame = DatasetReader(DATA, split="test")[0]
    np.testing.assert_array_equal(ours(frame).labels, bundled(frame).labels)
    assert main(["export", "--model", str(default_model_path("checkpoint")), "--out",
                 str(tmp_path / "x.onnx"), "--train-camera", "1,2"]) == 2
    assert "--train-camera" in capsys.readouterr().err
