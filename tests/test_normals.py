import cv2
import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.preprocess import estimate_normals, normals_to_angle
from edgeseg.preprocess.normals import surface_angle_deg
from edgeseg.scenes.cloud import Box, render_box_scene

from .conftest import KINECT_960


@pytest.mark.parametrize("step_px", [1, 2])
def test_planar_surfaces_get_exact_normals(step_px):
    scene = render_box_scene(KINECT_960, camera_height_m=1.4, pitch_deg=12.0,
                             boxes=(Box((-1.0, 3.0, 0.0), (0.0, 4.0, 1.0)),), seed=0)
    normals = estimate_normals(scene.points, 9, 0.05, step_px)
    assert normals.shape == scene.points.shape and normals.dtype == np.float32
    interior = cv2.erode((scene.labels == 0).astype(np.uint8), np.ones((21, 21), np.uint8),
                         borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    floor = normals[interior]
    assert np.isfinite(floor).all()
    np.testing.assert_allclose(np.linalg.norm(floor, axis=1), 1.0, atol=1e-4)
    error = np.degrees(np.arccos(np.clip(floor @ np.array(scene.plane.normal, np.float32), -1, 1)))
    assert error.max() < 0.1
    # Every normal faces the camera (n · p < 0), as Open3D's orient_normals_towards_camera_location.
    facing = np.einsum("hwc,hwc->hw", normals, scene.points)
    assert (facing[np.isfinite(facing)] < 0).all()


def test_depth_edges_and_holes_get_no_normal():
    scene = render_box_scene(KINECT_960, camera_height_m=1.4, pitch_deg=12.0,
                             boxes=(Box((-1.0, 3.0, 0.0), (0.0, 4.0, 1.0)),), hole_fraction=0.05,
                             seed=1)
    normals = estimate_normals(scene.points, 9, 0.05)
    assert np.isnan(normals[np.isnan(scene.points[..., 2])]).all()
    # The box's silhouette against the far floor/wall is a depth jump: no normal across it.
    box = (scene.labels == 2).astype(np.uint8)
    rim = (cv2.dilate(box, np.ones((5, 5), np.uint8)) - cv2.erode(box, np.ones((5, 5), np.uint8))) > 0
    assert np.isnan(normals[rim, 0]).mean() > 0.5


@pytest.mark.parametrize("step_px", [1, 2])
def test_angle_channel_equals_arccos_of_normals(step_px):
    scene = render_box_scene(KINECT_960, camera_height_m=1.4, pitch_deg=12.0,
                             boxes=(Box((-1.0, 3.0, 0.0), (0.0, 4.0, 1.0)),), depth_noise_m=0.002,
                             seed=2)
    up = np.array(scene.plane.normal)
    angle = surface_angle_deg(scene.points, up, 9, 0.05, step_px)
    reference = normals_to_angle(estimate_normals(scene.points, 9, 0.05, step_px), up)
    both = np.isfinite(angle) & np.isfinite(reference)
    assert both.mean() > 0.9
    tolerance = 1e-2 if step_px == 1 else 2.0  # step 2 upsamples angles vs. unit vectors
    assert np.percentile(np.abs(angle[both] - reference[both]), 99) < tolerance
    assert np.median(angle[(scene.labels == 0) & both]) < 1.5  # floor: horizontal
    assert abs(np.median(angle[(scene.labels == 1) & both]) - 90) < 1.5  # wall: vertical


def test_normals_agree_with_open3d_on_smooth_real_surfaces(mosd):
    o3d = pytest.importorskip("open3d")
    encoding = load_profile("mosd").encoding
    for cloud in mosd.values():
        points, labels = cloud.points(), cloud.fields["label"]
        ours = estimate_normals(points, encoding.normal_window_px,
                                encoding.normal_max_depth_change, encoding.normal_step_px)
        valid = np.isfinite(points[..., 2])
        pcd = o3d.geometry.PointCloud()
        pcd.points = o3d.utility.Vector3dVector(points[valid].astype(np.float64))
        # A neighbourhood comparable to our 9 px box at ~0.9 m (≈ 3 cm across).
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.04, max_nn=100))
        pcd.orient_normals_towards_camera_location(np.zeros(3))
        theirs = np.full(points.shape, np.nan, np.float32)
        theirs[valid] = np.asarray(pcd.normals)
        # Smooth regions: the table and each object's parts, 7 px away from any label edge.
        for lo, hi in ((1, 9), (20, 29), (30, 39)):
            region = ((labels >= lo) & (labels <= hi)).astype(np.uint8)
            smooth = cv2.erode(region, np.ones((15, 15), np.uint8)) > 0
            cos = np.einsum("nc,nc->n", ours[smooth], theirs[smooth])
            cos = cos[np.isfinite(cos)]
            assert cos.size > 0.95 * smooth.sum()
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))).mean() < 5.0
