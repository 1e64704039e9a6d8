"""Every install flavour works on its own: a clean venv per flavour (the runtime core
``pip install edgeseg`` and each extra), the package installed from a built wheel, and a
command of that flavour run in it. Catches a dependency that only another extra brings (eval
needing matplotlib or tqdm, a PCD needing python-lzf, …).

Slow (minutes: each venv downloads or unpacks its dependencies). It runs in CI all the same:
``make test`` runs ``pytest -q`` and nothing deselects ``slow``; ``-m 'not slow'`` skips it
while developing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WAREHOUSE = ROOT / "tests" / "data" / "warehouse"
PRETRAINED = ROOT / "edgeseg" / "pretrained"
# torch first and pinned, as the Makefile does: a looser requirement pulls a CUDA build.
TORCH = "torch==2.13.0"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("flavour-wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out), str(ROOT)], check=True, capture_output=True)
    return next(out.glob("edgeseg-*.whl"))


def _venv(root: Path, requirements: list[str]) -> dict[str, str]:
    """A fresh venv at ``root`` with ``requirements`` installed in order (each a pip call);
    returns the environment to run its commands in."""
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True, capture_output=True)
    env = {k: v for k, v in os.environ.items()
           if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    env.update(PATH=f"{root / 'bin'}:/usr/bin:/bin", OMP_NUM_THREADS="1")
    for requirement in requirements:
        # --no-compile: byte-compiling every installed module (torch, open3d) was most of the
        # install's time; the commands below compile what they import.
        done = subprocess.run([str(root / "bin" / "python"), "-m", "pip", "install", "-q",
                               "--no-compile", requirement], capture_output=True, text=True,
                              env=env)
        assert done.returncode == 0, done.stderr[-3000:]
    return env


def _run(env: dict[str, str], cwd: Path, *command: str) -> str:
    done = subprocess.run(list(command), capture_output=True, text=True, env=env, cwd=cwd)
    assert done.returncode == 0, (command, done.stdout[-2000:], done.stderr[-3000:])
    return done.stdout


def _modules(env: dict[str, str], cwd: Path, *names: str) -> dict[str, bool]:
    code = ("import importlib.util, json, sys; print(json.dumps({n: importlib.util.find_spec(n) "
            "is not None for n in sys.argv[1:]}))")
    return json.loads(_run(env, cwd, "python", "-c", code, *names))


def _eval(env: dict[str, str], cwd: Path, model: Path, out: Path) -> dict:
    _run(env, cwd, "edgeseg", "eval", "--model", str(model), "--data", str(WAREHOUSE), "--out",
         str(out), "--max-frames", "2", "--overlays", "1")
    return json.loads((out / "metrics.json").read_text())


def test_runtime_core_alone_evaluates_onnx_and_encodes(wheel: Path, tmp_path: Path) -> None:
    env = _venv(tmp_path / "venv", [str(wheel)])
    assert _modules(env, tmp_path, "torch", "open3d", "matplotlib", "tqdm", "lzf") == dict.fromkeys(
        ("torch", "open3d", "matplotlib", "tqdm", "lzf"), False)
    report = _eval(env, tmp_path, PRETRAINED / "edge_rgbh_crf.onnx", tmp_path / "eval")
    assert report["frames"] == 2 and report["mIU"] > 0.5
    assert not (tmp_path / "eval" / "trimap.png").exists()  # no matplotlib: no plot, no crash
    _run(env, tmp_path, "edgeseg", "encode", str(ROOT / "tests" / "data" / "mosd" / "test0.pcd"),
         "--profile", "mosd", "--out", str(tmp_path / "encode"))
    assert (tmp_path / "encode" / "test0_h.png").is_file()


def test_train_extra_evaluates_a_checkpoint_with_plots(wheel: Path, tmp_path: Path) -> None:
    env = _venv(tmp_path / "venv", [TORCH, f"{wheel}[train]"])
    report = _eval(env, tmp_path, PRETRAINED / "edge_rgbh_crf.pt", tmp_path / "eval")
    assert report["model_kind"] == "checkpoint" and report["mIU"] > 0.5
    assert (tmp_path / "eval" / "trimap.png").stat().st_size > 1000


def test_data_extra_renders_a_dataset_and_decodes_lzf_in_c(wheel: Path, tmp_path: Path) -> None:
    env = _venv(tmp_path / "venv", [f"{wheel}[data]"])
    _run(env, tmp_path, "edgeseg", "synth", "--out", str(tmp_path / "synth"), "--frames", "2",
         "--resolution", "64x48", "--workers", "1", "--no-progress")
    assert (tmp_path / "synth" / "dataset.yaml").is_file()
    backend = _run(env, tmp_path, "python", "-c",
                   "from edgeseg.io.pcd import lzf_backend; print(lzf_backend())")
    assert backend.strip() == "python-lzf"


def test_dev_extra_runs_the_tools_and_plots(wheel: Path, tmp_path: Path) -> None:
    env = _venv(tmp_path / "venv", [f"{wheel}[dev]"])
    _eval(env, tmp_path, PRETRAINED / "edge_rgbh_crf.onnx", tmp_path / "eval")
    assert (tmp_path / "eval" / "trimap.png").is_file()
    _run(env, tmp_path, "python", "-m", "pytest", "--version")
    _run(env, tmp_path, "ruff", "--version")
