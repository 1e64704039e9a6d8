"""Augmentations keep labels and geometry in agreement; cut-and-paste moves class frequencies.

Frames are rendered without sensor noise (ideal depth), so "ground ↔ height ≈ 0" holds
exactly before a transform and any violation afterwards is the transform's fault.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from edgeseg.config.data import AugmentConfig
from edgeseg.data.augment import (
    DonorPool,
    FrameAugmenter,
    degrade_colour,
    jitter_colour,
    object_pixels,
    paste_marker,
    paste_object,
    random_background,
    replace_void,
    warp_frame,
)
from edgeseg.data.statistics import class_pixel_counts
from edgeseg.frame import Frame
from edgeseg.geometry.camera import depth_to_points
from edgeseg.synth.dataset_writer import render_indexed_frame
from edgeseg.synth.objects import CLASS_NAMES, GROUND, MARKER, PALLET, PERSON, VOID
from edgeseg.synth.scene_config import load_scene


def _clean_frame(index: int) -> Frame:
    r, _, _ = render_indexed_frame(load_scene("warehouse"), seed=7, index=index, width=192,
                                   height=108)
    return Frame(points=depth_to_points(r.depth_clean_m, r.intrinsics), rgb=r.rgb,
                 labels=r.labels, intrinsics=r.intrinsics, ground_plane=r.plane, name=str(index))


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    return [_clean_frame(i) for i in range(8)]


def _check_geometry(frame: Frame) -> None:
    """Ground pixels on the plane, pallets low, points where the intrinsics project them."""
    h = frame.ground_plane.height_of(frame.points)
    ok = np.isfinite(h)
    ground = (frame.labels == GROUND) & ok
    assert ground.sum() > 100
    assert np.abs(h[ground]).max() < 0.02
    pallets = (frame.labels == PALLET) & ok
    if pallets.any():
        assert h[pallets].min() > -0.02
    marker = (frame.labels == MARKER) & ok
    if marker.any():
        assert np.abs(h[marker]).max() < 0.02


def _projection_error_px(frame: Frame) -> float:
    k, p = frame.intrinsics, frame.points
    ok = np.isfinite(p[..., 2])
    vv, uu = np.nonzero(ok)
    u = k.fx * p[ok][:, 0] / p[ok][:, 2] + k.cx
    v = k.fy * p[ok][:, 1] / p[ok][:, 2] + k.cy
    return float(max(np.abs(u - uu).max(), np.abs(v - vv).max()))


@pytest.mark.parametrize("kwargs", [
    {"mirror": True},
    {"angle_deg": 12.0},
    {"scale": 1.4, "offset_px": (30.0, 15.0)},
    {"scale": 0.7, "offset_px": (-20.0, -10.0)},
    {"out_size": (128, 72), "offset_px": (40.0, 20.0)},
    {"mirror": True, "scale": 1.2, "angle_deg": -8.0, "out_size": (160, 90),
     "offset_px": (20.0, 10.0)},
])
def test_geometric_transforms_keep_heights_and_camera_consistent(frames: list[Frame],
                                                                 kwargs: dict) -> None:
    for frame in frames[:3]:
        _check_geometry(frame)
        out = warp_frame(frame, **kwargs)
        assert out.size == (kwargs.get("out_size", (192, 108))[1],
                            kwargs.get("out_size", (192, 108))[0])
        _check_geometry(out)
        # Each output point is one input point moved with the camera: heights are preserved.
        h_in = frame.ground_plane.height_of(frame.points)
        h_out = out.ground_plane.height_of(out.points)
        for cls in (PALLET, PERSON, VOID):
            a, b = h_in[(frame.labels == cls) & np.isfinite(h_in)], \
                h_out[(out.labels == cls) & np.isfinite(h_out)]
            if a.size and b.size:
                # every output height is one of the input heights of the same class
                a = np.sort(a)
                pos = np.clip(np.searchsorted(a, b), 1, a.size - 1)
                nearest = np.minimum(np.abs(a[pos] - b), np.abs(a[pos - 1] - b))
                assert nearest.max() < 1e-4
        assert _projection_error_px(out) <= 0.75 * kwargs.get("scale", 1.0) + 0.05
        outside = out.labels == 255
        assert np.isnan(out.points[outside]).all()


def test_mirror_is_exact_flip(frames: list[Frame]) -> None:
    frame = frames[0]
    out = warp_frame(frame, mirror=True)
    assert np.array_equal(out.labels, frame.labels[:, ::-1])
    assert np.allclose(out.points[..., 2], frame.points[:, ::-1, 2], equal_nan=True)
    assert np.allclose(out.points[..., 0], -frame.points[:, ::-1, 0], equal_nan=True)
    assert out.ground_plane.normal[0] == pytest.approx(-frame.ground_plane.normal[0])


def test_colour_jitter_changes_only_rgb(frames: list[Frame]) -> None:
    rng = np.random.default_rng(0)
    rgb = jitter_colour(frames[0].rgb, rng, brightness=0.3, contrast=0.3, saturation=0.3,
                        hue_deg=10)
    assert rgb.shape == frames[0].rgb.shape and rgb.dtype == np.uint8
    assert np.abs(rgb.astype(int) - frames[0].rgb).mean() > 1.0


def _pool(frames: list[Frame]) -> DonorPool:
    pixels = np.stack([class_pixel_counts(f.labels, len(CLASS_NAMES)) for f in frames])
    return DonorPool(load=lambda i: frames[i], class_pixels=pixels)


def _whole_background(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """The reference: the whole image computed at once (the version before ``where``)."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    image = np.zeros((height, width, 3), np.float32)
    for ch in range(3):
        a, b = rng.uniform(-1, 1, 2) / max(height, width)
        image[..., ch] = rng.uniform(40, 200) + rng.uniform(20, 80) * np.sin(
            2 * np.pi * (a * xx + b * yy) * rng.uniform(1, 12) + rng.uniform(0, 6.3))
    for _ in range(int(rng.integers(3, 12))):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        radius = int(rng.integers(max(2, width // 40), max(3, width // 6)))
        colour = tuple(float(c) for c in rng.uniform(0, 255, 3))
        if rng.random() < 0.5:
            cv2.circle(image, centre, radius, colour, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(image, centre, (centre[0] + radius, centre[1] + radius // 2), colour, -1)
    image += rng.normal(0, rng.uniform(2, 15), image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("fraction", [0.0, 0.03, 0.5, 1.0])
def test_random_background_on_some_pixels_is_the_whole_image_there(fraction: float) -> None:
    for seed in range(4):
        where = np.random.default_rng(50 + seed).random((90, 160)) < fraction
        reference_rng, whole_rng, part_rng = (np.random.default_rng(seed) for _ in range(3))
        reference = _whole_background(reference_rng, 90, 160)
        assert np.array_equal(random_background(whole_rng, 90, 160), reference)
        part = random_background(part_rng, 90, 160, where=where)
        assert np.array_equal(part[where], reference[where]) and not part[~where].any()
        # The same draws: the stream goes on identically after either.
        assert reference_rng.random() == whole_rng.random() == part_rng.random()


def test_object_pixels_are_the_8_connected_regions_scipy_finds() -> None:
    """Oracle: scipy.ndimage.label with the 3x3 structure (8-connectivity); regions compared as
    pixel sets, each in raster order, the small ones dropped."""
    from scipy import ndimage

    rng = np.random.default_rng(5)
    labels = np.where(rng.random((60, 90)) < 0.3, PERSON, 0).astype(np.uint8)
    labels[5:9, 80:84] = PERSON  # a square among the speckles
    regions = object_pixels(labels, PERSON, min_pixels=12)
    found, count = ndimage.label(labels == PERSON, structure=np.ones((3, 3)))
    expected = {}
    for i in range(1, count + 1):
        ys, xs = np.nonzero(found == i)
        if len(ys) >= 12:
            expected[(int(ys[0]), int(xs[0]))] = (ys, xs)
    assert len(regions) == len(expected) >= 3
    for ys, xs in regions:
        assert ys.dtype == np.int32 and xs.dtype == np.int32
        ey, ex = expected[(int(ys[0]), int(xs[0]))]
        assert np.array_equal(ys, ey) and np.array_equal(xs, ex)
    assert object_pixels(labels, PERSON, min_pixels=10_000) == []
    assert object_pixels(np.zeros((4, 4), np.uint8), PERSON) == []


def test_cut_paste_keeps_donor_heights_on_the_target_floor(frames: list[Frame]) -> None:
    pool = _pool(frames)
    donor_index = pool.frame_with(PERSON, np.random.default_rng(0), min_pixels=100)
    assert donor_index is not None
    donor = frames[donor_index]
    pixels = object_pixels(donor.labels, PERSON, min_pixels=50)[0]
    target = frames[(donor_index + 1) % len(frames)]
    out = paste_object(target, donor, pixels, PERSON)
    pasted = (out.labels == PERSON) & (target.labels != PERSON)
    assert pasted.sum() > 20
    h_donor = donor.ground_plane.height_of(donor.points)
    h_out = out.ground_plane.height_of(out.points)
    both = pasted & np.isfinite(h_out) & np.isfinite(h_donor)
    assert both.sum() > 10
    assert np.allclose(h_out[both], h_donor[both], atol=1e-3)
    # Pasted only where it is in front of what the target saw.
    tz = target.points[..., 2]
    assert np.all(out.points[both][:, 2] <= tz[both] + 1e-4) or not np.isfinite(tz[both]).any()
    _check_geometry(out)


def test_cut_paste_prefers_rare_classes_and_shifts_frequencies(frames: list[Frame]) -> None:
    pool = _pool(frames)
    weights = pool.class_weights([PALLET, PERSON], power=1.0)
    totals = pool.class_pixels.sum(axis=0)
    assert (weights[1] > weights[0]) == (totals[PERSON] < totals[PALLET])
    config = AugmentConfig(cut_paste_probability=1.0, cut_paste_max_objects=3,
                           cut_paste_classes=("person",), void_replace_probability=0.0,
                           marker_probability=0.0, mirror_probability=0.0, scale_range=(1.0, 1.0),
                           rotation_deg=0.0, brightness=0.0, contrast=0.0, saturation=0.0,
                           hue_deg=0.0)
    augment = FrameAugmenter(config, class_names=CLASS_NAMES, donors=pool)
    before = sum(class_pixel_counts(f.labels, 6) for f in frames)
    after = sum(class_pixel_counts(augment(f, np.random.default_rng(i)).labels, 6)
                for i, f in enumerate(frames))
    share = lambda c: c[PERSON] / c.sum()  # noqa: E731
    assert share(after) > 1.3 * share(before)


def test_void_replacement_changes_only_void_colours(frames: list[Frame]) -> None:
    frame = frames[1]
    background = random_background(np.random.default_rng(3), 50, 80)
    out = replace_void(frame, background, VOID)
    void = frame.labels == VOID
    assert np.array_equal(out.rgb[~void], frame.rgb[~void])
    assert (np.abs(out.rgb[void].astype(int) - frame.rgb[void]).sum(axis=1) > 0).mean() > 0.5
    assert np.array_equal(out.labels, frame.labels)
    assert np.array_equal(out.points, frame.points, equal_nan=True)


def test_markers_are_painted_on_ground_pixels_only(frames: list[Frame]) -> None:
    rng = np.random.default_rng(4)
    frame = frames[2]
    out = frame
    for _ in range(3):
        out = paste_marker(out, rng, size_m=0.5, ground_index=GROUND, marker_index=MARKER)
    new = (out.labels == MARKER) & (frame.labels != MARKER)
    assert new.sum() > 30
    assert np.all(frame.labels[new] == GROUND)
    assert np.array_equal(out.points, frame.points, equal_nan=True)
    assert out.rgb[new].mean() > frame.rgb[new].mean()  # white paint
    _check_geometry(out)


def test_full_augmenter_with_crop_gives_valid_frames(frames: list[Frame]) -> None:
    config = AugmentConfig(crop_size=(160, 96), cut_paste_probability=1.0,
                           void_replace_probability=1.0, marker_probability=1.0)
    augment = FrameAugmenter(config, class_names=CLASS_NAMES, donors=_pool(frames))
    for i, frame in enumerate(frames[:4]):
        out = augment(frame, np.random.default_rng(i))
        assert out.size == (96, 160) and out.intrinsics.width == 160
        assert set(np.unique(out.labels)) <= set(range(6)) | {255}
        _check_geometry(out)
        same = augment(frame, np.random.default_rng(i))
        assert np.array_equal(same.rgb, out.rgb)  # a function of the generator's state
    disabled = FrameAugmenter(replace(config, enabled=False), class_names=CLASS_NAMES)
    assert disabled(frames[0], np.random.default_rng(0)) is frames[0]


def test_warping_straight_into_a_crop_equals_cropping_the_whole_warp(frames: list[Frame]) -> None:
    """train.augment_crop_only rests on this: the warp with the window's corner moved by
    (x0, y0) and the crop's size gives the pixels, points and camera of that crop of the
    whole-frame warp (up to OpenCV's fixed-point interpolation weights)."""
    frame = frames[2]
    h, w = frame.size
    for mirror, scale, angle, (ox, oy) in ((False, 1.0, 0.0, (0.0, 0.0)),
                                             (True, 1.37, 4.0, (21.25, 9.5)),
                                             (False, 0.8, -6.0, (-3.5, -2.25))):
        whole = warp_frame(frame, mirror=mirror, scale=scale, angle_deg=angle, out_size=(w, h),
                           offset_px=(ox, oy))
        x0, y0, cw, ch = 37, 11, 96, 64
        crop = warp_frame(frame, mirror=mirror, scale=scale, angle_deg=angle,
                          out_size=(cw, ch), offset_px=(ox + x0, oy + y0))
        assert crop.size == (ch, cw)
        window = (slice(y0, y0 + ch), slice(x0, x0 + cw))
        assert np.mean(crop.labels == whole.labels[window]) > 0.995
        rgb_diff = np.abs(crop.rgb.astype(int) - whole.rgb[window].astype(int))
        assert np.mean(rgb_diff <= 1) > 0.995
        both = np.isfinite(crop.points[..., 2]) & np.isfinite(whole.points[window][..., 2])
        assert np.mean(both) > 0.5
        assert np.mean(np.abs(crop.points[both] - whole.points[window][both]) < 1e-5) > 0.995
        assert crop.intrinsics.cx == pytest.approx(whole.intrinsics.cx - x0)
        assert crop.intrinsics.cy == pytest.approx(whole.intrinsics.cy - y0)
        assert crop.intrinsics.fx == pytest.approx(whole.intrinsics.fx)
        _check_geometry(crop)


def test_augmenter_out_size_overrides_the_configured_crop(frames: list[Frame]) -> None:
    augment = FrameAugmenter(AugmentConfig(crop_size=(160, 96)), class_names=CLASS_NAMES)
    out = augment(frames[0], np.random.default_rng(3), out_size=(128, 72))
    assert out.size == (72, 128) and out.intrinsics.width == 128 and out.intrinsics.height == 72
    _check_geometry(out)
    assert augment(frames[0], np.random.default_rng(3)).size == (96, 160)


SHORTCUT_BREAKERS = dict(grayscale_probability=1.0, blur_probability=1.0, noise_probability=1.0,
                         jpeg_probability=1.0)


def test_colour_shortcut_breakers_change_only_rgb_and_keep_labels_aligned(
        frames: list[Frame]) -> None:
    """Grayscale, blur, noise and JPEG run after the warp and draw their numbers last: the
    same generator gives the same labels, points and plane with and without them."""
    base = AugmentConfig(crop_size=(160, 96), hue_deg=180.0, scale_range=(0.6, 1.6))
    plain = FrameAugmenter(base, class_names=CLASS_NAMES)
    strong = FrameAugmenter(replace(base, **SHORTCUT_BREAKERS), class_names=CLASS_NAMES)
    for i, frame in enumerate(frames[:3]):
        a, b = plain(frame, np.random.default_rng(i)), strong(frame, np.random.default_rng(i))
        assert np.array_equal(a.labels, b.labels)
        assert np.array_equal(a.points, b.points, equal_nan=True)
        assert a.ground_plane == b.ground_plane and a.intrinsics == b.intrinsics
        assert b.rgb.shape == a.rgb.shape and b.rgb.dtype == np.uint8
        assert not np.array_equal(a.rgb, b.rgb)
        # grayscale first, then blur / noise / JPEG: the channels stay close to each other
        spread = np.abs(b.rgb.astype(int) - b.rgb.astype(int).mean(axis=2, keepdims=True))
        assert spread.mean() < np.abs(a.rgb.astype(int) - a.rgb.astype(int).mean(
            axis=2, keepdims=True)).mean()
        _check_geometry(b)


def test_degrade_colour_steps() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (40, 64, 3), dtype=np.uint8)
    off = AugmentConfig()
    rng = np.random.default_rng(1)
    assert np.array_equal(degrade_colour(rgb, rng, off), rgb)
    assert rng.random() == np.random.default_rng(1).random()  # nothing drawn when off
    grey = degrade_colour(rgb, np.random.default_rng(1), AugmentConfig(grayscale_probability=1.0))
    assert np.array_equal(grey[..., 0], grey[..., 1]) and np.array_equal(grey[..., 1], grey[..., 2])
    dropped = degrade_colour(rgb, np.random.default_rng(1),
                             AugmentConfig(colour_dropout_probability=1.0))
    assert (dropped == dropped[0, 0]).all()  # one colour left: only H carries information
    assert np.allclose(dropped[0, 0], rgb.reshape(-1, 3).mean(0), atol=0.6)
    blurred = degrade_colour(rgb, np.random.default_rng(1),
                             AugmentConfig(blur_probability=1.0, blur_sigma_px=(1.5, 1.5)))
    assert np.abs(np.diff(blurred.astype(int), axis=1)).mean() < 0.5 * np.abs(
        np.diff(rgb.astype(int), axis=1)).mean()
    noisy = degrade_colour(np.full_like(rgb, 128), np.random.default_rng(1),
                           AugmentConfig(noise_probability=1.0, noise_sigma=(8.0, 8.0)))
    assert 6.0 < noisy.astype(float).std() < 10.0
    smooth = np.tile(np.linspace(0, 255, 64, dtype=np.uint8)[None, :, None], (40, 1, 3))
    jpeg = degrade_colour(smooth, np.random.default_rng(1),
                          AugmentConfig(jpeg_probability=1.0, jpeg_quality=(5, 5)))
    assert jpeg.shape == smooth.shape and 0 < np.abs(jpeg.astype(int) - smooth).mean() < 30
