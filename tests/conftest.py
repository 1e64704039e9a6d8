"""Shared fixtures: the real mOSD frames (read once) and small analytic scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edgeseg.geometry.camera import Intrinsics
from edgeseg.io.pcd import PointCloudFile, read_pcd

DATA = Path(__file__).parent / "data"
MOSD_FRAMES = ("test0", "test31")
KINECT_960 = Intrinsics(1081.37, 1081.37, 959.5, 539.5, 1920, 1080).scaled(960, 540)


@pytest.fixture(autouse=True, scope="session")
def _engine_cache(tmp_path_factory) -> None:
    """Engine ``auto`` caches its measurements: in a folder of the test session, not ~/.cache."""
    import os

    os.environ["EDGESEG_CACHE_DIR"] = str(tmp_path_factory.mktemp("engine_cache"))


@pytest.fixture(scope="session")
def mosd() -> dict[str, PointCloudFile]:
    """The two bundled mOSD clouds, keyed by name."""
    return {name: read_pcd(DATA / "mosd" / f"{name}.pcd") for name in MOSD_FRAMES}


@pytest.fixture(scope="session")
def small_intrinsics() -> Intrinsics:
    """A 160x120 camera with a Kinect-like field of view."""
    return Intrinsics(140.0, 140.0, 79.5, 59.5, 160, 120)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors in degrees."""
    cos = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
