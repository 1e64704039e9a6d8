"""The faster stages around the net: guided upsampling against a per-pixel oracle, objects()
against scipy's connected components with plain numpy statistics, on real frames, and the
overlay as one blend. Expected values come from those independent implementations."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.data.reader import DatasetReader
from edgeseg.io.frames import load_frame
from edgeseg.pretrained import default_model_path
from edgeseg.robot.segment import onnx_segmenter
from edgeseg.runtime import RuntimeConfig, find_objects
from edgeseg.runtime.objects import OBJECT_CLASSES, ground_frame
from edgeseg.runtime.result import SegmentationResult
from edgeseg.runtime.upsample import SIGMA_CELLS, upsample_labels

DATA = Path(__file__).parent / "data"
CLASSES = ("ground", "pallet", "person", "forklift", "marker", "void")


def _vote_oracle(labels: np.ndarray, rgb: np.ndarray, rgb_small: np.ndarray,
                 sigma_color: float) -> np.ndarray:
    """The documented rule pixel by pixel: nearest cell's label unless the pixel's 3x3 cell
    neighbourhood holds two labels; then argmax of Σ exp(−d_space²/2σ_s² − d_colour²/2σ_c²)."""
    h, w = labels.shape
    big_h, big_w = rgb.shape[:2]
    out = np.empty((big_h, big_w), np.uint8)
    for y in range(big_h):
        for x in range(big_w):
            cy, cx = (y + 0.5) * h / big_h - 0.5, (x + 0.5) * w / big_w - 0.5
            ny, nx = min(int((y + 0.5) * h / big_h), h - 1), min(int((x + 0.5) * w / big_w), w - 1)
            iy, ix = int(np.rint(np.float32(cy))), int(np.rint(np.float32(cx)))
            near = labels[max(ny - 1, 0):ny + 2, max(nx - 1, 0):nx + 2]
            if near.min() == near.max():
                out[y, x] = labels[ny, nx]
                continue
            votes = np.zeros(256)
            votes[labels[ny, nx]] = 1e-30
            for qy in (max(iy - 1, 0), iy, min(iy + 1, h - 1)):
                for qx in (max(ix - 1, 0), ix, min(ix + 1, w - 1)):
                    colour = np.sum((rgb[y, x].astype(float) - rgb_small[qy, qx]) ** 2)
                    space = (qy - cy) ** 2 + (qx - cx) ** 2
                    votes[labels[qy, qx]] += np.exp(max(-colour / (2 * sigma_color ** 2)
                                                        - space / (2 * SIGMA_CELLS ** 2), -80.0))
            out[y, x] = int(np.argmax(votes))
    return out


@pytest.mark.parametrize("small,big", [((12, 20), (36, 60)), ((12, 20), (24, 80)),
                                       ((13, 19), (30, 50))])
def test_guided_upsampling_matches_the_per_pixel_oracle(small, big) -> None:
    rng = np.random.default_rng(sum(small + big))
    # Blocky labels and an image whose colours follow them loosely: boundaries to vote on.
    labels = cv2.resize(rng.integers(0, 4, (4, 5), dtype=np.uint8), small[::-1],
                        interpolation=cv2.INTER_NEAREST)
    palette = rng.integers(0, 256, (4, 3))
    truth = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_LINEAR)
    rgb = np.clip(palette[truth] + rng.normal(0, 12, big + (3,)), 0, 255).astype(np.uint8)
    rgb_small = cv2.resize(rgb, small[::-1], interpolation=cv2.INTER_AREA)
    got = upsample_labels(labels, big, rgb=rgb, rgb_small=rgb_small)  # the default σ: 13
    expected = _vote_oracle(labels, rgb, rgb_small, 13.0)
    nearest = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    assert np.mean(expected != nearest) > 0.01  # the vote changes labels here
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("small,big,sigma_color", [((10, 14), (20, 42), 13.0), ((9, 11), (36, 44), 30.0),
                                                   ((9, 11), (27, 33), 0.5), ((7, 9), (20, 25), 13.0)])
def test_guided_upsampling_matches_the_oracle_at_junctions_and_borders(small, big, sigma_color) -> None:
    """Every cell its own random label of 7 (junctions of up to 9 labels, every border cell a
    boundary), colours loosely following them; sigma 0.5 floors every weight, so the nearest
    label's tie-break decides; (20, 25) from (7, 9) is a non-integer factor."""
    rng = np.random.default_rng(sum(big))
    labels = rng.integers(0, 7, small, dtype=np.uint8)
    palette = rng.integers(0, 256, (7, 3))
    truth = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    rgb = np.clip(palette[truth] + rng.normal(0, 25, big + (3,)), 0, 255).astype(np.uint8)
    rgb_small = cv2.resize(rgb, small[::-1], interpolation=cv2.INTER_AREA)
    got = upsample_labels(labels, big, rgb=rgb, rgb_small=rgb_small, sigma_color=sigma_color)
    expected = _vote_oracle(labels, rgb, rgb_small, sigma_color)
    nearest = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    if sigma_color < 1:
        np.testing.assert_array_equal(expected, nearest)
    else:
        assert np.mean(expected != nearest) > 0.005
    np.testing.assert_array_equal(got, expected)


def _random_cells(small: tuple[int, int], big: tuple[int, int], noise: float,
                  seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(labels, rgb, rgb_small): every cell its own random label of 7, the image its label's
    colour plus Gaussian noise of ``noise`` (0: one colour per label, exactly)."""
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 7, small, dtype=np.uint8)
    palette = rng.integers(0, 256, (7, 3)).astype(np.float64)
    truth = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    rgb = np.clip(palette[truth] + rng.normal(0, noise, big + (3,)), 0, 255).astype(np.uint8)
    return labels, rgb, cv2.resize(rgb, small[::-1], interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("small,big", [((12, 20), (12, 60)), ((12, 20), (36, 50)), ((20, 30), (12, 17)),
                                       ((5, 4), (40, 36)), ((1, 7), (3, 21)), ((7, 1), (21, 2))])
def test_guided_upsampling_matches_the_oracle_at_odd_factors_and_single_rows(small, big) -> None:
    """A factor of 1 on one axis, an integer factor on one axis only, labels shrunk, factors
    of 8 and 9, one row and one column of cells (both neighbours clamped onto the cell)."""
    labels, rgb, rgb_small = _random_cells(small, big, 25.0, sum(big))
    got = upsample_labels(labels, big, rgb=rgb, rgb_small=rgb_small, sigma_color=13.0)
    expected = _vote_oracle(labels, rgb, rgb_small, 13.0)
    nearest = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    assert np.mean(expected != nearest) > 0.02
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("small,big", [((12, 20), (12, 60)), ((5, 4), (40, 36)), ((7, 1), (21, 2)),
                                       ((6, 8), (18, 24))])
def test_guided_upsampling_matches_the_oracle_when_colour_says_nothing(small, big) -> None:
    """One colour everywhere: the colour term is 0, the vote is space alone."""
    labels, rgb, _ = _random_cells(small, big, 0.0, sum(big))
    rgb[:] = rgb[0, 0]
    rgb_small = np.broadcast_to(rgb[0, 0], small + (3,)).copy()
    got = upsample_labels(labels, big, rgb=rgb, rgb_small=rgb_small, sigma_color=13.0)
    expected = _vote_oracle(labels, rgb, rgb_small, 13.0)
    nearest = cv2.resize(labels, big[::-1], interpolation=cv2.INTER_NEAREST_EXACT)
    assert np.mean(expected != nearest) > 0.1
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("left,centre,right", [(1, 0, 2), (2, 0, 1), (3, 5, 4), (4, 5, 3)])
def test_guided_upsampling_gives_exact_ties_to_the_lower_label(left, centre, right) -> None:
    """3x3 cells, factor 3: the centre cell ``centre`` has ``left`` and ``right`` either side
    of it, all the other cells are ``centre`` too. The centre block's pixels have the colour
    of the left and right cells, every other cell a colour 200 away (weight floored), so each
    pixel votes between left and right by distance alone: the left column of the block goes
    left, the right column right, and the middle column, as far from both, ties exactly and
    goes to the lower label."""
    labels = np.full((3, 3), centre, np.uint8)
    labels[1, 0], labels[1, 2] = left, right
    rgb_small = np.full((3, 3, 3), 230, np.uint8)
    rgb_small[1, 0] = rgb_small[1, 2] = 30
    rgb = np.full((9, 9, 3), 230, np.uint8)
    rgb[3:6, 3:6] = 30
    got = upsample_labels(labels, (9, 9), rgb=rgb, rgb_small=rgb_small, sigma_color=13.0)
    np.testing.assert_array_equal(got[3:6, 3:6], np.array([[left, min(left, right), right]] * 3))
    np.testing.assert_array_equal(got, _vote_oracle(labels, rgb, rgb_small, 13.0))


@pytest.mark.parametrize("margin,near,other", [(1.5, 1, 4), (1.5, 4, 1), (0.5, 1, 4), (0.5, 4, 1)])
def test_guided_upsampling_floor_and_nearest_bonus_decide_a_knife_edge(margin, near, other) -> None:
    """The floor e^-80 and the nearest bonus 1e-30, exactly. 3x3 cells, factor 3: the centre
    cell ``near``, the other eight ``other``. The centre block is black, every cell white
    (weights floored to F = e^-80) except the left one, grey 30, which σ makes weigh w at the
    block's centre pixel (spatial distance 1). That pixel votes near: 1e-30 + F against
    other: w + 7F, a tie at w = 1e-30 − 6F. With w = 1e-30 − 6F · margin, margin 1.5 goes
    near and 0.5 other; a floor of e^-79 or e^-81 (or another bonus) would swap one side."""
    floor = np.exp(-80.0)
    weight = 1e-30 - 6 * floor * margin
    sigma = float(np.sqrt(3 * 30**2 / (2 * (-np.log(weight) - 0.5 / SIGMA_CELLS**2))))
    labels = np.full((3, 3), other, np.uint8)
    labels[1, 1] = near
    rgb_small = np.full((3, 3, 3), 255, np.uint8)
    rgb_small[1, 0] = 30
    rgb = np.repeat(np.repeat(rgb_small, 3, 0), 3, 1)
    rgb[3:6, 3:6] = 0
    got = upsample_labels(labels, (9, 9), rgb=rgb, rgb_small=rgb_small, sigma_color=sigma)
    assert got[4, 4] == (near if margin > 1 else other)
    np.testing.assert_array_equal(got, _vote_oracle(labels, rgb, rgb_small, sigma))


def test_guided_upsampling_keeps_cells_two_rows_from_a_boundary() -> None:
    """6 rows of cells → 9 pixel rows (factor 1.5): pixel row 7 lies half-way (cell row 4.5),
    where OpenCV's nearest takes cell 5 and the vote would centre on cell 4 (rint to even).
    Cells 0-3 are label 1, cells 4-5 label 2: cell 5's 3x3 neighbourhood (rows 4-5) is all 2,
    so row 7 keeps 2 although its colour is label 1's — a vote reaching row 3, two cells up,
    would take 1."""
    labels = np.full((6, 4), 2, np.uint8)
    labels[:4] = 1
    colours = np.array([[0, 0, 0], [40, 60, 200], [220, 180, 30]], np.uint8)
    nearest = cv2.resize(labels, (4, 9), interpolation=cv2.INTER_NEAREST_EXACT)
    assert nearest[7, 0] == 2 and np.rint(np.float32((7 + 0.5) * 6 / 9 - 0.5)) == 4
    rgb = colours[nearest]
    rgb[7] = colours[1]
    got = upsample_labels(labels, (9, 4), rgb=rgb, rgb_small=colours[labels])
    np.testing.assert_array_equal(got, nearest)


def _vote_oracle_vectorised(labels: np.ndarray, rgb: np.ndarray, rgb_small: np.ndarray,
                            sigma_color: float) -> np.ndarray:
    """``_vote_oracle`` for all pixels at once in float64 (votes per label by np.add.at)."""
    h, w = labels.shape
    big_h, big_w = rgb.shape[:2]
    y, x = np.mgrid[0:big_h, 0:big_w]
    cy, cx = (y + 0.5) * h / big_h - 0.5, (x + 0.5) * w / big_w - 0.5
    ny, nx = np.minimum(((y + 0.5) * h / big_h).astype(int), h - 1), np.minimum(
        ((x + 0.5) * w / big_w).astype(int), w - 1)
    iy, ix = np.rint(cy.astype(np.float32)).astype(int), np.rint(cx.astype(np.float32)).astype(int)
    votes = np.zeros((big_h, big_w, 256))
    np.add.at(votes, (y, x, labels[ny, nx]), 1e-30)
    for qy in (np.maximum(iy - 1, 0), iy, np.minimum(iy + 1, h - 1)):
        for qx in (np.maximum(ix - 1, 0), ix, np.minimum(ix + 1, w - 1)):
            colour = np.sum((rgb.astype(float) - rgb_small[qy, qx]) ** 2, axis=-1)
            space = (qy - cy) ** 2 + (qx - cx) ** 2
            weight = np.exp(np.maximum(-colour / (2 * sigma_color**2) - space / (2 * SIGMA_CELLS**2), -80))
            np.add.at(votes, (y, x, labels[qy, qx]), weight)
    kernel = np.ones((3, 3), np.uint8)
    near = cv2.dilate(labels, kernel)[ny, nx] == cv2.erode(labels, kernel)[ny, nx]
    return np.where(near, labels[ny, nx], votes.argmax(-1)).astype(np.uint8)


def test_guided_upsampling_matches_the_oracle_on_many_boundary_cells() -> None:
    """9,000 boundary cells (every cell its own random label): index arithmetic past 2^15."""
    rng = np.random.default_rng(11)
    labels = rng.integers(0, 6, (300, 30), dtype=np.uint8)
    rgb = rng.integers(0, 256, (600, 60, 3), dtype=np.uint8)
    rgb_small = cv2.resize(rgb, (30, 300), interpolation=cv2.INTER_AREA)
    got = upsample_labels(labels, (600, 60), rgb=rgb, rgb_small=rgb_small, sigma_color=40.0)
    expected = _vote_oracle_vectorised(labels, rgb, rgb_small, 40.0)
    assert np.mean(got == expected) > 0.9999  # float32 against float64: ties may differ



def test_guided_upsampling_matches_the_oracle_where_cells_hold_two_labels() -> None:
    """A camera-like case: blobs of two labels with a third in one corner (most boundary
    cells see two labels, a few three), colours following the labels with noise; factor 3."""
    rng = np.random.default_rng(5)
    labels = (cv2.GaussianBlur(rng.normal(size=(60, 90)), (0, 0), 3) > 0).astype(np.uint8) * 2
    labels[:12, :20] = np.where(labels[:12, :20] == 2, 2, 5)
    kernel = np.ones((3, 3), np.uint8)
    boundary = cv2.dilate(labels, kernel) != cv2.erode(labels, kernel)
    seen = sum((cv2.dilate((labels == c).astype(np.uint8), kernel) > 0).astype(int) for c in (0, 2, 5))
    assert boundary.sum() > 500 and np.mean(seen[boundary] == 2) > 0.9 and np.any(seen[boundary] == 3)
    palette = np.array([[60, 90, 40], [0, 0, 0], [150, 120, 200], [0, 0, 0], [0, 0, 0], [220, 60, 50]])
    truth = cv2.resize(labels, (270, 180), interpolation=cv2.INTER_LINEAR)
    rgb = np.clip(palette[truth] + rng.normal(0, 20, (180, 270, 3)), 0, 255).astype(np.uint8)
    rgb_small = cv2.resize(rgb, (90, 60), interpolation=cv2.INTER_AREA)
    got = upsample_labels(labels, (180, 270), rgb=rgb, rgb_small=rgb_small, sigma_color=13.0)
    expected = _vote_oracle_vectorised(labels, rgb, rgb_small, 13.0)
    nearest = cv2.resize(labels, (270, 180), interpolation=cv2.INTER_NEAREST_EXACT)
    assert np.mean(expected != nearest) > 0.01
    assert np.mean(got == expected) > 0.9999  # float32 against float64: ties may differ


def _objects_oracle(labels: np.ndarray, points: np.ndarray, plane, min_pixels: int) -> list[dict]:
    """scipy.ndimage's 8-connected components and numpy statistics over each whole region."""
    from scipy import ndimage

    rotation, origin = ground_frame(plane)
    found = []
    for name in OBJECT_CLASSES:
        index = CLASSES.index(name)
        components, count = ndimage.label(labels == index, structure=np.ones((3, 3)))
        for component in range(1, count + 1):
            ys, xs = np.nonzero(components == component)
            if ys.size < min_pixels:
                continue
            pts = points[ys, xs]
            pts = pts[np.isfinite(pts).all(axis=1)].astype(np.float64)
            if len(pts) < 10:
                continue
            lo, hi = np.percentile(pts, [2, 98], axis=0)
            d = np.linalg.norm(pts, axis=1)
            g = (pts - origin) @ rotation.T
            glo, ghi = np.percentile(g, [2, 98], axis=0)
            horizontal = np.hypot(g[:, 0], g[:, 1])
            k = int(np.argmin(horizontal))
            found.append({
                "class_name": name, "class_index": index, "pixels": int(ys.size),
                "bbox_px": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                            int(ys.max() - ys.min() + 1)],
                "valid_points": len(pts), "centroid_m": list(pts.mean(axis=0)),
                "extent_m": list(hi - lo), "nearest_point_m": list(pts[int(np.argmin(d))]),
                "distance_m": float(d.min()), "ground_centroid_m": list(g.mean(axis=0)),
                "ground_extent_m": list(ghi - glo), "ground_nearest_point_m": list(g[k]),
                "ground_distance_m": float(horizontal[k])})
    return sorted(found, key=lambda o: (o["distance_m"], o["class_index"], o["bbox_px"]))


def _real_cases() -> list[tuple[np.ndarray, np.ndarray, object]]:
    """(labels, points, plane): two bundled warehouse frames with their true labels brought
    to 960x540 (nearest), and the mOSD sensor frame labelled by the default model."""
    reader = DatasetReader(DATA / "warehouse", split="test")
    cases = []
    for i in (0, 3):
        frame = reader[i]
        labels = cv2.resize(frame.labels, (960, 540), interpolation=cv2.INTER_NEAREST_EXACT)
        labels[labels == 255] = 5
        points = cv2.resize(frame.points, (960, 540), interpolation=cv2.INTER_NEAREST_EXACT)
        cases.append((labels, points, frame.ground_plane))
    seg = onnx_segmenter(default_model_path("runtime"), ground=load_profile("mosd").ground,
                         config=RuntimeConfig(engine="onnxruntime"))  # the table-top rig's prior
    result = seg(load_frame(DATA / "mosd" / "test0.pcd"))
    cases.append((result.labels, result.frame.points, result.plane))
    return cases


def test_objects_equal_independent_connected_components_on_real_frames() -> None:
    total = 0
    for labels, points, plane in _real_cases():
        min_pixels = max(20, labels.size // 10_000)
        got = find_objects(labels, points, CLASSES, plane=plane, min_pixels=min_pixels)
        assert [o.distance_m for o in got] == sorted(o.distance_m for o in got)
        got = sorted((o.to_dict() for o in got),
                     key=lambda o: (o["distance_m"], o["class_index"], o["bbox_px"]))
        expected = _objects_oracle(labels, points, plane, min_pixels)
        assert [(o["class_name"], o["pixels"], o["bbox_px"], o["valid_points"]) for o in got] == \
            [(o["class_name"], o["pixels"], o["bbox_px"], o["valid_points"]) for o in expected]
        for a, b in zip(got, expected):
            for key in ("centroid_m", "extent_m", "nearest_point_m", "ground_centroid_m",
                        "ground_extent_m", "ground_nearest_point_m"):
                np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9)
            assert a["distance_m"] == pytest.approx(b["distance_m"], abs=1e-12)
        total += len(got)
    assert total >= 6  # people, pallets and forklifts were found



@pytest.mark.parametrize("blocks_h, blocks_w", [(2, 32767), (255, 257), (300, 450)])
def test_objects_label_the_most_components_a_mask_holds(blocks_h: int, blocks_w: int) -> None:
    """One pallet component in every 2x2 block (the most an 8-connected mask can hold):
    65,534 (the limit of OpenCV's 16-bit labels), 65,535 and 135,000 components. One of them
    has a second pixel (the corner block's diagonal): the one object of at least 2 pixels."""
    from scipy import ndimage

    h, w = 2 * blocks_h, 2 * blocks_w
    labels = np.full((h, w), 5, np.uint8)
    labels[::2, ::2] = 1
    y, x = h - 2, w - 2  # the last block: the frame's corner has no speckles beyond it
    labels[y + 1, x + 1] = 1  # touches only (y, x), its block's speckle
    _, count = ndimage.label(labels == 1, structure=np.ones((3, 3)))
    assert count == blocks_h * blocks_w
    points = np.random.default_rng(2).uniform(1.0, 9.0, (h, w, 3)).astype(np.float32)
    got = find_objects(labels, points, CLASSES, min_pixels=2, min_points=2)
    assert [(o.class_name, o.pixels, o.bbox_px) for o in got] == [("pallet", 2, (x, y, 2, 2))]
    pair = np.stack([points[y, x], points[y + 1, x + 1]]).astype(np.float64)
    np.testing.assert_allclose(got[0].centroid_m, pair.mean(axis=0), rtol=0, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_object_percentiles_equal_numpys_at_every_small_size(dtype) -> None:
    """The 2nd/98th percentiles behind the extents against np.percentile (method "linear")
    on float64: every size from 1 to 80 points (the virtual index below 0, at the ends and
    in between) and a large one, with ties."""
    from edgeseg.runtime.objects import _percentiles_2_98

    rng = np.random.default_rng(3)
    for n in list(range(1, 81)) + [5000]:
        planar = np.round(rng.normal(0, 3, (3, n)), 1).astype(dtype)  # rounded: many ties
        expected = np.percentile(planar.astype(np.float64), [2, 98], axis=1)
        np.testing.assert_allclose(_percentiles_2_98(planar), expected, rtol=1e-13, atol=1e-15)

def test_overlay_is_the_alpha_blend_rounded_and_colours_are_exact() -> None:
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 7, (30, 40), dtype=np.uint8)  # 6 = unknown index: white
    rgb = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    colours = tuple(tuple(int(v) for v in rng.integers(0, 256, 3)) for _ in range(6))
    from edgeseg.frame import Frame
    from edgeseg.geometry.plane import GroundPlane

    result = SegmentationResult(labels=labels, timings_ms={}, class_names=CLASSES,
                                frame=Frame(points=np.zeros((30, 40, 3), np.float32), rgb=rgb),
                                plane=GroundPlane.from_coefficients([0, -1, 0, 1.5]),
                                class_colours=colours, model_size=(30, 40))
    table = np.vstack([np.asarray(colours), np.full((250, 3), 255)])
    np.testing.assert_array_equal(result.colour_labels(), table[labels])
    for alpha in (0.0, 0.3, 0.55, 1.0):
        blend = (1 - alpha) * rgb.astype(np.float64) + alpha * table[labels]
        got = result.overlay(alpha).astype(np.float64)
        assert np.abs(got - blend).max() <= 0.5 + 1e-6, alpha
    np.testing.assert_array_equal(result.overlay(0.0), rgb)
    np.testing.assert_array_equal(result.overlay(1.0), table[labels])
