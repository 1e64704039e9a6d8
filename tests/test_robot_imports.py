"""Robot code runs on the torch-free runtime only: it never imports the model, training or
export packages (or torch/open3d), and importing it needs neither rosbags nor rclpy."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROBOT = Path(__file__).resolve().parents[1] / "edgeseg" / "robot"
# What robot code may import from edgeseg: the runtime and what the runtime stands on, and
# the dataset folder format (numpy/YAML only) for `edgeseg extract`.
ALLOWED = ("edgeseg.runtime", "edgeseg.io", "edgeseg.preprocess", "edgeseg.geometry",
           "edgeseg.frame", "edgeseg.errors", "edgeseg.atomic", "edgeseg.config",
           "edgeseg.data.format", "edgeseg.robot")
FORBIDDEN = ("torch", "open3d", "edgeseg.model", "edgeseg.train", "edgeseg.export",
             "edgeseg.compress", "edgeseg.synth", "edgeseg.cli", "edgeseg.evaluation",
             "edgeseg.benchmarks")


def _matches(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_robot_modules_import_only_the_torch_free_runtime():
    modules = sorted(ROBOT.glob("*.py"))
    assert len(modules) >= 10  # the scan sees the package
    violations = []
    for path in modules:
        for name in sorted(_imports(path)):
            if any(_matches(name, p) for p in FORBIDDEN):
                violations.append(f"{path.name}: {name}")
            elif _matches(name, "edgeseg") and not any(_matches(name, p) for p in ALLOWED):
                violations.append(f"{path.name}: {name} (not in the allowed list)")
    assert violations == []


def test_importing_the_robot_package_loads_no_training_code_nor_ros():
    probe = ("import sys, edgeseg.robot, edgeseg.robot.replay, edgeseg.robot.ros2_node\n"
             "print(' '.join(sorted(sys.modules)))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = done.stdout.split()
    bad = [m for m in loaded if any(_matches(m, p) for p in
                                    ("torch", "open3d", "edgeseg.model", "edgeseg.train",
                                     "edgeseg.export", "rclpy", "rosbags"))]
    assert bad == []


def test_the_generator_does_not_import_robot_code():
    synth = ROBOT.parent / "synth"
    bad = [f"{p.name}: {n}" for p in sorted(synth.glob("*.py")) for n in sorted(_imports(p))
           if _matches(n, "edgeseg.robot")]
    assert bad == []
