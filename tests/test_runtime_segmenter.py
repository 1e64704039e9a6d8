"""The edge runtime: stages, CRF as a stage vs in the graph, scale stage, result object, objects,
clouds, thread safety, engines, and that bad input gives project errors ("expected …, got …")."""

from __future__ import annotations

import json
import threading
from dataclasses import FrozenInstanceError, replace
from pathlib import Path

import numpy as np
import pytest

from edgeseg.data.reader import DatasetReader
from edgeseg.errors import ConfigError, EdgesegError, InputError, ModelError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics, depth_to_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.io.pcd import read_pcd
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.runtime import RuntimeConfig, Segmenter, find_objects
from edgeseg.runtime.engines import openvino_available
from edgeseg.runtime.model_file import METADATA_KEY, parse_metadata_payload
from edgeseg.runtime.upsample import upsample_labels
from edgeseg.scenes.cloud import render_box_scene, warehouse_boxes

DATA = Path(__file__).parent / "data" / "warehouse"
onnx = pytest.importorskip("onnx")
torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory) -> dict[str, Path]:
    """A thin RGB-H net with a CRF (random weights, edge profile's CRF), exported three ways."""
    from edgeseg.config.loader import load_profile
    from edgeseg.export.onnx_graph import export_onnx
    from edgeseg.model import build_model_from_profile

    profile = load_profile("edge", ["model.width_multiplier=0.03125", "crf.iterations_infer=3",
                                    "model.norm=none"])
    torch.manual_seed(0)
    net = build_model_from_profile(profile).eval()
    with torch.no_grad():  # distinct CRF weights per class, so parameter mix-ups show
        net.crf.spatial_weight.copy_(torch.linspace(2.0, 4.0, 6))
    root = tmp_path_factory.mktemp("models")
    return {crf: export_onnx(net, profile, root / f"tiny_{crf}.onnx", crf=crf, variant=crf).path
            for crf in ("graph", "stage", "none")}


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    reader = DatasetReader(DATA, split="test")
    return [reader[i] for i in range(3)]


def _rewrite_metadata(src: Path, dst: Path, edit) -> Path:
    model = onnx.load(str(src))
    for prop in model.metadata_props:
        if prop.key == METADATA_KEY:
            prop.value = edit(prop.value)
    onnx.save(model, str(dst))
    return dst


def test_stage_export_carries_the_trained_crf_and_an_fcn_only_graph(tiny_models):
    stage = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(engine="onnxruntime"))
    crf = stage.metadata.crf
    assert crf.placement == "stage" and stage.metadata.variant == "stage"
    np.testing.assert_allclose(crf.parameters.spatial_weight, np.linspace(2.0, 4.0, 6), atol=1e-6)
    assert crf.config.iterations_infer == 3 and crf.config.downsample == 4
    assert crf.config.theta_alpha_px == 27.0
    assert stage.metadata.train_camera.width == 320 and stage.crf_iterations == 3
    # ONNX Runtime for both: the graphs are compared, not engines (auto may pick OpenVINO bf16).
    none = Segmenter.from_onnx(tiny_models["none"], RuntimeConfig(engine="onnxruntime"))
    assert none.crf_placement == "none" and none.crf_iterations == 0
    graph = Segmenter.from_onnx(tiny_models["graph"])
    assert graph.crf_placement == "graph" and graph.crf_iterations == 0
    # The stage file's graph is the FCN: the same scores as the crf="none" file.
    rgb = np.random.default_rng(0).normal(0, 50, (3, 48, 64)).astype(np.float32)
    depth = np.random.default_rng(1).normal(0, 50, (1, 48, 64)).astype(np.float32)
    np.testing.assert_allclose(stage.run_network(rgb, depth), none.run_network(rgb, depth), atol=1e-5)
    assert np.abs(graph.run_network(rgb, depth) - none.run_network(rgb, depth)).max() > 1e-3


def test_crf_stage_matches_the_crf_inside_the_graph(tiny_models, frames):
    graph = Segmenter.from_onnx(tiny_models["graph"], RuntimeConfig(engine="onnxruntime"))
    stage = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(engine="onnxruntime"))
    fcn = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(crf_iterations=0))
    for frame in frames:
        a, b, c = graph(frame), stage(frame), fcn(frame)
        assert a.labels.shape == b.labels.shape == frame.size
        assert np.mean(a.labels == b.labels) > 0.99
        assert b.timings_ms["crf"] > 0 and c.timings_ms["crf"] < b.timings_ms["crf"]
        assert np.any(c.labels != b.labels)  # the CRF stage changes labels


def test_scale_stage_runs_the_net_at_its_training_scale(tiny_models, frames):
    seg = Segmenter.from_onnx(tiny_models["stage"])
    small = frames[0]  # 320x180, the training camera: no resize
    big = Frame(points=np.repeat(np.repeat(small.points, 2, 0), 2, 1),
                rgb=np.repeat(np.repeat(small.rgb, 2, 0), 2, 1),
                intrinsics=small.intrinsics.scaled(640, 360), ground_plane=small.ground_plane)
    a, b = seg(small), seg(big)
    assert a.model_size == (180, 320) and b.model_size == (180, 320)
    assert b.labels.shape == (360, 640)
    # 2x2 blocks of one pixel: the scale stage recovers the 320x180 frame exactly.
    assert np.mean(b.labels[::2, ::2] == a.labels) > 0.99
    unscaled = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(scale_to_model=False))
    assert unscaled(big).model_size == (360, 640)
    # Without intrinsics they are estimated from the cloud: same result.
    guessed = seg(replace(big, intrinsics=None))
    assert guessed.model_size == (180, 320)
    zoomed = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(zoom=1.25))(big)
    assert zoomed.model_size == (225, 400) and zoomed.labels.shape == (360, 640)


def test_result_outputs_overlay_cloud_probabilities(tiny_models, frames, tmp_path):
    seg = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(probabilities=True))
    frame = frames[1]
    result = seg(frame)
    h, w = frame.size
    assert result.labels.dtype == np.uint8 and result.labels.shape == (h, w)
    assert list(result.timings_ms) == ["scale", "preprocess", "infer", "crf", "upsample", "total"]
    assert result.timings_ms["total"] >= result.timings_ms["infer"] > 0
    probs = result.probabilities
    assert probs.shape == (6, h, w) and probs.dtype == np.float32
    np.testing.assert_allclose(probs.sum(0), 1.0, atol=1e-4)
    assert np.mean(probs.argmax(0) == result.labels) > 0.98
    overlay = result.overlay()
    assert overlay.shape == (h, w, 3) and overlay.dtype == np.uint8
    colours = result.colour_labels()
    np.testing.assert_array_equal(result.overlay(alpha=1.0), colours)
    points, cloud_colours = result.colored_cloud()
    assert points is frame.points and cloud_colours.shape == (h, w, 3)
    pcd = read_pcd(result.write_cloud(tmp_path / "c.pcd"))
    assert (pcd.height, pcd.width) == (h, w)
    np.testing.assert_array_equal(pcd.rgb(), colours)
    np.testing.assert_array_equal(pcd.fields["label"], result.labels)
    ply = result.write_cloud(tmp_path / "c.ply").read_bytes()
    valid = int(np.isfinite(frame.points).all(axis=2).sum())
    assert f"element vertex {valid}".encode() in ply[:300]
    assert len(ply) - ply.index(b"end_header\n") - 11 == valid * 16
    with pytest.raises(InputError, match="expected a .pcd or .ply path"):
        result.write_cloud(tmp_path / "c.xyz")
    summary = json.loads(json.dumps(result.to_dict()))
    assert sum(summary["class_pixels"].values()) == h * w


def test_objects_have_camera_frame_positions():
    camera_height = 1.5
    k = Intrinsics(200.0, 200.0, 159.5, 89.5, 320, 180)
    scene = render_box_scene(k, camera_height_m=camera_height, pitch_deg=15.0,
                             boxes=warehouse_boxes())
    labels = np.full(scene.labels.shape, 5, np.uint8)
    labels[scene.labels == 0] = 0
    box = scene.labels == 2  # the first box, called a person here
    labels[box] = 2
    found = find_objects(labels, scene.points, ("ground", "pallet", "person", "forklift", "marker",
                                                "void"), plane=scene.plane, min_pixels=5)
    people = [o for o in found if o.class_name == "person"]
    assert len(people) == 1
    person = people[0]
    pts = scene.points[box]
    assert person.pixels == int(box.sum())
    np.testing.assert_allclose(person.centroid_m, pts.mean(0), atol=1e-4)
    assert person.distance_m == pytest.approx(np.linalg.norm(pts, axis=1).min(), abs=1e-4)
    # Ground-frame values against a scene built in the ground frame:
    # test_objects_in_a_scene_built_in_the_ground_frame.
    assert person.ground_distance_m < person.distance_m  # horizontal ≤ straight-line
    assert 0.0 <= person.ground_centroid_m[2] <= 3.0 and person.ground_centroid_m[0] > 0
    assert json.loads(json.dumps(person.to_dict()))["class_name"] == "person"
    with pytest.raises(FrozenInstanceError):  # results are values: shared between threads, hashable
        person.distance_m = 0.0  # type: ignore[misc]
    assert len({person, person}) == 1
    assert find_objects(labels, scene.points, ("a", "b"), plane=scene.plane) == []
    # no "pallet" among the names (the first object class) and "person" at index 2: still found
    assert [o.class_name for o in find_objects(labels, scene.points, ("ground", "forklift", "person"),
                                               plane=scene.plane, min_pixels=5)] == ["person"]
    with pytest.raises(InputError, match="expected"):
        find_objects(labels, scene.points[:10], ("person",))
    with pytest.raises(InputError, match=r"^points: expected \(180, 320, 3\)"):  # wider, not shorter
        find_objects(labels, np.zeros((180, 320, 4), np.float32), ("person",))
    for bad in (labels.astype(np.uint16), labels.astype(np.float32), labels > 0, labels[..., None],
                labels[0]):
        with pytest.raises(InputError, match=r"^labels: expected uint8 \(H, W\)"):
            find_objects(bad, np.zeros(bad.shape + (3,), np.float32), ("person",))


def _pitched_camera(height_m: float, pitch_deg: float,
                    roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray, GroundPlane]:
    """A camera ``height_m`` over the floor, pitched down ``pitch_deg``, looking along the
    ground frame's x (forward; y left, z up), rolled ``roll_deg`` about its optical axis.
    Returns (R, c, plane): p_ground = R p_camera + c with camera axes x right, y down,
    z forward, and the floor plane in the camera frame."""
    t, r = np.radians(pitch_deg), np.radians(roll_deg)
    forward = np.array([np.cos(t), 0.0, -np.sin(t)])  # the optical axis, in ground coordinates
    right0 = np.array([0.0, -1.0, 0.0])
    down0 = np.cross(forward, right0)
    # the roll turns right and down within the image plane; the optical axis stays
    right, down = np.cos(r) * right0 + np.sin(r) * down0, np.cos(r) * down0 - np.sin(r) * right0
    rotation = np.stack([right, down, forward], axis=1)  # columns: camera axes in the ground frame
    up_in_camera = rotation.T @ np.array([0.0, 0.0, 1.0])
    plane = GroundPlane.from_coefficients([*up_in_camera, height_m])
    return rotation, np.array([0.0, 0.0, height_m]), plane


@pytest.mark.parametrize("roll_deg", [0.0, 15.0])
def test_objects_in_a_scene_built_in_the_ground_frame(roll_deg):
    """A person (a 0.4 x 1.8 m board facing the camera) exactly 2 m ahead and 0.5 m left of the
    camera's foot point, a pallet 3 m ahead and 1 m right, the floor elsewhere; camera 1.2 m
    up, pitched 20° down, level or rolled 15° (forward is still the optical axis on the floor,
    not image-up). Expected values are the construction's, not ground_frame's."""
    rotation, camera, plane = _pitched_camera(1.2, 20.0, roll_deg)
    h, w = 60, 80
    ground = np.zeros((h, w, 3))
    xs, ys = np.meshgrid(np.linspace(1.0, 4.0, w), np.linspace(1.5, -1.5, h))
    ground[..., 0], ground[..., 1] = xs, ys  # the floor, z = 0
    labels = np.zeros((h, w), np.uint8)
    # The person: rows 5..44 → z 1.8..0, columns 10..29 → y 0.7..0.3 (image left = world left).
    zs, ls = np.meshgrid(np.linspace(1.8, 0.0, 40), np.linspace(0.7, 0.3, 20), indexing="ij")
    ground[5:45, 10:30] = np.stack([np.full_like(zs, 2.0), ls, zs], axis=-1)
    labels[5:45, 10:30] = 2
    # The pallet: rows 30..39, columns 50..69, a 0.8 x 0.15 m face at x = 3, y −0.6..−1.4.
    zp, lp = np.meshgrid(np.linspace(0.15, 0.0, 10), np.linspace(-0.6, -1.4, 20), indexing="ij")
    ground[30:40, 50:70] = np.stack([np.full_like(zp, 3.0), lp, zp], axis=-1)
    labels[30:40, 50:70] = 1
    points = ((ground - camera) @ rotation).astype(np.float32)  # p_camera = Rᵀ (p_ground − c)
    points[20, 15] = np.nan  # a missing return inside the person is skipped
    names = ("ground", "pallet", "person", "forklift", "marker", "void")
    found = find_objects(labels, points, names, plane=plane, min_pixels=5)
    assert [o.class_name for o in found] == ["person", "pallet"]  # nearest first
    person, pallet = found
    assert person.pixels == 800 and person.valid_points == 799 and person.bbox_px == (10, 5, 20, 40)
    body = ground[5:45, 10:30].reshape(-1, 3)
    body = body[np.isfinite(points[5:45, 10:30].reshape(-1, 3)).all(axis=1)]
    np.testing.assert_allclose(person.ground_centroid_m, body.mean(axis=0), atol=1e-4)
    np.testing.assert_allclose(person.ground_centroid_m, (2.0, 0.5, 0.9), atol=2e-3)
    assert person.ground_distance_m == pytest.approx(np.hypot(2.0, 0.3), abs=1e-4)
    np.testing.assert_allclose(person.ground_nearest_point_m[:2], (2.0, 0.3), atol=1e-4)
    # 2nd-98th percentile range: each grid level holds over 2 % of the points, so the full size.
    np.testing.assert_allclose(person.ground_extent_m, (0.0, 0.4, 1.8), atol=1e-3)
    # Camera frame: the person is left (x < 0), below the lens (y > 0 near the feet), ahead.
    np.testing.assert_allclose(person.centroid_m, rotation.T @ (body.mean(axis=0) - camera), atol=1e-4)
    assert person.distance_m == pytest.approx(np.linalg.norm(body - camera, axis=1).min(), abs=1e-4)
    if roll_deg == 0.0:
        assert person.centroid_m[0] == pytest.approx(-0.5, abs=1e-3)
    np.testing.assert_allclose(pallet.ground_centroid_m, (3.0, -1.0, 0.075), atol=2e-3)
    assert pallet.ground_distance_m == pytest.approx(np.hypot(3.0, 0.6), abs=1e-4)
    if roll_deg == 0.0:
        assert pallet.centroid_m[0] == pytest.approx(1.0, abs=1e-3)
    without_plane = find_objects(labels, points, names, min_pixels=5)
    assert without_plane[0].ground_centroid_m is None and without_plane[0].ground_distance_m is None
    np.testing.assert_allclose(without_plane[0].centroid_m, person.centroid_m)
    assert [o.class_name for o in find_objects(labels, points, names, min_pixels=300)] == ["person"]


@pytest.mark.parametrize("pitch_rad,roll_rad", [(0.0, 0.0), (5e-7, -6e-7)])
def test_objects_under_a_camera_looking_straight_down(pitch_rad, roll_rad):
    """Camera 3 m over the floor, optical axis straight down, image-up = ground forward: a
    person 1 m ahead and 0.5 m left stands on points (−left, −forward, 3 − z) in the camera
    frame (x right, y down, z along the axis). Then the same camera tipped under a
    micro-radian in pitch (about left) and roll (about forward): still "straight down", so
    forward is image-up on the floor, which both tips leave on the ground x axis — the
    ground frame is exactly the construction's, to float64 rounding."""
    zs, ls = np.meshgrid(np.linspace(1.8, 0.0, 30), np.linspace(0.7, 0.3, 10), indexing="ij")
    ground = np.stack([np.ones_like(ls), ls, zs], axis=-1)
    down = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # columns: camera axes
    cp, sp, cr, sr = np.cos(pitch_rad), np.sin(pitch_rad), np.cos(roll_rad), np.sin(roll_rad)
    pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # about ground y (left)
    roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])  # about ground x (forward)
    rotation = pitch @ roll @ down  # p_ground = R p_camera + (0, 0, 3)
    camera = np.array([0.0, 0.0, 3.0])
    points = np.full((40, 30, 3), np.nan, np.float32)
    points[5:35, 10:20] = (ground - camera) @ rotation
    if pitch_rad == 0.0:
        np.testing.assert_array_equal(points[5:35, 10:20],
                                      np.stack([-ls, -np.ones_like(ls), 3.0 - zs], -1).astype(np.float32))
    labels = np.zeros((40, 30), np.uint8)
    labels[5:35, 10:20] = 2
    plane = GroundPlane.from_coefficients([*(rotation.T @ (0.0, 0.0, 1.0)), 3.0])
    names = ("ground", "pallet", "person", "forklift", "marker", "void")
    (person,) = find_objects(labels, points, names, plane=plane, min_pixels=5)
    np.testing.assert_allclose(person.ground_centroid_m, (1.0, 0.5, 0.9), atol=1e-4)
    assert person.ground_distance_m == pytest.approx(np.hypot(1.0, 0.3), abs=1e-4)
    # the float32 points taken back to the ground frame by the construction's rotation
    back = points[5:35, 10:20].reshape(-1, 3).astype(np.float64) @ rotation.T + camera
    np.testing.assert_allclose(person.ground_centroid_m, back.mean(axis=0), rtol=0, atol=1e-10)
    nearest = back[np.argmin(np.hypot(back[:, 0], back[:, 1]))]
    np.testing.assert_allclose(person.ground_nearest_point_m, nearest, rtol=0, atol=1e-10)
    # camera frame: 0.4 m wide (x), one forward distance (y), 1.8 m along the axis (z)
    np.testing.assert_allclose(person.extent_m, (0.4, 0.0, 1.8), atol=1e-5)


def test_objects_straight_down_threshold_is_strict():
    """A camera 3 m up, its optical axis tipped toward image-down just so far that its
    projection on the floor is exactly 1e-6 long (found here, on this machine's float64):
    not below the documented threshold, so forward is still the optical axis on the floor,
    i.e. image-down, and a person 1 m image-down, 0.5 m image-right is 1 m ahead, 0.5 m
    left (image-up, the fallback, would put it 1 m behind)."""
    def projection(b: float) -> float:
        up = np.asarray(GroundPlane.from_coefficients([0.0, b, -1.0, 3.0]).normal)
        return float(np.linalg.norm(np.array([0.0, 0.0, 1.0]) - up[2] * up))

    lo, hi = 0.5e-6, 2e-6  # bisect to the tilt where the projection reaches 1e-6
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if projection(mid) < 1e-6 else (lo, mid)
    hits = [b for b in hi + np.spacing(hi) * np.arange(-64, 65) if projection(b) == 1e-6]
    if not hits:
        pytest.skip("no float64 tilt gives a projection of exactly 1e-6 here")
    zs, ls = np.meshgrid(np.linspace(1.8, 0.0, 30), np.linspace(0.7, 0.3, 10), indexing="ij")
    points = np.full((40, 30, 3), np.nan, np.float32)
    points[5:35, 10:20] = np.stack([ls, np.ones_like(ls), 3.0 - zs], axis=-1)
    labels = np.zeros((40, 30), np.uint8)
    labels[5:35, 10:20] = 2
    plane = GroundPlane.from_coefficients([0.0, hits[0], -1.0, 3.0])
    names = ("ground", "pallet", "person", "forklift", "marker", "void")
    (person,) = find_objects(labels, points, names, plane=plane, min_pixels=5)
    np.testing.assert_allclose(person.ground_centroid_m, (1.0, 0.5, 0.9), atol=1e-4)


def test_objects_extent_is_the_2nd_to_98th_percentile_range_of_a_leaning_pole():
    """A leaning pole in the image's first column (its box starts at row 0 and column 0): 101
    points p_i = p_0 + i·d, so in any frame each coordinate is evenly spaced and its q-th
    percentile is p_0 + q·d (numpy's linear rule on 0..100): extents are 0.96 · |100 d|,
    the centroid is p_0 + 50 d. Camera 1.2 m up, pitched 20°, rolled 10°."""
    rotation, camera, plane = _pitched_camera(1.2, 20.0, 10.0)
    i = np.arange(101.0)[:, None]
    start, step = np.array([2.0, 0.5, 0.0]), np.array([0.002, -0.003, 0.018])
    ground = start + i * step  # ground frame: 0.2 m forward, 0.3 m right, 1.8 m up
    points = np.full((101, 6, 3), np.nan, np.float32)
    points[:, 0] = (ground - camera) @ rotation
    labels = np.full((101, 6), 5, np.uint8)
    labels[:, 0] = 2
    names = ("ground", "pallet", "person", "forklift", "marker", "void")
    (pole,) = find_objects(labels=labels, points=points, class_names=names, plane=plane)
    assert (pole.pixels, pole.valid_points, pole.bbox_px) == (101, 101, (0, 0, 1, 101))
    np.testing.assert_allclose(pole.ground_extent_m, 0.96 * np.abs(100 * step), atol=1e-5)
    np.testing.assert_allclose(pole.extent_m, 0.96 * np.abs(100 * step @ rotation), atol=1e-5)
    np.testing.assert_allclose(pole.ground_centroid_m, start + 50 * step, atol=1e-5)
    np.testing.assert_allclose(pole.centroid_m, (start + 50 * step - camera) @ rotation, atol=1e-5)
    in_camera = (ground - camera) @ rotation
    nearest = int(np.argmin(np.linalg.norm(in_camera, axis=1)))
    np.testing.assert_allclose(pole.nearest_point_m, in_camera[nearest], atol=1e-5)
    assert pole.distance_m == pytest.approx(np.linalg.norm(in_camera[nearest]), abs=1e-5)
    closest = int(np.argmin(np.hypot(ground[:, 0], ground[:, 1])))
    np.testing.assert_allclose(pole.ground_nearest_point_m, ground[closest], atol=1e-5)
    with pytest.raises(TypeError):  # the options are keyword-only
        find_objects(labels, points, names, plane)


def test_objects_keep_regions_of_exactly_min_pixels_and_min_points():
    """The defaults: regions of 50 pixels and 10 valid points are kept, 49 pixels or 9 points
    dropped; a dropped region does not end its class's search (the regions below it are
    still found); each region's statistics are its own pixels', not its box's."""
    points = np.full((60, 60, 3), np.nan, np.float32)
    labels = np.full((60, 60), 5, np.uint8)
    names = ("ground", "pallet", "person", "forklift", "marker", "void")

    def put(rows: slice, cols: slice, label: int, depth: float, valid: int | None = None) -> None:
        labels[rows, cols] = label
        block = points[rows, cols]
        y, x = np.mgrid[rows, cols]
        block[:] = np.stack([x * 0.01, y * 0.01, np.full(x.shape, depth)], -1)
        if valid is not None:  # only the first ``valid`` pixels in row-major order have a return
            block[np.arange(y.size).reshape(y.shape) >= valid] = np.nan

    put(slice(0, 7), slice(0, 7), 3, 1.0)  # forklift, 49 pixels: dropped
    put(slice(0, 5), slice(10, 20), 3, 1.5)  # forklift, 50 pixels: kept
    put(slice(0, 8), slice(30, 38), 2, 0.5, valid=9)  # person, 9 points: dropped
    put(slice(20, 28), slice(30, 38), 2, 0.8, valid=10)  # person, 10 points: kept
    # A pallet shaped like a C around a smaller pallet inside its box (another region).
    put(slice(40, 60), slice(0, 20), 1, 2.0)
    labels[43:57, 3:20], points[43:57, 3:20] = 5, np.nan
    put(slice(46, 54), slice(6, 16), 1, 1.2)  # the inner pallet, 80 pixels
    found = find_objects(labels, points, names)
    assert [(o.class_name, o.pixels, o.valid_points) for o in found] == [
        ("person", 64, 10), ("pallet", 80, 80), ("forklift", 50, 50),
        ("pallet", 400 - 14 * 17, 400 - 14 * 17)]
    c_shape, inner = found[3], found[1]
    assert c_shape.bbox_px == (0, 40, 20, 20) and inner.bbox_px == (6, 46, 10, 8)
    c_mask = np.ones((20, 20), bool)
    c_mask[3:17, 3:] = False
    ys, xs = np.nonzero(c_mask)
    np.testing.assert_allclose(c_shape.centroid_m, (xs.mean() * 0.01, (ys + 40).mean() * 0.01, 2.0),
                               atol=1e-6)
    assert c_shape.distance_m == pytest.approx(np.hypot(0.4, 2.0), abs=1e-6)  # its pixel (0, 40)


def _brightness_model(template: Path, path: Path) -> Path:
    """A hand-built graph with ``template``'s edgeseg metadata (CRF none): a 1x1 convolution
    scoring class 1 (pallet) by the pixel's mean brightness above the training mean and class
    5 (void) by the negative, so bright pixels are pallet and dark ones void by construction."""
    from onnx import TensorProto, helper, numpy_helper

    weight = np.zeros((6, 3, 1, 1), np.float32)
    weight[1, :, 0, 0], weight[5, :, 0, 0] = 1.0 / 3, -1.0 / 3
    bias = np.array([-1e3, 0, -1e3, -1e3, -1e3, 0], np.float32)
    graph = helper.make_graph(
        [helper.make_node("Conv", ["rgb", "w", "b"], ["conv"]),
         helper.make_node("ReduceSum", ["depth", "axes"], ["depth_sum"], keepdims=1),
         helper.make_node("Mul", ["depth_sum", "zero"], ["depth_zero"]),
         helper.make_node("Add", ["conv", "depth_zero"], ["scores"])], "brightness",
        [helper.make_tensor_value_info("rgb", TensorProto.FLOAT, [1, 3, "h", "w"]),
         helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, "h", "w"])],
        [helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 6, "h", "w"])],
        [numpy_helper.from_array(weight, "w"), numpy_helper.from_array(bias, "b"),
         numpy_helper.from_array(np.array([1], np.int64), "axes"),
         numpy_helper.from_array(np.array(0.0, np.float32), "zero")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for prop in onnx.load(str(template)).metadata_props:
        model.metadata_props.add(key=prop.key, value=prop.value)
    onnx.save(model, str(path))
    return path


def test_segmenter_upsamples_along_colour_edges_inside_model_cells(tiny_models, frames, tmp_path):
    """A 640x360 frame (twice the training camera) whose dark/bright edge lies at x = 301,
    inside the 2-pixel model cell 300..301: the brightness model labels each side by
    construction, guided upsampling puts the boundary at x = 301, nearest cannot."""
    path = _brightness_model(tiny_models["none"], tmp_path / "brightness.onnx")
    small = frames[0]
    rgb = np.full((360, 640, 3), 20, np.uint8)
    rgb[:, 301:] = 230
    big = Frame(points=np.repeat(np.repeat(small.points, 2, 0), 2, 1), rgb=rgb,
                intrinsics=small.intrinsics.scaled(640, 360), ground_plane=small.ground_plane)
    truth = np.where(np.arange(640) >= 301, 1, 5).astype(np.uint8)[None].repeat(360, 0)
    guided = Segmenter.from_onnx(path, RuntimeConfig(engine="onnxruntime"))(big)
    nearest = Segmenter.from_onnx(path, RuntimeConfig(engine="onnxruntime", upsample="nearest"))(big)
    assert guided.model_size == nearest.model_size == (180, 320)
    np.testing.assert_array_equal(guided.labels, truth)
    # Nearest copies each cell into a 2x2 block: one column of the split cell is wrong.
    np.testing.assert_array_equal(nearest.labels[:, ::2], nearest.labels[:, 1::2])
    assert np.unique(np.nonzero(nearest.labels != truth)[1]).tolist() in ([300], [301])


def test_guided_upsampling_follows_colour_edges_inside_cells():
    big = np.zeros((30, 30, 3), np.uint8)
    big[:, 13:] = 200  # a colour edge at x = 13, inside the cell spanning x = 12..14
    truth = (np.arange(30)[None, :].repeat(30, 0) >= 13).astype(np.uint8)
    small_rgb = big.reshape(10, 3, 10, 3, 3).mean(axis=(1, 3)).astype(np.uint8)
    small = (small_rgb[..., 0] > 100).astype(np.uint8)  # the edge cell goes to the bright side
    nearest = upsample_labels(small, (30, 30))
    guided = upsample_labels(small, (30, 30), rgb=big, rgb_small=small_rgb)
    assert np.mean(nearest == truth) < 1.0
    np.testing.assert_array_equal(guided, truth)
    # A boundary between the first and second column of cells, on the colour edge: the
    # border cells keep their own label (their 3x3 neighbourhood is clipped at the image edge).
    # Colours 20 apart (σ 13): the other side's cell still gets a vote, so a clipped-away
    # border cell would lose.
    border = np.full((30, 30, 3), 100, np.uint8)
    border[:, 3:] = 120
    border_small = border.reshape(10, 3, 10, 3, 3).mean(axis=(1, 3)).astype(np.uint8)
    border_labels = (border_small[..., 0] > 110).astype(np.uint8)
    np.testing.assert_array_equal(upsample_labels(border_labels, (30, 30), rgb=border,
                                                  rgb_small=border_small),
                                  (np.arange(30)[None, :].repeat(30, 0) >= 3).astype(np.uint8))
    flat = np.full((10, 10), 3, np.uint8)
    np.testing.assert_array_equal(upsample_labels(flat, (30, 30), rgb=big, rgb_small=small_rgb), 3)


def test_upsampling_refuses_bad_labels_and_images_of_other_sizes():
    """Labels must be uint8 (h, w); the two images must be exactly uint8 (H, W, 3) and
    (h, w, 3): each wrong in either direction or type, alone, is refused with both named. The same size
    returns the labels as they are (no copy, no vote)."""
    labels = np.zeros((4, 5), np.uint8)
    labels[:, 2:] = 1
    rgb, rgb_small = np.zeros((8, 10, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)
    for bad in (labels.astype(np.uint16), labels.astype(np.float32), labels[..., None], labels[0],
                [[0, 1]]):
        with pytest.raises(InputError, match=r"^labels: expected uint8 \(h, w\), got"):
            upsample_labels(bad, (8, 10))
    message = r"^rgb: expected uint8 \(8, 10, 3\) and \(4, 5, 3\) images, got"
    for big in ((9, 10, 3), (7, 10, 3), (8, 11, 3), (8, 9, 3), (8, 10, 4), (8, 10)):
        with pytest.raises(InputError, match=message):
            upsample_labels(labels, (8, 10), rgb=np.zeros(big, np.uint8), rgb_small=rgb_small)
    for small in ((5, 5, 3), (3, 5, 3), (4, 6, 3), (4, 4, 3), (4, 5, 1), (4, 5)):
        with pytest.raises(InputError, match=message):
            upsample_labels(labels, (8, 10), rgb=rgb, rgb_small=np.zeros(small, np.uint8))
    # colour in another type (float images in 8-bit units included) is refused, not misread
    for dtype in (np.float32, np.uint16, np.int32):
        got = rf" array of shape \(8, 10, 3\) and dtype {np.dtype(dtype).name}"
        with pytest.raises(InputError, match=message + got):
            upsample_labels(labels, (8, 10), rgb=rgb.astype(dtype), rgb_small=rgb_small)
        with pytest.raises(InputError, match=message):
            upsample_labels(labels, (8, 10), rgb=rgb, rgb_small=rgb_small.astype(dtype))
    assert upsample_labels(labels, (4, 5), rgb=rgb, rgb_small=rgb_small) is labels
    # one colour everywhere: space alone votes, and here that gives nearest
    np.testing.assert_array_equal(upsample_labels(labels, (8, 10), rgb=rgb, rgb_small=rgb_small),
                                  np.repeat(np.repeat(labels, 2, 0), 2, 1))


def _plane_frames(count: int, *, one_mount: bool) -> list[Frame]:
    """Frames of one camera mount (same cloud, other colours) or of different mounts (other
    floor planes); every odd frame carries a known plane (another one than the cloud's)."""
    k = Intrinsics(180.0, 180.0, 79.5, 44.5, 160, 90)
    frames = []
    rng = np.random.default_rng(5)
    for i in range(count):
        mount = 0 if one_mount else i
        scene = render_box_scene(k, camera_height_m=1.0 + 0.1 * mount, pitch_deg=8.0 + 2.0 * mount,
                                 boxes=warehouse_boxes(), depth_noise_m=0.005, seed=mount)
        rgb = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
        rgb[scene.labels == 0] = (120, 110, 100)
        known = GroundPlane.from_coefficients([*scene.plane.normal, scene.plane.offset_m + 0.3])
        frames.append(Frame(points=scene.points, rgb=rgb, intrinsics=k, name=f"f{i}",
                            ground_plane=known if i % 2 else None))
    return frames


def _run_in_threads(seg: Segmenter, frames: list[Frame], expected: list) -> dict[int, object]:
    results: dict[int, object] = {}
    errors: list[BaseException] = []
    start = threading.Barrier(4)

    def work(offset: int) -> None:
        try:
            start.wait()  # all four threads meet the empty plane cache at once
            for _ in range(3):
                for i in range(offset, len(frames), 4):
                    results[i] = seg(frames[i])
                    np.testing.assert_array_equal(results[i].labels, expected[i].labels)
        except BaseException as err:  # collected and re-raised in the main thread
            errors.append(err)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[0]
    return results


@pytest.mark.parametrize("policy", ["static", "every_frame"])
def test_one_segmenter_from_four_threads_equals_sequential_calls(tiny_models, policy):
    """Static plane (thesis § 4.1): fitted once, on whichever frame comes first, and shared;
    re-estimation every frame: each frame gets the plane of its own cloud."""
    frames = _plane_frames(8, one_mount=policy == "static")
    config = RuntimeConfig(engine="onnxruntime", threads=1, scale_to_model=False)

    def segmenter() -> Segmenter:
        seg = Segmenter.from_onnx(tiny_models["stage"], config)
        ground = replace(seg.profile.ground, min_inliers=50,
                         reestimate_every_frames=0 if policy == "static" else 1)
        seg.preprocessor = FramePreprocessor(ground, seg.profile.encoding)
        return seg

    reference = segmenter()
    expected = [reference(f) for f in frames]
    shared = segmenter()
    results = _run_in_threads(shared, frames, expected)
    for i, frame in enumerate(frames):
        assert results[i].plane == expected[i].plane
        if frame.ground_plane is not None:
            assert results[i].plane == frame.ground_plane
    if policy == "static":
        assert shared.preprocessor.fit_count == 1  # not once per racing thread
    else:
        assert shared.preprocessor.fit_count == 3 * 4


def test_bad_frames_are_input_errors(tiny_models, frames):
    seg = Segmenter.from_onnx(tiny_models["stage"])
    frame = frames[0]
    with pytest.raises(InputError, match="expected a Frame"):
        seg(frame.points)
    with pytest.raises(InputError, match="expected a frame with an RGB image"):
        seg(replace(frame, rgb=None))
    with pytest.raises(InputError, match="expected RGB of the cloud's size"):
        seg.segment_arrays(frame.points, frame.rgb[:-1])
    with pytest.raises(InputError, match="dtype float32"):
        seg.segment_arrays(frame.points.astype(np.float64), frame.rgb)
    with pytest.raises(InputError, match="uint8"):
        seg.segment_arrays(frame.points, frame.rgb.astype(np.float32))
    with pytest.raises(InputError, match="at least 32 px"):
        seg(Frame(points=frame.points[:20, :20].copy(), rgb=frame.rgb[:20, :20].copy(),
                  intrinsics=Intrinsics(180.2, 180.2, 9.5, 9.5, 20, 20),
                  ground_plane=frame.ground_plane))
    with pytest.raises(InputError, match="focal length within"):
        seg(replace(frame, intrinsics=Intrinsics(1.0, 1.0, 159.5, 89.5, 320, 180)))
    nan = replace(frame, points=np.full_like(frame.points, np.nan), ground_plane=None)
    with pytest.raises(InputError):
        Segmenter.from_onnx(tiny_models["stage"])(nan)  # no plane can be fitted on no points
    # NaN depth is normal input: here the upper half of the cloud has no return.
    holes = frame.points.copy()
    holes[: holes.shape[0] // 2] = np.nan
    assert seg(replace(frame, points=holes)).labels.shape == frame.size


def test_runtime_config_checks_its_values():
    for bad in (dict(engine="tensorrt"), dict(threads=0), dict(crf_iterations=-1),
                dict(upsample="cubic"), dict(precision="fp8"), dict(intrinsics=(1, 2, 3)),
                dict(zoom=0.0), dict(plane_policy="per_hour"), dict(spin_wait="no"),
                dict(spin_wait=None), dict(engine="onnxruntime", precision="bf16")):
        with pytest.raises(ConfigError, match="expected"):
            RuntimeConfig(**bad)
    with pytest.raises(InputError, match="expected a RuntimeConfig"):
        Segmenter.from_onnx(DATA, {"engine": "onnxruntime"})


def test_bad_model_files_are_model_errors(tiny_models, tmp_path):
    src = tiny_models["stage"]

    def edited(name: str, edit) -> Path:
        return _rewrite_metadata(src, tmp_path / f"{name}.onnx", edit)

    def payload_edit(change):
        def edit(text: str) -> str:
            payload = json.loads(text)
            change(payload)
            return json.dumps(payload)
        return edit

    cases = {
        "bad_json": (lambda text: text[:-5], "expected JSON"),
        "not_object": (lambda text: "[1, 2]", "expected a JSON object"),
        "version": (payload_edit(lambda p: p.update(metadata_version=99)), "metadata version"),
        "missing_key": (payload_edit(lambda p: p.pop("profile")), "expected key 'profile'"),
        "wrong_type": (payload_edit(lambda p: p.update(class_names="ground")),
                       "'class_names' of type list"),
        "classes": (payload_edit(lambda p: p.update(class_names=["a", "b"])),
                    "expected class_names equal"),
        "crf_shape": (payload_edit(lambda p: p["crf"].update(compatibility=[[1.0]])),
                      r"crf.compatibility as finite numbers of shape \(6, 6\)"),
        "placement": (payload_edit(lambda p: p["crf"].update(placement="gpu")),
                      "crf.placement"),
        "camera": (payload_edit(lambda p: p["train_camera"].pop("fx")), "expected key 'fx'"),
        "profile": (payload_edit(lambda p: p["profile"]["crf"].update(downsample=0)),
                    "metadata profile"),
    }
    for name, (edit, message) in cases.items():
        with pytest.raises(ModelError, match=message):
            Segmenter.from_onnx(edited(name, edit))
    # A graph whose score channels disagree with the class list (5 names, 6 channels).
    def five_classes(p):
        names = ["ground", "pallet", "person", "forklift", "void"]
        p["class_names"] = names
        p["profile"]["classes"]["names"] = names
        p["profile"]["balance"]["keep_fractions"] = [1.0] * 5
        p["crf"]["placement"] = "none"
    with pytest.raises(ModelError, match="expected 5 score channels"):
        Segmenter.from_onnx(edited("five", payload_edit(five_classes)))
    plain = onnx.load(str(src))
    del plain.metadata_props[:]
    onnx.save(plain, str(tmp_path / "plain.onnx"))
    with pytest.raises(ModelError, match="expected edgeseg pipeline metadata"):
        Segmenter.from_onnx(tmp_path / "plain.onnx")
    with pytest.raises(InputError, match="missing path"):
        Segmenter.from_onnx(tmp_path / "absent.onnx")
    # Version-1 files (before the CRF stage) still parse: CRF in the graph.
    profile = json.loads(onnx.load(str(src)).metadata_props[0].value)["profile"]
    v1 = {"metadata_version": 1, "edgeseg_version": "0.1.0",
          "class_names": profile["classes"]["names"], "profile": profile}
    assert parse_metadata_payload(json.dumps(v1)).crf.placement == "graph"


@pytest.mark.skipif(not openvino_available(), reason="the [openvino] extra is not installed")
def test_openvino_engine_matches_onnx_runtime(tiny_models, frames):
    ort_seg = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(engine="onnxruntime"))
    ov_seg = Segmenter.from_onnx(tiny_models["stage"],
                                 RuntimeConfig(engine="openvino", precision="fp32"))
    assert ov_seg.engine.name == "openvino"
    rgb = np.random.default_rng(0).normal(0, 50, (3, 48, 64)).astype(np.float32)
    depth = np.random.default_rng(1).normal(0, 50, (1, 48, 64)).astype(np.float32)
    a, b = ort_seg.run_network(rgb, depth), ov_seg.run_network(rgb, depth)
    assert np.abs(a - b).max() < 1e-2 * max(1.0, np.abs(a).max())
    for frame in frames[:2]:
        assert np.mean(ort_seg(frame).labels == ov_seg(frame).labels) > 0.99


@pytest.mark.skipif(not openvino_available(), reason="the [openvino] extra is not installed")
def test_openvino_auto_precision_runs_the_bundled_in_graph_crf_model(frames):
    """auto precision on the bundled model with the CRF inside the graph: fp32 (bf16 gave NaN
    scores there), the same labels as ONNX Runtime; the CRF-stage model may use bf16."""
    from edgeseg.pretrained import default_model_path

    graph = default_model_path("onnx")
    ov_seg = Segmenter.from_onnx(graph, RuntimeConfig(engine="openvino", threads=1))
    ort_seg = Segmenter.from_onnx(graph, RuntimeConfig(engine="onnxruntime", threads=1))
    assert ov_seg.engine.precision == "fp32"
    assert np.mean(ov_seg(frames[0]).labels == ort_seg(frames[0]).labels) > 0.99
    stage = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(engine="openvino"))
    assert stage.engine.precision in ("bf16", "fp32")


def test_fuzzed_frames_give_labels_or_project_errors(tiny_models):
    """A few hundred small random frames: every outcome is labels or an EdgesegError."""
    # ONNX Runtime: OpenVINO compiles once per input shape (300 shapes here, ~35 s).
    seg = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(engine="onnxruntime", threads=1))
    rng = np.random.default_rng(1234)
    outcomes = {"labels": 0, "error": 0}
    for _i in range(300):
        h, w = int(rng.integers(1, 72)), int(rng.integers(1, 96))
        k = Intrinsics(float(rng.uniform(20, 400)), float(rng.uniform(20, 400)), w / 2, h / 2, w, h)
        depth = rng.uniform(-1.0, 8.0, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < rng.uniform(0, 1)] = np.nan
        points = depth_to_points(depth, k) if rng.random() < 0.8 else rng.normal(
            0, 3, (h, w, 3)).astype(np.float32)
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        plane = GroundPlane.from_coefficients(rng.normal(0, 1, 4)) if rng.random() < 0.5 else None
        try:
            frame = Frame(points=points, rgb=rgb, ground_plane=plane,
                          intrinsics=k if rng.random() < 0.7 else None)
            result = seg(frame)
        except EdgesegError:
            outcomes["error"] += 1
            continue
        assert result.labels.shape == (h, w) and result.labels.max() < 6
        outcomes["labels"] += 1
    assert outcomes["labels"] > 20 and outcomes["error"] > 20, outcomes


def test_non_finite_scores_are_a_model_error(tiny_models: dict, tmp_path: Path) -> None:
    """A graph whose scores come out NaN (here: its classifier bias set to NaN) is refused
    instead of labelling every pixel class 0."""
    damaged = onnx.load(str(tiny_models["none"]))
    bias = next(t for t in damaged.graph.initializer if t.name.endswith("score_fr.bias"))
    values = onnx.numpy_helper.to_array(bias).copy()
    values[:] = np.nan
    bias.CopyFrom(onnx.numpy_helper.from_array(values, bias.name))
    path = tmp_path / "nan.onnx"
    onnx.save(damaged, str(path))
    segmenter = Segmenter.from_onnx(path)
    frame = DatasetReader(DATA, split="test")[0]
    with pytest.raises(ModelError, match="expected finite scores"):
        segmenter(frame)
