"""Generated frames: labels agree with the geometry, every class appears, sensor models behave.

The 50-frame default set is rendered at 240x135 (not 960x540) to keep the suite fast; the
scene content and camera model do not depend on the resolution.
"""

from __future__ import annotations

import numpy as np
import pytest

from edgeseg.geometry.camera import depth_to_points
from edgeseg.synth.dataset_writer import render_indexed_frame
from edgeseg.synth.objects import CLASS_NAMES, FORKLIFT, GROUND, PALLET, PERSON
from edgeseg.synth.scene_config import DepthSensorConfig, load_scene
from edgeseg.synth.sensor import apply_tof_model

FRAMES, WIDTH, HEIGHT = 50, 240, 135


@pytest.fixture(scope="module")
def rendered() -> list[tuple]:
    """(frame, instance height ranges) of the 50-frame default set, seed 0."""
    scene = load_scene("warehouse")
    out = []
    for index in range(FRAMES):
        frame, _, layout = render_indexed_frame(scene, seed=0, index=index, width=WIDTH,
                                                height=HEIGHT)
        out.append((frame, layout.geometry_at(0.0).instance_height_ranges()))
    return out


def _heights(frame) -> np.ndarray:
    points = depth_to_points(frame.depth_clean_m, frame.intrinsics)
    return frame.plane.height_of(points)


def test_every_class_appears_in_the_default_set(rendered: list[tuple]) -> None:
    counts = sum(np.bincount(f.labels.ravel(), minlength=len(CLASS_NAMES)) for f, _ in rendered)
    assert counts.shape == (len(CLASS_NAMES),)
    assert (counts > 0).all(), dict(zip(CLASS_NAMES, counts.tolist()))


def test_ground_pixels_lie_on_the_recorded_plane(rendered: list[tuple]) -> None:
    for frame, _ in rendered:
        h = _heights(frame)
        ground = (frame.labels == GROUND) & (frame.depth_clean_m > 0)
        assert ground.sum() > 0.05 * ground.size
        assert np.nanmax(np.abs(h[ground])) < 0.02
        # The plane is the camera mount: a plausible trolley height and tilt.
        assert 0.9 < frame.plane.camera_height_m < 1.6


def test_pallet_pixels_stay_within_their_pallet(rendered: list[tuple]) -> None:
    checked = 0
    for frame, ranges in rendered:
        h = _heights(frame)
        pallet = (frame.labels == PALLET) & (frame.depth_clean_m > 0)
        for inst in np.unique(frame.instances[pallet]):
            lo, hi = ranges[int(inst)]
            assert hi - lo == pytest.approx(0.144, abs=1e-3)  # one EUR pallet, 144 mm
            hs = h[pallet & (frame.instances == inst)]
            assert hs.min() > lo - 0.01 and hs.max() < hi + 0.01
            checked += 1
    assert checked > 50


def test_people_and_forklifts_rise_above_one_metre(rendered: list[tuple]) -> None:
    for cls in (PERSON, FORKLIFT):
        tops = [np.nanmax(_heights(f)[(f.labels == cls) & (f.depth_clean_m > 0)])
                for f, _ in rendered if ((f.labels == cls) & (f.depth_clean_m > 0)).sum() > 50]
        assert tops, CLASS_NAMES[cls]
        assert max(tops) > 1.0
        # Most visible instances show their upper part (the camera looks down from ~1.2 m).
        assert np.mean(np.array(tops) > 1.0) > 0.5


def test_measured_depth_has_holes_noise_and_stays_in_range(rendered: list[tuple]) -> None:
    scene = load_scene("warehouse")
    lo, hi = scene.depth_sensor.range_m
    for frame, _ in rendered[:10]:
        valid = frame.depth_m > 0
        assert 0.1 < valid.mean() < 0.98
        assert frame.depth_m[valid].min() >= lo and frame.depth_m[valid].max() <= hi
        both = valid & (frame.depth_clean_m > 0)
        err = frame.depth_m[both] - frame.depth_clean_m[both]
        assert 0 < np.median(np.abs(err)) < 0.05


def _flat(value: float, shape=(64, 64)) -> np.ndarray:
    return np.full(shape, value, np.float32)


def test_tof_noise_grows_with_distance_and_weak_surfaces_drop_out() -> None:
    cfg = DepthSensorConfig(range_m=(0.5, 8.0), flying_pixel_probability=0.0,
                            amplitude_variation=0.0)
    rng = np.random.default_rng(0)
    spread = {}
    for d in (1.0, 4.0):
        depth = apply_tof_model(_flat(d), distance_m=_flat(d), cos_incidence=_flat(1.0),
                                reflectivity=_flat(0.5), specular=_flat(0.0), config=cfg, rng=rng)
        spread[d] = float(np.std(depth[depth > 0]))
    assert spread[4.0] > 4 * spread[1.0]
    dark = apply_tof_model(_flat(4.0), distance_m=_flat(4.0), cos_incidence=_flat(1.0),
                           reflectivity=_flat(0.01), specular=_flat(0.0), config=cfg, rng=rng)
    grazing = apply_tof_model(_flat(2.0), distance_m=_flat(2.0), cos_incidence=_flat(0.05),
                              reflectivity=_flat(0.5), specular=_flat(0.0), config=cfg, rng=rng)
    shiny = apply_tof_model(_flat(2.0), distance_m=_flat(2.0), cos_incidence=_flat(0.5),
                            reflectivity=_flat(0.5), specular=_flat(1.0), config=cfg, rng=rng)
    beyond = apply_tof_model(_flat(9.0), distance_m=_flat(9.0), cos_incidence=_flat(1.0),
                             reflectivity=_flat(1.0), specular=_flat(0.0), config=cfg, rng=rng)
    assert (dark > 0).mean() < 0.05 and (grazing > 0).mean() == 0 and (beyond > 0).mean() == 0
    assert (shiny > 0).mean() < 0.05


def test_tof_flying_pixels_lie_between_foreground_and_background() -> None:
    cfg = DepthSensorConfig(range_m=(0.5, 8.0), flying_pixel_probability=1.0,
                            amplitude_variation=0.0, noise_floor_m=0.0, noise_at_1m_m=0.0)
    depth = _flat(4.0)
    depth[:, :32] = 2.0  # a step from 2 m to 4 m
    out = apply_tof_model(depth, distance_m=depth, cos_incidence=_flat(1.0),
                          reflectivity=_flat(1.0), specular=_flat(0.0), config=cfg,
                          rng=np.random.default_rng(1))
    edge = out[:, 31:33]
    between = (edge > 2.05) & (edge < 3.95)
    assert between.mean() > 0.9
    assert np.all((out[:, :30] == 2.0) & (out[:, 34:] == 4.0))
