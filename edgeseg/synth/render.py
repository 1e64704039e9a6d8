"""Render one frame of a scene with Open3D's ray caster (``RaycastingScene``, CPU, Embree).

One primary ray per pixel from the colour camera gives depth, the hit triangle (→ part →
class, material) and the surface normal; one shadow ray per lit pixel towards the key
light gives shadows. Texturing and shading are vectorised numpy/OpenCV over the pixels of
each texture kind. The ideal depth then goes through the ToF model and the radiance
through the colour-camera model (``sensor``).

Ray directions are ``R · ((u - cx) / fx, (v - cy) / fy, 1)``, unnormalised, so the caster's
hit distance *is* the depth along the optical axis, registered to the colour image exactly,
and back-projecting it with the same intrinsics (``edgeseg.geometry.camera.depth_to_points``) gives
the hit points in the camera frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane
from edgeseg.synth.geometry import (
    TEX_EMISSIVE,
    TEX_FLOOR,
    TEX_HIVIS,
    TEX_MARKER,
    TEX_WOOD,
    SceneGeometry,
)
from edgeseg.synth.layout import CameraPose, FloorStyle, SceneLayout
from edgeseg.synth.objects import VOID
from edgeseg.synth.sensor import apply_colour_model, apply_tof_model
from edgeseg.synth.textures import TILE_PX, TextureBank, sample_tile, smooth_noise

# Retro-reflective vest stripes return far more infrared than their albedo suggests.
RETRO_REFLECTIVE_GAIN = 40.0


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered frame.

    rgb: uint8 (H, W, 3) RGB. depth_m: float32 (H, W) measured depth along the optical
    axis, metres, 0 = no return. depth_clean_m: the same before the sensor model (0 = the
    ray hit nothing). labels: uint8 (H, W) class ids. instances: int32 (H, W), the object
    instance hit (0 = building, floor, clutter). plane: the floor in the camera frame.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    depth_clean_m: np.ndarray
    labels: np.ndarray
    instances: np.ndarray
    plane: GroundPlane
    intrinsics: Intrinsics
    pose: CameraPose


@functools.lru_cache(maxsize=8)
def _pixel_directions(intrinsics: Intrinsics) -> np.ndarray:
    """Camera-frame ray directions ((u - cx) / fx, (v - cy) / fy, 1), float32 (H·W, 3)."""
    u = (np.arange(intrinsics.width, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(
        intrinsics.fx)
    v = (np.arange(intrinsics.height, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(
        intrinsics.fy)
    grid = np.empty((intrinsics.height, intrinsics.width, 3), np.float32)
    grid[..., 0] = u[None, :]
    grid[..., 1] = v[:, None]
    grid[..., 2] = 1.0
    grid.setflags(write=False)
    return grid.reshape(-1, 3)


def camera_rays(intrinsics: Intrinsics, pose: CameraPose) -> np.ndarray:
    """Rays (H·W, 6) float32: world origin + unnormalised world direction with z_cam = 1."""
    rays = np.empty((intrinsics.height * intrinsics.width, 6), np.float32)
    rays[:, :3] = pose.position.astype(np.float32)
    grid = _pixel_directions(intrinsics)
    r = pose.rotation.astype(np.float32)
    # Elementwise, not matmul: BLAS threads would fight the worker processes for the cores.
    for k in range(3):
        rays[:, 3 + k] = grid[:, 0] * r[k, 0] + grid[:, 1] * r[k, 1] + r[k, 2]
    return rays


def _local_uv(geometry: SceneGeometry, part: np.ndarray, points: np.ndarray, normals: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Part-local coordinates (N, 3) metres, the dominant local normal axis (N,) and the two
    in-face coordinates (u, v) of N hit pixels."""
    rot = geometry.rotation[part]  # (N, 3, 3) local→world
    local = np.einsum("nji,nj->ni", rot, points - geometry.centre[part])
    local_n = np.einsum("nji,nj->ni", rot, normals)
    axis = np.argmax(np.abs(local_n), axis=1)
    u = np.where(axis == 0, local[:, 1], local[:, 0])
    v = np.where(axis == 2, local[:, 1], local[:, 2])
    return local, axis, u, v


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a · b for (N, 3) and (3,), without BLAS (whose threads would oversubscribe
    the cores when worker processes already use each one)."""
    return a[:, 0] * b[0] + a[:, 1] * b[1] + a[:, 2] * b[2]


def _take(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[index]`` along the first axis; np.take is ~3x faster than fancy indexing."""
    return np.take(values, index, axis=0)


def _dominant_axis(normals: np.ndarray) -> np.ndarray:
    """Index (N,) of each normal's largest absolute component (0 x, 1 y, 2 z)."""
    a = np.abs(normals)
    return np.where(a[:, 2] >= np.maximum(a[:, 0], a[:, 1]), 2, (a[:, 1] > a[:, 0]).astype(np.int64))


def _floor_albedo(world: np.ndarray, base: np.ndarray, floor: FloorStyle, bank: TextureBank
                  ) -> np.ndarray:
    """Concrete with stains and painted lanes at world XY (N, 2) → RGB albedo (N, 3)."""
    x, y = world[:, 0], world[:, 1]
    grain = sample_tile(bank.concrete, x, y, tile_m=1.7)
    grain *= np.float32(0.65)
    grain += np.float32(0.35) * sample_tile(bank.fine, x, y, tile_m=0.4, offset_u=31, offset_v=17)
    stain = sample_tile(bank.stain, x, y, tile_m=11.0, offset_u=5, offset_v=101)
    np.clip(stain - np.float32(0.4), 0.0, 2.5, out=stain)
    value = (np.float32(1.0) + np.float32(floor.contrast) * grain) * (
        np.float32(1.0) - np.float32(floor.stain_strength / 2.5) * stain)
    albedo = base.astype(np.float32)[None, :] * value[:, None]
    for lane in floor.lanes:
        across, along = (x, y) if lane.axis == "y" else (y, x)
        paint = np.abs(across - np.float32(lane.offset_m)) < np.float32(lane.width_m / 2)
        if lane.dash_m > 0:
            paint &= np.remainder(along, np.float32(2 * lane.dash_m)) < np.float32(lane.dash_m)
        if paint.any():
            wear = np.float32(0.88) + np.float32(0.12) * grain[paint, None]
            albedo[paint] = lane.colour.astype(np.float32)[None, :] * wear
    return albedo


@dataclass(frozen=True)
class _PartTexels:
    """Per-part texture mapping: texels per metre and texel offsets (decorrelate parts)."""

    per_m: np.ndarray
    offset_u: np.ndarray
    offset_v: np.ndarray

    @classmethod
    def of(cls, geometry: SceneGeometry) -> _PartTexels:
        index = np.arange(geometry.num_parts, dtype=np.float32)
        return cls(np.float32(TILE_PX) / geometry.tex_scale_m, (index * 61.8) % TILE_PX,
                   (index * 37.3) % TILE_PX)


def _albedo(geometry: SceneGeometry, layout: SceneLayout, part: np.ndarray, texture: np.ndarray,
            points: np.ndarray, normals: np.ndarray, bank: TextureBank, texels: _PartTexels
            ) -> tuple[np.ndarray, np.ndarray]:
    """Textured albedo (N, 3) and NIR gain (N,) of N hit pixels.

    Noise textures use world coordinates on the face's dominant world axis (no per-pixel
    rotation is needed: a noise pattern has no orientation to get wrong); wood grain runs
    along each board's local x; vest stripes sit at fixed heights on the torso.
    """
    albedo = _take(geometry.albedo, part)
    nir = _take(geometry.nir_gain, part)
    value = np.ones(part.shape[0], np.float32)
    rest = np.flatnonzero((texture != TEX_FLOOR) & (texture != TEX_MARKER)
                          & (texture != TEX_EMISSIVE))
    if rest.size:
        p = _take(part, rest)
        pts, nrm = _take(points, rest), _take(normals, rest)
        axis = _dominant_axis(nrm)
        u = np.where(axis == 0, pts[:, 1], pts[:, 0])
        v = np.where(axis == 2, pts[:, 1], pts[:, 2])
        scale = _take(texels.per_m, p)
        off_u, off_v = _take(texels.offset_u, p), _take(texels.offset_v, p)
        contrast = _take(geometry.contrast, p)
        kind = _take(texture, rest)
        wood = kind == TEX_WOOD
        if not wood.all():
            plain = ~wood
            if wood.any():
                u, v, scale_p, ou, ov = u[plain], v[plain], scale[plain], off_u[plain], off_v[plain]
                target, c = rest[plain], contrast[plain]
            else:
                scale_p, ou, ov, target, c = scale, off_u, off_v, rest, contrast
            value[target] = 1.0 + c * sample_tile(bank.fine, u, v, texels_per_m=scale_p,
                                                  offset_u=ou, offset_v=ov)
        if wood.any():
            grain_dir = geometry.rotation[p[wood], :, 0]  # each board's local x in the world
            along = np.einsum("ni,ni->n", pts[wood], grain_dir)
            top = axis[wood] == 2
            across = np.where(top, pts[wood, 1] * grain_dir[:, 0] - pts[wood, 0] * grain_dir[:, 1],
                              pts[wood, 2])
            grain = sample_tile(bank.wood, along, across * 4.0, texels_per_m=scale[wood],
                                offset_u=off_u[wood], offset_v=off_v[wood])
            # End faces (normal along the grain) are darker.
            end_face = np.abs(np.einsum("ni,ni->n", nrm[wood], grain_dir)) > 0.7
            value[rest[wood]] = (1.0 + contrast[wood] * grain) * np.where(end_face,
                                                                          np.float32(0.8), 1.0)
        hivis = np.flatnonzero(kind == TEX_HIVIS)
        if hivis.size:
            z = pts[hivis, 2] - geometry.centre[p[hivis], 2]
            stripe = ((np.abs(z + 0.06) < 0.025) | (np.abs(z - 0.1) < 0.025)) & (axis[hivis] != 2)
            target = rest[hivis[stripe]]
            albedo[target] = (0.78, 0.78, 0.76)
            nir[target] *= RETRO_REFLECTIVE_GAIN
    albedo *= value[:, None]
    flat = np.flatnonzero((texture == TEX_FLOOR) | (texture == TEX_MARKER))
    if flat.size:
        # Markers are decals: the floor shows through where they carry no paint.
        base = geometry.albedo[int(np.flatnonzero(geometry.texture == TEX_FLOOR)[0])]
        floor_albedo = _floor_albedo(_take(points, flat), base, layout.floor, bank)
        is_marker = texture[flat] == TEX_MARKER
        if is_marker.any():
            _paint_markers(geometry, layout, part[flat[is_marker]], points[flat[is_marker]],
                           normals[flat[is_marker]], floor_albedo, np.flatnonzero(is_marker))
        albedo[flat] = floor_albedo
    return albedo, nir


def _paint_markers(geometry: SceneGeometry, layout: SceneLayout, part: np.ndarray,
                   points: np.ndarray, normals: np.ndarray, albedo: np.ndarray,
                   rows: np.ndarray) -> None:
    """Mix each marker's paint into ``albedo[rows]`` (the floor under it), in place."""
    local, _, _, _ = _local_uv(geometry, part, points, normals)
    size = geometry.tex_scale_m[part]
    marker = geometry.marker[part]
    for m in np.unique(marker):
        sel = marker == m
        paint_img = layout.marker_paints[int(m)]
        px = paint_img.shape[0] - 1
        mx = ((local[sel, 0] / size[sel] + 0.5) * px).astype(np.float32).reshape(1, -1)
        my = ((0.5 - local[sel, 1] / size[sel]) * px).astype(np.float32).reshape(1, -1)
        paint = cv2.remap(paint_img, mx, my, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE).reshape(-1, 1)
        target = rows[sel]
        albedo[target] = albedo[target] * (1 - paint) + geometry.albedo[part[sel]] * paint


def _blocks(n: int, size: int) -> list[slice]:
    return [slice(s, min(n, s + size)) for s in range(0, n, size)]


SHADOW_STEP_PX = 3


def _shadow_image(scene: object, geometry: SceneGeometry, layout: SceneLayout, rays: np.ndarray,
                  t_all: np.ndarray, prim_all: np.ndarray, normals_all: np.ndarray,
                  shape: tuple[int, int], nthreads: int) -> np.ndarray:
    """1 where the key light reaches the pixel's surface, 0 in shadow, float32 (H·W,).

    Shadow rays are cast from every ``SHADOW_STEP_PX``-th pixel in each direction and the
    mask is upsampled bilinearly: soft-edged shadows at a ninth of the cost. Rays
    stop just under the ceiling, which would otherwise shadow everything (the key light
    stands for the lamps below it).
    """
    import open3d as o3d

    h, w = shape
    step = SHADOW_STEP_PX
    gh, gw = -(-h // step), -(-w // step)
    grid = (np.arange(0, h, step)[:, None] * w + np.arange(0, w, step)[None, :]).reshape(-1)
    t = t_all[grid]
    keep = np.isfinite(t)
    grid_pos = np.flatnonzero(keep)
    idx = grid[grid_pos]
    t = t[grid_pos]
    dirs = rays[idx, 3:]
    points = rays[0, :3][None, :] + t[:, None] * dirs
    normals = normals_all[idx]
    normals *= np.where(np.einsum("ni,ni->n", normals, dirs) > 0, np.float32(-1), 1)[:, None]
    texture = geometry.texture[geometry.triangle_part[prim_all[idx]]]
    light_dir = layout.lighting.key_direction.astype(np.float32)
    ceiling = layout.ceiling_height_m
    cast = (texture != TEX_EMISSIVE) & (points[:, 2] < ceiling - 0.6) & (_dot3(normals, light_dir) > 0)
    half = np.ones(gh * gw, np.float32)
    sel = np.flatnonzero(cast)
    if sel.size:
        p0 = points[sel] + np.float32(0.01) * normals[sel]
        reach = (np.float32(ceiling - 0.5) - p0[:, 2]) / np.float32(max(float(light_dir[2]), 0.05))
        shadow_rays = np.empty((sel.size, 6), np.float32)
        shadow_rays[:, :3] = p0
        shadow_rays[:, 3:] = light_dir[None, :] * reach[:, None]
        occluded = scene.test_occlusions(o3d.core.Tensor(shadow_rays), tnear=0.0, tfar=1.0,
                                         nthreads=nthreads).numpy()
        half[grid_pos[sel]] = ~occluded
    # Upsample so that grid samples land on their own pixels (pixel-centre alignment).
    scale = np.float64(step)
    matrix = np.array([[1 / scale, 0.0, 0.0], [0.0, 1 / scale, 0.0]])
    up = cv2.warpAffine(half.reshape(gh, gw), matrix, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                        borderMode=cv2.BORDER_REPLICATE)
    return up.reshape(-1)


# Pixels per block: the per-pixel shading runs block by block so that its intermediates stay
# in cache (about 2x faster alone and 3x with two processes sharing memory bandwidth).
BLOCK_PX = 32768


def render_frame(layout: SceneLayout, *, geometry: SceneGeometry, pose: CameraPose,
                 intrinsics: Intrinsics, bank: TextureBank, rng: np.random.Generator,
                 nthreads: int = 0) -> RenderedFrame:
    """Ray-cast, shade and pass through the sensor models; see ``RenderedFrame``.

    nthreads: Embree threads (0 = all cores; 1 inside a worker process of a pool).
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
    scene.add_triangles(o3d.core.Tensor(geometry.vertices), o3d.core.Tensor(geometry.triangles))
    h, w = intrinsics.height, intrinsics.width
    n_px = h * w
    rays = camera_rays(intrinsics, pose)
    cast = scene.cast_rays(o3d.core.Tensor(rays), nthreads=nthreads)
    t_all = cast["t_hit"].numpy().reshape(-1)
    prim_all = cast["primitive_ids"].numpy().reshape(-1)
    normals_all = cast["primitive_normals"].numpy().reshape(-1, 3)
    lit_all = _shadow_image(scene, geometry, layout, rays, t_all, prim_all, normals_all, (h, w),
                            nthreads)
    light = layout.lighting
    ldir = light.key_direction.astype(np.float32)
    origin = rays[0, :3][None, :]
    gloss, ceiling = np.float32(layout.floor.gloss), layout.ceiling_height_m - 0.6
    luma = np.array([0.3, 0.59, 0.11], np.float32)
    texels = _PartTexels.of(geometry)

    labels = np.full(n_px, VOID, np.uint8)
    instances = np.zeros(n_px, np.int32)
    radiance = np.zeros((n_px, 3), np.float32)
    distance = np.zeros(n_px, np.float32)
    cos_incidence = np.zeros(n_px, np.float32)
    reflectivity = np.zeros(n_px, np.float32)
    specular_img = np.zeros(n_px, np.float32)
    for block in _blocks(n_px, BLOCK_PX):
        t = t_all[block]
        hit = np.isfinite(t)
        # A closed hall: normally every ray hits something and ``rows`` is the whole block.
        rows = slice(None) if hit.all() else np.flatnonzero(hit)
        if isinstance(rows, np.ndarray) and rows.size == 0:
            continue
        t = t[rows]
        dirs = np.ascontiguousarray(rays[block, 3:][rows])
        part = _take(geometry.triangle_part, prim_all[block][rows])
        normals = normals_all[block][rows]
        facing = np.einsum("ni,ni->n", normals, dirs)
        normals = normals * np.where(facing > 0, np.float32(-1), np.float32(1))[:, None]
        points = origin + t[:, None] * dirs
        ray_len = np.sqrt(np.einsum("ni,ni->n", dirs, dirs))
        texture = _take(geometry.texture, part)
        emissive = texture == TEX_EMISSIVE
        albedo, nir = _albedo(geometry, layout, part, texture, points, normals, bank, texels)
        ndl = np.clip(_dot3(normals, ldir), 0.0, 1.0)
        lit = lit_all[block][rows] * ((~emissive) & (points[:, 2] < ceiling))
        shade = np.float32(light.ambient) * (np.float32(0.55) + np.float32(0.45) * normals[:, 2])
        shade += np.float32(light.key) * ndl * lit
        rad = albedo * shade[:, None]
        specular = _take(geometry.specular, part)
        specular[texture == TEX_FLOOR] = gloss
        glossy = np.flatnonzero((specular > 0.01) & (lit > 0) & (ndl > 0))
        if glossy.size and light.specular > 0:
            halfway = ldir[None, :] - dirs[glossy] / ray_len[glossy, None]
            halfway /= np.sqrt(np.einsum("ni,ni->n", halfway, halfway))[:, None]
            n_h = np.clip(np.einsum("ni,ni->n", normals[glossy], halfway), 0, 1)
            rad[glossy] += (np.float32(light.specular) * specular[glossy] * n_h**24
                            * lit[glossy])[:, None]
        if emissive.any():
            rad[emissive] = albedo[emissive] * np.float32(3.0)
        index = block if isinstance(rows, slice) else np.arange(block.start, block.stop)[rows]
        labels[index] = _take(geometry.class_id, part)
        instances[index] = _take(geometry.instance, part)
        radiance[index] = rad
        distance[index] = ray_len * t
        cos_incidence[index] = np.abs(facing) / ray_len
        reflectivity[index] = _dot3(albedo, luma) * nir
        specular_img[index] = specular
    uneven = 1.0 + light.unevenness * 0.5 * smooth_noise(rng, (h, w), 4)
    config = layout.config
    rgb = apply_colour_model(radiance.reshape(h, w, 3), pixel_gain=uneven,
                             exposure=light.exposure, white_balance=light.white_balance,
                             config=config.colour_sensor, rng=rng)
    depth_clean = np.where(np.isfinite(t_all), t_all, 0.0).astype(np.float32).reshape(h, w)
    depth = apply_tof_model(depth_clean, distance_m=distance.reshape(h, w),
                            cos_incidence=cos_incidence.reshape(h, w),
                            reflectivity=reflectivity.reshape(h, w),
                            specular=specular_img.reshape(h, w), config=config.depth_sensor,
                            rng=rng)
    return RenderedFrame(rgb=rgb, depth_m=depth, depth_clean_m=depth_clean,
                         labels=labels.reshape(h, w), instances=instances.reshape(h, w),
                         plane=pose.ground_plane, intrinsics=intrinsics, pose=pose)
