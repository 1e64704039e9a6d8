"""Robot code runs on the torch-free runtime only (the forbidden imports are in
``test_architecture``); here: what it may import at all, and that importing it needs neither
training code nor rosbags nor rclpy."""

from __future__ import annotations

import subprocess
import sys

from tests.test_architecture import SOURCES, _imports, _matches, _modules

# What robot code may import from edgeseg: the runtime and what the runtime stands on (the
# BLAS probe of the reports among it), and the dataset folder format and the split assignment
# (numpy/YAML only) for `edgeseg extract`.
ALLOWED = ("edgeseg.runtime", "edgeseg.io", "edgeseg.preprocess", "edgeseg.geometry",
           "edgeseg.frame", "edgeseg.errors", "edgeseg.atomic", "edgeseg.config",
           "edgeseg.reports", "edgeseg.blas", "edgeseg.data.format", "edgeseg.data.splits",
           "edgeseg.robot")


def test_robot_modules_import_only_the_runtime_side() -> None:
    modules = [(name, path) for name, path in _modules() if _matches(name, "edgeseg.robot")]
    assert len(modules) >= 10  # the scan sees the package
    violations = [f"{name}: {imported}" for name, path in modules
                  for imported in sorted(_imports(path))
                  if _matches(imported, "edgeseg") and not any(_matches(imported, p) for p in ALLOWED)]
    assert violations == []


def test_importing_the_robot_package_loads_no_training_code_nor_ros() -> None:
    probe = ("import sys, edgeseg.robot, edgeseg.robot.replay, edgeseg.robot.ros2_node\n"
             "print(' '.join(sorted(sys.modules)))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, cwd=SOURCES["edgeseg"].parent)
    assert done.returncode == 0, done.stderr
    bad = [m for m in done.stdout.split() if any(_matches(m, p) for p in (
        "torch", "open3d", "edgeseg.model", "edgeseg.train", "edgeseg.export", "rclpy", "rosbags"))]
    assert bad == []
