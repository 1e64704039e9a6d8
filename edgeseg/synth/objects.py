"""Warehouse objects built from primitives: EUR pallets, loads, people, forklifts, racks, markers.

Each builder adds parts to a ``GeometryBuilder`` with their class and material. Object
frames: x right/forward as documented per builder, Z up, origin on the floor, metres.
Class ids follow ``CLASS_NAMES`` (the thesis's label set, thesis § 4.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.config.schema import DEFAULT_CLASS_NAMES
from edgeseg.synth.geometry import (
    BOX,
    CYLINDER,
    SPHERE,
    TEX_HIVIS,
    TEX_NOISE,
    TEX_WOOD,
    GeometryBuilder,
    Material,
    axis_rotation,
    yaw_rotation,
)
from edgeseg.synth.scene_config import Colour, ForkliftConfig, PersonConfig

CLASS_NAMES = DEFAULT_CLASS_NAMES
GROUND, PALLET, PERSON, FORKLIFT, MARKER, VOID = range(6)

# EUR pallet (EN 13698-1): 1200 x 800 x 144 mm. Boards 22 mm, blocks 78 mm high.
PALLET_LENGTH_M, PALLET_WIDTH_M, PALLET_HEIGHT_M = 1.2, 0.8, 0.144


def _eur_template() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (20, 3), sizes (20, 3), yaw (20,)) of the boards and blocks, pallet frame.

    Pallet frame: x along the 1.2 m side, y along the 0.8 m side, z up from the floor.
    Local x of every board is its length (grain direction).
    """
    centres, sizes, yaws = [], [], []
    xs = (-0.6 + 0.0725, 0.0, 0.6 - 0.0725)
    ys_outer = (-0.4 + 0.05, 0.0, 0.4 - 0.05)
    widths_outer = (0.1, 0.145, 0.1)
    for y, w in zip(ys_outer, widths_outer):  # 3 bottom boards along x
        centres.append((0.0, y, 0.011))
        sizes.append((1.2, w, 0.022))
        yaws.append(0.0)
    for x in xs:  # 9 blocks
        for y, w in zip(ys_outer, widths_outer):
            centres.append((x, y, 0.022 + 0.039))
            sizes.append((0.145, w, 0.078))
            yaws.append(0.0)
    for x in xs:  # 3 cross boards along y (local x = world y: yaw 90°)
        centres.append((x, 0.0, 0.1 + 0.011))
        sizes.append((0.8, 0.145, 0.022))
        yaws.append(np.pi / 2)
    for y, w in zip((-0.3275, -0.164, 0.0, 0.164, 0.3275), (0.145, 0.1, 0.145, 0.1, 0.145)):
        centres.append((0.0, y, 0.122 + 0.011))  # 5 top deck boards along x
        sizes.append((1.2, w, 0.022))
        yaws.append(0.0)
    return np.array(centres), np.array(sizes), np.array(yaws)


_EUR = _eur_template()


def _tint(rng: np.random.Generator, colour: Colour | np.ndarray, spread: float, n: int
          ) -> np.ndarray:
    """``n`` copies of ``colour`` with brightness jitter (relative ``spread``), in [0, 1]."""
    base = np.asarray(colour, np.float64)
    gain = 1.0 + spread * rng.standard_normal((n, 1))
    return np.clip(base[None, :] * gain, 0.0, 1.0)


def pick_colour(rng: np.random.Generator, colours: tuple[Colour, ...]) -> np.ndarray:
    """One of ``colours`` at random, as a float64 (3,) array."""
    return np.asarray(colours[int(rng.integers(0, len(colours)))], np.float64)


def add_pallets(builder: GeometryBuilder, rng: np.random.Generator, *, positions: np.ndarray,
                yaws: np.ndarray, wood: np.ndarray) -> list[int]:
    """Add N EUR pallets; returns their instance ids.

    positions: (N, 3) centre of each pallet's bottom face, world metres; yaws: (N,) radians
    (pallet x = 1.2 m side); wood: (N, 3) base wood colour per pallet.
    """
    positions = np.atleast_2d(positions)
    n = positions.shape[0]
    if n == 0:
        return []
    t_centres, t_sizes, t_yaws = _EUR
    k = t_centres.shape[0]
    r_pallet = yaw_rotation(yaws)  # (N, 3, 3)
    centres = np.einsum("nij,kj->nki", r_pallet, t_centres) + positions[:, None, :]
    rotations = np.einsum("nij,kjl->nkil", r_pallet, yaw_rotation(t_yaws))
    instances = np.array([builder.new_instance() for _ in range(n)], np.int32)
    albedo = wood[:, None, :] * (1.0 + 0.1 * rng.standard_normal((n, k, 1)))
    # Some boards are replacements: noticeably lighter or darker than their neighbours.
    swap = rng.random((n, k, 1)) < 0.12
    albedo = np.where(swap, albedo * rng.uniform(0.7, 1.25, (n, k, 1)), albedo)
    material = Material(albedo=np.clip(albedo, 0, 1).reshape(-1, 3), texture=TEX_WOOD,
                        tex_scale_m=rng.uniform(0.35, 0.7, n * k), contrast=0.22, nir_gain=1.1)
    builder.add(BOX, centres=centres.reshape(-1, 3), sizes=np.tile(t_sizes, (n, 1)),
                rotations=rotations.reshape(-1, 3, 3), material=material, class_id=PALLET,
                instance=np.repeat(instances, k))
    return [int(i) for i in instances]


def add_loads(builder: GeometryBuilder, rng: np.random.Generator, *, positions: np.ndarray,
              yaws: np.ndarray, heights_m: np.ndarray, colours: tuple[Colour, ...]) -> None:
    """Goods on pallets (void): shrink-wrapped blocks or stacks of cartons.

    positions: (N, 3) centre of each load's bottom face (a pallet's top), world metres;
    yaws: (N,) pallet yaw; heights_m: (N,) load heights.
    """
    positions = np.atleast_2d(positions)
    yaws, heights = np.atleast_1d(yaws), np.atleast_1d(heights_m)
    n = positions.shape[0]
    if n == 0:
        return
    palette = np.asarray(colours, np.float64)
    base = palette[rng.integers(0, len(colours), n)]
    wrapped = rng.random(n) < 0.4
    rotations = yaw_rotation(yaws)
    centres, sizes, rots, albedo, spec, scale, contrast = [], [], [], [], [], [], []
    w = np.flatnonzero(wrapped)
    if w.size:  # one wrapped block per pallet, glossy
        centres.append(positions[w] + np.stack([np.zeros(w.size), np.zeros(w.size), heights[w] / 2],
                                               1))
        sizes.append(np.stack([rng.uniform(1.05, 1.2, w.size), rng.uniform(0.7, 0.8, w.size),
                               heights[w]], 1))
        rots.append(rotations[w])
        albedo.append(base[w])
        spec.append(rng.uniform(0.3, 0.7, w.size))
        scale.append(np.full(w.size, 0.8))
        contrast.append(np.full(w.size, 0.06))
    c = np.flatnonzero(~wrapped)
    if c.size:  # a grid of nx x ny cartons per layer, vectorised over all pallets
        nx, ny = rng.integers(1, 4, c.size), rng.integers(1, 3, c.size)
        layers = np.maximum(1, np.round(heights[c] / rng.uniform(0.25, 0.45, c.size))).astype(int)
        counts = nx * ny * layers
        owner = np.repeat(np.arange(c.size), counts)
        k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        ox, oy = nx[owner], ny[owner]
        bx, by, bz = 1.18 / ox, 0.78 / oy, heights[c][owner] / layers[owner]
        local = np.stack([(k % ox + 0.5) * bx - 0.59, ((k // ox) % oy + 0.5) * by - 0.39,
                          (k // (ox * oy) + 0.5) * bz], axis=1)
        rot = rotations[c][owner]
        centres.append(positions[c][owner] + np.einsum("nij,nj->ni", rot, local))
        sizes.append(np.stack([bx * 0.97, by * 0.97, bz * 0.98], axis=1))
        rots.append(rot)
        albedo.append(base[c][owner] * rng.uniform(0.85, 1.1, (owner.size, 1)))
        spec.append(np.full(owner.size, 0.02))
        scale.append(np.full(owner.size, 0.4))
        contrast.append(np.full(owner.size, 0.08))
    builder.add(BOX, centres=np.concatenate(centres), sizes=np.concatenate(sizes),
                rotations=np.concatenate(rots),
                material=Material(albedo=np.clip(np.concatenate(albedo), 0, 1),
                                  tex_scale_m=np.concatenate(scale),
                                  contrast=np.concatenate(contrast), specular=np.concatenate(spec)),
                class_id=VOID)


def add_pallet_stack(builder: GeometryBuilder, rng: np.random.Generator, *, x: float, y: float,
                     z: float, yaw: float, count: int, wood: np.ndarray, load_height_m: float,
                     load_colours: tuple[Colour, ...]) -> float:
    """A stack of ``count`` pallets at (x, y) on height z, optionally loaded on top.

    Returns the stack's top height (including the load), metres.
    """
    positions = np.array([[x, y, z + i * PALLET_HEIGHT_M] for i in range(count)])
    jitter = rng.normal(0.0, 0.015, (count, 3))
    jitter[:, 2] = 0.0
    jitter[0] = 0.0
    add_pallets(builder, rng, positions=positions + jitter,
                yaws=yaw + rng.normal(0, 0.02, count) * (np.arange(count) > 0),
                wood=_tint(rng, wood, 0.06, count))
    top = z + count * PALLET_HEIGHT_M
    if load_height_m > 0:
        add_loads(builder, rng, positions=np.array([[x, y, top]]), yaws=np.array([yaw]),
                  heights_m=np.array([load_height_m]), colours=load_colours)
        top += load_height_m
    return top


@dataclass(frozen=True)
class PersonStyle:
    """What stays fixed about a person while they walk: size and clothing."""

    height_m: float
    shirt: np.ndarray
    trousers: np.ndarray
    skin: np.ndarray
    shoes: np.ndarray
    vest: np.ndarray | None
    helmet: np.ndarray | None
    long_sleeves: bool
    arm_raise_rad: float


def sample_person_style(rng: np.random.Generator, config: PersonConfig) -> PersonStyle:
    """Draw a person's size and clothing from the scene's ranges."""
    vest = pick_colour(rng, config.hivis_colours) if rng.random() < config.hivis_probability \
        else None
    helmet = None
    if rng.random() < config.helmet_probability:
        helmet = np.array([(0.95, 0.95, 0.92), (0.95, 0.8, 0.1), (0.9, 0.4, 0.05),
                           (0.2, 0.35, 0.75)][int(rng.integers(0, 4))])
    return PersonStyle(
        height_m=float(rng.uniform(*config.height_m)),
        shirt=pick_colour(rng, config.clothing_colours) * rng.uniform(0.8, 1.15),
        trousers=pick_colour(rng, config.clothing_colours) * rng.uniform(0.7, 1.0),
        skin=pick_colour(rng, config.skin_colours),
        shoes=np.array([0.08, 0.08, 0.09]) * rng.uniform(0.6, 2.0),
        vest=vest, helmet=helmet, long_sleeves=bool(rng.random() < 0.6),
        arm_raise_rad=float(rng.uniform(0.6, 1.4)) if rng.random() < 0.2 else 0.0)


def add_person(builder: GeometryBuilder, style: PersonStyle, *, x: float, y: float,
               heading_rad: float, phase_rad: float, stride: float, instance: int) -> None:
    """An articulated person standing or walking at (x, y), facing ``heading_rad``.

    Person frame: x to the person's right, y forward, z up. The walking cycle swings hips,
    knees, shoulders and elbows with amplitude ``stride`` (0 = standing); the lower foot is
    put on the floor.
    """
    h = style.height_m
    hip_z, shoulder_z = 0.53 * h, 0.815 * h
    segments: list[tuple[np.ndarray, np.ndarray, float, np.ndarray, int]] = []  # a, b, diam, rgb
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []  # centre, size, rgb, tex
    spheres: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # centre, size, rgb
    feet = []
    for side, offset in ((-1.0, 0.0), (1.0, np.pi)):
        swing = stride * 0.42 * np.sin(phase_rad + offset)
        knee_flex = stride * 0.65 * max(0.0, np.sin(phase_rad + offset + 1.3)) + 0.03
        hip = np.array([side * 0.055 * h, 0.0, hip_z])
        thigh = np.array([0.0, np.sin(swing), -np.cos(swing)])
        knee = hip + 0.245 * h * thigh
        shin = np.array([0.0, np.sin(swing - knee_flex), -np.cos(swing - knee_flex)])
        ankle = knee + 0.245 * h * shin
        segments.append((hip, knee, 0.078 * h, style.trousers, TEX_NOISE))
        segments.append((knee, ankle, 0.056 * h, style.trousers, TEX_NOISE))
        feet.append(ankle)
        boxes.append((ankle + np.array([0.0, 0.045 * h, -0.02 * h]),
                      np.array([0.055 * h, 0.15 * h, 0.04 * h]), style.shoes, TEX_NOISE))
        arm_swing = -stride * 0.35 * np.sin(phase_rad + offset)
        if side > 0:
            arm_swing += style.arm_raise_rad  # carrying or pointing: the right arm forward
        shoulder = np.array([side * 0.12 * h, 0.0, shoulder_z - 0.025 * h])
        upper = np.array([side * 0.12, np.sin(arm_swing), -np.cos(arm_swing)])
        upper /= np.linalg.norm(upper)
        elbow = shoulder + 0.16 * h * upper
        forearm = arm_swing + 0.25 + 0.35 * stride  # elbows bend forward
        fore = np.array([side * 0.05, np.sin(forearm), -np.cos(forearm)])
        fore /= np.linalg.norm(fore)
        wrist = elbow + 0.145 * h * fore
        sleeve = style.shirt if style.long_sleeves else style.skin
        segments.append((shoulder, elbow, 0.05 * h, style.shirt, TEX_NOISE))
        segments.append((elbow, wrist, 0.04 * h, sleeve, TEX_NOISE))
        spheres.append((wrist + 0.025 * h * fore, np.full(3, 0.05 * h), style.skin))
        spheres.append((shoulder, np.full(3, 0.062 * h), style.shirt))
    torso_h = shoulder_z - hip_z
    torso_colour = style.vest if style.vest is not None else style.shirt
    boxes.append((np.array([0.0, 0.0, hip_z + 0.5 * torso_h]),
                  np.array([0.22 * h, 0.12 * h, torso_h]), torso_colour,
                  TEX_HIVIS if style.vest is not None else TEX_NOISE))
    boxes.append((np.array([0.0, 0.0, hip_z + 0.01 * h]), np.array([0.19 * h, 0.11 * h, 0.09 * h]),
                  style.trousers, TEX_NOISE))
    segments.append((np.array([0.0, 0.0, shoulder_z - 0.01 * h]),
                     np.array([0.0, 0.0, 0.87 * h]), 0.05 * h, style.skin, TEX_NOISE))
    spheres.append((np.array([0.0, 0.005 * h, 0.925 * h]), np.array([0.09, 0.11, 0.125]) * h,
                    style.skin))
    if style.helmet is not None:
        spheres.append((np.array([0.0, 0.005 * h, 0.955 * h]), np.array([0.105, 0.125, 0.08]) * h,
                        style.helmet))
    lift = -min(f[2] for f in feet) + 0.04 * h  # lower foot sole on the floor
    r = yaw_rotation(heading_rad)
    origin = np.array([x, y, lift])

    def to_world(p: np.ndarray) -> np.ndarray:
        return r @ p + origin

    a = np.array([to_world(s[0]) for s in segments])
    b = np.array([to_world(s[1]) for s in segments])
    lengths = np.linalg.norm(b - a, axis=1)
    diam = np.array([s[2] for s in segments])
    builder.add(CYLINDER, centres=(a + b) / 2, sizes=np.stack([diam, diam, lengths], 1),
                rotations=axis_rotation(b - a),
                material=Material(albedo=np.clip([s[3] for s in segments], 0, 1), tex_scale_m=0.15,
                                  contrast=0.06), class_id=PERSON, instance=instance)
    builder.add(BOX, centres=np.array([to_world(bx[0]) for bx in boxes]),
                sizes=np.array([bx[1] for bx in boxes]), rotations=r,
                material=Material(albedo=np.clip([bx[2] for bx in boxes], 0, 1),
                                  texture=np.array([bx[3] for bx in boxes]), tex_scale_m=0.2,
                                  contrast=0.07), class_id=PERSON, instance=instance)
    builder.add(SPHERE, centres=np.array([to_world(s[0]) for s in spheres]),
                sizes=np.array([s[1] for s in spheres]), rotations=r,
                material=Material(albedo=np.clip([s[2] for s in spheres], 0, 1), tex_scale_m=0.2,
                                  contrast=0.04, specular=0.1), class_id=PERSON, instance=instance)


def add_forklift(builder: GeometryBuilder, rng: np.random.Generator, config: ForkliftConfig, *,
                 x: float, y: float, yaw: float, load_colours: tuple[Colour, ...],
                 wood_colours: tuple[Colour, ...]) -> float:
    """A counterbalance forklift centred at (x, y), forks pointing along ``yaw`` (local +x).

    Local frame: x forward (towards the forks), y left, z up. Returns the reach from the
    centre to the fork tips, metres (for placement).
    """
    length = float(rng.uniform(*config.length_m))
    width = float(rng.uniform(*config.width_m))
    guard_h = float(rng.uniform(*config.guard_height_m))
    mast_h = float(rng.uniform(*config.mast_height_m))
    fork_h = float(rng.uniform(*config.fork_height_m))
    livery = pick_colour(rng, config.liveries)
    dark = np.array([0.09, 0.09, 0.1]) * rng.uniform(0.8, 1.6)
    guard_colour = dark if rng.random() < 0.6 else livery
    r = yaw_rotation(yaw)
    origin = np.array([x, y, 0.0])
    inst = builder.new_instance()
    half_l, half_w = length / 2, width / 2
    body: list[tuple[tuple, tuple, np.ndarray, float]] = [  # centre, size, colour, specular
        ((0.05, 0.0, 0.4), (length - 0.1, width, 0.5), livery, 0.35),
        ((-half_l + 0.25, 0.0, 0.62), (0.5, width * 0.98, 0.9), livery * 0.9, 0.35),
        ((-0.2, 0.0, 0.78), (0.45, 0.45, 0.12), dark, 0.05),
        ((-0.42, 0.0, 1.0), (0.08, 0.45, 0.45), dark, 0.05),
        ((0.25, 0.0, 0.85), (0.35, width * 0.7, 0.4), livery, 0.35),
    ]
    post_x = (-half_l + 0.45, half_l - 0.35)
    for px in post_x:
        for py in (-half_w + 0.06, half_w - 0.06):
            body.append(((px, py, (0.65 + guard_h) / 2), (0.07, 0.07, guard_h - 0.65), guard_colour,
                         0.2))
    roof_len = post_x[1] - post_x[0] + 0.07
    for py in (-half_w + 0.06, half_w - 0.06):
        body.append((((post_x[0] + post_x[1]) / 2, py, guard_h), (roof_len, 0.08, 0.06),
                     guard_colour, 0.2))
    for k in range(4):
        bx = post_x[0] + (k + 0.5) * (post_x[1] - post_x[0]) / 4
        body.append(((bx, 0.0, guard_h), (0.05, width - 0.12, 0.04), guard_colour, 0.2))
    mast_x = half_l + 0.08
    for py in (-0.34, 0.34):
        body.append(((mast_x, py, 0.1 + mast_h / 2), (0.1, 0.09, mast_h), dark, 0.25))
    for hz in (0.25, 0.55 * mast_h, mast_h):
        body.append(((mast_x, 0.0, hz), (0.08, 0.76, 0.08), dark, 0.25))
    carriage_x = mast_x + 0.1
    body.append(((carriage_x, 0.0, fork_h + 0.25), (0.05, 0.95, 0.45), dark, 0.25))
    for py in (-0.4, 0.0, 0.4):
        body.append(((carriage_x, py, fork_h + 0.75), (0.04, 0.04, 0.6), dark, 0.25))
    body.append(((carriage_x, 0.0, fork_h + 1.05), (0.04, 0.95, 0.04), dark, 0.25))
    fork_len = 1.15
    for py in (-0.3, 0.3):
        body.append(((carriage_x + 0.03 + fork_len / 2, py, fork_h + 0.0225),
                     (fork_len, 0.12, 0.045), dark * 1.5, 0.4))
    body.append(((half_l - 0.05, half_w - 0.1, guard_h + 0.08), (0.1, 0.1, 0.1),
                 np.array([1.0, 0.55, 0.05]), 0.3))  # warning beacon
    centres = np.array([r @ np.array(c) + origin for c, _, _, _ in body])
    builder.add(BOX, centres=centres, sizes=np.array([s for _, s, _, _ in body]), rotations=r,
                material=Material(albedo=np.clip([c for _, _, c, _ in body], 0, 1),
                                  tex_scale_m=0.6, contrast=0.04,
                                  specular=np.array([s for _, _, _, s in body])),
                class_id=FORKLIFT, instance=inst)
    # Wheels: cylinders with their axis along local y; tyres are dark rubber (weak ToF return).
    rf, rr = float(rng.uniform(0.25, 0.3)), float(rng.uniform(0.2, 0.24))
    wheels = [(half_l - 0.3, -half_w + 0.12, rf), (half_l - 0.3, half_w - 0.12, rf),
              (-half_l + 0.35, -half_w + 0.12, rr), (-half_l + 0.35, half_w - 0.12, rr)]
    to_y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    builder.add(CYLINDER, centres=np.array([r @ np.array([wx, wy, wr]) + origin
                                            for wx, wy, wr in wheels]),
                sizes=np.array([(2 * wr, 2 * wr, 0.22) for _, _, wr in wheels]),
                rotations=r @ to_y,
                material=Material(albedo=np.array([0.05, 0.05, 0.055]), contrast=0.1,
                                  tex_scale_m=0.2, nir_gain=0.35),
                class_id=FORKLIFT, instance=inst)
    builder.add(CYLINDER, centres=r @ np.array([0.15, 0.0, 1.12]) + origin, sizes=(0.3, 0.3, 0.03),
                rotations=r @ axis_rotation(np.array([[0.6, 0.0, 0.8]]))[0],
                material=Material(albedo=dark), class_id=FORKLIFT, instance=inst)
    if rng.random() < config.carry_pallet_probability:
        centre = r @ np.array([carriage_x + 0.05 + 0.6, 0.0, fork_h + 0.045]) + origin
        load_h = float(rng.uniform(0.0, 1.0)) if rng.random() < 0.6 else 0.0
        add_pallet_stack(builder, rng, x=centre[0], y=centre[1], z=centre[2], yaw=yaw, count=1,
                         wood=pick_colour(rng, wood_colours), load_height_m=load_h,
                         load_colours=load_colours)
    return half_l + 0.1 + fork_len + 0.1


def add_rack_row(builder: GeometryBuilder, rng: np.random.Generator, *, front_x: float,
                 side: float, y_range: tuple[float, float], depth_m: float, bay_m: float,
                 levels: int, level_m: float, fill_probability: float, upright: np.ndarray,
                 beam: np.ndarray, wood_colours: tuple[Colour, ...],
                 load_colours: tuple[Colour, ...]) -> None:
    """Pallet racking along Y (void), facing the aisle, with pallets (class pallet) and goods.

    front_x: X of the face towards the aisle; side: -1 (left of the aisle) or +1 (right);
    the rack extends away from the aisle by ``depth_m``. Level 0 is the floor.
    """
    y0, y1 = y_range
    n_bays = max(1, int((y1 - y0) / bay_m))
    back_x = front_x + side * depth_m
    top = levels * level_m + 0.3
    ys = y0 + np.arange(n_bays + 1) * bay_m
    cu, su = [], []
    for fx in (front_x, back_x):
        for yk in ys:
            cu.append((fx, yk, top / 2))
            su.append((0.1, 0.09, top))
    cb, sb = [], []
    for lvl in range(1, levels + 1):
        z = lvl * level_m
        for fx in (front_x, back_x):
            for yk in ys[:-1]:
                cb.append((fx, yk + bay_m / 2, z - 0.06))
                sb.append((0.06, bay_m - 0.1, 0.12))
    builder.add(BOX, centres=np.array(cu), sizes=np.array(su),
                material=Material(albedo=upright, contrast=0.05, specular=0.2), class_id=VOID)
    builder.add(BOX, centres=np.array(cb), sizes=np.array(sb),
                material=Material(albedo=beam, contrast=0.04, specular=0.25), class_id=VOID)
    # Pallets: up to 3 per bay and level, the 1.2 m side into the rack (pallet x = world x).
    slots = []
    for lvl in range(levels + 1):
        z = 0.0 if lvl == 0 else lvl * level_m
        if lvl == levels:
            break
        for yk in ys[:-1]:
            for k in range(3):
                if rng.random() < fill_probability:
                    slots.append((front_x + side * (0.6 + 0.05), yk + (k + 0.5) * bay_m / 3, z))
    if not slots:
        return
    slots_a = np.array(slots) + np.concatenate([rng.normal(0, 0.03, (len(slots), 2)),
                                                np.zeros((len(slots), 1))], 1)
    wood = np.array([pick_colour(rng, wood_colours) for _ in slots])
    yaws = rng.normal(0.0, 0.02, len(slots))
    add_pallets(builder, rng, positions=slots_a, yaws=yaws, wood=wood)
    loaded = rng.random(len(slots)) < 0.85
    heights = np.minimum(rng.uniform(0.4, 1.3, len(slots)), level_m - 0.35)
    tops = slots_a.copy()
    tops[:, 2] += PALLET_HEIGHT_M
    add_loads(builder, rng, positions=tops[loaded], yaws=yaws[loaded], heights_m=heights[loaded],
              colours=load_colours)


__all__ = [
    "CLASS_NAMES",
    "FORKLIFT",
    "GROUND",
    "MARKER",
    "PALLET",
    "PALLET_HEIGHT_M",
    "PERSON",
    "PersonStyle",
    "VOID",
    "add_forklift",
    "add_loads",
    "add_pallet_stack",
    "add_pallets",
    "add_person",
    "add_rack_row",
    "pick_colour",
    "sample_person_style",
]
