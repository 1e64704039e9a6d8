import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.geometry.camera import (
    Intrinsics,
    check_points,
    depth_to_points,
    fit_intrinsics,
    points_to_depth,
)


def test_depth_points_round_trip(small_intrinsics):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 6.0, (120, 160)).astype(np.float32)
    depth[10:20, 30:40] = 0  # no return
    depth[50, 50] = np.nan
    points = depth_to_points(depth, small_intrinsics)
    assert points.dtype == np.float32 and points.shape == (120, 160, 3)
    assert np.isnan(points[10:20, 30:40]).all() and np.isnan(points[50, 50]).all()
    back = points_to_depth(points)
    valid = depth > 0
    np.testing.assert_array_equal(back[valid], depth[valid])
    assert (back[~valid] == 0).all()
    # pixel (u, v) sees x = (u - cx) z / fx
    u, v = 120, 90
    np.testing.assert_allclose(points[v, u, 0], (u - 79.5) * depth[v, u] / 140.0, rtol=1e-6)
    np.testing.assert_allclose(points[v, u, 1], (v - 59.5) * depth[v, u] / 140.0, rtol=1e-6)


def test_fit_intrinsics_recovers_the_camera(small_intrinsics, mosd):
    depth = np.full((120, 160), 2.0, np.float32)
    fitted = fit_intrinsics(depth_to_points(depth + np.arange(160) * 0.01, small_intrinsics))
    assert fitted.fx == pytest.approx(140.0, rel=1e-4) and fitted.cy == pytest.approx(59.5, abs=1e-3)
    # The mOSD README states fx = fy = 525, cx = 319.5, cy = 239.5 (an exact fit).
    real = fit_intrinsics(mosd["test0"].points())
    assert (real.fx, real.fy) == (pytest.approx(525.0, abs=0.01), pytest.approx(525.0, abs=0.01))
    assert (real.cx, real.cy) == (pytest.approx(319.5, abs=0.01), pytest.approx(239.5, abs=0.01))


def test_intrinsics_matrix_and_scaling():
    k = Intrinsics(1081.37, 1081.37, 959.5, 539.5, 1920, 1080)
    assert Intrinsics.from_matrix(k.matrix, 1920, 1080) == k
    half = k.scaled(960, 540)
    assert half.fx == pytest.approx(540.685) and half.cx == pytest.approx(479.5)
    assert half.to_dict() == {"fx": half.fx, "fy": half.fy, "cx": half.cx, "cy": half.cy,
                              "width": 960, "height": 540}


@pytest.mark.parametrize("matrix", [np.eye(4), np.ones((3, 2)), [[1, 2, 3]]])
def test_intrinsics_must_be_3x3(matrix):
    with pytest.raises(InputError, match="expected a 3x3 intrinsics matrix"):
        Intrinsics.from_matrix(np.asarray(matrix), 10, 10)


def test_bad_depth_inputs(small_intrinsics):
    with pytest.raises(InputError, match="expected 120x160 pixels"):
        depth_to_points(np.ones((100, 160), np.float32), small_intrinsics)
    with pytest.raises(InputError, match=r"expected a 2-D depth image"):
        depth_to_points(np.ones((120, 160, 1), np.float32), small_intrinsics)
    with pytest.raises(InputError, match="expected dtype float32"):
        check_points(np.ones((4, 4, 3), np.float64))
    with pytest.raises(InputError, match=r"expected an organized cloud of shape \(H, W, 3\)"):
        check_points(np.ones((16, 3), np.float32))
