"""Scene sampling: a warehouse hall, its objects, lights and the trolley camera, from a seed.

``sample_layout`` draws everything static once (the building, racks, pallets, forklifts,
clutter, markers) plus people as ``Walker``s; ``SceneLayout.geometry_at(t)`` poses the
walkers at time t and ``camera_at(t, rng)`` gives the trolley camera on its trajectory with
per-frame jitter. Single frames use t = 0 (people frozen mid-stride); ``--sequence`` renders
t = i / fps. World frame: X right, Y along the aisle, Z up, floor at Z = 0, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from edgeseg.data.markers import draw_marker_paint, random_marker_code
from edgeseg.geometry.plane import GroundPlane
from edgeseg.synth.geometry import (
    BOX,
    CYLINDER,
    TEX_EMISSIVE,
    TEX_FLOOR,
    TEX_MARKER,
    GeometryBuilder,
    Material,
    SceneGeometry,
)
from edgeseg.synth.objects import (
    GROUND,
    MARKER,
    VOID,
    PersonStyle,
    add_forklift,
    add_pallet_stack,
    add_person,
    add_rack_row,
    pick_colour,
    sample_person_style,
)
from edgeseg.synth.scene_config import SceneConfig

MARKER_TEXTURE_PX = 96


def _uniform(rng: np.random.Generator, span: tuple[float, float]) -> float:
    return float(rng.uniform(span[0], span[1])) if span[1] > span[0] else float(span[0])


def _integers(rng: np.random.Generator, span: tuple[int, int]) -> int:
    return int(rng.integers(span[0], span[1] + 1))


@dataclass(frozen=True)
class CameraPose:
    """The colour camera in the world: ``rotation`` (3, 3) camera→world (columns: camera x
    right, y down, z forward in world coordinates), ``position`` (3,) metres."""

    position: np.ndarray
    rotation: np.ndarray

    @property
    def ground_plane(self) -> GroundPlane:
        """The floor (world Z = 0) in the camera frame: height = n · p + camera height."""
        normal = self.rotation.T @ np.array([0.0, 0.0, 1.0])
        return GroundPlane(tuple(float(v) for v in normal), float(self.position[2]))


def camera_pose(*, x: float, y: float, height_m: float, yaw_deg: float, pitch_deg: float,
                roll_deg: float) -> CameraPose:
    """Camera at (x, y, height_m) looking along yaw (0 = +Y, positive = towards +X), pitched
    down by ``pitch_deg`` and rolled by ``roll_deg`` about its optical axis."""
    yaw, pitch, roll = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    forward = np.array([math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch),
                        -math.sin(pitch)])
    right0 = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    down0 = np.cross(forward, right0)
    right = math.cos(roll) * right0 + math.sin(roll) * down0
    down = -math.sin(roll) * right0 + math.cos(roll) * down0
    return CameraPose(np.array([x, y, height_m]), np.stack([right, down, forward], axis=1))


@dataclass(frozen=True)
class Lane:
    """A painted floor line: along Y at X = ``offset_m`` (axis "y") or along X at Y = offset."""

    axis: str
    offset_m: float
    width_m: float
    colour: np.ndarray
    dash_m: float = 0.0


@dataclass(frozen=True)
class FloorStyle:
    """The floor's look (its base colour is the floor part's albedo): texture contrast,
    stains, gloss and painted lanes."""

    contrast: float
    stain_strength: float
    gloss: float
    lanes: tuple[Lane, ...]


@dataclass(frozen=True)
class Lighting:
    """Ambient level, key light (direction towards the light, world), exposure and colour."""

    ambient: float
    key: float
    key_direction: np.ndarray
    exposure: float
    white_balance: np.ndarray
    unevenness: float
    specular: float


@dataclass(frozen=True)
class Walker:
    """A person going back and forth between ``start`` and ``end`` (world XY) at ``speed``."""

    style: PersonStyle
    start: np.ndarray
    end: np.ndarray
    speed_m_s: float
    phase0_rad: float
    stride: float
    heading_rad: float
    instance: int

    def pose_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, gait phase) at time ``t_s``."""
        delta = self.end - self.start
        length = float(np.linalg.norm(delta))
        if length < 1e-6 or self.speed_m_s <= 0:
            return float(self.start[0]), float(self.start[1]), self.heading_rad, self.phase0_rad
        travelled = self.speed_m_s * t_s
        lap = travelled % (2 * length)
        forward = lap <= length
        s = lap / length if forward else 2.0 - lap / length
        x, y = self.start + s * delta
        heading = math.atan2(delta[0], delta[1]) if forward else math.atan2(-delta[0], -delta[1])
        # A gait cycle (two steps) covers about 0.8 body heights.
        phase = self.phase0_rad + 2 * math.pi * travelled / (0.8 * self.style.height_m)
        return float(x), float(y), -heading, phase


@dataclass(frozen=True)
class Trajectory:
    """The trolley's path: start mount plus forward speed and a gentle sway (sequences)."""

    x_m: float
    y_m: float
    yaw_deg: float
    height_m: float
    pitch_deg: float
    roll_deg: float
    speed_m_s: float = 0.0
    sway_m: float = 0.0
    yaw_sway_deg: float = 0.0
    period_s: float = 10.0

    def mount_at(self, t_s: float) -> tuple[float, float, float]:
        """(x, y, yaw_deg) at time ``t_s``."""
        w = 2 * math.pi * t_s / self.period_s
        yaw = self.yaw_deg + self.yaw_sway_deg * math.sin(w + 1.0)
        return (self.x_m + self.sway_m * math.sin(w), self.y_m + self.speed_m_s * t_s, yaw)


@dataclass
class SceneLayout:
    """A sampled scene; static geometry is built once and reused for every frame."""

    config: SceneConfig
    static: SceneGeometry
    walkers: list[Walker]
    trajectory: Trajectory
    floor: FloorStyle
    lighting: Lighting
    marker_paints: list[np.ndarray]
    ceiling_height_m: float
    codes: list[str] = field(default_factory=list)

    def geometry_at(self, t_s: float) -> SceneGeometry:
        """The whole scene at time ``t_s`` (static parts + people posed)."""
        if not self.walkers:
            return self.static
        builder = GeometryBuilder()
        for walker in self.walkers:
            x, y, heading, phase = walker.pose_at(t_s)
            add_person(builder, walker.style, x=x, y=y, heading_rad=heading, phase_rad=phase,
                       stride=walker.stride, instance=walker.instance)
        return concatenate_geometry(self.static, builder.build())

    def camera_at(self, t_s: float, rng: np.random.Generator) -> CameraPose:
        """The trolley camera at ``t_s`` with the per-frame jitter drawn from ``rng``."""
        cam = self.config.camera
        x, y, yaw = self.trajectory.mount_at(t_s)
        return camera_pose(
            x=x, y=y, yaw_deg=yaw,
            height_m=self.trajectory.height_m + cam.jitter_height_m * rng.standard_normal(),
            pitch_deg=self.trajectory.pitch_deg + cam.jitter_pitch_deg * rng.standard_normal(),
            roll_deg=self.trajectory.roll_deg + cam.jitter_roll_deg * rng.standard_normal())


def concatenate_geometry(a: SceneGeometry, b: SceneGeometry) -> SceneGeometry:
    """One scene holding both (b's triangles and parts renumbered after a's)."""
    fields = {}
    for name in SceneGeometry.__dataclass_fields__:
        va, vb = getattr(a, name), getattr(b, name)
        if name == "triangles":
            vb = vb + np.uint32(a.vertices.shape[0])
        elif name == "triangle_part":
            vb = vb + np.int32(a.num_parts)
        fields[name] = np.concatenate([va, vb])
    return SceneGeometry(**fields)


class _FloorPlan:
    """Free floor space: rectangle bounds and circular footprints already taken."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float]) -> None:
        self.x_range, self.y_range = x_range, y_range
        self.taken: list[tuple[float, float, float]] = []

    def free(self, x: float, y: float, radius: float, margin: float = 0.15) -> bool:
        if not (self.x_range[0] + radius <= x <= self.x_range[1] - radius
                and self.y_range[0] + radius <= y <= self.y_range[1] - radius):
            return False
        return all(math.hypot(x - tx, y - ty) >= radius + tr + margin for tx, ty, tr in self.taken)

    def take(self, x: float, y: float, radius: float) -> None:
        self.taken.append((x, y, radius))


def sample_layout(config: SceneConfig, rng: np.random.Generator, *,
                  duration_s: float = 0.0) -> SceneLayout:
    """Draw a scene. ``duration_s`` > 0 makes a sequence scene: the trolley moves forward
    for that long, objects line the way and people walk."""
    hall, cam = config.hall, config.camera
    sequence = duration_s > 0
    open_hall = rng.random() < hall.open_hall_probability
    width = _uniform(rng, hall.open_hall_width_m if open_hall else hall.aisle_width_m)
    half = width / 2
    ceiling = _uniform(rng, hall.ceiling_height_m)
    # The trolley mount (fixed per scene; thesis § 4.1: "approximately constant height").
    speed = _uniform(rng, config.sequence.speed_m_s) if sequence else 0.0
    trajectory = Trajectory(
        x_m=_uniform(rng, cam.lateral_fraction) * half * (0.5 if open_hall else 1.0), y_m=0.0,
        yaw_deg=_uniform(rng, cam.yaw_deg) * (0.3 if sequence else 1.0),
        height_m=_uniform(rng, cam.height_m), pitch_deg=_uniform(rng, cam.pitch_deg),
        roll_deg=_uniform(rng, cam.roll_deg), speed_m_s=speed,
        sway_m=_uniform(rng, config.sequence.sway_m) if sequence else 0.0,
        yaw_sway_deg=_uniform(rng, config.sequence.yaw_sway_deg) if sequence else 0.0,
        period_s=_uniform(rng, config.sequence.sway_period_s))
    travel = speed * duration_s
    end_y = max(_uniform(rng, hall.end_wall_distance_m), travel + 12.0)
    start_y = -6.0
    rack_depth = _uniform(rng, hall.rack_depth_m)
    outer = half + rack_depth + 1.5
    builder = GeometryBuilder()

    # Floor (ground): the top face of a slab at Z = 0.
    floor_len = end_y - start_y + 2
    builder.add(BOX, centres=(0.0, (start_y + end_y) / 2, -0.1), sizes=(2 * outer + 4, floor_len, 0.2),
                material=Material(albedo=pick_colour(rng, config.floor.colours), texture=TEX_FLOOR),
                class_id=GROUND)
    # Walls and ceiling (void); their textures use world coordinates.
    walls = [((0.0, end_y + 0.15, ceiling / 2), (2 * outer + 4, 0.3, ceiling)),
             ((0.0, start_y - 0.15, ceiling / 2), (2 * outer + 4, 0.3, ceiling)),
             ((-outer - 0.15, (start_y + end_y) / 2, ceiling / 2), (0.3, floor_len, ceiling)),
             ((outer + 0.15, (start_y + end_y) / 2, ceiling / 2), (0.3, floor_len, ceiling))]
    builder.add(BOX, centres=np.array([w[0] for w in walls]), sizes=np.array([w[1] for w in walls]),
                material=Material(albedo=pick_colour(rng, hall.wall_colours), tex_scale_m=2.0,
                                  contrast=0.06), class_id=VOID)
    builder.add(BOX, centres=(0.0, (start_y + end_y) / 2, ceiling + 0.15),
                sizes=(2 * outer + 4, floor_len, 0.3),
                material=Material(albedo=pick_colour(rng, hall.ceiling_colours), contrast=0.05),
                class_id=VOID)
    lamp_y = np.arange(start_y + 2.0, end_y, rng.uniform(4.0, 7.0))
    lamp_x = (-half * 0.5, half * 0.5)
    lamps = np.array([(x, y, ceiling - 0.4) for x in lamp_x for y in lamp_y])
    if lamps.size:
        builder.add(BOX, centres=lamps, sizes=(0.25, 1.4, 0.08),
                    material=Material(albedo=np.array([1.0, 0.98, 0.92]), texture=TEX_EMISSIVE,
                                      nir_gain=0.5), class_id=VOID)
    # Racks along both sides of an aisle (and sometimes along an open hall's walls).
    wood_c, load_c = config.pallets.wood_colours, config.pallets.load_colours
    for side in (-1.0, 1.0):
        if rng.random() < hall.rack_probability * (0.5 if open_hall else 1.0):
            add_rack_row(builder, rng, front_x=side * half, side=side,
                         y_range=(start_y + 1.0 + rng.uniform(0, 2), end_y - rng.uniform(0.5, 4)),
                         depth_m=rack_depth, bay_m=_uniform(rng, hall.rack_bay_width_m),
                         levels=max(1, _integers(rng, hall.rack_levels)),
                         level_m=_uniform(rng, hall.rack_level_height_m),
                         fill_probability=hall.rack_fill_probability,
                         upright=pick_colour(rng, hall.upright_colours),
                         beam=pick_colour(rng, hall.beam_colours), wood_colours=wood_c,
                         load_colours=load_c)

    plan = _FloorPlan((-half + 0.1, half - 0.1), (start_y + 0.5, end_y - 0.5))
    plan.take(trajectory.x_m, trajectory.y_m, 0.9)  # the trolley itself
    hfov = 2 * math.atan(cam.width / 2 / cam.fx)

    def candidate(distance_m: tuple[float, float]) -> tuple[float, float]:
        if sequence:  # anywhere along the way, beside the trolley's path
            y = rng.uniform(trajectory.y_m + distance_m[0], trajectory.y_m + travel + distance_m[1])
            x = rng.uniform(-half, half)
            return x, y
        r = _uniform(rng, distance_m)
        bearing = math.radians(trajectory.yaw_deg) + rng.uniform(-0.45, 0.45) * hfov
        return trajectory.x_m + r * math.sin(bearing), trajectory.y_m + r * math.cos(bearing)

    def corridor_ok(x: float, radius: float) -> bool:
        return not sequence or abs(x - trajectory.x_m) >= radius + trajectory.sway_m + 0.8

    def place(radius: float, distance_m: tuple[float, float], tries: int = 30
              ) -> tuple[float, float] | None:
        for _ in range(tries):
            x, y = candidate(distance_m)
            if plan.free(x, y, radius) and corridor_ok(x, radius):
                plan.take(x, y, radius)
                return x, y
        return None

    pal, fl = config.pallets, config.forklifts
    scale = 1.0 + travel / 8.0  # sequences cover more floor: proportionally more objects
    for _ in range(int(round(_integers(rng, fl.count) * scale))):
        # Mostly driving along the aisle. The footprint is a row of discs from the
        # counterweight (1.25 m behind the centre) to the fork tips (2.6 m ahead).
        yaw = float(rng.choice([-np.pi / 2, np.pi / 2]) + rng.normal(0, 0.25)) \
            if rng.random() < 0.7 else float(rng.uniform(-np.pi, np.pi))
        axis = np.array([math.cos(yaw), math.sin(yaw)])
        offsets = np.linspace(-1.25 + 0.65, 2.6 - 0.65, 4)
        for _ in range(30):
            x, y = candidate(fl.distance_m)
            discs = [(x + o * axis[0], y + o * axis[1]) for o in offsets]
            if all(plan.free(dx, dy, 0.65) and corridor_ok(dx, 0.65) for dx, dy in discs):
                for dx, dy in discs:
                    plan.take(dx, dy, 0.65)
                add_forklift(builder, rng, fl, x=x, y=y, yaw=yaw, load_colours=load_c,
                             wood_colours=wood_c)
                break
    for _ in range(int(round(_integers(rng, pal.count) * scale))):
        spot = place(0.75, pal.distance_m)
        if spot is not None:
            load = _uniform(rng, pal.load_height_m) if rng.random() < pal.loaded_probability else 0
            add_pallet_stack(builder, rng, x=spot[0], y=spot[1], z=0.0,
                             yaw=float(rng.choice([0.0, np.pi / 2]) + rng.normal(0, 0.15)),
                             count=_integers(rng, pal.stack_size), wood=pick_colour(rng, wood_c),
                             load_height_m=load, load_colours=load_c)
    _add_clutter(builder, rng, config, place, scale)
    codes, paints = _add_markers(builder, rng, config, place, scale)
    walkers = _sample_walkers(rng, config, builder, plan, candidate, corridor_ok, trajectory,
                              duration_s, scale)
    floor = _sample_floor(rng, config, half, open_hall, start_y, end_y)
    lighting = _sample_lighting(rng, config)
    return SceneLayout(config=config, static=builder.build(), walkers=walkers,
                       trajectory=trajectory, floor=floor, lighting=lighting,
                       marker_paints=paints, ceiling_height_m=ceiling, codes=codes)


def _add_clutter(builder: GeometryBuilder, rng: np.random.Generator, config: SceneConfig,
                 place, scale: float) -> None:
    cl = config.clutter
    for _ in range(int(round(_integers(rng, cl.count) * scale))):
        size = _uniform(rng, cl.size_m)
        spot = place(0.6 * size + 0.05, cl.distance_m)
        if spot is None:
            continue
        colour = pick_colour(rng, cl.colours)
        x, y = spot
        kind = rng.random()
        if kind < 0.3:  # barrel
            h = size * rng.uniform(1.0, 1.6)
            builder.add(CYLINDER, centres=(x, y, h / 2), sizes=(size * 0.8, size * 0.8, h),
                        material=Material(albedo=colour, contrast=0.05, specular=0.3),
                        class_id=VOID)
        else:  # boxes, bins, crates, possibly stacked
            layers = int(rng.integers(1, 4))
            z = 0.0
            for _ in range(layers):
                sx, sy, sz = size * rng.uniform(0.6, 1.0, 3)
                builder.add(BOX, centres=(x + rng.normal(0, 0.03), y + rng.normal(0, 0.03),
                                          z + sz / 2), sizes=(sx, sy, sz),
                            material=Material(albedo=np.clip(colour * rng.uniform(0.8, 1.1), 0, 1),
                                              contrast=0.08, tex_scale_m=0.4),
                            class_id=VOID)
                z += sz
                size *= 0.9


def _add_markers(builder: GeometryBuilder, rng: np.random.Generator, config: SceneConfig,
                 place, scale: float) -> tuple[list[str], list[np.ndarray]]:
    mk = config.markers
    codes, paints = [], []
    for _ in range(int(round(_integers(rng, mk.count) * scale))):
        size = _uniform(rng, mk.size_m)
        spot = place(0.72 * size, mk.distance_m)
        if spot is None:
            continue
        code = random_marker_code(rng)
        filled = bool(rng.random() < mk.filled_probability)
        codes.append(code)
        paints.append(draw_marker_paint(code, MARKER_TEXTURE_PX, filled=filled,
                                        line_fraction=rng.uniform(0.06, 0.12)))
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        # A 2 mm decal on the floor: its own part, textured by the paint image.
        builder.add(BOX, centres=(spot[0], spot[1], 0.001), sizes=(size, size, 0.002),
                    rotations=np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
                    material=Material(albedo=pick_colour(rng, mk.paint_colours), texture=TEX_MARKER,
                                      tex_scale_m=size, marker=len(paints) - 1),
                    class_id=MARKER)
    return codes, paints


def _sample_walkers(rng: np.random.Generator, config: SceneConfig, builder: GeometryBuilder,
                    plan: _FloorPlan, candidate, corridor_ok, trajectory: Trajectory,
                    duration_s: float, scale: float) -> list[Walker]:
    pc = config.persons
    walkers = []
    for _ in range(int(round(_integers(rng, pc.count) * scale))):
        style = sample_person_style(rng, pc)
        for _ in range(30):
            x, y = candidate(pc.distance_m)
            if not plan.free(x, y, 0.35):
                continue
            start = np.array([x, y])
            speed = 0.0
            end = start
            if duration_s > 0:
                speed = _uniform(rng, pc.walk_speed_m_s)
                direction = rng.uniform(-np.pi, np.pi)
                length = rng.uniform(2.0, 8.0)
                end = start + length * np.array([math.sin(direction), math.cos(direction)])
                path = start + np.linspace(0, 1, 12)[:, None] * (end - start)
                if not all(plan.free(px, py, 0.35) for px, py in path):
                    continue
                # Keep 1.2 m from the trolley at every moment.
                times = np.linspace(0, duration_s, 40)
                ok = True
                for t in times:
                    wx, wy, _, _ = Walker(style, start, end, speed, 0, 0, 0, 0).pose_at(t)
                    cx, cy, _ = trajectory.mount_at(t)
                    if math.hypot(wx - cx, wy - cy) < 1.2:
                        ok = False
                        break
                if not ok:
                    continue
            elif not corridor_ok(x, 0.35):
                continue
            plan.take(x, y, 0.35)
            walkers.append(Walker(style=style, start=start, end=end, speed_m_s=speed,
                                  phase0_rad=float(rng.uniform(0, 2 * np.pi)),
                                  stride=_uniform(rng, pc.stride) if speed == 0 else 1.0,
                                  heading_rad=float(rng.uniform(-np.pi, np.pi)),
                                  instance=builder.new_instance()))
            break
    return walkers


def _sample_floor(rng: np.random.Generator, config: SceneConfig, half: float, open_hall: bool,
                  start_y: float, end_y: float) -> FloorStyle:
    fc = config.floor
    lanes = []
    for side in (-1.0, 1.0):
        if rng.random() < fc.lane_probability:
            lanes.append(Lane("y", side * (half - rng.uniform(0.15, 0.6)),
                              _uniform(rng, fc.lane_width_m), pick_colour(rng, fc.lane_colours),
                              dash_m=0.0 if rng.random() < 0.7 else rng.uniform(0.5, 1.5)))
    if open_hall and rng.random() < fc.lane_probability:
        y = rng.uniform(start_y + 4, end_y - 2)
        colour = pick_colour(rng, fc.lane_colours)
        width = _uniform(rng, fc.lane_width_m)
        lanes += [Lane("x", y, width, colour), Lane("x", y + rng.uniform(1.0, 2.0), width, colour)]
    return FloorStyle(contrast=_uniform(rng, fc.texture_contrast),
                      stain_strength=_uniform(rng, fc.stain_strength), gloss=_uniform(rng, fc.gloss),
                      lanes=tuple(lanes))


def _sample_lighting(rng: np.random.Generator, config: SceneConfig) -> Lighting:
    lc = config.lighting
    elevation = math.radians(_uniform(rng, lc.key_elevation_deg))
    azimuth = rng.uniform(-np.pi, np.pi)
    direction = np.array([math.cos(elevation) * math.sin(azimuth),
                          math.cos(elevation) * math.cos(azimuth), math.sin(elevation)])
    wb = np.clip(1.0 + lc.white_balance * rng.standard_normal(3), 0.5, 1.5)
    return Lighting(ambient=_uniform(rng, lc.ambient), key=_uniform(rng, lc.key),
                    key_direction=direction, exposure=_uniform(rng, lc.exposure),
                    white_balance=wb / wb.mean(), unevenness=_uniform(rng, lc.unevenness),
                    specular=_uniform(rng, lc.specular))


__all__ = ["CameraPose", "SceneLayout", "Walker", "camera_pose", "concatenate_geometry",
           "sample_layout"]
