"""The coloured organized point cloud of a segmentation, and its PLY / PCD writers.

points float32 (H, W, 3) camera frame, metres, NaN = no return; colours uint8 (H, W, 3) RGB
(class colours); labels uint8 (H, W). PCD keeps the organization (WIDTH x HEIGHT, NaN
points included, PCL's packed float ``rgb`` and a ``label`` field); PLY has no notion of an
organized cloud, so it holds the valid points only, each with its colour and label.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edgeseg.atomic import atomic_write_bytes
from edgeseg.errors import InputError, describe_array
from edgeseg.io.pcd import write_pcd


def _check(points: np.ndarray, colours: np.ndarray, labels: np.ndarray | None) -> None:
    if not (isinstance(points, np.ndarray) and points.ndim == 3 and points.shape[2] == 3):
        raise InputError(f"points: expected float32 (H, W, 3), got {describe_array(points)}")
    if not (isinstance(colours, np.ndarray) and colours.shape == points.shape
            and colours.dtype == np.uint8):
        raise InputError(f"colours: expected uint8 {points.shape}, got {describe_array(colours)}")
    if labels is not None and (not isinstance(labels, np.ndarray) or labels.shape != points.shape[:2]
                               or labels.dtype != np.uint8):
        raise InputError(f"labels: expected uint8 {points.shape[:2]}, got {describe_array(labels)}")


def write_colored_pcd(path: str | Path, points: np.ndarray, colours: np.ndarray,
                      labels: np.ndarray | None = None, data: str = "binary") -> Path:
    """An organized PCD (x, y, z, rgb[, label]); atomic."""
    _check(points, colours, labels)
    c = colours.astype(np.uint32)
    packed = ((c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]).view(np.float32)
    fields = {"x": points[..., 0].astype(np.float32), "y": points[..., 1].astype(np.float32),
              "z": points[..., 2].astype(np.float32), "rgb": packed}
    if labels is not None:
        fields["label"] = labels
    return write_pcd(path, fields, data=data)


def write_colored_ply(path: str | Path, points: np.ndarray, colours: np.ndarray,
                      labels: np.ndarray | None = None) -> Path:
    """A binary little-endian PLY of the valid points (x, y, z float, red/green/blue uchar
    [, label uchar]); atomic."""
    _check(points, colours, labels)
    valid = np.isfinite(points).all(axis=2)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
              ("blue", "u1")] + ([("label", "u1")] if labels is not None else [])
    table = np.empty(int(valid.sum()), np.dtype(fields))
    for k, axis in enumerate("xyz"):
        table[axis] = points[..., k][valid]
    for k, channel in enumerate(("red", "green", "blue")):
        table[channel] = colours[..., k][valid]
    if labels is not None:
        table["label"] = labels[valid]
    types = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(table)}"]
    header += [f"property {types[t]} {n}" for n, t in fields] + ["end_header", ""]
    return atomic_write_bytes(path, "\n".join(header).encode("ascii") + table.tobytes())
