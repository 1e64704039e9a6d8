"""Scene geometry as one triangle soup with per-part attributes, built from Open3D primitives.

Objects are assembled from unit primitives (box, cylinder, sphere: Open3D's mesh factories,
normalised to extent 1 and centred at the origin) placed by per-part affine transforms.
Parts are added in batches (arrays of centres, sizes, rotations) so a warehouse of thousands
of boards costs a few numpy operations, not a Python loop per board.

Each part carries what the renderer needs: its class, a material (albedo, texture kind,
texture scale, contrast, near-infrared gain for the ToF model, specularity, marker image)
and its local frame (rotation + centre) for texture coordinates in metres.
World frame: X right, Y along the aisle, Z up, metres.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# Texture kinds (see ``textures``): how a part's albedo varies over its surface.
TEX_NOISE, TEX_FLOOR, TEX_WOOD, TEX_HIVIS, TEX_MARKER, TEX_EMISSIVE = range(6)

BOX, CYLINDER, SPHERE = "box", "cylinder", "sphere"


@functools.cache
def unit_mesh(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float32 (V, 3), triangles int32 (T, 3)) of a primitive with extent 1, centred.

    Built once per process with Open3D's factories; triangles wind outwards.
    """
    import open3d as o3d

    if kind == BOX:
        mesh = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
        mesh.translate((-0.5, -0.5, -0.5))
    elif kind == CYLINDER:
        mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=0.5, height=1.0, resolution=14,
                                                         split=1)
    elif kind == SPHERE:
        mesh = o3d.geometry.TriangleMesh.create_sphere(radius=0.5, resolution=8)
    else:
        raise ValueError(f"expected one of box, cylinder, sphere, got {kind!r}")
    return (np.asarray(mesh.vertices, np.float32).copy(),
            np.asarray(mesh.triangles, np.int32).copy())


def yaw_rotation(yaw_rad: np.ndarray | float) -> np.ndarray:
    """Rotation(s) about +Z by ``yaw_rad``: (3, 3) for a scalar, (N, 3, 3) for an array."""
    yaw = np.asarray(yaw_rad, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)],
                    -2)


def axis_rotation(direction: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) whose local +Z maps to each unit ``direction`` (N, 3)."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    helper = np.where(np.abs(d[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    x = np.cross(helper, d)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(d, x)
    return np.stack([x, y, d], axis=-1)


@dataclass(frozen=True)
class Material:
    """Surface appearance of a batch of parts (arrays broadcast over the batch).

    albedo: RGB in [0, 1]; texture: a ``TEX_*`` kind; tex_scale_m: metres per texture tile;
    contrast: relative texture amplitude; nir_gain: ToF reflectivity = nir_gain · luminance;
    specular: 0 matte … 1 mirror-like (highlights, ToF loss off-normal); marker: index of
    the marker paint image for ``TEX_MARKER`` parts, else -1.
    """

    albedo: np.ndarray
    texture: int = TEX_NOISE
    tex_scale_m: float | np.ndarray = 0.5
    contrast: float | np.ndarray = 0.05
    nir_gain: float | np.ndarray = 1.0
    specular: float | np.ndarray = 0.0
    marker: int | np.ndarray = -1


@dataclass(frozen=True)
class SceneGeometry:
    """The built scene. Triangles index ``vertices``; ``triangle_part`` maps each to its part.

    Per-part arrays (P = number of parts): class_id int32, instance int32, albedo float32
    (P, 3), texture int32, tex_scale_m / contrast / nir_gain / specular float32, marker
    int32, rotation float32 (P, 3, 3) local→world, centre float32 (P, 3).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    triangle_part: np.ndarray
    class_id: np.ndarray
    instance: np.ndarray
    albedo: np.ndarray
    texture: np.ndarray
    tex_scale_m: np.ndarray
    contrast: np.ndarray
    nir_gain: np.ndarray
    specular: np.ndarray
    marker: np.ndarray
    rotation: np.ndarray
    centre: np.ndarray

    @property
    def num_parts(self) -> int:
        """Number of parts."""
        return int(self.class_id.shape[0])


_PART_FIELDS = ("class_id", "instance", "albedo", "texture", "tex_scale_m", "contrast",
                "nir_gain", "specular", "marker", "rotation", "centre")


class GeometryBuilder:
    """Collects batches of primitives; ``build()`` turns them into one ``SceneGeometry``."""

    def __init__(self) -> None:
        self._batches: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, dict]] = []
        self._next_instance = 0

    def new_instance(self) -> int:
        """A fresh instance id (one pallet, one person, …)."""
        self._next_instance += 1
        return self._next_instance

    def add(self, kind: str, *, centres: np.ndarray, sizes: np.ndarray,
            rotations: np.ndarray | None = None, material: Material, class_id: int,
            instance: int | np.ndarray = 0) -> None:
        """Add N primitives of ``kind``.

        centres: (N, 3) or (3,) world position of each part's centre, metres.
        sizes: (N, 3) or (3,) full extents along the part's local axes (cylinder: diameter,
            diameter, length along local Z), metres.
        rotations: (N, 3, 3) or (3, 3) local→world; None = axis-aligned.
        """
        centres = np.atleast_2d(np.asarray(centres, np.float64))
        n = centres.shape[0]
        sizes = np.broadcast_to(np.asarray(sizes, np.float64), (n, 3))
        if rotations is None:
            rotations = np.eye(3)
        rotations = np.broadcast_to(np.asarray(rotations, np.float64), (n, 3, 3))

        def per_part(value: object, dtype: type, shape: tuple[int, ...] = ()) -> np.ndarray:
            return np.broadcast_to(np.asarray(value, dtype), (n, *shape)).copy()

        attrs = {
            "class_id": per_part(class_id, np.int32),
            "instance": per_part(instance, np.int32),
            "albedo": per_part(material.albedo, np.float32, (3,)),
            "texture": per_part(material.texture, np.int32),
            "tex_scale_m": per_part(material.tex_scale_m, np.float32),
            "contrast": per_part(material.contrast, np.float32),
            "nir_gain": per_part(material.nir_gain, np.float32),
            "specular": per_part(material.specular, np.float32),
            "marker": per_part(material.marker, np.int32),
            "rotation": rotations.astype(np.float32),
            "centre": centres.astype(np.float32),
        }
        self._batches.append((kind, centres, sizes.copy(), rotations.copy(), attrs))

    def extend(self, other: GeometryBuilder) -> None:
        """Append another builder's batches (instances keep their ids)."""
        self._batches.extend(other._batches)
        self._next_instance = max(self._next_instance, other._next_instance)

    def build(self) -> SceneGeometry:
        """Transform every primitive into world space and concatenate."""
        verts, tris, tri_part = [], [], []
        attrs: dict[str, list[np.ndarray]] = {k: [] for k in _PART_FIELDS}
        v_offset = p_offset = 0
        for kind, centres, sizes, rotations, batch in self._batches:
            unit_v, unit_t = unit_mesh(kind)
            n = centres.shape[0]
            linear = rotations * sizes[:, None, :]  # R · diag(size): scale along local axes
            world = np.einsum("nij,vj->nvi", linear, unit_v) + centres[:, None, :]
            verts.append(world.reshape(-1, 3).astype(np.float32))
            offsets = v_offset + np.arange(n, dtype=np.int64)[:, None, None] * unit_v.shape[0]
            tris.append((unit_t[None] + offsets).reshape(-1, 3))
            tri_part.append(np.repeat(np.arange(p_offset, p_offset + n, dtype=np.int32),
                                      unit_t.shape[0]))
            for key in _PART_FIELDS:
                attrs[key].append(batch[key])
            v_offset += n * unit_v.shape[0]
            p_offset += n
        if not verts:
            raise ValueError("expected at least one part in the scene, got none")
        return SceneGeometry(
            vertices=np.concatenate(verts), triangles=np.concatenate(tris).astype(np.uint32),
            triangle_part=np.concatenate(tri_part),
            **{k: np.concatenate(v) for k, v in attrs.items()})
