"""Benchmark of reading binary_compressed PCD files: our reader with the compiled LZF decoder
(python-lzf), with the pure-Python decoder, and Open3D's reader, in one process.

The clouds are the bundled mOSD captures (640x480, written by PCL with real LZF compression),
read from disk each time. Times are medians of ``repeats`` after a warm-up.

Run: ``python -m edgeseg.benchmarks.pcd [--repeats N] [FILE.pcd ...]``; prints one line per
reader and file.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from unittest import mock

from edgeseg.benchmarks.timing import median_seconds
from edgeseg.errors import InputError
from edgeseg.io import pcd

DEFAULT_FILES = tuple(Path(__file__).resolve().parents[2] / "tests" / "data" / "mosd" / f"{n}.pcd"
                      for n in ("test0", "test31"))


def time_pcd_readers(path: Path, repeats: int = 5) -> dict[str, float | None]:
    """Median milliseconds to read ``path`` per reader: ``compiled`` (python-lzf, None when
    not installed), ``python`` (pure-Python LZF) and ``open3d`` (None when not installed)."""
    if repeats < 1:
        raise InputError(f"--repeats: expected at least 1, got {repeats}")
    times: dict[str, float | None] = {"compiled": None, "python": None, "open3d": None}
    if pcd.lzf_backend() == "python-lzf":
        times["compiled"] = median_seconds(lambda: pcd.read_pcd(path), repeats)[1] * 1e3
    with mock.patch.object(pcd, "_LZF_DECODE", None):
        times["python"] = median_seconds(lambda: pcd.read_pcd(path), max(1, repeats // 2))[1] * 1e3
    try:
        import open3d as o3d
    except ImportError:
        return times
    times["open3d"] = median_seconds(lambda: o3d.io.read_point_cloud(str(path)), repeats)[1] * 1e3
    return times


def main(argv: Sequence[str] | None = None) -> int:
    """Print the read times of each file."""
    parser = argparse.ArgumentParser(prog="python -m edgeseg.benchmarks.pcd",
                                     description="Time binary_compressed PCD reading.")
    parser.add_argument("files", nargs="*", type=Path, default=list(DEFAULT_FILES))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    fmt = lambda v: "n/a" if v is None else f"{v:.1f} ms"  # noqa: E731
    for path in args.files:
        cloud = pcd.read_pcd(path)
        times = time_pcd_readers(path, args.repeats)
        print(f"{path.name} ({cloud.width}x{cloud.height}, DATA {cloud.header['DATA']}): "
              f"ours + python-lzf {fmt(times['compiled'])}, ours + pure-Python LZF "
              f"{fmt(times['python'])}, Open3D {fmt(times['open3d'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
