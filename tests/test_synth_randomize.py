"""Domain randomisation (issue 14): the randomised and appearance-shift scene families load,
their ranges take effect and are respected, everything is deterministic per seed, bad values
are ConfigErrors naming the key, and per-object colour draws move an object's parts together."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edgeseg.errors import ConfigError
from edgeseg.synth.dataset_writer import render_indexed_frame
from edgeseg.synth.layout import sample_layout
from edgeseg.synth.objects import PALLET, VOID
from edgeseg.synth.randomize import colour_of_temperature, randomize_colours
from edgeseg.synth.scene_config import (
    AppearanceConfig,
    ClassAppearanceConfig,
    bundled_scenes,
    load_scene,
    scene_from_dict,
)

SHIFT_FAMILIES = ("shift_palette", "shift_lighting", "shift_layout")


def test_families_load_and_differ_from_the_default() -> None:
    assert {"randomized", *SHIFT_FAMILIES} <= set(bundled_scenes())
    default = load_scene("warehouse")
    assert not default.appearance.active and default.lighting.colour_temperature_k is None
    randomized = load_scene("randomized")
    assert randomized.appearance.active
    assert randomized.camera.height_m == (0.3, 2.5)
    assert randomized.depth_sensor.range_m[1] == 8.0
    for name in SHIFT_FAMILIES:
        scene = load_scene(name)
        assert scene != default and scene != randomized
        assert not scene.appearance.active  # fixed palettes: no per-object colour draws


@pytest.mark.parametrize(("data", "key"), [
    ({"appearance": {"pallet": {"hue_degs": 10}}}, "appearance.pallet.hue_degs"),
    ({"appearance": {"void": {"hue_deg": 200.0}}}, "appearance.void.hue_deg"),
    ({"appearance": {"ground": {"random_value": [0.9, 0.2]}}}, "appearance.ground.random_value"),
    ({"hall": {"column_count": [3, 1]}}, "hall.column_count"),
    ({"lighting": {"colour_temperature_k": [500.0, 3000.0]}}, "lighting.colour_temperature_k"),
    ({"lighting": {"extra_lights": [0, 20]}}, "lighting.extra_lights"),
    ({"depth_sensor": {"max_range_m": [0.1, 6.0]}}, "depth_sensor.max_range_m"),
    ({"markers": {"line_fraction": [0.2, 0.9]}}, "markers.line_fraction"),
])
def test_bad_randomisation_values_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        scene_from_dict(data)
    assert str(err.value).startswith(key)


def test_randomized_layouts_respect_their_ranges() -> None:
    scene = load_scene("randomized")
    heights, ranges, lights, pitches = [], [], [], []
    for seed in range(12):
        layout = sample_layout(scene, np.random.default_rng(seed))
        heights.append(layout.trajectory.height_m)
        pitches.append(layout.trajectory.pitch_deg)
        ranges.append(layout.depth_range_m[1])
        lights.append(len(layout.lighting.extra))
        assert layout.lighting.key_colour is not None and layout.appearance_seed is not None
        assert 0.5 * 0.99 <= layout.depth_noise_scale <= 3.0
        for intensity, direction, _ in layout.lighting.extra:
            assert 0.1 <= intensity <= 0.6 and abs(np.linalg.norm(direction) - 1) < 1e-9
    assert all(0.3 <= h <= 2.5 for h in heights) and max(heights) - min(heights) > 0.8
    assert all(0.0 <= p <= 32.0 for p in pitches)
    assert all(4.5 <= r <= 8.0 for r in ranges)
    assert set(lights) <= {0, 1, 2} and len(set(lights)) > 1


def test_randomized_frames_are_deterministic_per_seed_and_reach_far() -> None:
    scene = load_scene("randomized")
    a, _, _ = render_indexed_frame(scene, seed=3, index=1, width=96, height=54, nthreads=1)
    b, _, _ = render_indexed_frame(scene, seed=3, index=1, width=96, height=54, nthreads=1)
    c, _, _ = render_indexed_frame(scene, seed=4, index=1, width=96, height=54, nthreads=1)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m)
    assert np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.rgb, c.rgb)
    # Depth within the scene's range; the family's depth reaches beyond the default 5 m.
    depths = []
    for index in range(6):
        frame, _, layout = render_indexed_frame(scene, seed=3, index=index, width=96, height=54,
                                                nthreads=1)
        valid = frame.depth_m[frame.depth_m > 0]
        assert valid.size and valid.max() <= layout.depth_range_m[1] + 1e-6
        depths.append(valid.max())
    assert max(depths) > 5.0


def test_shift_families_render_with_their_own_camera() -> None:
    scene = load_scene("shift_layout")
    for index in range(2):
        frame, _, _ = render_indexed_frame(scene, seed=8, index=index, width=96, height=54,
                                           nthreads=1)
        lo, hi = scene.camera.height_m
        assert lo - 0.05 <= frame.plane.camera_height_m <= hi + 0.05
        assert (frame.depth_m > 0).mean() > 0.2


def test_colour_draws_move_an_objects_parts_together_and_stay_in_range() -> None:
    layout = sample_layout(load_scene("warehouse"), np.random.default_rng(1))
    geometry = layout.static
    hue_only = AppearanceConfig(pallet=ClassAppearanceConfig(hue_deg=40.0))
    out = randomize_colours(geometry, hue_only, np.random.default_rng(0))
    assert randomize_colours(geometry, AppearanceConfig(), np.random.default_rng(0)) is geometry
    pallet = geometry.class_id == PALLET
    assert np.array_equal(out.albedo[~pallet], geometry.albedo[~pallet])  # other classes kept
    import cv2

    def hsv(rgb: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(rgb.astype(np.float32).reshape(-1, 1, 3),
                            cv2.COLOR_RGB2HSV).reshape(-1, 3)

    before, after = hsv(geometry.albedo[pallet]), hsv(out.albedo[pallet])
    shift = (after[:, 0] - before[:, 0] + 180.0) % 360.0 - 180.0
    saturated = before[:, 1] > 0.05
    assert np.all(np.abs(shift[saturated]) <= 40.0 + 0.5)
    assert np.allclose(after[:, 1:], before[:, 1:], atol=2e-3)
    # One draw per pallet: the boards of one instance share the hue shift.
    instances = geometry.instance[pallet]
    spreads = [np.ptp(shift[saturated & (instances == i)]) for i in np.unique(instances)
               if (saturated & (instances == i)).sum() > 1]
    assert spreads and max(spreads) < 1.0
    assert len({round(float(np.median(shift[instances == i])), 1)
                for i in np.unique(instances)}) > 1
    # Random colours keep the variation between an object's parts (ratios to the mean).
    full = AppearanceConfig(void=ClassAppearanceConfig(random_probability=1.0))
    out = randomize_colours(geometry, full, np.random.default_rng(0))
    void = geometry.class_id == VOID
    assert not np.allclose(out.albedo[void], geometry.albedo[void])
    assert out.albedo.min() >= 0.0 and out.albedo.max() <= 1.0


def test_colour_temperature_is_warm_to_cold_with_unit_luminance() -> None:
    warm, white, cold = (colour_of_temperature(k) for k in (2200.0, 6500.0, 10000.0))
    luma = np.array([0.3, 0.59, 0.11])
    assert all(abs(c @ luma - 1.0) < 1e-9 for c in (warm, white, cold))
    assert warm[0] > warm[2] and cold[2] > cold[0] and np.allclose(white, white.mean(), atol=0.01)


def test_default_scene_takes_no_randomisation_path() -> None:
    """The new keys default to off: the default scene's layout carries no extra draws."""
    layout = sample_layout(load_scene("warehouse"), np.random.default_rng(2))
    assert layout.lighting.extra == () and layout.lighting.key_colour is None
    assert layout.depth_range_m is None and layout.depth_noise_scale == 1.0
    assert layout.appearance_seed is None
    dataclasses.replace(load_scene("warehouse"))  # still a frozen, valid config
