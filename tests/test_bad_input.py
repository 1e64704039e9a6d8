"""The bad-input table: user mistakes of every kind the reliability review found, each one a
single line on stderr and exit code 2 (CLI), or a project error type (library), and the
message names the file or the option at fault. Nothing here may end in a traceback.

Each case builds its inputs under ``tmp_path`` and returns (argv, needle): ``needle`` must
appear in the one-line message ("{tmp}" in it stands for the case's folder).
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from edgeseg.cli.main import main
from edgeseg.errors import ConfigError, EdgesegError, InputError
from edgeseg.pretrained import default_model_path

DATA = Path(__file__).parent / "data"
WAREHOUSE = DATA / "warehouse"
HEADER = ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\n"
          "HEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")


def _pcd(tmp: Path, body: bytes, *, w: int = 2, h: int = 2, n: int | None = None,
         data: str = "ascii", header: str | None = None) -> Path:
    text = header if header is not None else HEADER.format(w=w, h=h, n=w * h if n is None else n,
                                                          data=data)
    path = tmp / "bad.pcd"
    path.write_bytes(text.encode("ascii") + body)
    return path


def _encode(path: Path, tmp: Path) -> list[str]:
    return ["encode", str(path), "--out", str(tmp / "out")]


ROWS = b"0 0 1\n1 0 1\n0 1 1\n1 1 1\n"

# --- damaged or hostile PCD files (encode) -----------------------------------------------
PCD_CASES: dict[str, Callable[[Path], tuple[list[str], str]]] = {
    "pcd_ascii_garbage": lambda t: (_encode(_pcd(t, b"hello world !\n" * 4), t), "bad.pcd"),
    "pcd_too_few_rows": lambda t: (_encode(_pcd(t, b"10.5 10.5 10.5\n" * 3), t),
                                   "ASCII data rows"),
    "pcd_too_few_columns": lambda t: (_encode(_pcd(t, b"10.5 10.5\n" * 4), t), "rows of 2"),
    "pcd_non_ascii_bytes": lambda t: (_encode(_pcd(t, ROWS[:-3] + "é 1\n".encode()), t),
                                      "expected ASCII data"),
    "pcd_zero_width": lambda t: (_encode(_pcd(t, ROWS, w=0), t), "WIDTH/HEIGHT"),
    "pcd_negative_width": lambda t: (_encode(_pcd(t, ROWS, w=-4, n=4), t), "WIDTH/HEIGHT"),
    "pcd_width_not_a_number": lambda t: (_encode(_pcd(t, ROWS, header=HEADER.format(
        w="two", h=2, n=4, data="ascii")), t), "WIDTH"),
    "pcd_points_mismatch": lambda t: (_encode(_pcd(t, ROWS, n=5), t), "POINTS"),
    "pcd_unknown_type": lambda t: (_encode(_pcd(t, ROWS, header=HEADER.format(
        w=2, h=2, n=4, data="ascii").replace("TYPE F F F", "TYPE F F Q")), t), "TYPE/SIZE"),
    "pcd_no_data_line": lambda t: (_encode(_pcd(t, b"", header="VERSION 0.7\nFIELDS x y z\n"),
                                           t), "DATA"),
    "pcd_binary_truncated": lambda t: (_encode(_pcd(t, b"\0" * 20, data="binary"), t),
                                       "data bytes"),
    "pcd_compressed_wrong_raw_size": lambda t: (_encode(_pcd(
        t, struct.pack("<II", 49, 47) + bytes([31]) + b"\0" * 32 + bytes([15]) + b"\0" * 16,
        data="binary_compressed"), t), "uncompressed size"),
    "pcd_compressed_size_past_end": lambda t: (_encode(_pcd(
        t, struct.pack("<II", 4000, 48) + b"\0" * 10, data="binary_compressed"), t),
        "compressed bytes"),
    # 100 bytes that declare a 10^10-point cloud: refused before anything is allocated.
    "pcd_compressed_huge_declared_cloud": lambda t: (_encode(_pcd(
        t, struct.pack("<II", 8, 1_200_000_000) + b"\0" * 8, w=100_000, h=1000,
        data="binary_compressed"), t), "expected an LZF stream that can hold"),
    "pcd_compressed_corrupt_stream": lambda t: (_encode(_pcd(
        t, struct.pack("<II", 3, 48) + bytes([0xE0, 0xFF, 0xFF]), data="binary_compressed"), t),
        "bad.pcd"),
}


def _write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def _latin1_profile(t: Path) -> Path:
    return _write(t / "latin1.yaml", "name: caf\xe9\n".encode("latin-1"))


def _onnx_with_payload(t: Path, edit: Callable[[dict], object]) -> Path:
    """The default model with its pipeline metadata replaced by ``edit(payload)`` (a dict
    edited in place, or a string/object that replaces the JSON text)."""
    onnx = pytest.importorskip("onnx")
    from edgeseg.runtime.model_file import METADATA_KEY

    model = onnx.load(str(default_model_path("onnx")))
    prop = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    payload = json.loads(prop.value)
    replaced = edit(payload)
    prop.value = replaced if isinstance(replaced, str) else json.dumps(
        payload if replaced is None else replaced)
    path = t / "model.onnx"
    onnx.save(model, str(path))
    return path


def _seven_class_payload(payload: dict) -> None:
    names = [*payload["class_names"], "extra"]
    payload["class_names"] = names
    payload["profile"]["classes"]["names"] = names


def _seven_class_data(t: Path) -> Path:
    root = t / "data7"
    shutil.copytree(WAREHOUSE, root)
    meta = yaml.safe_load((root / "dataset.yaml").read_text())
    meta["classes"]["names"].append("extra")
    meta["classes"]["colours"].append([9, 9, 9])
    (root / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return root


def _dataset_with(t: Path, edit: Callable[[str], str | bytes]) -> Path:
    """A copy of the bundled frames whose dataset.yaml text is ``edit(text)``."""
    root = t / "data"
    shutil.copytree(WAREHOUSE, root)
    text = (root / "dataset.yaml").read_text()
    edited = edit(text)
    assert edited != text
    _write(root / "dataset.yaml", edited)
    return root


def _eval(model: Path, t: Path, *extra: str, data: Path = WAREHOUSE) -> list[str]:
    return ["eval", "--model", str(model), "--data", str(data), "--out", str(t / "eval"),
            "--max-frames", "1", "--overlays", "0", "--no-progress", *extra]


def _checkpoint(t: Path, edit: Callable[[dict], None]) -> Path:
    torch = pytest.importorskip("torch")
    payload = torch.load(default_model_path("checkpoint"), map_location="cpu", weights_only=True)
    edit(payload)
    path = t / "model.pt"
    torch.save(payload, path)
    return path


def _run_folder(t: Path, run_json: str | None, profile: bool = True) -> Path:
    run = t / "run"
    run.mkdir()
    if run_json is not None:
        (run / "run.json").write_text(run_json)
    if profile:
        shutil.copy(Path(__file__).parents[1] / "profiles" / "tiny.yaml",
                    run / "profile.resolved.yaml")
    return run


def _a_file(t: Path) -> Path:
    return _write(t / "taken.txt", "not a folder\n")


def _read_only(t: Path) -> Path:
    """A folder nobody can write into: mode 0555, and immutable when we run as root (root
    ignores mode bits); skips where neither works."""
    folder = t / "readonly"
    folder.mkdir()
    folder.chmod(0o555)
    if _writable(folder) and shutil.which("chattr"):
        subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
    if _writable(folder):
        pytest.skip("cannot make a read-only folder here")
    return folder


def _writable(folder: Path) -> bool:
    try:
        (folder / ".probe").touch()
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True


SYNTH = ["--frames", "1", "--resolution", "64x48", "--no-progress", "--workers", "1"]
TRAIN = ["--profile", "tiny", "--data", str(WAREHOUSE)]

CLI_CASES: dict[str, Callable[[Path], tuple[list[str], str]]] = {
    **PCD_CASES,
    # --- profile files that are not text ------------------------------------------------
    "profile_not_utf8_encode": lambda t: (["encode", "--benchmark", "--profile",
                                           str(_latin1_profile(t)), "--out", str(t / "o")],
                                          "latin1.yaml"),
    "profile_not_utf8_train": lambda t: (["train", "--profile", str(_latin1_profile(t)),
                                          "--data", str(WAREHOUSE), "--out", str(t / "r")],
                                         "latin1.yaml"),
    "scene_not_utf8_synth": lambda t: (["synth", "--out", str(t / "s"), "--scene",
                                        str(_latin1_profile(t)), *SYNTH], "latin1.yaml"),
    # --- option values -------------------------------------------------------------------
    "encode_repeats_zero": lambda t: (["encode", "--benchmark", "--repeats", "0", "--out",
                                       str(t / "o")], "--repeats"),
    "synth_seed_negative": lambda t: (["synth", "--out", str(t / "s"), "--seed", "-1", *SYNTH],
                                      "--seed"),
    "synth_frames_zero": lambda t: (["synth", "--out", str(t / "s"), *SYNTH, "--frames", "0"],
                                    "--frames"),
    "synth_workers_zero": lambda t: (["synth", "--out", str(t / "s"), *SYNTH, "--workers", "0"],
                                     "--workers"),
    "train_device_cuda_without_gpu": lambda t: (_skip_with_gpu() or ["train", *TRAIN, "--out",
                                                str(t / "r"), "--device", "cuda"], "--device"),
    "eval_device_bogus": lambda t: (_eval(default_model_path("checkpoint"), t, "--device",
                                          "bogus"), "--device"),
    "eval_device_cuda_for_onnx": lambda t: (_eval(default_model_path(), t, "--device", "cuda"),
                                            "--device"),
    "eval_device_cuda_without_gpu": lambda t: (_skip_with_gpu() or _eval(
        default_model_path("checkpoint"), t, "--device", "cuda"), "--device"),
    "eval_threads_zero": lambda t: (_eval(default_model_path(), t, "--threads", "0"),
                                    "--threads"),
    "eval_overlays_negative": lambda t: (_eval(default_model_path(), t, "--overlays", "-1"),
                                         "--overlays"),
    "eval_trimap_width_zero": lambda t: (_eval(default_model_path(), t, "--trimap-width", "0"),
                                         "--trimap-width"),
    "eval_fallback_plane_off_prior": lambda t: (_eval(default_model_path(), t,
                                                      "--fallback-plane", "0,0,-1,2"),
                                                "fallback plane"),
    # --- encode --plane against the camera-mount prior -----------------------------------
    "encode_plane_100m_away": lambda t: (["encode", str(DATA / "mosd" / "test0.pcd"),
                                          "--profile", "mosd", "--plane", "0,-1,0,100", "--out",
                                          str(t / "o")], "--plane"),
    "encode_plane_is_a_wall": lambda t: (["encode", str(DATA / "mosd" / "test0.pcd"),
                                          "--profile", "mosd", "--plane", "0,0,-1,1", "--out",
                                          str(t / "o")], "--plane"),
    # --- --out targets (export's belong to the export command's own checks) --------------
    "encode_out_is_a_file": lambda t: (["encode", "--benchmark", "--out", str(_a_file(t))],
                                       "--out"),
    "synth_out_is_a_file": lambda t: (["synth", "--out", str(_a_file(t)), *SYNTH], "--out"),
    "train_out_is_a_file": lambda t: (["train", *TRAIN, "--out", str(_a_file(t))], "--out"),
    "eval_out_is_a_file": lambda t: (["eval", "--model", str(default_model_path()), "--data",
                                      str(WAREHOUSE), "--out", str(_a_file(t))], "--out"),
    "encode_out_read_only": lambda t: (["encode", "--benchmark", "--out",
                                        str(_read_only(t) / "o")], "--out"),
    "synth_out_read_only": lambda t: (["synth", "--out", str(_read_only(t) / "s"), *SYNTH],
                                      "--out"),
    "train_out_read_only": lambda t: (["train", *TRAIN, "--out", str(_read_only(t) / "r")],
                                      "--out"),
    "eval_out_read_only": lambda t: (["eval", "--model", str(default_model_path()), "--data",
                                      str(WAREHOUSE), "--out", str(_read_only(t))], "--out"),
    # --- damaged run folders for train --resume ------------------------------------------
    "resume_run_json_not_json": lambda t: (["train", "--resume", str(_run_folder(t, "{bad"))],
                                           "run.json"),
    "resume_run_json_a_list": lambda t: (["train", "--resume", str(_run_folder(t, "[1, 2]"))],
                                         "run.json"),
    "resume_run_json_missing_keys": lambda t: (["train", "--resume", str(_run_folder(
        t, '{"init": null}'))], "stages"),
    "resume_run_json_bad_stages": lambda t: (["train", "--resume", str(_run_folder(
        t, '{"stages": ["warp"], "data": "d"}'))], "stages"),
    "resume_without_profile": lambda t: (["train", "--resume", str(_run_folder(
        t, '{"stages": ["rgb"], "data": "d"}', profile=False))], "profile.resolved.yaml"),
    "resume_run_json_not_utf8": lambda t: (["train", "--resume", str(_latin1_run(t))],
                                           "run.json"),
    # --- checkpoints -------------------------------------------------------------------------
    "checkpoint_profile_is_a_string": lambda t: (_eval(_checkpoint(
        t, lambda p: p.__setitem__("profile", "edge")), t), "model.pt"),
    "checkpoint_profile_is_a_list": lambda t: (_eval(_checkpoint(
        t, lambda p: p.__setitem__("profile", [1, 2])), t), "model.pt"),
    "checkpoint_missing_keys": lambda t: (_eval(_checkpoint(t, lambda p: p.pop("model")), t),
                                          "model.pt"),
    "checkpoint_not_a_checkpoint": lambda t: (_eval(_write(t / "model.pt", b"PK\3\4junk"), t),
                                              "model.pt"),
    # --- ONNX metadata as eval reads it -------------------------------------------------
    "onnx_metadata_bad_json": lambda t: (_eval(_onnx_with_payload(t, lambda p: "{nope"), t),
                                         "model.onnx"),
    "onnx_metadata_a_list": lambda t: (_eval(_onnx_with_payload(t, lambda p: [1, 2]), t),
                                       "model.onnx"),
    "onnx_metadata_missing_profile": lambda t: (_eval(_onnx_with_payload(
        t, lambda p: p.pop("profile") and None), t), "model.onnx"),
    "onnx_metadata_profile_wrong_type": lambda t: (_eval(_onnx_with_payload(
        t, lambda p: p.__setitem__("profile", "edge")), t), "model.onnx"),
    "onnx_metadata_class_names_wrong": lambda t: (_eval(_onnx_with_payload(
        t, lambda p: p.__setitem__("class_names", ["a", "b"])), t), "model.onnx"),
    # --- dataset folders as eval reads them ----------------------------------------------
    "dataset_yaml_not_utf8": lambda t: (_eval(default_model_path(), t, data=_dataset_with(
        t, lambda text: text.replace("warehouse", "caf\xe9").encode("latin-1"))),
        "dataset.yaml"),
    "dataset_yaml_value_of_wrong_kind": lambda t: (_eval(default_model_path(), t,
                                                         data=_dataset_with(t, lambda text: (
        text.replace("depth_scale_m: 0.001", "depth_scale_m: [0.001]")))), "dataset.yaml"),
    "dataset_yaml_plane_not_numbers": lambda t: (_eval(default_model_path(), t,
                                                       data=_dataset_with(t, lambda text: (
        text.replace("ground_plane: [-0.008338049", "ground_plane: [abc")))), "dataset.yaml"),
    # The profile says 7 classes, the graph scores 6: refused, not scored.
    "onnx_score_channels_differ_from_classes": lambda t: (_eval(
        _onnx_with_payload(t, _seven_class_payload), t, data=_seven_class_data(t)),
        "for the classes"),
    # --- issue 22: depth-image options, export's --out --------------------------------------
    "encode_depth_scale_inf": lambda t: (_encode_esanet(t, "--depth-scale", "inf"),
                                         "--depth-scale"),
    "encode_max_valid_raw_negative": lambda t: (_encode_esanet(
        t, "--depth-scale", "0.0001", "--max-valid-raw", "-1"), "--max-valid-raw"),
    "segment_depth_scale_zero": lambda t: (["segment", str(DATA / "esanet" / "sample_depth.png"),
                                            "--intrinsics", ESANET_INTRINSICS, "--depth-scale", "0",
                                            "--out", str(t / "o")], "--depth-scale"),
    "export_out_read_only": lambda t: (["export", "--model", str(default_model_path("checkpoint")),
                                        "--out", str(_read_only(t) / "m.onnx")], "--out"),
    # ONNX Runtime runs the graph as stored: a bf16 request to it is refused, before --out.
    "runtime_bf16_on_onnxruntime": lambda t: (["profile", "--engine", "onnxruntime",
                                               "--precision", "bf16", "--out", str(t / "p")],
                                              "with engine 'onnxruntime'"),
}

ESANET_INTRINSICS = "365.5,365.5,255.5,211.5"


def _encode_esanet(t: Path, *options: str) -> list[str]:
    return ["encode", str(DATA / "esanet" / "sample_depth.png"), "--intrinsics", ESANET_INTRINSICS,
            *options, "--profile", "esanet", "--out", str(t / "o")]


def _latin1_run(t: Path) -> Path:
    run = _run_folder(t, None)
    (run / "run.json").write_bytes(b'{"stages": ["rgb"], "data": "caf\xe9"}')
    return run


def _skip_with_gpu() -> None:
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("a CUDA GPU is present: --device cuda is valid here")


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_cli_user_mistake_is_one_line_and_exit_2(case: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    argv, needle = CLI_CASES[case](tmp_path)
    try:
        code = main(argv)
    finally:
        for folder in tmp_path.glob("readonly"):
            subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
            folder.chmod(0o755)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1 and lines[0].startswith(f"edgeseg {argv[0]}: error: "), err
    assert needle in lines[0], lines[0]


# --- the library: project error types, the file or field named -----------------------------
def _read_pcd_case(body_case: str) -> Callable[[Path], object]:
    def call(t: Path) -> object:
        from edgeseg.io.pcd import read_pcd

        argv, _ = PCD_CASES[body_case](t)
        return read_pcd(argv[1])
    return call


def _scores_check(scores: np.ndarray) -> Callable[[Path], object]:
    def call(t: Path) -> object:
        from edgeseg.config import load_profile
        from edgeseg.evaluation.predictors import labels_from_scores

        return labels_from_scores(scores, load_profile("edge"), t / "m.onnx")
    return call


def _nan_scores() -> np.ndarray:
    scores = np.zeros((6, 4, 5), np.float32)
    scores[:, 1, 1] = np.nan
    return scores


def _segmenter() -> object:
    from edgeseg.runtime import Segmenter

    return Segmenter.from_onnx(default_model_path("runtime"))


def _empty_frame(t: Path) -> object:
    from edgeseg.frame import Frame

    return _segmenter()(Frame(points=np.zeros((0, 0, 3), np.float32),
                              rgb=np.zeros((0, 0, 3), np.uint8)))


def _encode_without_plane(t: Path) -> object:
    from edgeseg.config import load_profile
    from edgeseg.preprocess.depth_encoding import encode_depth

    cloud = np.ones((4, 5, 3), np.float32)
    return encode_depth(cloud, None, load_profile("edge").encoding)


def _crf_on_nan(t: Path) -> object:
    from edgeseg.config import load_profile
    from edgeseg.runtime.crf import CRFParameters, SeparableCRF

    crf = load_profile("edge").crf
    unary = np.full((6, 8, 10), np.nan, np.float32)
    return SeparableCRF(crf, CRFParameters.initial(crf, 6)).refine_labels(
        unary, np.zeros((8, 10, 3), np.uint8))


LIBRARY_CASES: dict[str, tuple[Callable[[Path], object], type[EdgesegError], str]] = {
    "read_pcd_ascii_garbage": (_read_pcd_case("pcd_ascii_garbage"), InputError, "bad.pcd"),
    "read_pcd_huge_declared_cloud": (_read_pcd_case("pcd_compressed_huge_declared_cloud"),
                                     InputError, "bad.pcd"),
    "read_pcd_zero_width": (_read_pcd_case("pcd_zero_width"), InputError, "WIDTH"),
    "load_profile_not_utf8": (lambda t: __import__("edgeseg.config").config.load_profile(
        _latin1_profile(t)), ConfigError, "latin1.yaml"),
    "profile_from_dict_wrong_type": (lambda t: __import__(
        "edgeseg.config.loader").config.loader.profile_from_dict(["edge"]), ConfigError,
        "profile"),
    "scores_nan": (_scores_check(_nan_scores()), InputError, "finite scores"),
    "scores_wrong_channels": (_scores_check(np.zeros((5, 4, 5), np.float32)), InputError,
                              "m.onnx"),
    "plane_prior": (lambda t: __import__("edgeseg.preprocess.ground_plane").preprocess
                    .ground_plane.check_plane_prior(
                        __import__("edgeseg.geometry.plane").geometry.plane.GroundPlane.from_coefficients(
                            [0, -1, 0, 100]), __import__("edgeseg.config.schema").config.schema
                        .GroundConfig(), "--plane"), InputError, "--plane"),
    # --- issue 22: the runtime API and the preprocessing it exposes -------------------------
    "segmenter_from_onnx_none": (lambda t: __import__("edgeseg.runtime").runtime.Segmenter
                                 .from_onnx(None), InputError, "path: expected an ONNX file path"),
    "segmenter_empty_frame": (_empty_frame, InputError, "points: expected a frame of at least"),
    "segmenter_run_network_strings": (lambda t: _segmenter().run_network("abc", "def"), InputError,
                                      "rgb: expected a float32 array"),
    "encode_depth_plane_none": (_encode_without_plane, InputError, "plane: expected a GroundPlane"),
    "crf_unary_nan": (_crf_on_nan, InputError, "unary: expected finite scores"),
}


@pytest.mark.parametrize("case", sorted(LIBRARY_CASES))
def test_library_raises_project_errors_naming_the_input(case: str, tmp_path: Path) -> None:
    call, error, needle = LIBRARY_CASES[case]
    with pytest.raises(error) as raised:
        call(tmp_path)
    assert needle in str(raised.value)
    assert "\n" not in str(raised.value)


def test_the_table_covers_every_kind() -> None:
    kinds = {name.split("_")[0] for name in CLI_CASES}
    assert {"pcd", "profile", "scene", "encode", "synth", "train", "eval", "resume",
            "checkpoint", "onnx", "dataset"} <= kinds
    assert len(CLI_CASES) + len(LIBRARY_CASES) >= 55
