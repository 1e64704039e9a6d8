"""The whole loop on real frames: a bag of the mOSD captures → extract (with splits) → select
→ prelabel → the "annotator" (the captures' own ground truth, saved as an annotation tool
saves it) → import-labels → eval and a fine-tuning step, all through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

pytest.importorskip("rosbags")
pytest.importorskip("torch")

from edgeseg.annotate.annotations import PrelabelImage  # noqa: E402
from edgeseg.annotate.formats import write_annotations  # noqa: E402
from edgeseg.cli.main import main  # noqa: E402
from edgeseg.io import read_pcd  # noqa: E402
from tests.robot_bags import DATA, write_mosd_bag  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "edgeseg" / "pretrained"
CLASSES = ("ground", "pallet", "person", "forklift", "marker", "void")
FRAMES = 10


def mosd_ground_truth(step: int = 4) -> list[np.ndarray]:
    """The captures' own labels at the bag's resolution, in our classes: the supporting table
    (mOSD labels 1–9) as ground, the objects on it (≥ 20) as pallets, cropped points (0) as
    unlabelled."""
    out = []
    for name in ("test0", "test31"):
        labels = read_pcd(DATA / "mosd" / f"{name}.pcd").fields["label"][::step, ::step]
        gt = np.full(labels.shape, 255, np.uint8)
        gt[(labels >= 1) & (labels <= 9)] = CLASSES.index("ground")
        gt[labels >= 20] = CLASSES.index("pallet")
        out.append(gt)
    return out


def _yaml(path: Path) -> dict:
    return yaml.safe_load((path / "dataset.yaml").read_text())


def test_bag_to_fine_tuned_model(tmp_path, capsys):
    fmt = "cvat"  # every format's round trip: tests/test_annotate_formats.py
    bag = tmp_path / "seq"
    write_mosd_bag(bag, FRAMES)                     # frames alternate test0 / test31
    truth = mosd_ground_truth()

    extracted = tmp_path / "extracted"
    assert main(["extract", "--bag", str(bag), "--out", str(extracted), "--every", "1",
                 "--split", "train=0.6,val=0.2,test=0.2", "--no-progress"]) == 0
    frames = _yaml(extracted)["frames"]
    assert len(frames) == FRAMES
    # One recording: contiguous blocks in time, 6 / 2 / 2.
    assert [f["split"] for f in frames] == ["train"] * 6 + ["val"] * 2 + ["test"] * 2
    assert {f["sequence"] for f in frames} == {"seq"}

    # The bag holds two distinct captures ten times: select keeps one of each.
    selected = tmp_path / "selected"
    assert main(["select", str(extracted), "--count", "4", "--out", str(selected),
                 "--ground-profile", "mosd", "--threads", "1", "--no-progress"]) == 0
    report = json.loads((selected / "select.json").read_text())
    picked = report["picked"]
    assert len(picked) == 2 and {int(n) % 2 for n in picked} == {0, 1}
    assert all(r["decision"].startswith("near-duplicate of") for r in report["ranking"]
               if r["name"] not in picked)
    assert sorted(f["name"] for f in _yaml(selected)["frames"]) == sorted(picked)

    pre = tmp_path / "pre"
    assert main(["prelabel", str(selected), "--format", fmt, "--out", str(pre),
                 "--ground-profile", "mosd", "--threads", "1", "--no-progress"]) == 0
    assert sorted(p.stem for p in (pre / "masks").glob("*.png")) == sorted(picked)

    # The annotator: corrects one pre-label to the ground truth, clears the other to do
    # later, and saves in the tool's format.
    corrected, later = sorted(picked)[:1], sorted(picked)[1]
    images = [PrelabelImage(n, f"images/{n}.png", truth[int(n) % 2]) for n in corrected]
    images.append(PrelabelImage(later, f"images/{later}.png", np.full((120, 160), 255, np.uint8)))
    write_annotations(fmt, pre, images, CLASSES, [(0, 0, 0)] * 6, 255)
    planes = {e["name"]: e["ground_plane"]
              for e in yaml.safe_load((pre / "prelabel.yaml").read_text())["images"]}

    dataset = tmp_path / "dataset"
    assert main(["import-labels", str(pre), "--format", fmt, "--out", str(dataset),
                 "--split", "train=1.0"]) == 0
    assert f"skipped 1 frame(s) without a label: {later}" in capsys.readouterr().out
    written = _yaml(dataset)["frames"]
    assert [f["name"] for f in written] == corrected
    assert _yaml(dataset)["source"]["unlabelled"] == [later]
    source = {f["name"]: f for f in _yaml(selected)["frames"]}
    for entry in written:
        name = entry["name"]
        label = cv2.imread(str(dataset / entry["label"]), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(label, truth[int(name) % 2])
        assert (dataset / entry["depth"]).read_bytes() == \
            (extracted / f"depth/{name}.png").read_bytes()
        assert entry["intrinsics"] == source[name]["intrinsics"]
        assert entry["timestamp_s"] == source[name]["timestamp_s"]
        assert entry["sequence"] == "seq" and entry["split"] == "train"
        assert entry["ground_plane"] == planes[name]  # the table the pre-labels stood on

    evaluated = tmp_path / "eval"
    assert main(["eval", "--model", str(PRETRAINED / "edge_rgbh_crf.onnx"), "--data",
                 str(dataset), "--split", "all", "--out", str(evaluated), "--overlays", "0",
                 "--no-progress"]) == 0
    assert json.loads((evaluated / "metrics.json").read_text())["frames"] == len(corrected)

    run = tmp_path / "run"
    assert main(["train", "--profile", "finetune", "--init", str(PRETRAINED / "edge_rgbh_crf.pt"),
                 "--data", str(dataset), "--split", "all", "--out", str(run),
                 "--set", "train.crf.iterations=1", "--set", "train.crop_size=[128,96]",
                 "--set", "train.checkpoint_every=0", "--no-progress"]) == 0
    assert (run / "model.pt").is_file()


def test_own_class_list_through_a_class_map(tmp_path, capsys):
    # A team without forklifts and markers: its frames have four classes; the default model
    # pre-labels them by name (its forklift / marker pixels left unlabelled) and fine-tunes
    # into the four through --class-map.
    classes = ["ground", "pallet", "person", "void"]
    bag = tmp_path / "seq"
    write_mosd_bag(bag, 2)
    frames = tmp_path / "frames"
    assert main(["extract", "--bag", str(bag), "--out", str(frames), "--classes",
                 ",".join(classes), "--split", "train=1.0", "--no-progress"]) == 0
    pre = tmp_path / "pre"
    assert main(["prelabel", str(frames), "--format", "labelme", "--out", str(pre),
                 "--ground-profile", "mosd", "--threads", "1", "--no-progress"]) == 0
    masks = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted((pre / "masks").glob("*"))]
    assert set(np.unique(np.stack(masks)).tolist()) <= {0, 1, 2, 3, 255}
    truth = mosd_ground_truth()
    lut = np.array([classes.index(CLASSES[v]) if v < 6 and CLASSES[v] in classes else 255
                    for v in range(256)], np.uint8)
    write_annotations("labelme", pre, [PrelabelImage(n, f"images/{n}.png", lut[truth[i % 2]])
                                       for i, n in enumerate(["000000", "000001"])],
                      classes, [(0, 0, 0)] * 4, 255)
    dataset = tmp_path / "dataset"
    assert main(["import-labels", str(pre), "--format", "labelme", "--out", str(dataset)]) == 0
    assert _yaml(dataset)["classes"]["names"] == classes
    class_map = tmp_path / "map.yaml"
    class_map.write_text(yaml.safe_dump({"source_classes": list(CLASSES),
                                         "map": {c: c for c in classes}}))
    run = tmp_path / "run"
    assert main(["train", "--profile", "finetune", "--init", str(PRETRAINED / "edge_rgbh_crf.pt"),
                 "--class-map", str(class_map), "--data", str(dataset), "--split", "all",
                 "--out", str(run), "--set", f"classes.names={classes}",
                 "--set", "balance.method=none", "--set", "augment.cut_paste_classes=[pallet,person]",
                 "--set", "train.crf.iterations=1", "--set", "train.crop_size=[128,96]",
                 "--set", "train.checkpoint_every=0", "--no-progress"]) == 0, capsys.readouterr().err
    import torch

    stored = torch.load(run / "model.pt", weights_only=True, map_location="cpu")
    assert stored["profile"]["classes"]["names"] == classes
    assert "full weight transfer through class map" in capsys.readouterr().out
