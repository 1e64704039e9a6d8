import dataclasses
import multiprocessing

import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.preprocess import (
    FramePreprocessor,
    encode_depth,
    inpaint_holes,
    points_to_disparity,
    prepare_network_input,
    scale_to_uint8,
)
from edgeseg.preprocess.row_bands import run_in_row_bands
from edgeseg.scenes.cloud import Box, render_box_scene

from .conftest import KINECT_960

THESIS = load_profile("thesis")
HHA = dataclasses.replace(THESIS.encoding, channels="hha")
BOX = Box((-0.5, 3.0, 0.0), (0.5, 3.8, 1.2))


@pytest.fixture(scope="module")
def scene():
    return render_box_scene(KINECT_960, camera_height_m=1.5, pitch_deg=15.0, boxes=(BOX,),
                            hole_fraction=0.1, seed=0)


def test_height_is_metres_over_the_plane(scene):
    height = scene.plane.height_of(scene.points)
    valid = np.isfinite(height)
    assert np.abs(height[(scene.labels == 0) & valid]).max() < 1e-4
    box = height[(scene.labels == 2) & valid]
    assert box.max() == pytest.approx(1.2, abs=1e-3) and box.min() > -1e-3
    assert np.isnan(height[~np.isfinite(scene.points[..., 2])]).all()


def test_disparity_is_bf_over_z(scene):
    disparity = points_to_disparity(scene.points, 120.0)
    valid = np.isfinite(scene.points[..., 2])
    np.testing.assert_allclose(disparity[valid], 120.0 / scene.points[..., 2][valid], rtol=1e-6)


def test_scale_to_uint8_is_linear_clipped_and_black_for_missing():
    values = np.array([[-1.0, 0.0, 2.5, 5.0, 7.0, np.nan]], np.float32)
    assert scale_to_uint8(values, (0.0, 5.0)).tolist() == [[0, 0, 128, 255, 255, 0]]
    disparity = np.array([[9.0, 34.5, 60.0]], np.float32)
    assert scale_to_uint8(disparity, (9.0, 60.0)).tolist() == [[0, 128, 255]]


def test_h_only_encoding(scene):
    encoded = encode_depth(scene.points, scene.plane, THESIS.encoding)
    assert encoded.values.shape == (540, 960, 1) and encoded.values.dtype == np.float32
    assert encoded.image_u8.shape == (540, 960, 1) and encoded.image_u8.dtype == np.uint8
    assert not np.isnan(encoded.values).any()
    measured = encoded.valid[..., 0]
    raw = scene.plane.height_of(scene.points)
    assert np.array_equal(encoded.values[..., 0][measured], raw[measured])  # untouched
    top = (scene.labels == 2) & measured & (raw > 1.19)
    assert (encoded.image_u8[..., 0][top] == round(1.2 / 5 * 255)).mean() > 0.9


def test_hha_encoding_channels(scene):
    encoded = encode_depth(scene.points, scene.plane, HHA)
    assert encoded.values.shape == (540, 960, 3) and encoded.image_u8.shape == (540, 960, 3)
    assert not np.isnan(encoded.values).any()
    h, d, a = (encoded.values[..., c] for c in range(3))
    measured = np.isfinite(scene.points[..., 2])
    np.testing.assert_allclose(d[measured], 120.0 / scene.points[..., 2][measured], rtol=1e-6)
    floor = (scene.labels == 0) & encoded.valid[..., 2]
    wall = (scene.labels == 1) & encoded.valid[..., 2]
    assert np.median(a[floor]) < 1.0 and abs(np.median(a[wall]) - 90.0) < 1.0
    # The parallel and sequential paths compute the same thing.
    sequential = encode_depth(scene.points, scene.plane, HHA, parallel=False)
    assert np.array_equal(sequential.image_u8, encoded.image_u8)
    # H is the same channel in both modes (resampling 2 channels at once may round differently).
    h_only = encode_depth(scene.points, scene.plane, THESIS.encoding).values[..., 0]
    assert np.array_equal(h[measured], h_only[measured])
    np.testing.assert_allclose(h, h_only, atol=1e-5)


def test_h_only_equals_the_height_with_its_holes_inpainted(scene):
    # The fused H path (height computed band by band into the filler) against its parts.
    encoded = encode_depth(scene.points, scene.plane, THESIS.encoding)
    height = scene.plane.height_of(scene.points)
    filled = inpaint_holes(height, THESIS.encoding.inpaint_scale,
                           THESIS.encoding.inpaint_radius_px)
    assert np.array_equal(encoded.values[..., 0], filled)
    assert np.array_equal(encoded.valid[..., 0], ~np.isnan(height))
    assert np.array_equal(encoded.image_u8[..., 0],
                          scale_to_uint8(filled, THESIS.encoding.height_range_m))


def test_height_written_into_a_band_of_a_larger_image(scene):
    full = scene.plane.height_of(scene.points)
    out = np.full((540, 960), -1.0, np.float32)
    returned = scene.plane.height_of(scene.points[100:200], out=out[100:200])
    assert np.shares_memory(returned, out)
    assert np.array_equal(out[100:200], full[100:200], equal_nan=True)
    assert (out[:100] == -1).all() and (out[200:] == -1).all()
    with pytest.raises(InputError, match=r"out: expected float32 \(100, 960\)"):
        scene.plane.height_of(scene.points[100:200], out=out[:50])


def test_bad_inputs_are_input_errors(scene):
    for encoding in (HHA, THESIS.encoding):
        with pytest.raises(InputError, match="got all NaN"):
            encode_depth(np.full((30, 40, 3), np.nan, np.float32), scene.plane, encoding)
    with pytest.raises(InputError, match=r"expected an organized cloud of shape \(H, W, 3\)"):
        encode_depth(scene.points[..., :2], scene.plane, HHA)
    with pytest.raises(InputError, match="expected dtype float32"):
        encode_depth(scene.points.astype(np.float64), scene.plane, HHA)


def test_frame_checks_rgb_and_cloud_sizes(scene):
    rgb = np.zeros((540, 960, 3), np.uint8)
    Frame(points=scene.points, rgb=rgb)
    with pytest.raises(InputError, match=r"expected RGB of the cloud's size \(540, 960\), got \(270, 480\)"):
        Frame(points=scene.points, rgb=rgb[::2, ::2])
    with pytest.raises(InputError, match=r"rgb: expected uint8 \(H, W, 3\)"):
        Frame(points=scene.points, rgb=rgb.astype(np.float32))
    with pytest.raises(InputError, match="labels: expected uint8"):
        Frame(points=scene.points, labels=np.zeros((540, 960), np.int32))


def test_network_input(scene):
    encoded = encode_depth(scene.points, scene.plane, HHA)
    rgb = np.random.default_rng(4).integers(0, 256, (540, 960, 3), dtype=np.uint8)
    rgb_in, depth_in = prepare_network_input(rgb, encoded.image_u8, HHA)
    assert rgb_in.shape == (3, 540, 960) and depth_in.shape == (3, 540, 960)
    assert rgb_in.dtype == np.float32 and rgb_in.flags.c_contiguous and depth_in.flags.c_contiguous
    cases = ((rgb_in, rgb, HHA.rgb_mean), (depth_in, encoded.image_u8, HHA.depth_mean))
    for got, image, mean in cases:
        expected = np.moveaxis(image, 2, 0).astype(np.float64) - np.array(mean)[:, None, None]
        # float32: half an ulp of 256 plus the mean's own rounding
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    h_only = encode_depth(scene.points, scene.plane, THESIS.encoding).image_u8
    _, depth_h = prepare_network_input(rgb, h_only, THESIS.encoding)
    assert depth_h.shape == (1, 540, 960)
    np.testing.assert_allclose(depth_h[0], h_only[..., 0] - THESIS.encoding.depth_mean[0], rtol=0,
                               atol=1e-5)
    with pytest.raises(InputError, match=r"expected uint8 \(H, W, 1\) for channels='h'"):
        prepare_network_input(rgb, encoded.image_u8, THESIS.encoding)
    with pytest.raises(InputError, match="same size"):
        prepare_network_input(rgb[:100], encoded.image_u8[..., :1], THESIS.encoding)


def test_frame_preprocessor_fits_once_and_uses_known_planes(scene):
    pre = FramePreprocessor(THESIS.ground, THESIS.encoding)
    first = pre.process(Frame(points=scene.points))
    second = pre.process(Frame(points=scene.points))
    assert first.plane_fitted and not second.plane_fitted and pre.fit_count == 1
    assert first.plane.tilt_deg(scene.plane.normal) < 0.1
    known = pre.process(Frame(points=scene.points, ground_plane=scene.plane))
    assert known.plane == scene.plane and not known.plane_fitted
    assert set(first.timings_ms) == {"plane_ms", "encode_ms"}


def _encode_in_child(points, plane, encoding):
    return encode_depth(points, plane, encoding).image_u8


def test_encoding_works_in_a_forked_child_after_the_parent_used_the_worker_threads(scene):
    # DataLoader workers are forked: pools created in the parent have no threads there.
    small = np.ascontiguousarray(scene.points[::4, ::4])
    expected = {name: encode_depth(small, scene.plane, enc).image_u8
                for name, enc in (("h", THESIS.encoding), ("hha", HHA))}
    with multiprocessing.get_context("fork").Pool(1) as pool:
        for name, enc in (("h", THESIS.encoding), ("hha", HHA)):
            got = pool.apply_async(_encode_in_child, (small, scene.plane, enc)).get(timeout=60)
            assert np.array_equal(got, expected[name])


def test_bands_run_inline_when_called_from_a_band(scene):
    # A band task that itself encodes (nested use) must not wait on its own pool.
    small = np.ascontiguousarray(scene.points[::4, ::4])
    expected = encode_depth(small, scene.plane, THESIS.encoding).image_u8
    results = {}

    def task(r0, r1):
        results[r0] = encode_depth(small, scene.plane, THESIS.encoding).image_u8

    run_in_row_bands(task, [(0, 1), (1, 2)])
    assert all(np.array_equal(r, expected) for r in results.values()) and len(results) == 2


def test_interlaced_returns_are_encoded_or_rejected_clearly(scene):
    # Every other column missing: no complete 2x2 cell, yet H has values everywhere to fill from.
    striped = scene.points.copy()
    striped[:, 1::2] = np.nan
    encoded = encode_depth(striped, scene.plane, THESIS.encoding)
    assert not np.isnan(encoded.values).any()
    measured = ~np.isnan(striped[..., 2])
    assert np.array_equal(encoded.values[..., 0][measured],
                          scene.plane.height_of(striped)[measured])
    # ...but no normal window has the neighbours it needs: the angle channel cannot exist.
    with pytest.raises(InputError, match="surface normals"):
        encode_depth(striped, scene.plane, HHA)
    with pytest.raises(InputError, match="got an empty cloud"):
        encode_depth(np.zeros((0, 4, 3), np.float32), scene.plane, THESIS.encoding)
