import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgeseg.cli.main import build_parser, main

from .conftest import DATA

MOSD = DATA / "mosd"


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # noqa: SLF001 (argparse internals)
    assert "encode" in commands
    for name in commands:
        with pytest.raises(SystemExit) as exit_info:
            main([name, "--help"])
        assert exit_info.value.code == 0
        assert "usage: edgeseg " + name in capsys.readouterr().out


def test_encode_pcd_sequence_writes_images_report_and_profile(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["encode", str(MOSD / "test0.pcd"), str(MOSD / "test31.pcd"), "--profile", "mosd",
                 "--out", str(out), "--set", "encoding.height_range_m=[0, 0.4]"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "test0.pcd: 640x480, plane" in printed and "(fitted," in printed
    assert "test31.pcd: 640x480, plane" in printed and "(cached," in printed  # static plane
    hha = cv2.imread(str(out / "test0_hha.png"), cv2.IMREAD_UNCHANGED)
    h = cv2.imread(str(out / "test0_h.png"), cv2.IMREAD_UNCHANGED)
    assert hha.shape == (480, 640, 3) and h.shape == (480, 640) and h.dtype == np.uint8
    values = np.load(out / "test0_values.npy")
    assert values.shape == (480, 640, 3) and not np.isnan(values).any()
    assert (out / "test0_preview.png").is_file()
    report = json.loads((out / "encode.json").read_text())
    assert [f["plane_fitted"] for f in report["frames"]] == [True, False]
    assert report["frames"][0]["inlier_fraction"] > 0.5 and "cpu" in report["environment"]
    resolved = yaml.safe_load((out / "profile.resolved.yaml").read_text())
    assert resolved["name"] == "mosd" and resolved["encoding"]["height_range_m"] == [0.0, 0.4]


def test_encode_depth_png_with_intrinsics(tmp_path):
    out = tmp_path / "esanet"
    code = main(["encode", str(DATA / "esanet" / "sample_depth.png"), "--rgb",
                 str(DATA / "esanet" / "sample_rgb.png"), "--intrinsics", "365.5,365.5,255.5,211.5",
                 "--depth-scale", "0.0001", "--max-valid-raw", "65534", "--profile", "esanet",
                 "--channels", "h", "--out", str(out)])
    assert code == 0
    h = cv2.imread(str(out / "sample_depth_h.png"), cv2.IMREAD_UNCHANGED)
    assert h.shape == (424, 512)
    assert not (out / "sample_depth_hha.png").exists()
    report = json.loads((out / "encode.json").read_text())
    assert 1.0 < report["frames"][0]["plane"][3] < 1.5  # camera ≈ 1.2 m above the floor


@pytest.mark.parametrize("args, message", [
    (["encode", "missing.pcd", "--out", "{tmp}/a"], "expected existing input files"),
    (["encode", str(DATA / "esanet" / "sample_depth.png"), "--out", "{tmp}/b"], "expected intrinsics"),
    (["encode", str(MOSD / "test0.pcd"), "--out", "{tmp}/c", "--set", "ground.max_tilt=3"],
     "did you mean 'max_tilt_deg'"),
    (["encode", str(MOSD / "test0.pcd"), "--out", "{tmp}/d", "--intrinsics", "1,2"],
     "expected 4 comma-separated numbers"),
    (["encode", str(MOSD / "test0.pcd"), "--out", "{tmp}/e"], "mount prior"),  # thesis prior
    (["encode", str(MOSD / "test0.pcd"), "--out", "{tmp}/full", "--profile", "mosd"],
     "expected an empty or new folder"),
])
def test_user_mistakes_print_one_line_and_exit_2(tmp_path, capsys, args, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("precious")
    code = main([a.replace("{tmp}", str(tmp_path)) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err and err.startswith("edgeseg encode: error:")
    assert (tmp_path / "full" / "keep.txt").read_text() == "precious"


def test_python_dash_m_and_console_script_agree(tmp_path):
    result = subprocess.run([sys.executable, "-m", "edgeseg", "encode", "--help"],
                            capture_output=True, text=True, check=True)
    assert "--benchmark" in result.stdout
    bad = subprocess.run([sys.executable, "-m", "edgeseg", "encode", "x.pcd", "--out",
                          str(tmp_path / "o")], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_bench_commands_print_their_numbers(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``edgeseg bench pcd`` and ``bench crf`` run and print measured times (not asserted:
    timings are benchmarks), and bad values are one-line errors."""
    mosd = Path(__file__).parent / "data" / "mosd" / "test0.pcd"
    assert main(["bench", "pcd", str(mosd), "--repeats", "1"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("test0.pcd (640x480, DATA binary_compressed): ours + python-lzf ")
    assert main(["bench", "crf", "--out", str(tmp_path / "crf"), "--frames", "1", "--width", "96",
                 "--height", "54", "--repeats", "1", "--no-torch"]) == 0
    report = json.loads((tmp_path / "crf" / "crf_benchmark.json").read_text())
    assert report["frames"] == 1 and (tmp_path / "crf" / "crf_benchmark.md").is_file()
    assert main(["bench", "thesis-net", "--out", str(tmp_path / "t"), "--repeats", "0"]) == 2
