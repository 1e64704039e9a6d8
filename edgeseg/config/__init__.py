"""Profiles: YAML recipes loaded into frozen dataclasses (``schema``) by one loader (``loader``)."""

from edgeseg.config.loader import (
    apply_overrides,
    build_section,
    load_profile,
    profile_from_dict,
    profile_to_dict,
    write_resolved_profile,
)
from edgeseg.config.schema import ClassesConfig, EncodingConfig, GroundConfig, Profile

__all__ = [
    "ClassesConfig",
    "EncodingConfig",
    "GroundConfig",
    "Profile",
    "apply_overrides",
    "build_section",
    "load_profile",
    "profile_from_dict",
    "profile_to_dict",
    "write_resolved_profile",
]
