"""``edgeseg select`` over several dataset folders and a bag on a local Ray cluster of 2 worker
processes (127.0.0.1), against the serial ``edgeseg select`` over one folder that holds all
the same frames (built here by hand, the bag through ``edgeseg extract``): the same pick,
the same ranking, the same files; a broken input among good ones; bad arguments."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

ray = pytest.importorskip("ray")
pytest.importorskip("rosbags")

from edgeseg.cli.main import main  # noqa: E402
from tests.interruptible import edgeseg_argv  # noqa: E402
from tests.ray_cluster import COMMON, local_ray_cluster  # noqa: E402
from tests.robot_bags import DATA, write_mosd_bag  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    """One local Ray cluster for the module: its GCS address."""
    with local_ray_cluster(ray) as address:
        yield address


def _yaml(folder: Path) -> dict:
    return yaml.safe_load((folder / "dataset.yaml").read_text())


def _subset(source: Path, target: Path, names: list[str]) -> Path:
    """A copy of the dataset ``source`` with only the frames ``names``."""
    shutil.copytree(source, target)
    info = _yaml(source)
    info["frames"] = [f for f in info["frames"] if f["name"] in names]
    info["splits"] = {"test": names}
    info.pop("class_pixels", None)
    info.pop("class_frequencies", None)
    (target / "dataset.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    return target


def _merge(folders: dict[str, Path], target: Path) -> Path:
    """One dataset folder holding every frame of ``folders`` (name → folder) as NAME-FRAME,
    each frame with its own intrinsics: the serial reference's input."""
    frames = []
    for name, folder in folders.items():
        info = _yaml(folder)
        for f in info["frames"]:
            key = f"{name}-{f['name']}"
            entry = {"name": key, "split": f.get("split") or "test",
                     "ground_plane": f.get("ground_plane"), "timestamp_s": f.get("timestamp_s"),
                     "intrinsics": f.get("intrinsics") or info["intrinsics"]}
            for role in ("rgb", "depth", "label"):
                entry[role] = f"{role}/{key}.png"
                (target / role).mkdir(parents=True, exist_ok=True)
                shutil.copy(folder / f[role], target / entry[role])
            frames.append(entry)
    first = _yaml(next(iter(folders.values())))
    (target / "dataset.yaml").write_text(yaml.safe_dump(
        {"classes": first["classes"], "depth_scale_m": 0.001, "frames": frames}, sort_keys=False))
    return target


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Two dataset folders (3 + 3 synthetic warehouse frames), a bag of 8 mOSD frames
    alternating two captures, of which every 3rd (0, 3, 6: the first and last are the same
    capture, near-duplicates) is scored, and the merged folder of all 9 frames."""
    root = tmp_path_factory.mktemp("select")
    names = [f"{i:06d}" for i in range(6)]
    part0 = _subset(DATA / "warehouse", root / "part0", names[:3])
    part1 = _subset(DATA / "warehouse", root / "part1", names[3:])
    bag = root / "bag.bag"
    write_mosd_bag(bag, 8, first_scene=1)
    extracted = root / "extracted"
    assert main(["extract", "--bag", str(bag), "--out", str(extracted), "--every", "3",
                 "--no-progress"]) == 0
    merged = _merge({"part0": part0, "part1": part1, "bag": extracted}, root / "merged")
    return part0, part1, bag, extracted, merged


def _select_n(args: list[str], out: Path, count: int) -> dict:
    assert main(["select", *args, "--count", str(count), "--out", str(out), *COMMON]) == 0
    return json.loads((out / "select.json").read_text())


def _select(args: list[str], out: Path) -> dict:
    return _select_n(args, out, 6)


def test_select_over_folders_and_a_bag_on_two_workers_equals_one_serial_select(
        cluster, inputs, tmp_path):
    part0, part1, bag, extracted, merged = inputs
    serial = _select([str(merged)], tmp_path / "serial")
    many = _select([f"{part0},{part1}", str(bag), "--every", "3", "--cluster", "auto",
                    "--chunk-frames", "2"], tmp_path / "many")
    assert many["job"]["executor"] == "ray" and many["job"]["parts"] == 2 + 2 + 1
    assert many["picked"] == serial["picked"] and many["frames_scored"] == 9
    keys = ("name", "mean_entropy", "mean_margin", "nearest_picked", "nearest_distance",
            "decision")
    assert [{k: r[k] for k in keys} for r in many["ranking"]] == \
        [{k: r[k] for k in keys} for r in serial["ranking"]]
    # The check can fail: the bag's captures repeat, so the pick skips near-duplicates and
    # takes frames of several inputs.
    assert any(r["decision"].startswith("near-duplicate") for r in many["ranking"])
    assert len({r["input"] for r in many["ranking"] if r["decision"] == "picked"}) >= 2
    # The same frames, byte for byte, with the same entries.
    out, ref = _yaml(tmp_path / "many"), _yaml(tmp_path / "serial")
    assert [f["name"] for f in out["frames"]] == [f["name"] for f in ref["frames"]]
    for f, g in zip(out["frames"], ref["frames"]):
        for role in ("rgb", "depth", "label"):
            assert f[role] == g[role]
            assert (tmp_path / "many" / f[role]).read_bytes() == \
                (tmp_path / "serial" / g[role]).read_bytes()
        assert f["intrinsics"] == g["intrinsics"] and f["ground_plane"] == g["ground_plane"]
    # Provenance: the input and its own frame name; a bag frame's number and stamp.
    stamps = {f["name"]: f["timestamp_s"] for f in _yaml(extracted)["frames"]}
    for row in many["ranking"]:
        source, frame = row["name"].split("-", 1)
        assert row["frame"] == frame
        assert row["input"] == str({"part0": part0, "part1": part1, "bag": bag}[source].resolve())
        if source == "bag":
            assert row["bag_frame"] == 3 * int(frame) and row["timestamp_s"] == stamps[frame]
    rows = {r["name"]: r for r in many["ranking"]}
    where = ("input", "frame", "timestamp_s", "bag_frame")
    assert out["source"]["frames"] == {n: {k: rows[n][k] for k in where if k in rows[n]}
                                       for n in many["picked"]}
    assert not (tmp_path / "many" / ".extract").exists()


def test_broken_inputs_are_reported_and_the_others_picked(cluster, inputs, tmp_path, capsys):
    part0, part1, _, _, _ = inputs
    holed = shutil.copytree(part1, tmp_path / "holed")
    (holed / "depth" / "000004.png").unlink()
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 40)
    out = tmp_path / "many"
    code = main(["select", str(part0), str(holed), str(bad), "--cluster", "auto", "--count", "6",
                 "--out", str(out), *COMMON])
    err = capsys.readouterr().err
    assert code == 2 and "2 input(s) failed" in err
    report = json.loads((out / "select.json").read_text())
    assert set(report["failed"]) == {str(holed), str(bad)}
    assert "000004.png" in report["failed"][str(holed)] and "bad.bag" in report["failed"][str(bad)]
    assert [i["frames_scored"] for i in report["inputs"]] == [3, 0, 0]
    # The pick over what was scored is that of a serial select over part0 alone.
    alone = _select([str(part0)], tmp_path / "alone")
    assert report["picked"] == [f"part0-{n}" for n in alone["picked"]]
    assert sorted(p.name for p in (out / "rgb").iterdir()) == \
        sorted(f"part0-{n}.png" for n in alone["picked"])


def test_ctrl_c_leaves_no_half_selection_and_the_same_command_then_picks(cluster, tmp_path):
    bag = tmp_path / "long.bag"
    write_mosd_bag(bag, 16)
    out = tmp_path / "picked"
    command = ["select", str(bag), "--count", "3", "--out", str(out), *COMMON]
    proc = subprocess.Popen(edgeseg_argv(*command, "--cluster", cluster),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and not list(
            (out / ".extract").glob("*/rgb/*.png")):
        time.sleep(0.02)
    assert proc.poll() is None, "the selection ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert not (out / "select.json").exists() and not (out / "dataset.yaml").exists()
    assert main([*command, "--cluster", "auto"]) == 0  # no --overwrite needed
    assert not (out / ".extract").exists()
    # One bag alone keeps extract's frame names: the serial select over its extraction.
    extracted = tmp_path / "extracted"
    assert main(["extract", "--bag", str(bag), "--out", str(extracted), "--every", "1",
                 "--no-progress"]) == 0
    serial = _select_n([str(extracted)], tmp_path / "serial", 3)
    assert json.loads((out / "select.json").read_text())["picked"] == serial["picked"]


@pytest.mark.parametrize("extra,message", [
    (["/nonexistent/*"], "INPUT: expected a glob that matches"),
    (["{0}", "{1}", "--every", "2"], "--every: expected a bag among the inputs"),
    (["{0}", "--image-topic", "/c"], "--image-topic: expected a bag among the inputs"),
    (["{0}", "{1}", "--cluster", "nowhere"], "--cluster: expected local"),
    (["{0}", "{1}", "--workers", "2"], "--workers: expected it with --cluster local"),
    (["{0}", "{1}", "--chunk-frames", "-1"], "--chunk-frames: expected 0"),
    (["{0}", "{1}", "--count", "0"], "--count: expected at least 1"),
    (["{0}", "{2}/part0"], "expected one output name per input"),
    (["{0}", "{2}/mosd_classes"], "expected one class list in every input"),
    (["{0}", "{2}/scaled"], "expected one depth_scale_m in every input"),
    (["{2}/holed", "{2}/mosd_classes/rgb"], "expected at least one input to score"),
])
def test_bad_select_arguments_are_one_line_exit_2(inputs, tmp_path, capsys, extra, message):
    part0, part1, _, _, _ = inputs
    shutil.copytree(part0, tmp_path / "part0")
    other = _yaml(part0)
    other["classes"] = {"names": ["table", "object"]}
    shutil.copytree(part0, tmp_path / "mosd_classes")
    (tmp_path / "mosd_classes" / "dataset.yaml").write_text(yaml.safe_dump(other))
    scaled = dict(_yaml(part0), depth_scale_m=0.0001)
    shutil.copytree(part0, tmp_path / "scaled")
    (tmp_path / "scaled" / "dataset.yaml").write_text(yaml.safe_dump(scaled))
    shutil.copytree(part0, tmp_path / "holed")
    (tmp_path / "holed" / "depth" / "000000.png").unlink()
    extra = [e.format(part0, part1, tmp_path) for e in extra]
    count = [] if "--count" in extra else ["--count", "2"]
    code = main(["select", *extra, *count, "--out", str(tmp_path / "out"), *COMMON])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
