"""The package installs as one namespace: editable here, and from a built wheel."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIGHT_CHECK = (
    "import sys, edgeseg, edgeseg.runtime, edgeseg.export, edgeseg.compress\n"
    "heavy = sorted(m for m in ('torch', 'open3d', 'onnx') if m in sys.modules)\n"
    "assert not heavy, heavy\n"
    "print(edgeseg.__file__)\n"
)


def test_import_edgeseg_and_runtime_stay_light():
    result = subprocess.run([sys.executable, "-c", LIGHT_CHECK], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_editable_install_maps_export_and_compress_into_the_namespace():
    import edgeseg.compress
    import edgeseg.export
    import edgeseg.profiles

    assert Path(edgeseg.export.__file__).parent == ROOT / "export"
    assert Path(edgeseg.compress.__file__).parent == ROOT / "compress"
    assert (Path(edgeseg.profiles.__file__).parent / "thesis.yaml").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out), str(ROOT)], check=True, capture_output=True)
    return next(out.glob("edgeseg-*.whl"))


def test_wheel_has_no_top_level_export_or_compress(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"edgeseg", next(t for t in tops if t.endswith(".dist-info"))}
    assert "edgeseg/export/__init__.py" in names and "edgeseg/compress/pruning.py" in names
    assert "edgeseg/profiles/thesis.yaml" in names
    for name in ("edge_rgbh_crf.onnx", "edge_rgbh_crf.pt", "edge_rgbh_crf_stage.onnx",
                 "edge_rgbh_crf_stage_int8.onnx", "MODEL_CARD.md"):
        assert f"edgeseg/pretrained/{name}" in names


def test_wheel_installs_and_imports(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(target), str(wheel)], check=True, capture_output=True)
    assert not (target / "export").exists() and not (target / "compress").exists()
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    result = subprocess.run([sys.executable, "-c", LIGHT_CHECK +
                             "from edgeseg.config import load_profile; load_profile('tiny')"],
                            capture_output=True, text=True, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().startswith(str(target))
