import dataclasses

import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.config.schema import GroundConfig
from edgeseg.errors import InputError, PlaneNotFoundError
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess import GroundPlaneTracker, fit_ground_plane, points_to_height
from edgeseg.scenes.cloud import Box, render_box_scene, warehouse_boxes

from .conftest import KINECT_960, angle_deg

THESIS = load_profile("thesis")


@pytest.mark.parametrize("height_m, pitch_deg, seed", [(1.5, 15.0, 0), (0.6, 5.0, 1),
                                                        (2.4, 30.0, 2), (1.1, -3.0, 3)])
def test_fit_is_within_half_a_degree_and_5_mm(height_m, pitch_deg, seed):
    # Kinect v2-like noise: σ = 1.5 mm at 1 m, growing with z² (7.5 cm at 7 m).
    scene = render_box_scene(KINECT_960, camera_height_m=height_m, pitch_deg=pitch_deg,
                             boxes=warehouse_boxes(), depth_noise_m=0.0015, hole_fraction=0.15,
                             seed=seed)
    fit = fit_ground_plane(scene.points, THESIS.ground)
    assert angle_deg(np.array(fit.plane.normal), np.array(scene.plane.normal)) < 0.5
    assert abs(fit.plane.offset_m - height_m) < 0.005


def test_finds_the_floor_not_the_larger_back_wall():
    # A wall 3 m ahead fills most of the view; the floor is a strip at the bottom.
    scene = render_box_scene(KINECT_960, camera_height_m=1.2, pitch_deg=5.0, wall_distance_m=3.0,
                             depth_noise_m=0.0015, seed=4)
    wall = (scene.labels == 1).sum()
    floor = (scene.labels == 0).sum()
    assert wall > 2 * floor
    fit = fit_ground_plane(scene.points, THESIS.ground)
    assert angle_deg(np.array(fit.plane.normal), np.array(scene.plane.normal)) < 0.5
    assert abs(fit.plane.offset_m - 1.2) < 0.005
    assert fit.inlier_mask[scene.labels == 0].mean() > 0.95
    assert fit.inlier_mask[scene.labels == 1].mean() < 0.05
    # Without the mount prior (every camera-facing plane admissible) RANSAC takes the wall.
    anything = dataclasses.replace(THESIS.ground, expected_normal=(0.0, 0.0, -1.0),
                                   max_tilt_deg=90.0, camera_height_range_m=(0.0, 100.0))
    assert fit_ground_plane(scene.points, anything).plane.tilt_deg((0, -1, 0)) > 80


def test_mount_prior_rejects_a_floor_at_the_wrong_height():
    scene = render_box_scene(KINECT_960, camera_height_m=1.5, pitch_deg=15.0, seed=5)
    with pytest.raises(PlaneNotFoundError, match="mount prior"):
        fit_ground_plane(scene.points, dataclasses.replace(THESIS.ground,
                                                          camera_height_range_m=(2.0, 3.0)))


def test_no_plane_with_enough_support():
    rng = np.random.default_rng(0)
    points = rng.uniform(-2, 2, (120, 160, 3)).astype(np.float32)
    points[..., 2] += 4.0
    with pytest.raises(PlaneNotFoundError, match="expected"):
        fit_ground_plane(points, THESIS.ground)


def test_all_nan_and_bad_shapes_are_input_errors():
    with pytest.raises(InputError, match="got only NaN"):
        fit_ground_plane(np.full((40, 50, 3), np.nan, np.float32), THESIS.ground)
    with pytest.raises(InputError, match=r"expected an organized cloud of shape \(H, W, 3\)"):
        fit_ground_plane(np.zeros((40, 50), np.float32), THESIS.ground)
    with pytest.raises(InputError, match="expected dtype float32"):
        fit_ground_plane(np.zeros((40, 50, 3)), THESIS.ground)


def test_region_restricts_the_search():
    # Boxes whose tops are planes parallel to the floor; the region excludes the floor.
    scene = render_box_scene(KINECT_960, camera_height_m=1.5, pitch_deg=20.0,
                             boxes=(Box((-3, 1.5, 0), (3, 12, 0.5)),), wall_distance_m=None, seed=6)
    top = fit_ground_plane(scene.points, dataclasses.replace(THESIS.ground, min_inliers=100),
                           region=(0.0, 0.0, 1.0, 0.5))
    assert top.plane.offset_m == pytest.approx(1.0, abs=0.005)  # 1.5 m camera - 0.5 m box top


def test_fit_is_seeded():
    scene = render_box_scene(KINECT_960, boxes=warehouse_boxes(), depth_noise_m=0.004, seed=7)
    a = fit_ground_plane(scene.points, THESIS.ground).plane
    b = fit_ground_plane(scene.points, THESIS.ground).plane
    assert a == b


def test_real_mosd_table_is_found(mosd):
    profile = load_profile("mosd")
    for cloud in mosd.values():
        points, labels = cloud.points(), cloud.fields["label"]
        fit = fit_ground_plane(points, profile.ground)
        table = (labels >= 1) & (labels <= 9)
        iou = (fit.inlier_mask & table).sum() / (fit.inlier_mask | table).sum()
        assert iou >= 0.9
        height = points_to_height(points, fit.plane)
        assert np.median(height[labels >= 20]) > 0.02
        assert abs(np.median(height[table])) < 0.003


def test_plane_agrees_with_open3d_segment_plane(mosd):
    o3d = pytest.importorskip("open3d")
    profile = load_profile("mosd")
    for cloud in mosd.values():
        points = cloud.points()
        ours = fit_ground_plane(points, profile.ground).plane
        pcd = o3d.geometry.PointCloud()
        pcd.points = o3d.utility.Vector3dVector(points[np.isfinite(points[..., 2])].astype(float))
        o3d.utility.random.seed(0)
        model, _ = pcd.segment_plane(distance_threshold=profile.ground.ransac_threshold_m,
                                     ransac_n=3, num_iterations=1000)
        theirs = GroundPlane.from_coefficients(model)
        assert angle_deg(np.array(ours.normal), np.array(theirs.normal)) < 1.0
        assert abs(ours.offset_m - theirs.offset_m) < 0.005


def test_tracker_keeps_a_static_plane_and_reestimates_on_request():
    a = render_box_scene(KINECT_960, camera_height_m=1.5, pitch_deg=15.0, seed=8)
    b = render_box_scene(KINECT_960, camera_height_m=1.0, pitch_deg=10.0, seed=9)
    static = GroundPlaneTracker(THESIS.ground)
    first, fitted = static.update(a.points)
    assert fitted and static.fit_count == 1
    again, fitted = static.update(b.points)
    assert not fitted and again == first  # thesis: estimated once per sequence
    every2 = GroundPlaneTracker(dataclasses.replace(THESIS.ground, reestimate_every_frames=2))
    flags = [every2.update(a.points)[1] for _ in range(5)]
    assert flags == [True, False, True, False, True]
    bumped = GroundPlaneTracker(dataclasses.replace(THESIS.ground,
                                                    reestimate_below_inlier_fraction=0.3))
    bumped.update(a.points)
    plane, fitted = bumped.update(b.points)  # the camera moved: the old plane explains little
    assert fitted and plane.offset_m == pytest.approx(1.0, abs=0.005)
    fixed = GroundPlaneTracker(GroundConfig(), plane=a.plane)
    assert fixed.update(b.points) == (a.plane, False)
