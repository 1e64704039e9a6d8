"""Scene YAML: bundled scenes load, bad keys and impossible ranges are ConfigErrors naming the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edgeseg.errors import ConfigError
from edgeseg.synth.dataset_writer import render_indexed_frame
from edgeseg.synth.scene_config import SceneConfig, bundled_scenes, load_scene, scene_from_dict


def test_bundled_scenes_load_and_default_yaml_matches_the_dataclass_defaults() -> None:
    assert {"warehouse", "heldout"} <= set(bundled_scenes())
    default = load_scene("warehouse")
    assert default == SceneConfig(description=default.description)
    heldout = load_scene("heldout")
    assert heldout.camera.height_m != default.camera.height_m
    assert heldout.lighting.ambient != default.lighting.ambient
    assert heldout.floor.colours != default.floor.colours


@pytest.mark.parametrize(("data", "key"), [
    ({"persons": {"heigth_m": [1.5, 1.9]}}, "persons.heigth_m"),
    ({"camera": {"height_m": [1.6, 1.0]}}, "camera.height_m"),
    ({"pallets": {"load_height_m": [-0.5, 1.0]}}, "pallets.load_height_m"),
    ({"markers": {"size_m": [-0.3, 0.5]}}, "markers.size_m"),
    ({"forklifts": {"liveries": [[1.5, 0.0, 0.0]]}}, "forklifts.liveries[0]"),
    ({"hall": {"rack_levels": [3, 1]}}, "hall.rack_levels"),
    ({"lighting": {"exposure": "bright"}}, "lighting.exposure"),
    ({"unknown_section": {}}, "unknown_section"),
])
def test_bad_scene_values_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        scene_from_dict(data)
    assert str(err.value).startswith(key)


def test_bad_scene_file_names_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("camera:\n  pitch_degs: [5, 10]\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: camera\.pitch_degs: unknown key.*pitch_deg"):
        load_scene(path)
    with pytest.raises(ConfigError, match="scene: expected a scene YAML file or one of"):
        load_scene("no_such_scene")


def test_heldout_scene_renders_with_its_own_ranges() -> None:
    """A scene YAML with other ranges renders without code changes, and they take effect."""
    scene = load_scene("heldout")
    heights = []
    for index in range(3):
        frame, _, _ = render_indexed_frame(scene, seed=5, index=index, width=160, height=90)
        assert frame.rgb.shape == (90, 160, 3) and frame.labels.shape == (90, 160)
        assert (frame.depth_m > 0).mean() > 0.2
        heights.append(frame.plane.camera_height_m)
    lo, hi = scene.camera.height_m
    jitter = 4 * scene.camera.jitter_height_m
    assert all(lo - jitter <= h <= hi + jitter for h in heights)
    assert max(heights) < load_scene("warehouse").camera.height_m[0]


def test_scene_dict_round_trip() -> None:
    from edgeseg.synth.scene_config import scene_to_dict

    scene = load_scene("heldout")
    assert scene_from_dict(scene_to_dict(scene)) == scene
    assert np.allclose(scene_to_dict(scene)["camera"]["height_m"], scene.camera.height_m)
