"""``edgeseg run --bags`` and multi-dataset ``edgeseg eval`` on a local Ray cluster of 2 worker
processes (127.0.0.1), against the serial commands: the same bags message for message
(serialized bytes), the same metrics number for number, and the faults of issue 21 (a worker
killed mid-bag, a corrupt bag, Ctrl-C of the driver then a resume)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ray = pytest.importorskip("ray")
pytest.importorskip("rosbags")
psutil = pytest.importorskip("psutil")

from edgeseg.cli.main import main  # noqa: E402
from edgeseg.cluster.executor import RayExecutor, SerialExecutor  # noqa: E402
from edgeseg.cluster.fleet_run import run_bags  # noqa: E402
from edgeseg.cluster.tasks import RunSettings  # noqa: E402
from edgeseg.config import load_profile  # noqa: E402
from edgeseg.evaluation.job import evaluate_model  # noqa: E402
from edgeseg.frame import Frame  # noqa: E402
from edgeseg.robot.bag import BagReader  # noqa: E402
from edgeseg.robot.segment import onnx_segmenter  # noqa: E402
from tests.interruptible import edgeseg_argv  # noqa: E402
from tests.ray_cluster import COMMON, MODEL, local_ray_cluster  # noqa: E402
from tests.robot_bags import DATA, mosd_arrays, read_bag, write_mosd_bag  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    """One local Ray cluster for the module: its GCS address."""
    with local_ray_cluster(ray) as address:
        yield address


def serialized(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """topic → [(log time, serialized message)] of a bag, in log-time order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(path) as reader:
        for m in reader.serialized_messages():
            out.setdefault(m.topic, []).append((m.log_time_ns, m.data))
    return out


def serial_run(bag: Path, out: Path) -> dict[str, list[tuple[int, bytes]]]:
    """The reference: plain ``edgeseg run --bag`` (one process, one bag)."""
    assert main(["run", "--bag", str(bag), "--out", str(out), *COMMON]) == 0
    return serialized(out)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Three bags (ROS 1 and ROS 2, starting on either mOSD scene, so the sequence plane of
    one is wrong for the next) and their serial outputs."""
    root = tmp_path_factory.mktemp("bags")
    inputs = root / "in"
    inputs.mkdir()
    write_mosd_bag(inputs / "a.bag", 4, first_scene=1)
    write_mosd_bag(inputs / "b_db3", 3)
    write_mosd_bag(inputs / "c.bag", 7, first_scene=1)
    reference = {name: serial_run(inputs / name, root / f"serial_{name}")
                 for name in ("a.bag", "b_db3", "c.bag")}
    return inputs, reference


def _manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def _listening(port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def client_address(cluster):
    """``ray://127.0.0.1:PORT``: a Ray Client server (proxy mode, as ``ray start --head`` runs
    it on port 10001) for the module's cluster, in its own process group, ended with it."""
    pytest.importorskip("grpc")  # Ray Client: ray[client] (the [cluster] extra)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    node = ray._private.worker.global_worker.node  # the proxy starts per-client servers there
    server = subprocess.Popen(
        [sys.executable, "-m", "ray.util.client.server", "--address", cluster, "--host",
         "127.0.0.1", "--port", str(port), "--mode", "proxy", "--runtime-env-agent-address",
         node.runtime_env_agent_address, "--node-id", ray.get_runtime_context().get_node_id()],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not _listening(port):
            assert server.poll() is None and time.monotonic() < deadline, "no client server"
            time.sleep(0.1)
        yield f"ray://127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):  # the group may be gone already
            os.killpg(server.pid, signal.SIGTERM)  # the proxy and the servers it started
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(server.pid, signal.SIGKILL)
            server.wait()


# The proxy's per-driver server once failed to start in 1 of 3 clean CI runs
# ("ConnectionAbortedError: Initialization failure from server", a start-up race inside Ray);
# ray_session now retries that for ray:// (tests/test_cluster_connect.py), and this test passed
# 10 of 10 runs at load average 3–4 after it (docs/cluster.md).
def test_bags_through_ray_client_equal_the_serial_run(cluster, client_address, bags, tmp_path):
    inputs, reference = bags
    out = tmp_path / "job"
    # Another process: this one is a driver of the cluster already.
    done = subprocess.run([sys.executable, "-m", "edgeseg", "run", "--bags", str(inputs / "a.bag"),
                           "--out", str(out), *COMMON, "--cluster", client_address],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert serialized(out / "a_edgeseg.bag") == reference["a.bag"]
    job = json.loads((out / "job_summary.json").read_text())
    assert job["executor"] == "ray" and job["slots"] == 2 and job["frames"] == 4


def test_bags_on_two_workers_equal_the_serial_runs(cluster, bags, tmp_path):
    inputs, reference = bags
    out = tmp_path / "job"
    assert main(["run", "--bags", f"{inputs}/*", "--cluster", "auto", "--out", str(out),
                 *COMMON]) == 0
    for name, expected in reference.items():
        output = out / (name.replace(".bag", "_edgeseg.bag") if name.endswith(".bag")
                        else f"{name}_edgeseg")
        assert serialized(output) == expected, name
    manifest = _manifest(out)
    assert {e["status"] for e in manifest["bags"].values()} == {"done"}
    job = json.loads((out / "job_summary.json").read_text())
    assert job["executor"] == "ray" and job["slots"] == 2 and job["frames"] == 4 + 3 + 7
    assert sum(w["frames"] for w in job["workers"].values()) == 14
    # every worker process loaded the model once, however many bags it ran
    loads = [r["load_s"] > 0 for e in manifest["bags"].values() for r in e["parts"].values()]
    assert sum(loads) == len(job["workers"])


def test_one_process_reuses_its_model_and_refits_the_plane_per_bag(bags, tmp_path):
    inputs, reference = bags
    settings = RunSettings(str(MODEL), "mosd", 1)
    # c (first scene test31) after b (test0): b's plane must not carry over into c
    summary = run_bags([inputs / "b_db3", inputs / "c.bag"], tmp_path / "job", settings,
                       SerialExecutor(), progress=False)
    assert summary.done == 2 and len(summary.workers) == 1
    assert serialized(tmp_path / "job" / "c_edgeseg.bag") == reference["c.bag"]


def test_a_bag_cut_into_parts_equals_the_serial_run(cluster, bags, tmp_path):
    inputs, reference = bags
    out = tmp_path / "job"
    # c has 7 frames from test31: parts of 3 start at frames 0, 3 (test0) and 6
    assert main(["run", "--bags", str(inputs / "c.bag"), "--cluster", "auto", "--chunk-frames",
                 "3", "--out", str(out), *COMMON]) == 0
    assert serialized(out / "c_edgeseg.bag") == reference["c.bag"]
    entry = _manifest(out)["bags"][str((inputs / "c.bag").resolve())]
    assert entry["plan"] == [[0, 3], [3, 6], [6, None]] and entry["frames"] == 7
    assert not (out / ".parts").exists()
    summary = json.loads((out / "c_edgeseg.bag.summary.json").read_text())
    assert summary["frames_processed"] == 7 and summary["unmatched"] == 0
    # The check can fail: a part that fitted its own plane on its first frame (test0) would
    # label frame 3 differently from the one pass, whose plane comes from test31.
    points, rgb = mosd_arrays()[0]
    fresh = onnx_segmenter(MODEL, ground=load_profile("mosd").ground, threads=1)
    own_plane = fresh(Frame(points=points, rgb=rgb)).labels
    _, recorded = read_bag(out / "c_edgeseg.bag")["/edgeseg/labels"][3]
    labels = np.asarray(recorded.data, np.uint8).reshape(recorded.height, recorded.width)
    assert not np.array_equal(labels, own_plane)


def _split_dataset(source: Path, root: Path, parts: list[list[int]]) -> list[Path]:
    """Copies of the dataset ``source`` whose test splits are the given frame positions."""
    info = yaml.safe_load((source / "dataset.yaml").read_text())
    names = info["splits"]["test"]
    out = []
    for i, positions in enumerate(parts):
        target = root / f"part{i}"
        shutil.copytree(source, target)
        keep = [names[p] for p in positions]
        info_i = dict(info, splits={"test": keep},
                      frames=[f for f in info["frames"] if f["name"] in keep])
        info_i.pop("class_pixels", None)
        info_i.pop("class_frequencies", None)
        (target / "dataset.yaml").write_text(yaml.safe_dump(info_i, sort_keys=False))
        out.append(target)
    return out


def test_merged_eval_equals_one_eval_over_all_frames(cluster, tmp_path):
    warehouse = DATA / "warehouse"
    one = evaluate_model(MODEL, warehouse, tmp_path / "one", threads=1, trimap_widths_px=(5, 20),
                         overlay_frames=2).report
    first, second = _split_dataset(warehouse, tmp_path, [[0, 1, 2, 3], [4, 5]])
    assert main(["eval", "--model", str(MODEL), "--data", str(first), "--data", str(second),
                 "--cluster", "auto", "--chunk-frames", "3", "--threads", "1",
                 "--trimap-widths", "5,20", "--overlays", "2", "--out", str(tmp_path / "many"),
                 "--no-progress"]) == 0
    many = json.loads((tmp_path / "many" / "metrics.json").read_text())
    assert many["job"]["parts"] == 3 and many["frames"] == one["frames"] == 6
    for key in ("confusion", "pixels", "PA", "mPA", "mIU", "fwIU", "mFP", "per_class", "trimap",
                "trimap_per_class", "trimap_mIU", "skipped_frames"):
        assert many[key] == one[key], key
    assert sorted(p.name for p in (tmp_path / "many" / "overlays").iterdir()) == \
        sorted(p.name for p in (tmp_path / "one" / "overlays").iterdir())


def _worker_writing(staging: Path) -> psutil.Process | None:
    """The Ray worker process (a descendant of this one) that has a file in ``staging`` open."""
    for child in psutil.Process().children(recursive=True):
        try:
            if any(str(staging) in f.path for f in child.open_files()):
                return child
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return None


def test_a_worker_killed_mid_bag_is_retried_and_nothing_is_duplicated(cluster, tmp_path):
    long_bag = tmp_path / "long.bag"
    write_mosd_bag(long_bag, 40)
    expected = serial_run(long_bag, tmp_path / "serial_long.bag")
    out = tmp_path / "job"
    codes: list[int] = []
    driver = threading.Thread(target=lambda: codes.append(main(
        ["run", "--bags", str(long_bag), "--cluster", "auto", "--out", str(out), *COMMON])))
    driver.start()
    staging = out / ".long_edgeseg.bag.partial"
    victim, deadline = None, time.monotonic() + 60
    while victim is None and time.monotonic() < deadline and driver.is_alive():
        victim = _worker_writing(staging)
        time.sleep(0.02)
    assert victim is not None, "the bag finished before its worker could be killed"
    time.sleep(0.3)  # a few frames into the bag
    victim.kill()
    driver.join(timeout=120)
    assert codes == [0]
    assert serialized(out / "long_edgeseg.bag") == expected  # redone whole, no frame twice
    part = _manifest(out)["bags"][str(long_bag.resolve())]["parts"]["0"]
    assert part["status"] == "done" and not part["worker"].endswith(f":{victim.pid}")


def test_a_corrupt_bag_is_reported_and_the_others_finish(cluster, bags, tmp_path):
    inputs, reference = bags
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 40)
    out = tmp_path / "job"
    code = main(["run", "--bags", f"{inputs / 'a.bag'},{bad}", "--cluster", "auto",
                 "--out", str(out), *COMMON])
    assert code == 2
    manifest = _manifest(out)["bags"]
    assert manifest[str(bad)]["status"] == "failed" and "bad.bag" in manifest[str(bad)]["error"]
    assert manifest[str((inputs / "a.bag").resolve())]["status"] == "done"
    assert serialized(out / "a_edgeseg.bag") == reference["a.bag"]
    job = json.loads((out / "job_summary.json").read_text())
    assert list(job["failed"]) == [str(bad)]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_of_the_driver_then_resume_redoes_only_unfinished_bags(cluster, tmp_path, signum):
    """Ctrl-C, or SIGTERM (which ray.init would turn into sys.exit(15) without the cleanup)."""
    source = tmp_path / "src.bag"
    write_mosd_bag(source, 12)
    expected = serial_run(source, tmp_path / "serial.bag")
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(6):
        shutil.copy(source, inputs / f"r{i}.bag")
    out = tmp_path / "job"
    command = ["run", "--bags", f"{inputs}/*.bag", "--out", str(out), *COMMON]
    proc = subprocess.Popen(edgeseg_argv(*command, "--cluster", cluster),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "manifest.json").exists() and any(
                e["status"] == "done" for e in _manifest(out)["bags"].values()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the job ended before it could be interrupted"
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    first = {b: e for b, e in _manifest(out)["bags"].items() if e["status"] == "done"}
    assert 1 <= len(first) < 6
    stamps = {b: os.stat(e["output"]).st_mtime_ns for b, e in first.items()}
    assert main([*command, "--cluster", "auto"]) == 0
    job = json.loads((out / "job_summary.json").read_text())
    assert job["skipped"] == len(first) and job["done"] == 6 - len(first)
    assert {b: os.stat(e["output"]).st_mtime_ns for b, e in first.items()} == stamps
    for i in range(6):
        assert serialized(out / f"r{i}_edgeseg.bag") == expected, i
    assert not list(out.glob(".*.partial"))


def _beat(path: str) -> None:
    """A task that never ends on its own: it appends a byte to ``path`` every 20 ms."""
    while True:
        with open(path, "ab") as f:
            f.write(b"x")
        time.sleep(0.02)


def test_cancel_in_a_session_the_caller_keeps_stops_the_tasks_and_leaves_it_open(
        cluster, tmp_path):
    executor = RayExecutor(ray, owns_session=False)
    beats = [tmp_path / f"beat{i}" for i in range(2)]
    for path in beats:
        executor.submit(_beat, str(path))
    deadline = time.monotonic() + 60
    while not all(p.exists() and p.stat().st_size > 3 for p in beats):
        assert time.monotonic() < deadline, "the tasks never started"
        time.sleep(0.02)
    executor.cancel_all()
    assert executor.pending == 0
    time.sleep(1.0)  # a cancelled worker is killed within this
    sizes = [p.stat().st_size for p in beats]
    time.sleep(0.5)
    assert [p.stat().st_size for p in beats] == sizes  # nothing beats any more
    assert ray.is_initialized()  # the caller's session stays


@pytest.mark.parametrize("extra,message", [
    (["--bags", "/nonexistent/*.bag"], "--bags: expected a glob that matches"),
    (["--bags", "@/nonexistent.txt"], "--bags: expected @FILE to name a list"),
    (["--bags", "{a}", "--cluster", "nowhere"], "--cluster: expected local"),
    (["--bags", "{a}", "--workers", "2"], "--workers: expected it with --cluster local"),
    (["--bag", "{a}", "--chunk-frames", "2"], "expected them with --bags"),
    (["--bags", "{a}", "--chunk-frames", "-1"], "--chunk-frames: expected 0"),
])
def test_bad_cluster_arguments_are_one_line_exit_2(bags, tmp_path, capsys, extra, message):
    inputs, _ = bags
    extra = [e.replace("{a}", str(inputs / "a.bag")) for e in extra]
    code = main(["run", *extra, "--out", str(tmp_path / "job"), *COMMON])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_resuming_with_other_settings_is_refused(bags, tmp_path, capsys):
    inputs, _ = bags
    out = tmp_path / "job"
    assert main(["run", "--bags", str(inputs / "b_db3"), "--out", str(out), *COMMON]) == 0
    code = main(["run", "--bags", str(inputs / "b_db3"), "--out", str(out), *COMMON,
                 "--slop-ms", "20"])
    assert code == 2 and "different slop_ms" in capsys.readouterr().err


def test_outputs_the_job_did_not_write_are_not_replaced(bags, tmp_path, capsys):
    inputs, _ = bags
    out = tmp_path / "job"
    out.mkdir()
    (out / "a_edgeseg.bag").write_bytes(b"someone else's")
    code = main(["run", "--bags", str(inputs / "a.bag"), "--out", str(out), *COMMON])
    assert code == 2 and "expected no outputs that this job did not write" in \
        capsys.readouterr().err
    assert (out / "a_edgeseg.bag").read_bytes() == b"someone else's"
