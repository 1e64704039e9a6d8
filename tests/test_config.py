import dataclasses

import pytest
import yaml

from edgeseg.config import load_profile, profile_from_dict, profile_to_dict, write_resolved_profile
from edgeseg.config.loader import bundled_profiles
from edgeseg.config.schema import EncodingConfig, GroundConfig, Profile
from edgeseg.errors import ConfigError


def test_thesis_profile_has_the_thesis_values():
    profile = load_profile("thesis")
    assert profile.classes.names == ("ground", "pallet", "person", "forklift", "marker", "void")
    assert profile.encoding.height_range_m == (0.0, 5.0)
    assert profile.encoding.disparity_bf == 120.0
    assert profile.encoding.disparity_range == (9.0, 60.0)
    assert profile.encoding.inpaint_scale == 0.25
    assert profile.encoding.inpaint_radius_px == 3.0


def test_bundled_profiles_all_load():
    names = bundled_profiles()
    assert {"thesis", "tiny"} <= set(names)
    for name in names:
        assert isinstance(load_profile(name), Profile)


def test_extends_merges_one_level(tmp_path):
    tiny = load_profile("tiny")
    assert tiny.name == "tiny"
    assert tiny.ground.ransac_iterations == 64  # from tiny.yaml
    assert tiny.ground.ransac_threshold_m == 0.02  # inherited from thesis.yaml
    (tmp_path / "base.yaml").write_text("extends: thesis\nname: base\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\n")
    with pytest.raises(ConfigError, match="one level of extends"):
        load_profile(tmp_path / "child.yaml")


def test_unknown_key_gets_close_match_hint(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("extends: thesis\nground:\n  ransac_treshold_m: 0.01\n")
    with pytest.raises(ConfigError, match=r"ground\.ransac_treshold_m.*did you mean 'ransac_threshold_m'"):
        load_profile(path)
    path.write_text("encodng:\n  channels: h\n")
    with pytest.raises(ConfigError, match="did you mean 'encoding'"):
        load_profile(path)


@pytest.mark.parametrize("override, message", [
    ("encoding.height_range_m=[5, 0]", r"encoding\.height_range_m: expected \[min, max\]"),
    ("ground.max_tilt_deg=120", r"ground\.max_tilt_deg: expected a value in \[0.0, 90.0\]"),
    ("ground.ransac_iterations=1.5", r"ground\.ransac_iterations: expected an integer"),
    ("encoding.channels=rgbd", r"encoding\.channels: expected one of \['h', 'hha'\]"),
    ("encoding.normal_window_px=8", "expected an odd size"),
    ("ground.expected_normal=[0, 0]", "expected a list of 3 values"),
    ("ground.region=[0.5, 0, 0.2, 1]", "0 <= x0 < x1 <= 1"),
    ("classes.ignore_index=3", r"classes\.ignore_index: expected a value in \[6, 255\]"),
])
def test_bad_values_are_rejected_with_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        load_profile("thesis", [override])


def test_set_overrides_are_typed_and_validated():
    profile = load_profile("thesis", ["ground.max_tilt_deg=20", "encoding.channels=hha",
                                      "ground.region=[0, 0.5, 1, 1]"])
    assert profile.ground.max_tilt_deg == 20.0
    assert profile.encoding.channels == "hha"
    assert profile.ground.region == (0.0, 0.5, 1.0, 1.0)
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_profile("thesis", ["ground.max_tilt_deg"])
    with pytest.raises(ConfigError, match="did you mean 'max_tilt_deg'"):
        load_profile("thesis", ["ground.max_tilt=20"])


def test_unknown_profile_name_lists_bundled_ones():
    with pytest.raises(ConfigError, match="did you mean 'thesis'"):
        load_profile("thesys")


def test_profiles_are_frozen_and_round_trip(tmp_path):
    profile = load_profile("tiny", ["encoding.channels=h"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        profile.encoding.channels = "hha"  # type: ignore[misc]
    assert profile_from_dict(profile_to_dict(profile)) == profile
    path = write_resolved_profile(profile, tmp_path)
    assert load_profile(path) == profile
    assert yaml.safe_load(path.read_text())["encoding"]["channels"] == "h"


def test_defaults_equal_thesis_yaml():
    # The dataclass defaults are documented as the thesis recipe: keep them in sync.
    thesis = load_profile("thesis")
    assert thesis.ground == GroundConfig()
    assert thesis.encoding == EncodingConfig()
