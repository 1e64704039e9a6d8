"""The scene YAML (``profiles/scenes/<name>.yaml``) as frozen dataclasses.

Every random choice of the generator is drawn from a range here, so a held-out scene (other
lighting, colours, camera height) is a YAML file, not a code change. Ranges are ``[min, max]``
(``min == max`` fixes a value); colours are RGB in [0, 1]; lengths in metres, angles in
degrees. World frame: X right, Y along the aisle, Z up, floor at Z = 0.

Loaded with the profile loader's ``build_section``, so an unknown key or an impossible range
is a ``ConfigError`` naming the key (``persons.height_m: expected [min, max] …``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from edgeseg.config.bundled import bundled_names, resolve_bundled
from edgeseg.config.checks import check_range
from edgeseg.config.data import check_span
from edgeseg.config.loader import read_utf8
from edgeseg.errors import ConfigError

Span = tuple[float, float]
IntSpan = tuple[int, int]
Colour = tuple[float, float, float]


def _check_colours(name: str, colours: tuple[Colour, ...]) -> None:
    if not colours:
        raise ConfigError(f"{name}: expected at least one RGB colour, got []")
    for i, colour in enumerate(colours):
        if not all(0.0 <= c <= 1.0 for c in colour):
            raise ConfigError(f"{name}[{i}]: expected RGB values in [0, 1], got {list(colour)}")


def _check_count(name: str, span: IntSpan, hi: int = 1000) -> None:
    check_span(name, span, 0, hi)


@dataclass(frozen=True)
class CameraConfig:
    """Kinect v2 colour camera on a trolley (thesis § 3.1, § 4.1).

    The intrinsics are the Kinect v2 colour camera's at 1920x1080; the generator scales them
    to the output size. ``height_m``/``pitch_deg`` (down from horizontal) are the trolley
    mount, drawn per scene; ``jitter_*`` are the small per-frame wobble (1-sigma).
    """

    fx: float = 1081.37
    fy: float = 1081.37
    cx: float = 959.5
    cy: float = 539.5
    width: int = 1920
    height: int = 1080
    height_m: Span = (1.0, 1.5)
    pitch_deg: Span = (8.0, 22.0)
    yaw_deg: Span = (-20.0, 20.0)
    roll_deg: Span = (-1.5, 1.5)
    # Offset of the trolley from the aisle centre line, as a fraction of the half-width.
    lateral_fraction: Span = (-0.5, 0.5)
    jitter_height_m: float = 0.01
    jitter_pitch_deg: float = 0.5
    jitter_roll_deg: float = 0.5

    def __post_init__(self) -> None:
        check_range("fx", self.fx, 1.0, 1e5)
        check_range("fy", self.fy, 1.0, 1e5)
        check_range("width", self.width, 16, 16384)
        check_range("height", self.height, 16, 16384)
        check_range("cx", self.cx, 0.0, self.width)
        check_range("cy", self.cy, 0.0, self.height)
        check_span("height_m", self.height_m, 0.2, 5.0)
        check_span("pitch_deg", self.pitch_deg, -30.0, 60.0)
        check_span("yaw_deg", self.yaw_deg, -180.0, 180.0)
        check_span("roll_deg", self.roll_deg, -30.0, 30.0)
        check_span("lateral_fraction", self.lateral_fraction, -0.9, 0.9)
        check_range("jitter_height_m", self.jitter_height_m, 0.0, 0.5)
        check_range("jitter_pitch_deg", self.jitter_pitch_deg, 0.0, 10.0)
        check_range("jitter_roll_deg", self.jitter_roll_deg, 0.0, 10.0)


@dataclass(frozen=True)
class HallConfig:
    """The building: an aisle between pallet racks, or an open hall with walls (void)."""

    aisle_width_m: Span = (3.0, 4.5)
    open_hall_probability: float = 0.3
    open_hall_width_m: Span = (8.0, 18.0)
    end_wall_distance_m: Span = (14.0, 40.0)
    ceiling_height_m: Span = (6.0, 10.0)
    rack_probability: float = 0.9
    rack_depth_m: Span = (0.9, 1.2)
    rack_bay_width_m: Span = (2.5, 2.9)
    rack_levels: IntSpan = (2, 5)
    rack_level_height_m: Span = (1.3, 1.8)
    rack_fill_probability: float = 0.75
    upright_colours: tuple[Colour, ...] = ((0.1, 0.25, 0.6), (0.55, 0.55, 0.58), (0.2, 0.2, 0.22))
    beam_colours: tuple[Colour, ...] = ((0.95, 0.45, 0.05), (0.9, 0.6, 0.1), (0.75, 0.15, 0.1))
    wall_colours: tuple[Colour, ...] = ((0.85, 0.85, 0.82), (0.7, 0.72, 0.75), (0.6, 0.65, 0.6),
                                        (0.8, 0.78, 0.7))
    ceiling_colours: tuple[Colour, ...] = ((0.75, 0.75, 0.78), (0.5, 0.52, 0.55))
    # Void distractors (domain randomisation; 0 = none, the default scene has none):
    # free-standing columns on the floor and doors/roller shutters set into the walls.
    column_count: IntSpan = (0, 0)
    column_width_m: Span = (0.3, 0.6)
    column_colours: tuple[Colour, ...] = ((0.7, 0.7, 0.7), (0.9, 0.8, 0.1), (0.3, 0.3, 0.35))
    door_count: IntSpan = (0, 0)
    door_width_m: Span = (1.0, 4.0)
    door_height_m: Span = (2.0, 4.5)
    door_colours: tuple[Colour, ...] = ((0.6, 0.6, 0.62), (0.2, 0.4, 0.7), (0.8, 0.3, 0.1))

    def __post_init__(self) -> None:
        _check_count("column_count", self.column_count, 50)
        check_span("column_width_m", self.column_width_m, 0.05, 3.0)
        _check_count("door_count", self.door_count, 50)
        check_span("door_width_m", self.door_width_m, 0.3, 20.0)
        check_span("door_height_m", self.door_height_m, 0.5, 20.0)
        _check_colours("column_colours", self.column_colours)
        _check_colours("door_colours", self.door_colours)
        check_span("aisle_width_m", self.aisle_width_m, 2.0, 50.0)
        check_range("open_hall_probability", self.open_hall_probability, 0.0, 1.0)
        check_span("open_hall_width_m", self.open_hall_width_m, 2.0, 100.0)
        check_span("end_wall_distance_m", self.end_wall_distance_m, 5.0, 200.0)
        check_span("ceiling_height_m", self.ceiling_height_m, 3.0, 50.0)
        check_range("rack_probability", self.rack_probability, 0.0, 1.0)
        check_span("rack_depth_m", self.rack_depth_m, 0.3, 3.0)
        check_span("rack_bay_width_m", self.rack_bay_width_m, 1.0, 5.0)
        _check_count("rack_levels", self.rack_levels, 10)
        check_span("rack_level_height_m", self.rack_level_height_m, 0.8, 4.0)
        check_range("rack_fill_probability", self.rack_fill_probability, 0.0, 1.0)
        for name in ("upright_colours", "beam_colours", "wall_colours", "ceiling_colours"):
            _check_colours(name, getattr(self, name))


@dataclass(frozen=True)
class FloorConfig:
    """Concrete floor (class ground) with texture, painted lanes and stains."""

    colours: tuple[Colour, ...] = ((0.55, 0.55, 0.53), (0.62, 0.6, 0.56), (0.45, 0.46, 0.47),
                                   (0.5, 0.52, 0.5))
    texture_contrast: Span = (0.06, 0.18)
    stain_strength: Span = (0.0, 0.35)
    lane_probability: float = 0.8
    lane_colours: tuple[Colour, ...] = ((0.95, 0.8, 0.1), (0.92, 0.92, 0.9))
    lane_width_m: Span = (0.08, 0.15)
    # 0 = matte; glossy floors give highlights and, at grazing angles, fewer ToF returns.
    gloss: Span = (0.0, 0.4)

    def __post_init__(self) -> None:
        _check_colours("colours", self.colours)
        _check_colours("lane_colours", self.lane_colours)
        check_span("texture_contrast", self.texture_contrast, 0.0, 1.0)
        check_span("stain_strength", self.stain_strength, 0.0, 1.0)
        check_range("lane_probability", self.lane_probability, 0.0, 1.0)
        check_span("lane_width_m", self.lane_width_m, 0.01, 1.0)
        check_span("gloss", self.gloss, 0.0, 1.0)


@dataclass(frozen=True)
class PalletConfig:
    """EUR pallets (1.2 x 0.8 x 0.144 m) on the floor: stacks, some loaded with goods (void)."""

    count: IntSpan = (1, 5)
    stack_size: IntSpan = (1, 4)
    loaded_probability: float = 0.4
    load_height_m: Span = (0.3, 1.3)
    distance_m: Span = (1.6, 9.0)
    wood_colours: tuple[Colour, ...] = ((0.78, 0.62, 0.42), (0.7, 0.55, 0.36), (0.55, 0.5, 0.45),
                                        (0.82, 0.7, 0.5))
    load_colours: tuple[Colour, ...] = ((0.7, 0.52, 0.32), (0.6, 0.45, 0.3), (0.85, 0.85, 0.88),
                                        (0.3, 0.45, 0.7), (0.8, 0.2, 0.15))

    def __post_init__(self) -> None:
        _check_count("count", self.count)
        check_span("stack_size", self.stack_size, 1, 30)
        check_range("loaded_probability", self.loaded_probability, 0.0, 1.0)
        check_span("load_height_m", self.load_height_m, 0.05, 3.0)
        check_span("distance_m", self.distance_m, 0.5, 100.0)
        _check_colours("wood_colours", self.wood_colours)
        _check_colours("load_colours", self.load_colours)


@dataclass(frozen=True)
class PersonConfig:
    """Articulated people from primitives: poses, clothing, high-visibility vests."""

    count: IntSpan = (0, 4)
    height_m: Span = (1.55, 1.95)
    distance_m: Span = (1.8, 9.0)
    # Walking-cycle amplitude: 0 = standing still, 1 = a full stride.
    stride: Span = (0.0, 1.0)
    hivis_probability: float = 0.5
    hivis_colours: tuple[Colour, ...] = ((0.95, 0.95, 0.1), (1.0, 0.55, 0.05))
    clothing_colours: tuple[Colour, ...] = ((0.15, 0.18, 0.3), (0.1, 0.1, 0.1), (0.35, 0.35, 0.38),
                                            (0.5, 0.15, 0.1), (0.2, 0.35, 0.2), (0.75, 0.75, 0.72))
    skin_colours: tuple[Colour, ...] = ((0.95, 0.78, 0.65), (0.8, 0.6, 0.45), (0.55, 0.38, 0.26),
                                        (0.35, 0.24, 0.17))
    helmet_probability: float = 0.3
    walk_speed_m_s: Span = (0.8, 1.5)

    def __post_init__(self) -> None:
        _check_count("count", self.count)
        check_span("height_m", self.height_m, 0.5, 2.5)
        check_span("distance_m", self.distance_m, 0.5, 100.0)
        check_span("stride", self.stride, 0.0, 1.5)
        check_range("hivis_probability", self.hivis_probability, 0.0, 1.0)
        check_range("helmet_probability", self.helmet_probability, 0.0, 1.0)
        for name in ("hivis_colours", "clothing_colours", "skin_colours"):
            _check_colours(name, getattr(self, name))
        check_span("walk_speed_m_s", self.walk_speed_m_s, 0.0, 5.0)


@dataclass(frozen=True)
class ForkliftConfig:
    """Counterbalance forklifts: body, counterweight, mast, forks, overhead guard, wheels."""

    count: IntSpan = (0, 2)
    distance_m: Span = (3.0, 12.0)
    length_m: Span = (1.9, 2.5)
    width_m: Span = (1.0, 1.25)
    guard_height_m: Span = (2.0, 2.25)
    mast_height_m: Span = (2.0, 2.6)
    fork_height_m: Span = (0.05, 1.2)
    carry_pallet_probability: float = 0.4
    liveries: tuple[Colour, ...] = ((0.95, 0.72, 0.05), (0.78, 0.1, 0.08), (0.95, 0.45, 0.05),
                                    (0.2, 0.45, 0.25), (0.25, 0.3, 0.55), (0.6, 0.6, 0.62))

    def __post_init__(self) -> None:
        _check_count("count", self.count)
        check_span("distance_m", self.distance_m, 0.5, 100.0)
        check_span("length_m", self.length_m, 0.5, 6.0)
        check_span("width_m", self.width_m, 0.5, 3.0)
        check_span("guard_height_m", self.guard_height_m, 1.0, 4.0)
        check_span("mast_height_m", self.mast_height_m, 1.0, 8.0)
        check_span("fork_height_m", self.fork_height_m, 0.0, 5.0)
        check_range("carry_pallet_probability", self.carry_pallet_probability, 0.0, 1.0)
        _check_colours("liveries", self.liveries)


@dataclass(frozen=True)
class MarkerConfig:
    """Floor markers: white-outlined squares with codes such as "Q63" (thesis § 4.1)."""

    count: IntSpan = (1, 3)
    size_m: Span = (0.3, 0.6)
    distance_m: Span = (1.6, 6.0)
    # Share drawn as a filled white square with dark code instead of an outline.
    filled_probability: float = 0.3
    paint_colours: tuple[Colour, ...] = ((0.95, 0.95, 0.93),)
    # Outline width as a fraction of the marker's side.
    line_fraction: Span = (0.06, 0.12)

    def __post_init__(self) -> None:
        check_span("line_fraction", self.line_fraction, 0.01, 0.45)
        _check_count("count", self.count)
        check_span("size_m", self.size_m, 0.05, 5.0)
        check_span("distance_m", self.distance_m, 0.5, 100.0)
        check_range("filled_probability", self.filled_probability, 0.0, 1.0)
        _check_colours("paint_colours", self.paint_colours)


@dataclass(frozen=True)
class ClutterConfig:
    """Boxes, bins, barrels and crates on the floor (void)."""

    count: IntSpan = (2, 8)
    size_m: Span = (0.25, 1.2)
    distance_m: Span = (1.5, 14.0)
    colours: tuple[Colour, ...] = ((0.7, 0.52, 0.32), (0.2, 0.35, 0.65), (0.15, 0.5, 0.2),
                                   (0.6, 0.6, 0.6), (0.1, 0.1, 0.1), (0.85, 0.3, 0.1))

    def __post_init__(self) -> None:
        _check_count("count", self.count)
        check_span("size_m", self.size_m, 0.02, 5.0)
        check_span("distance_m", self.distance_m, 0.5, 100.0)
        _check_colours("colours", self.colours)


@dataclass(frozen=True)
class LightingConfig:
    """Ambient + one key light (with shadows), exposure, white balance and uneven lighting."""

    ambient: Span = (0.25, 0.5)
    key: Span = (0.5, 0.9)
    key_elevation_deg: Span = (35.0, 85.0)
    exposure: Span = (0.75, 1.25)
    # Per-channel white-balance gain spread (1-sigma, relative).
    white_balance: float = 0.06
    # Amplitude of large-scale brightness variation over the image (relative).
    unevenness: Span = (0.0, 0.3)
    specular: Span = (0.0, 0.5)
    # Key light azimuth (degrees about Z, 0 = along +Y); the default is any direction.
    key_azimuth_deg: Span = (-180.0, 180.0)
    # Colour temperature of the lights in kelvin (None = white light, the default scene).
    colour_temperature_k: Span | None = None
    # Extra directional lights without shadows (domain randomisation), their number and
    # intensity; each gets its own direction and colour temperature.
    extra_lights: IntSpan = (0, 0)
    extra_intensity: Span = (0.1, 0.5)

    def __post_init__(self) -> None:
        check_span("key_azimuth_deg", self.key_azimuth_deg, -360.0, 360.0)
        if self.colour_temperature_k is not None:
            check_span("colour_temperature_k", self.colour_temperature_k, 1500.0, 12000.0)
        _check_count("extra_lights", self.extra_lights, 8)
        check_span("extra_intensity", self.extra_intensity, 0.0, 5.0)
        check_span("ambient", self.ambient, 0.0, 5.0)
        check_span("key", self.key, 0.0, 5.0)
        check_span("key_elevation_deg", self.key_elevation_deg, 5.0, 90.0)
        check_span("exposure", self.exposure, 0.05, 10.0)
        check_range("white_balance", self.white_balance, 0.0, 0.5)
        check_span("unevenness", self.unevenness, 0.0, 1.0)
        check_span("specular", self.specular, 0.0, 2.0)


@dataclass(frozen=True)
class DepthSensorConfig:
    """Time-of-flight depth (Kinect v2, thesis table 3.1): noise, range, missing returns.

    Signal amplitude a = reflectivity · cos(incidence) / distance²; a return needs
    ``min_amplitude`` < a < ``max_amplitude`` (dark, grazing and far surfaces fall below,
    retro-reflective vest stripes saturate above). Specular surfaces lose amplitude away from
    normal incidence. Noise sigma = (``noise_floor_m`` + ``noise_at_1m_m`` · d²) · w with
    w = (1 + sqrt(min_amplitude / a)) / 2: the full value for the weakest valid return, half
    of it for strong ones.
    """

    range_m: Span = (0.5, 5.0)
    noise_floor_m: float = 0.001
    noise_at_1m_m: float = 0.0012
    min_amplitude: float = 0.003
    max_amplitude: float = 4.0
    grazing_limit_deg: float = 84.0
    # Spatially correlated amplitude variation (relative) that makes holes blobby.
    amplitude_variation: float = 0.35
    flying_pixel_probability: float = 0.6
    # A depth step larger than this fraction of the depth counts as an edge.
    edge_jump_fraction: float = 0.08
    # Domain randomisation: the far limit of the range drawn per scene from this span (None =
    # ``range_m[1]``) and a per-scene factor on both noise terms.
    max_range_m: Span | None = None
    noise_scale: Span = (1.0, 1.0)

    def __post_init__(self) -> None:
        if self.max_range_m is not None:
            check_span("max_range_m", self.max_range_m, self.range_m[0], 100.0)
        check_span("noise_scale", self.noise_scale, 0.0, 20.0)
        check_span("range_m", self.range_m, 0.01, 100.0)
        check_range("noise_floor_m", self.noise_floor_m, 0.0, 1.0)
        check_range("noise_at_1m_m", self.noise_at_1m_m, 0.0, 1.0)
        check_range("min_amplitude", self.min_amplitude, 0.0, 100.0)
        check_range("max_amplitude", self.max_amplitude, self.min_amplitude, 1e6)
        check_range("grazing_limit_deg", self.grazing_limit_deg, 0.0, 90.0)
        check_range("amplitude_variation", self.amplitude_variation, 0.0, 5.0)
        check_range("flying_pixel_probability", self.flying_pixel_probability, 0.0, 1.0)
        check_range("edge_jump_fraction", self.edge_jump_fraction, 0.001, 10.0)


@dataclass(frozen=True)
class ColourSensorConfig:
    """RGB sensor: noise (8-bit sigma, plus shot noise), blur (px at 960 wide), vignetting."""

    noise_sigma: Span = (1.0, 4.0)
    shot_noise: Span = (0.0, 0.6)
    blur_sigma_px: Span = (0.0, 1.0)
    motion_blur_px: Span = (0.0, 3.0)
    vignetting: Span = (0.0, 0.35)
    gamma: float = 2.2

    def __post_init__(self) -> None:
        check_span("noise_sigma", self.noise_sigma, 0.0, 50.0)
        check_span("shot_noise", self.shot_noise, 0.0, 5.0)
        check_span("blur_sigma_px", self.blur_sigma_px, 0.0, 20.0)
        check_span("motion_blur_px", self.motion_blur_px, 0.0, 50.0)
        check_span("vignetting", self.vignetting, 0.0, 1.0)
        check_range("gamma", self.gamma, 0.5, 5.0)


@dataclass(frozen=True)
class SequenceConfig:
    """``--sequence``: a smooth trolley trajectory through one scene, people walking."""

    fps: float = 10.0
    speed_m_s: Span = (0.4, 1.0)
    sway_m: Span = (0.0, 0.3)
    yaw_sway_deg: Span = (0.0, 6.0)
    sway_period_s: Span = (6.0, 14.0)

    def __post_init__(self) -> None:
        check_range("fps", self.fps, 0.1, 1000.0)
        check_span("speed_m_s", self.speed_m_s, 0.0, 10.0)
        check_span("sway_m", self.sway_m, 0.0, 5.0)
        check_span("yaw_sway_deg", self.yaw_sway_deg, 0.0, 45.0)
        check_span("sway_period_s", self.sway_period_s, 0.5, 1000.0)


@dataclass(frozen=True)
class ClassAppearanceConfig:
    """Per-object colour randomisation of one class (domain randomisation).

    Every object (instance; for building parts and clutter: every set of parts of one colour)
    gets one draw: its hue rotated by up to ±``hue_deg``, saturation and value multiplied by
    1 ± ``saturation`` / ``value``; with ``random_probability`` its colour is instead replaced
    by a uniformly random one (hue any, saturation and value from ``random_saturation`` /
    ``random_value``), keeping the variation between its parts. All zero = the listed colours.
    """

    hue_deg: float = 0.0
    saturation: float = 0.0
    value: float = 0.0
    random_probability: float = 0.0
    random_saturation: Span = (0.0, 1.0)
    random_value: Span = (0.1, 1.0)

    def __post_init__(self) -> None:
        check_range("hue_deg", self.hue_deg, 0.0, 180.0)
        check_range("saturation", self.saturation, 0.0, 1.0)
        check_range("value", self.value, 0.0, 1.0)
        check_range("random_probability", self.random_probability, 0.0, 1.0)
        check_span("random_saturation", self.random_saturation, 0.0, 1.0)
        check_span("random_value", self.random_value, 0.0, 1.0)

    @property
    def active(self) -> bool:
        """Whether this class's colours are randomised at all."""
        return (self.hue_deg > 0 or self.saturation > 0 or self.value > 0
                or self.random_probability > 0)


@dataclass(frozen=True)
class AppearanceConfig:
    """Colour randomisation per class (``ClassAppearanceConfig``); the default changes nothing."""

    ground: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)
    pallet: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)
    person: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)
    forklift: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)
    marker: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)
    void: ClassAppearanceConfig = field(default_factory=ClassAppearanceConfig)

    @property
    def active(self) -> bool:
        """Whether any class is randomised."""
        return any(getattr(self, name).active for name in
                   ("ground", "pallet", "person", "forklift", "marker", "void"))


@dataclass(frozen=True)
class SceneConfig:
    """A whole scene recipe; ``edgeseg synth --scene`` reads one."""

    name: str = "warehouse"
    description: str = ""
    camera: CameraConfig = field(default_factory=CameraConfig)
    hall: HallConfig = field(default_factory=HallConfig)
    floor: FloorConfig = field(default_factory=FloorConfig)
    pallets: PalletConfig = field(default_factory=PalletConfig)
    persons: PersonConfig = field(default_factory=PersonConfig)
    forklifts: ForkliftConfig = field(default_factory=ForkliftConfig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    depth_sensor: DepthSensorConfig = field(default_factory=DepthSensorConfig)
    colour_sensor: ColourSensorConfig = field(default_factory=ColourSensorConfig)
    sequence: SequenceConfig = field(default_factory=SequenceConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("name: expected a scene name, got ''")


def bundled_scenes() -> list[str]:
    """Names of the scene YAMLs shipped in ``profiles/scenes``."""
    return bundled_names("scenes")


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """A path to an existing scene YAML, or the name of a bundled one (``warehouse``)."""
    found = resolve_bundled(name_or_path, "scenes")
    if found is not None:
        return found
    raise ConfigError(f"scene: expected a scene YAML file or one of {bundled_scenes()}, got "
                      f"{str(name_or_path)!r}")


def scene_from_dict(data: dict[str, Any]) -> SceneConfig:
    """Build a ``SceneConfig`` from plain data (e.g. the copy stored in ``dataset.yaml``)."""
    from edgeseg.config.loader import build_section

    return build_section(SceneConfig, data)


def load_scene(name_or_path: str | Path = "warehouse") -> SceneConfig:
    """Read and validate a scene YAML; missing keys keep the defaults (the default scene)."""
    path = resolve_scene_path(name_or_path)
    text = read_utf8(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    data.setdefault("name", path.stem)
    try:
        return scene_from_dict(data)
    except ConfigError as err:
        raise ConfigError(f"{path.name}: {err}") from None


def scene_to_dict(scene: SceneConfig) -> dict[str, Any]:
    """Plain YAML/JSON data of a scene (tuples become lists); inverse of ``scene_from_dict``."""
    from edgeseg.config.loader import section_to_dict

    return section_to_dict(scene)
