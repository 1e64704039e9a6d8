"""Benchmark of reading binary_compressed PCD files: our reader with the compiled LZF decoder
(python-lzf), with the pure-Python decoder, and Open3D's reader, in one process.

The clouds are the bundled mOSD captures (640x480, written by PCL with real LZF compression),
read from disk each time. Times are medians of ``repeats`` after a warm-up.

Run: ``edgeseg bench pcd [--repeats N] [FILE.pcd ...]``; prints one line per file.
"""

from __future__ import annotations

from pathlib import Path

from edgeseg.benchmarks.timing import median_seconds
from edgeseg.errors import InputError
from edgeseg.io import pcd


def time_pcd_readers(path: Path, repeats: int = 5) -> dict[str, float | None]:
    """Median milliseconds to read ``path`` per reader: ``compiled`` (python-lzf, None when
    not installed), ``python`` (pure-Python LZF) and ``open3d`` (None when not installed)."""
    if repeats < 1:
        raise InputError(f"--repeats: expected at least 1, got {repeats}")
    times: dict[str, float | None] = {"compiled": None, "python": None, "open3d": None}
    if pcd.lzf_backend() == "python-lzf":
        times["compiled"] = median_seconds(lambda: pcd.read_pcd(path), repeats)[1] * 1e3
    times["python"] = median_seconds(lambda: pcd.read_pcd(path, compiled_lzf=False),
                                     max(1, repeats // 2))[1] * 1e3
    try:
        import open3d as o3d
    except ImportError:
        return times
    times["open3d"] = median_seconds(lambda: o3d.io.read_point_cloud(str(path)), repeats)[1] * 1e3
    return times


def pcd_report_line(path: Path, repeats: int = 5) -> str:
    """One line: ``path``'s size and DATA mode and each reader's median read time."""
    cloud = pcd.read_pcd(path)
    times = time_pcd_readers(path, repeats)
    fmt = lambda v: "n/a" if v is None else f"{v:.1f} ms"  # noqa: E731
    return (f"{path.name} ({cloud.width}x{cloud.height}, DATA {cloud.header['DATA']}): "
            f"ours + python-lzf {fmt(times['compiled'])}, ours + pure-Python LZF "
            f"{fmt(times['python'])}, Open3D {fmt(times['open3d'])}")
