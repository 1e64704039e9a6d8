"""The package's import rules (docs/architecture.md), checked on every module's source.

Every import counts, also those inside functions: a lazy import of torch in the runtime is
still a runtime that needs torch. And ``import edgeseg.runtime`` with only ``edgeseg/`` on the
path (a robot that copies the package) loads no training, export or heavy module.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Source folder → the package it installs as.
SOURCES = {"edgeseg": ROOT / "edgeseg", "edgeseg.export": ROOT / "export",
           "edgeseg.compress": ROOT / "compress"}

HEAVY = ("torch", "open3d")
STAGES_AFTER_PREPROCESS = ("edgeseg.model", "edgeseg.train", "edgeseg.export", "edgeseg.compress",
                           "edgeseg.runtime", "edgeseg.evaluation", "edgeseg.benchmarks")
BASICS = ("edgeseg.geometry", "edgeseg.reports", "edgeseg.config", "edgeseg.io", "edgeseg.blas")

# package → module prefixes it must never import (prefix match on dotted names).
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "edgeseg.runtime": HEAVY + ("edgeseg.model", "edgeseg.train", "edgeseg.export",
                                "edgeseg.compress", "edgeseg.data", "edgeseg.synth",
                                "edgeseg.evaluation", "edgeseg.benchmarks"),
    "edgeseg.preprocess": HEAVY + STAGES_AFTER_PREPROCESS + ("edgeseg.data", "edgeseg.synth"),
    "edgeseg.model": ("edgeseg.train", "edgeseg.export", "edgeseg.compress", "edgeseg.runtime",
                      "edgeseg.evaluation", "edgeseg.data", "edgeseg.synth", "edgeseg.benchmarks"),
    "edgeseg.data": ("edgeseg.model", "edgeseg.train", "edgeseg.export", "edgeseg.compress",
                     "edgeseg.runtime", "edgeseg.evaluation", "edgeseg.benchmarks"),
    "edgeseg.synth": ("edgeseg.model", "edgeseg.train", "edgeseg.export", "edgeseg.compress",
                      "edgeseg.runtime", "edgeseg.evaluation", "edgeseg.benchmarks",
                      "edgeseg.preprocess", "edgeseg.robot"),
    "edgeseg.train": ("edgeseg.export", "edgeseg.compress", "edgeseg.runtime",
                      "edgeseg.evaluation.runner", "edgeseg.evaluation.predictors",
                      "edgeseg.evaluation.outputs", "edgeseg.benchmarks"),
    "edgeseg.robot": HEAVY + ("edgeseg.model", "edgeseg.train", "edgeseg.export",
                              "edgeseg.compress", "edgeseg.synth", "edgeseg.evaluation",
                              "edgeseg.benchmarks", "edgeseg.data.torch_dataset",
                              "edgeseg.data.augment", "edgeseg.cluster"),
    "edgeseg.annotate": HEAVY + ("edgeseg.model", "edgeseg.train", "edgeseg.export",
                                 "edgeseg.compress", "edgeseg.synth", "edgeseg.evaluation",
                                 "edgeseg.benchmarks"),
    "edgeseg.scenes": HEAVY + STAGES_AFTER_PREPROCESS + ("edgeseg.data", "edgeseg.synth"),
    # The cluster drivers come after the robot and evaluation code they distribute.
    "edgeseg.cluster": HEAVY + ("edgeseg.model", "edgeseg.train", "edgeseg.export",
                                "edgeseg.compress", "edgeseg.synth", "edgeseg.benchmarks"),
    **{basic: HEAVY + STAGES_AFTER_PREPROCESS + ("edgeseg.data", "edgeseg.synth",
                                                 "edgeseg.preprocess", "edgeseg.scenes")
       for basic in BASICS},
}


def _modules() -> list[tuple[str, Path]]:
    found = []
    for package, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found.append((".".join((package, *parts)), path))
    return found


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _matches(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def test_no_module_breaks_the_import_rules() -> None:
    violations = []
    for module, path in _modules():
        imported = _imports(path)
        rules = [forbidden for package, forbidden in FORBIDDEN.items() if _matches(module, package)]
        for forbidden in rules:
            violations += [f"{module} imports {name}" for name in sorted(imported)
                           if any(_matches(name, prefix) for prefix in forbidden)]
        if not _matches(module, "edgeseg.cli") and module != "edgeseg.__main__":
            violations += [f"{module} imports {name} (library → CLI)" for name in sorted(imported)
                           if _matches(name, "edgeseg.cli")]
    assert violations == []


def test_the_rules_see_the_modules_they_guard() -> None:
    """The scan must find the packages it checks (a renamed folder would pass silently)."""
    names = {name for name, _ in _modules()}
    for package in ("edgeseg.runtime", "edgeseg.robot", "edgeseg.preprocess", "edgeseg.model",
                    "edgeseg.export",
                    "edgeseg.compress", "edgeseg.cli", *BASICS):
        assert package in names
    assert "torch" in _imports(SOURCES["edgeseg"] / "model" / "net.py")


def test_runtime_imports_with_only_the_package_folder_on_the_path(tmp_path: Path) -> None:
    shutil.copytree(SOURCES["edgeseg"], tmp_path / "edgeseg",
                    ignore=shutil.ignore_patterns("__pycache__", "*.onnx", "*.pt"))
    probe = ("import sys, edgeseg.runtime\n"
             "print(edgeseg.runtime.__file__)\n"
             "print(' '.join(sorted(sys.modules)))\n")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    where, loaded = done.stdout.splitlines()
    assert Path(where).is_relative_to(tmp_path)  # the copy, not the installed package
    loaded_set = set(loaded.split())
    bad = sorted(m for m in loaded_set if any(_matches(m, p) for p in (
        "torch", "open3d", "edgeseg.export", "edgeseg.model", "edgeseg.train", "edgeseg.compress",
        "edgeseg.cli")))
    assert bad == []
