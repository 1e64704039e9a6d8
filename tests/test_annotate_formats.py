"""Masks → each annotation format → import: the same label image back (every class, holes,
touching regions, one-pixel regions, unlabelled pixels), and the files read the same by
independent readers (PIL's polygon fill, which LabelMe's ``shape_to_mask`` uses, for LabelMe;
pycocotools' polygon fill and COCO API, which Datumaro and CVAT use, for CVAT, Label Studio
and COCO)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image, ImageDraw

from edgeseg.annotate.annotations import FORMATS, PrelabelImage
from edgeseg.annotate.formats import read_annotations, write_annotations
from edgeseg.annotate.importer import paint_image
from edgeseg.annotate.regions import UNLABELLED, Shape, labels_to_shapes, shapes_to_labels

pytest.importorskip("pycocotools")
# pycocotools 2.0.11 calls np.array(copy=False) on numpy 2 (harmless; its own warning).
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation:DeprecationWarning")

NAMES = ("ground", "pallet", "person", "forklift", "marker", "void")
COLOURS = ((128, 64, 128), (255, 160, 0), (220, 20, 60), (0, 90, 230), (0, 240, 240), (40, 40, 40))
IGNORE = 255
VALUE_OF = {**{n: i for i, n in enumerate(NAMES)}, UNLABELLED: IGNORE}


def hand_made_labels() -> np.ndarray:
    """40x56 labels drawn by hand: each class, a ring with a hole holding two other classes
    and an unlabelled patch, regions that touch along edges and only at corners, a one-pixel
    region, a one-pixel line, unlabelled pixels on the border."""
    lab = np.zeros((40, 56), np.uint8)                   # ground everywhere
    lab[2:20, 2:22] = 1                                  # pallet ring …
    lab[6:16, 6:18] = 2                                  # … holding a person …
    lab[9:13, 9:13] = IGNORE                             # … with an unlabelled hole …
    lab[10:12, 10:12] = 1                                # … holding a pallet island
    lab[2:20, 22:34] = 3                                 # forklift touching the pallet ring
    lab[20:30, 34:44] = 4                                # marker touching the forklift at a corner
    lab[30:38, 2:54] = 5                                 # void band
    lab[25, 25] = 2                                      # one-pixel person
    lab[22, 5:15] = 3                                    # one-pixel-high forklift line
    for i in range(6):                                   # a diagonal staircase of markers
        lab[22 + i, 45 + i] = 4
    lab[0:3, 50:56] = IGNORE                             # unlabelled corner
    lab[39, :] = IGNORE                                  # unlabelled bottom row
    return lab


def random_labels(seed: int) -> np.ndarray:
    """Noise: every pixel its own class or unlabelled (the hardest case for polygons)."""
    rng = np.random.default_rng(seed)
    lab = rng.integers(0, 7, (18, 24)).astype(np.uint8)
    lab[lab == 6] = IGNORE
    return lab


def test_fixture_has_what_it_claims():
    lab = hand_made_labels()
    assert set(np.unique(lab).tolist()) == {0, 1, 2, 3, 4, 5, IGNORE}


LABEL_CASES = [hand_made_labels(), random_labels(0), random_labels(1),
               np.full((8, 9), 3, np.uint8), np.full((8, 9), IGNORE, np.uint8)]
LABEL_IDS = ["hand", "noise0", "noise1", "one-class", "all-unlabelled"]


@pytest.mark.parametrize("inset", [False, True], ids=["centres", "inset"])
@pytest.mark.parametrize("labels", LABEL_CASES, ids=LABEL_IDS)
def test_shapes_paint_back_the_labels(labels, inset):
    shapes = labels_to_shapes(labels, NAMES, IGNORE, inset=inset)
    assert all(len(s.points) >= 3 for s in shapes)  # what CVAT, LabelMe, Datumaro accept
    np.testing.assert_array_equal(shapes_to_labels(shapes, labels.shape, VALUE_OF, IGNORE), labels)


def _pil_paint(shapes, size):
    canvas = Image.new("L", size[::-1], IGNORE)
    draw = ImageDraw.Draw(canvas)
    for shape in shapes:
        value = VALUE_OF[shape.label]
        draw.polygon([tuple(p) for p in shape.points.tolist()], outline=value, fill=value)
    return np.array(canvas)


def _coco_paint(shapes, size):
    """pycocotools' polygon fill (COCO tools, Datumaro, CVAT's exports): the pixels whose
    centres lie inside; its coordinates have their origin at the top-left pixel's corner."""
    import pycocotools.mask as mask_api

    canvas = np.full(size, IGNORE, np.uint8)
    for shape in shapes:
        rle = mask_api.frPyObjects([(shape.points + 0.5).reshape(-1).tolist()], *size)
        canvas[mask_api.decode(rle).max(-1).astype(bool)] = VALUE_OF[shape.label]
    return canvas


def test_independent_rasterisers_paint_the_same():
    # LabelMe fills polygons with PIL (outline included): polygons through pixel centres.
    # CVAT / Datumaro / COCO tools fill pixels whose centres are inside: inset polygons.
    for labels in (hand_made_labels(), random_labels(2)):
        np.testing.assert_array_equal(_pil_paint(labels_to_shapes(labels, NAMES, IGNORE),
                                                 labels.shape), labels)
        np.testing.assert_array_equal(
            _coco_paint(labels_to_shapes(labels, NAMES, IGNORE, inset=True), labels.shape), labels)


def _round_trip(tmp_path, fmt, frames):
    images = [PrelabelImage(name, f"images/{name}.png", lab) for name, lab in frames.items()]
    write_annotations(fmt, tmp_path, images, NAMES, COLOURS, IGNORE)
    return {img.name: img for img in read_annotations(fmt, tmp_path)}


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_is_lossless(tmp_path, fmt):
    frames = {"000000": hand_made_labels(), "000001": random_labels(3)}
    back = _round_trip(tmp_path, fmt, frames)
    assert sorted(back) == sorted(frames)
    for name, labels in frames.items():
        assert back[name].size in (labels.shape, None)
        if fmt == "label-studio":
            # tasks.json holds predictions, not labels: accept them as an annotator would.
            continue
        painted = paint_image(back[name], labels.shape, VALUE_OF, IGNORE)
        np.testing.assert_array_equal(painted, labels)


def test_label_studio_round_trip_through_accepted_predictions(tmp_path):
    frames = {"000000": hand_made_labels(), "000001": random_labels(4)}
    _round_trip(tmp_path, "label-studio", frames)
    tasks = json.loads((tmp_path / "tasks.json").read_text())
    # What Label Studio exports once an annotator accepts the prediction: an annotation
    # with the same result, the prediction kept beside it.
    for task in tasks:
        task["annotations"] = [{"result": task["predictions"][0]["result"], "was_cancelled": False}]
    (tmp_path / "export.json").write_text(json.dumps(tasks))
    back = {i.name: i for i in read_annotations("label-studio", tmp_path / "export.json")}
    for name, labels in frames.items():
        assert back[name].size == labels.shape
        np.testing.assert_array_equal(paint_image(back[name], labels.shape, VALUE_OF, IGNORE),
                                      labels)
        shapes = [layer.shape for layer in back[name].layers]
        np.testing.assert_array_equal(_coco_paint(shapes, labels.shape), labels)


def test_cvat_file_is_cvat_for_images(tmp_path):
    labels = hand_made_labels()
    _round_trip(tmp_path, "cvat", {"000007": labels})
    root = ET.parse(tmp_path / "annotations.xml").getroot()
    assert root.find("version").text == "1.1"
    assert [n.text for n in root.iter("name")][1:] == [*NAMES, UNLABELLED]
    image = root.find("image")
    assert (image.get("name"), image.get("width"), image.get("height")) == ("000007.png", "56", "40")
    polygons = image.findall("polygon")
    assert [int(p.get("z_order")) for p in polygons] == list(range(len(polygons)))
    # Painted by pycocotools (what Datumaro and CVAT's exports use), the file gives the labels.
    shapes = [Shape(p.get("label"), np.array([[float(v) for v in pt.split(",")] for pt in
                                              p.get("points").split(";")]) - 0.5)
              for p in polygons]
    np.testing.assert_array_equal(_coco_paint(shapes, labels.shape), labels)


def test_coco_file_reads_the_same_with_the_coco_api(tmp_path):
    from pycocotools.coco import COCO

    frames = {"000000": hand_made_labels(), "000001": random_labels(5)}
    _round_trip(tmp_path, "coco", frames)
    coco = COCO(str(tmp_path / "annotations.json"))
    assert [c["name"] for c in coco.loadCats(coco.getCatIds())] == list(NAMES)
    for image in coco.loadImgs(coco.getImgIds()):
        labels = frames[image["file_name"].split("/")[-1][:-4]]
        canvas = np.full(labels.shape, IGNORE, np.uint8)
        for ann in coco.loadAnns(coco.getAnnIds(imgIds=image["id"])):
            mask = coco.annToMask(ann).astype(bool)
            assert not (canvas[mask] != IGNORE).any()  # regions do not overlap
            canvas[mask] = ann["category_id"] - 1
            assert ann["area"] == mask.sum()
        np.testing.assert_array_equal(canvas, labels)


def test_labelme_files_sit_beside_their_images(tmp_path):
    labels = hand_made_labels()
    _round_trip(tmp_path, "labelme", {"000003": labels})
    data = json.loads((tmp_path / "images" / "000003.json").read_text())
    assert (data["imagePath"], data["imageHeight"], data["imageWidth"]) == ("000003.png", 40, 56)
    assert {s["label"] for s in data["shapes"]} == {*NAMES, UNLABELLED}
    assert {s["shape_type"] for s in data["shapes"]} == {"polygon"}


def test_foreign_shapes_cvat_box_and_mask_labelme_rectangle(tmp_path):
    # What annotators add by hand: a CVAT box and a brush mask, a LabelMe rectangle.
    (tmp_path / "annotations.xml").write_text(
        '<annotations><version>1.1</version><image id="0" name="a.png" width="6" height="4">'
        '<box label="pallet" xtl="1" ytl="0" xbr="4" ybr="2" z_order="0"/>'
        '<mask label="person" rle="1,2,2,1" left="3" top="2" width="3" height="2" z_order="1"/>'
        '</image></annotations>')
    expected = np.full((4, 6), IGNORE, np.uint8)
    expected[0:2, 1:4] = 1                         # pixel centres inside the box
    expected[2, 4:6] = 2                           # runs over the 3x2 box: 1 off, 2 on, 2 off, 1 on
    expected[3, 5] = 2
    (image,) = read_annotations("cvat", tmp_path)
    np.testing.assert_array_equal(paint_image(image, (4, 6), VALUE_OF, IGNORE), expected)
    (tmp_path / "b.json").write_text(json.dumps(
        {"shapes": [{"label": "marker", "points": [[4, 3], [1, 1]], "shape_type": "rectangle"}],
         "imagePath": "b.png", "imageHeight": 4, "imageWidth": 6}))
    (image,) = read_annotations("labelme", tmp_path / "b.json")
    expected = np.full((4, 6), IGNORE, np.uint8)
    expected[1:4, 1:5] = 4
    np.testing.assert_array_equal(paint_image(image, (4, 6), VALUE_OF, IGNORE), expected)
