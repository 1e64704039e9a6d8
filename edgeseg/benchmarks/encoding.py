"""Benchmark of the depth encoding against Open3D, both measured in the same run.

On synthetic warehouse clouds (floor, back wall, boxes; depth noise and holes) at 960x540
(Kinect v2 colour scaled by 1/2) and 512x424 (Kinect v2 depth), it times:
ours — fresh plane fit, normals, H-only and HHA encoding with the plane cached;
Open3D — ``estimate_normals`` (KNN 30, oriented to the camera) and ``segment_plane``.
Median of ``repeats`` runs after one warm-up. Results: JSON + Markdown + printed table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_text
from edgeseg.benchmarks.timing import median_seconds
from edgeseg.config.schema import Profile
from edgeseg.geometry.camera import Intrinsics
from edgeseg.preprocess.depth_encoding import encode_depth
from edgeseg.preprocess.ground_plane import fit_ground_plane
from edgeseg.preprocess.normals import estimate_normals
from edgeseg.reports.report import environment_info, markdown_table, write_json
from edgeseg.scenes.cloud import render_box_scene, warehouse_boxes

# Kinect v2: colour 1920x1080 (fx ≈ 1081.4) and depth 512x424 (fx ≈ 365.5) cameras.
KINECT_COLOR = Intrinsics(1081.37, 1081.37, 959.5, 539.5, 1920, 1080)
KINECT_DEPTH = Intrinsics(365.5, 365.5, 255.5, 211.5, 512, 424)
BENCH_SIZES = {"960x540": KINECT_COLOR.scaled(960, 540), "512x424": KINECT_DEPTH}


def median_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Median wall time of ``fn`` in milliseconds over ``repeats`` calls after one warm-up."""
    return median_seconds(fn, repeats)[1] * 1e3


def _open3d_cloud(points: np.ndarray) -> Any:
    import open3d as o3d

    valid = points[np.isfinite(points[..., 2])].astype(np.float64)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(valid)
    return cloud


def _bench_size(intrinsics: Intrinsics, profile: Profile, repeats: int) -> dict[str, Any]:
    import open3d as o3d

    cfg_g, cfg_e = profile.ground, profile.encoding
    h_cfg = dataclasses.replace(cfg_e, channels="h")
    hha_cfg = dataclasses.replace(cfg_e, channels="hha")
    scene = render_box_scene(intrinsics, camera_height_m=1.6, pitch_deg=12.0,
                             boxes=warehouse_boxes(), depth_noise_m=0.002, hole_fraction=0.08,
                             seed=1)
    points = scene.points
    fitted = fit_ground_plane(points, cfg_g).plane
    ours = {
        "plane_fit_ms": median_ms(lambda: fit_ground_plane(points, cfg_g), repeats),
        "normals_ms": median_ms(lambda: estimate_normals(
            points, cfg_e.normal_window_px, cfg_e.normal_max_depth_change, cfg_e.normal_step_px),
            repeats),
        "h_only_cached_ms": median_ms(lambda: encode_depth(points, fitted, h_cfg), repeats),
        "hha_cached_ms": median_ms(lambda: encode_depth(points, fitted, hha_cfg), repeats),
    }
    cloud = _open3d_cloud(points)
    o3d_repeats = max(3, repeats // 4)

    def o3d_normals() -> None:
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
        cloud.orient_normals_towards_camera_location(np.zeros(3))

    theirs = {
        "normals_ms": median_ms(o3d_normals, o3d_repeats),
        "segment_plane_ms": median_ms(lambda: cloud.segment_plane(
            distance_threshold=cfg_g.ransac_threshold_m, ransac_n=3, num_iterations=1000),
            o3d_repeats),
    }
    ours_total = ours["normals_ms"] + ours["plane_fit_ms"]
    theirs_total = theirs["normals_ms"] + theirs["segment_plane_ms"]
    return {
        "points_valid": int(np.isfinite(points[..., 2]).sum()), "ours": ours, "open3d": theirs,
        "speedup_normals_plus_plane": theirs_total / ours_total,
        "plane_error_deg": fitted.tilt_deg(scene.plane.normal),
        "plane_error_mm": abs(fitted.offset_m - scene.plane.offset_m) * 1e3,
    }


def run_encoding_benchmark(profile: Profile, out_dir: Path, repeats: int = 20) -> dict[str, Any]:
    """Time ours vs Open3D at both sizes; write ``encoding_benchmark.json``/``.md``; return data."""
    import open3d as o3d

    results: dict[str, Any] = {}
    rows = []
    for size, intrinsics in BENCH_SIZES.items():
        results[size] = _bench_size(intrinsics, profile, repeats)
        ours, theirs = results[size]["ours"], results[size]["open3d"]
        rows.append([size, ours["plane_fit_ms"], ours["normals_ms"], ours["h_only_cached_ms"],
                     ours["hha_cached_ms"], theirs["normals_ms"], theirs["segment_plane_ms"],
                     f"{results[size]['speedup_normals_plus_plane']:.1f}x"])
    report = {"benchmark": "encoding", "repeats": repeats, "profile": profile.name,
              "environment": environment_info(), "open3d_version": o3d.__version__,
              "results": results}
    headers = ["size", "ours plane fit ms", "ours normals ms", "ours H-only ms",
               "ours HHA ms", "Open3D normals ms", "Open3D segment_plane ms",
               "speed-up (normals+plane)"]
    table = markdown_table(headers, rows)
    write_json(out_dir / "encoding_benchmark.json", report)
    atomic_write_text(out_dir / "encoding_benchmark.md",
        f"# Encoding benchmark\n\nMedian of {repeats} runs (Open3D: {max(3, repeats // 4)}), "
        f"one process, {report['environment']['cpu']}.\n\n{table}")
    print(table, end="")
    return report
