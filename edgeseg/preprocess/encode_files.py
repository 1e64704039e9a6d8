"""Encode recorded frames to files: H / HHA PNGs, float values, previews and a timing report.

The library side of ``edgeseg encode``: the shared preprocessing (``FramePreprocessor``, one
static plane per sequence) over frames in sequence order, each written as it is done so an
interrupted run keeps every finished frame and a valid ``encode.json``.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write, atomic_write_png, atomic_write_text
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane
from edgeseg.io.frames import load_frame
from edgeseg.preprocess.pipeline import FramePreprocessor, PreprocessedFrame
from edgeseg.reports.report import environment_info, markdown_table, write_json
from edgeseg.reports.visualize import colorize, side_by_side


@dataclass(frozen=True)
class FrameSource:
    """How to read the inputs: ``intrinsics`` (pixels; size taken from each depth image) for
    depth images, metres per raw unit, the largest valid raw value, one colour image."""

    intrinsics: Intrinsics | None = None
    depth_scale_m: float = 0.001
    max_valid_raw: int | None = None
    rgb_path: Path | None = None


def _save_npy(path: Path, array: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, array)
    atomic_write(path, lambda tmp: tmp.write_bytes(buffer.getvalue()))


def write_encoding(out: Path, name: str, rgb: np.ndarray | None, result: PreprocessedFrame,
                   channels: str) -> list[str]:
    """Write one frame's ``NAME_h.png`` (and ``_hha.png``), ``_values.npy`` and ``_preview.png``
    into ``out``; returns the file names."""
    enc = result.encoded
    written = [f"{name}_h.png"]
    atomic_write_png(out / written[0], enc.image_u8[..., 0])
    if channels == "hha":
        written.append(f"{name}_hha.png")
        atomic_write_png(out / written[-1], enc.image_u8)
    written.append(f"{name}_values.npy")
    _save_npy(out / written[-1], enc.values)
    missing = ~enc.valid[..., 0]
    tiles = [] if rgb is None else [rgb]
    tiles += [colorize(enc.image_u8[..., 0], missing), colorize(enc.image_u8[..., 0])]
    labels = ([] if rgb is None else ["RGB"]) + ["H (black = no return)", "H inpainted"]
    if channels == "hha":
        tiles.append(enc.image_u8)
        labels.append("HHA")
    written.append(f"{name}_preview.png")
    atomic_write_png(out / written[-1], side_by_side(tiles, labels))
    return written


def _frame_line(path: Path, size: tuple[int, int], result: PreprocessedFrame, channels: str) -> str:
    fit_text = (f"fitted, {result.fit.inlier_fraction:.0%} inliers, " if result.fit is not None
                else "cached, ")
    return (f"{path.name}: {size[1]}x{size[0]}, plane {result.timings_ms['plane_ms']:.1f} ms "
            f"({fit_text}camera {result.plane.camera_height_m:.2f} m), {channels.upper()} "
            f"{result.timings_ms['encode_ms']:.1f} ms")


def check_inputs(paths: Sequence[Path], source: FrameSource) -> None:
    """``InputError`` unless ``paths`` name existing files that ``source`` can read."""
    if not paths:
        raise InputError("expected at least one input file, got none")
    missing = [str(p) for p in paths if not Path(p).is_file()]
    if missing:
        raise InputError(f"expected existing input files, got missing {missing}")
    if source.rgb_path is not None and len(paths) != 1:
        raise InputError(f"--rgb: expected exactly one depth input, got {len(paths)}")


def encode_files(paths: Sequence[Path], profile: Profile, out: Path, *,
                 source: FrameSource = FrameSource(), plane: GroundPlane | None = None,
                 on_frame: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Encode ``paths`` (one sequence, in order) into the existing folder ``out``.

    plane: the sequence's ground plane (else fitted on the first frame, re-estimated as the
    profile's ``ground`` says). on_frame: called with one summary line per frame. Returns the
    report also written to ``out/encode.json`` (after every frame) and ``out/encode.md``.
    """
    check_inputs(paths, source)
    channels = profile.encoding.channels
    pre = FramePreprocessor(profile.ground, profile.encoding, plane)
    report: dict[str, Any] = {"command": "encode", "profile": profile.name, "channels": channels,
                              "environment": environment_info(), "frames": []}
    rows = []
    for path in paths:
        frame = load_frame(path, intrinsics=source.intrinsics, depth_scale_m=source.depth_scale_m,
                           max_valid_raw=source.max_valid_raw, rgb_path=source.rgb_path)
        result = pre.process(frame)
        files = write_encoding(out, frame.name, frame.rgb, result, channels)
        report["frames"].append({
            "input": str(path), "size": list(frame.size), "plane": result.plane.coefficients,
            "plane_fitted": result.plane_fitted,
            "inlier_fraction": None if result.fit is None else result.fit.inlier_fraction,
            "valid_fraction": float(result.encoded.valid[..., 0].mean()),
            "timings_ms": result.timings_ms, "outputs": files,
        })
        write_json(out / "encode.json", report)  # after every frame: Ctrl-C loses nothing
        if on_frame is not None:
            on_frame(_frame_line(Path(path), frame.size, result, channels))
        rows.append([Path(path).name, f"{frame.size[1]}x{frame.size[0]}", result.plane_fitted,
                     result.timings_ms["plane_ms"], result.timings_ms["encode_ms"]])
    table = markdown_table(["input", "size", "plane fitted", "plane ms", "encode ms"], rows)
    atomic_write_text(out / "encode.md", f"# edgeseg encode ({profile.name})\n\n{table}")
    return report
