"""``edgeseg import-labels`` on bad exports — other class names, an image of no frame, a
missing file, corrupt JSON/XML, a mask of the wrong size — each one line naming the file,
exit 2, and no output folder; the fine-tuning profile; select's ranking."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from edgeseg.annotate.annotations import PrelabelImage
from edgeseg.annotate.formats import write_annotations
from edgeseg.annotate.select import rank_frames
from edgeseg.cli.main import main
from edgeseg.config import load_profile
from edgeseg.config.loader import profile_to_dict

pytest.importorskip("pycocotools")
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation:DeprecationWarning")

ROOT = Path(__file__).resolve().parents[1]
WAREHOUSE = ROOT / "tests" / "data" / "warehouse"
NAMES = ("ground", "pallet", "person", "forklift", "marker", "void")
SIZE = (180, 320)  # the warehouse frames


def _labels(value: int = 1) -> np.ndarray:
    labels = np.zeros(SIZE, np.uint8)
    labels[40:120, 100:200] = value
    return labels


def _export(tmp_path: Path, fmt: str, names=("000000", "000001")) -> Path:
    out = tmp_path / f"export-{fmt}"
    images = [PrelabelImage(n, f"images/{n}.png", _labels()) for n in names]
    write_annotations(fmt, out, images, NAMES, [(0, 0, 0)] * 6, 255)
    return out


def _import(tmp_path, capsys, export, fmt, frames=WAREHOUSE):
    out = tmp_path / "dataset"
    code = main(["import-labels", str(export), "--format", fmt, "--frames", str(frames),
                 "--out", str(out)])
    err = capsys.readouterr().err.strip()
    return code, err, out


def test_a_good_export_imports(tmp_path, capsys):
    code, err, out = _import(tmp_path, capsys, _export(tmp_path, "coco"), "coco")
    assert code == 0, err
    assert sorted(p.name for p in (out / "label").iterdir()) == ["000000.png", "000001.png"]


def _assert_one_line_error(code, err, out, *needles):
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("edgeseg import-labels: error:")
    for needle in needles:
        assert needle in err, err
    assert not out.exists()  # nothing half-written


def test_foreign_class_names(tmp_path, capsys):
    export = _export(tmp_path, "coco")
    data = json.loads((export / "annotations.json").read_text())
    data["categories"][1]["name"] = "Pallet"
    data["categories"][2]["name"] = "box"
    (export / "annotations.json").write_text(json.dumps(data))
    code, err, out = _import(tmp_path, capsys, export, "coco")
    _assert_one_line_error(code, err, out, str(export / "annotations.json"), "['Pallet']",
                           "expected class names from", "differ in case from ['pallet']")
    # --rename maps them.
    assert main(["import-labels", str(export), "--format", "coco", "--frames", str(WAREHOUSE),
                 "--out", str(out), "--rename", "Pallet=pallet"]) == 0


def test_image_of_no_frame(tmp_path, capsys):
    export = _export(tmp_path, "labelme", names=("000000", "000099"))
    code, err, out = _import(tmp_path, capsys, export, "labelme")
    _assert_one_line_error(code, err, out, "000099.json", "'000099', which is none of them")


def test_missing_frame_image(tmp_path, capsys):
    frames = tmp_path / "frames"
    shutil.copytree(WAREHOUSE, frames)
    (frames / "rgb" / "000001.png").unlink()
    code, err, out = _import(tmp_path, capsys, _export(tmp_path, "cvat"), "cvat", frames)
    _assert_one_line_error(code, err, out, str(frames / "rgb" / "000001.png"), "no such file")


@pytest.mark.parametrize("fmt,file,text", [
    ("coco", "annotations.json", '{"images": [{"id": 1, '),
    ("label-studio", "tasks.json", "[{]"),
    ("labelme", "images/000000.json", "not json"),
    ("cvat", "annotations.xml", "<annotations><image name='a.png'>"),
])
def test_corrupt_file(tmp_path, capsys, fmt, file, text):
    export = _export(tmp_path, fmt)
    (export / file).write_text(text)
    code, err, out = _import(tmp_path, capsys, export, fmt)
    _assert_one_line_error(code, err, out, str(export / file), "expected valid")


@pytest.mark.parametrize("fmt", ["coco", "cvat", "labelme"])
def test_mask_of_the_wrong_size(tmp_path, capsys, fmt):
    out = tmp_path / "small"
    small = np.zeros((90, 160), np.uint8)  # half the frames' size
    write_annotations(fmt, out, [PrelabelImage("000002", "images/000002.png", small)], NAMES,
                      [(0, 0, 0)] * 6, 255)
    code, err, dataset = _import(tmp_path, capsys, out, fmt)
    _assert_one_line_error(code, err, dataset, "000002", "expected", "320x180", "160x90")


def test_label_studio_brush_labels_are_refused(tmp_path, capsys):
    export = tmp_path / "export.json"
    export.write_text(json.dumps([{"data": {"image": "/data/upload/1/ab12cd34-000000.png"},
                                   "annotations": [{"result": [{"type": "brushlabels", "value": {
                                       "rle": [1, 2], "brushlabels": ["pallet"]}}]}]}]))
    code, err, out = _import(tmp_path, capsys, export, "label-studio")
    _assert_one_line_error(code, err, out, str(export), "brush labels")


def test_an_export_without_any_label(tmp_path, capsys):
    export = tmp_path / "empty"
    write_annotations("cvat", export, [PrelabelImage("000000", "images/000000.png",
                                                     np.full(SIZE, 255, np.uint8))],
                      NAMES, [(0, 0, 0)] * 6, 255)
    code, err, out = _import(tmp_path, capsys, export, "cvat")
    _assert_one_line_error(code, err, out, "expected at least one labelled image", "1 without")


def test_finetune_profile_matches_the_default_model():
    # --init edgeseg/pretrained/edge_rgbh_crf.pt needs the same network, CRF, input and
    # classes: finetune.yaml repeats edge.yaml's (profiles extend one level).
    import torch

    finetune, edge = profile_to_dict(load_profile("finetune")), profile_to_dict(load_profile("edge"))
    for section in ("classes", "ground", "encoding", "model", "crf", "data", "compress"):
        assert finetune[section] == edge[section], section
    stored = torch.load(ROOT / "edgeseg" / "pretrained" / "edge_rgbh_crf.pt", weights_only=True,
                        map_location="cpu")
    assert stored["profile"]["model"] == finetune["model"]
    assert finetune["train"]["stages"] == ["crf"] and finetune["train"]["crf"]["iterations"] <= 500


def test_select_ranks_by_uncertainty_and_skips_near_duplicates():
    # Worked by hand: c is the most uncertain, a is nearly c (distance 0.01 < 0.05), b is far.
    scores = {"a": (0.8, 0.5), "b": (0.5, 0.5), "c": (0.9, 0.1), "d": (0.1, 0.9)}
    emb = {"a": np.array([0.51, 0.5]), "b": np.array([0.0, 1.0]), "c": np.array([0.5, 0.5]),
           "d": np.array([1.0, 0.0])}
    rows = rank_frames(scores, emb, count=2, min_distance=0.05)
    assert [(r["name"], r["decision"]) for r in rows] == [
        ("c", "picked"), ("a", "near-duplicate of c"), ("b", "picked"), ("d", "not needed")]
    assert rows[1]["nearest_distance"] == pytest.approx(0.005)


def test_select_ranking_equals_the_pairwise_definition():
    # Oracle: the nearest picked frame by brute force, one distance() call per pair.
    from edgeseg.annotate.uncertainty import distance

    rng = np.random.default_rng(3)
    names = [f"f{i:03d}" for i in range(300)]
    base = rng.random((6, 384), dtype=np.float32)  # few looks: many near-duplicates, ties
    emb = {n: base[i % 6] + np.float32(0.01) * rng.random(384, dtype=np.float32) * (i % 3)
           for i, n in enumerate(names)}
    scores = {n: (float(rng.integers(0, 20)) / 20, float(rng.random())) for n in names}
    rows = rank_frames(scores, emb, count=40, min_distance=0.004)
    picked: list[str] = []
    for row in rows:
        nearest = min(((distance(emb[row["name"]], emb[p]), p) for p in picked),
                      default=(float("inf"), None))
        assert (row["nearest_picked"], row["nearest_distance"]) == (
            nearest[1], None if nearest[1] is None else round(nearest[0], 6)), row["name"]
        if row["decision"] == "picked":
            picked.append(row["name"])
    decisions = {r["decision"].split(" of ")[0] for r in rows}
    assert decisions == {"picked", "near-duplicate", "not needed"} and len(picked) == 40
