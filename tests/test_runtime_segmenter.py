"""The edge runtime: stages, CRF as a stage vs in the graph, scale stage, result object, objects,
clouds, thread safety, engines, and that bad input gives project errors ("expected …, got …")."""

from __future__ import annotations

import json
import threading
from dataclasses import replace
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
from edgeseg.runtime.objects import ground_frame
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
    none = Segmenter.from_onnx(tiny_models["none"])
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


def test_objects_have_camera_and_ground_frame_positions():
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
    # Ground frame: the nearest point's height over the floor is its plane height.
    rotation, origin = ground_frame(scene.plane)
    g = (pts.astype(np.float64) - origin) @ rotation.T
    np.testing.assert_allclose(g[:, 2], scene.plane.height_of(pts), atol=1e-4)
    assert person.ground_distance_m == pytest.approx(np.hypot(g[:, 0], g[:, 1]).min(), abs=1e-4)
    assert person.ground_distance_m < person.distance_m  # horizontal ≤ straight-line
    assert 0.0 <= person.ground_centroid_m[2] <= 3.0 and person.ground_centroid_m[0] > 0
    assert json.loads(json.dumps(person.to_dict()))["class_name"] == "person"
    assert find_objects(labels, scene.points, ("a", "b"), plane=scene.plane) == []
    with pytest.raises(InputError, match="expected"):
        find_objects(labels, scene.points[:10], ("person",))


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
    flat = np.full((10, 10), 3, np.uint8)
    np.testing.assert_array_equal(upsample_labels(flat, (30, 30), rgb=big, rgb_small=small_rgb), 3)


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
                dict(zoom=0.0), dict(plane_policy="per_hour")):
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


def test_fuzzed_frames_give_labels_or_project_errors(tiny_models):
    """A few hundred small random frames: every outcome is labels or an EdgesegError."""
    seg = Segmenter.from_onnx(tiny_models["stage"], RuntimeConfig(threads=1))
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
