"""``edgeseg run`` on bags made from the real mOSD frames: outputs match the runtime array for
array, stamps and frame ids survive, and damage, missing partners and Ctrl-C are handled."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from edgeseg.blas import blas_info  # noqa: E402
from edgeseg.cli.main import main  # noqa: E402
from edgeseg.config import load_profile  # noqa: E402
from edgeseg.frame import Frame  # noqa: E402
from edgeseg.geometry.plane import GroundPlane  # noqa: E402
from edgeseg.robot.bag import BagReader  # noqa: E402
from edgeseg.robot.messages import (  # noqa: E402
    MIN_MARKER_SIDE_M,
    cloud_to_arrays,
    image_to_rgb,
    markers_to_objects,
)
from edgeseg.robot.raw import BagError  # noqa: E402
from edgeseg.robot.replay import ReplayJob, replay_bag, summary_paths  # noqa: E402
from edgeseg.robot.segment import onnx_segmenter  # noqa: E402
from edgeseg.runtime import SegmentationResult, Segmenter  # noqa: E402
from tests.interruptible import edgeseg_argv  # noqa: E402
from tests.robot_bags import (  # noqa: E402
    CLOUD_FRAME,
    COLOUR_FRAME,
    frame_stamps,
    mosd_arrays,
    read_bag,
    write_mosd_bag,
)

MODEL = Path(__file__).resolve().parents[1] / "edgeseg" / "pretrained" / "edge_rgbh_crf.onnx"
OUT = ("/edgeseg/labels", "/edgeseg/overlay", "/edgeseg/cloud", "/edgeseg/objects")


def segmenter() -> Segmenter:
    """The runtime segmenter of the default model with the table-top ground prior of the mOSD
    rig, one thread (a fresh one per sequence: the plane is fitted per sequence)."""
    return onnx_segmenter(MODEL, ground=load_profile("mosd").ground, threads=1)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def expected_four() -> list[SegmentationResult]:
    """The runtime's own results for the 4-frame mOSD sequence, frame by frame."""
    arrays = mosd_arrays()
    frames = [Frame(points=arrays[i % 2][0], rgb=arrays[i % 2][1]) for i in range(4)]
    return [r for r in map(segmenter(), frames)]


@pytest.mark.parametrize("name,storage", [("in.bag", "sqlite3"), ("in_db3", "sqlite3"),
                                          ("in_mcap", "mcap")])
def test_replay_matches_the_runtime_array_for_array(tmp_path, name, storage, expected_four):
    frames = write_mosd_bag(tmp_path / name, 4, storage=storage)
    out = tmp_path / ("out.bag" if name.endswith(".bag") else "out")
    summary = replay_bag(ReplayJob(bag=tmp_path / name, out=out), segmenter(), progress=False)
    assert (summary.frames_processed, summary.unmatched, summary.dropped) == (4, 0, {})
    expected = expected_four
    bag = read_bag(out)
    assert sorted(bag) == sorted(OUT) and all(len(bag[t]) == 4 for t in OUT)
    for i, frame in enumerate(frames):
        colour_ns, cloud_ns = frame_stamps(i)
        (_, labels), (_, overlay) = bag[OUT[0]][i], bag[OUT[1]][i]
        (log_time, cloud), (_, markers) = bag[OUT[2]][i], bag[OUT[3]][i]
        assert log_time == cloud_ns
        for msg in (labels, overlay):
            assert (_stamp(msg), msg.header.frame_id) == (colour_ns, COLOUR_FRAME)
        assert (_stamp(cloud), cloud.header.frame_id) == (cloud_ns, CLOUD_FRAME)
        assert all((_stamp(m), m.header.frame_id) == (cloud_ns, CLOUD_FRAME)
                   for m in markers.markers)
        assert labels.encoding == "mono8" and overlay.encoding == "rgb8"
        np.testing.assert_array_equal(labels.data.reshape(frame.size), expected[i].labels)
        np.testing.assert_array_equal(image_to_rgb(overlay), expected[i].overlay())
        points, colours = cloud_to_arrays(cloud)
        want_points, want_colours = expected[i].colored_cloud()
        np.testing.assert_array_equal(points, want_points)
        np.testing.assert_array_equal(points, frame.points)
        np.testing.assert_array_equal(colours, want_colours)
        assert markers_to_objects(markers) == [
            (o.class_name, pytest.approx(o.centroid_m),
             pytest.approx(tuple(max(e, MIN_MARKER_SIDE_M) for e in o.extent_m)))
            for o in expected[i].objects()]
    assert any(expected[i].objects() for i in range(4))  # the markers are not trivially empty
    report = json.loads(summary_paths(out)[0].read_text())
    assert report["frames_processed"] == 4 and report["stages"]["segment"]["count"] == 4
    # the kernels the segmenter's CRF ran on, as the OPENBLAS_CORETYPE of this process forces
    blas = report["environment"]["blas"]
    if os.environ.get("OPENBLAS_CORETYPE") and blas and blas["library"] == "openblas":
        assert blas["kernels"].lower() == os.environ["OPENBLAS_CORETYPE"].lower()
    assert blas == blas_info()


def test_frames_without_a_partner_are_counted_not_fatal(tmp_path):
    frames = write_mosd_bag(tmp_path / "gaps.bag", 7, skip_colour=[2], skip_cloud=[4, 5])
    summary = replay_bag(ReplayJob(bag=tmp_path / "gaps.bag", out=tmp_path / "out.bag"),
                         segmenter(), progress=False)
    assert summary.frames_processed == len(frames) == 4
    assert summary.unmatched == 3  # the cloud of 2, the colour images of 4 and 5
    stamps = [_stamp(m) for _, m in read_bag(tmp_path / "out.bag")[OUT[2]]]
    assert stamps == [frame_stamps(i)[1] for i in (0, 1, 3, 6)]


def _processed_prefix(out: Path, full: Path) -> int:
    """Frames in ``out``; asserts they equal the first frames of the undamaged run ``full``."""
    got, want = read_bag(out), read_bag(full)
    count = len(got.get(OUT[0], []))
    for topic in OUT:
        assert len(got.get(topic, [])) == count  # whole frames only
    for (_, a), (_, b) in zip(got.get(OUT[0], []), want[OUT[0]]):
        assert _stamp(a) == _stamp(b)
        np.testing.assert_array_equal(a.data, b.data)
    return count


@pytest.fixture(scope="module", params=["ros1", "mcap"])
def eight_frames(request, tmp_path_factory) -> tuple[Path, Path]:
    """An 8-frame bag file (about 3 MB; ROS 1 in three chunks, or one MCAP file) and its
    undamaged replay."""
    root = tmp_path_factory.mktemp(f"eight_{request.param}")
    if request.param == "ros1":
        write_mosd_bag(root / "in.bag", 8)
        source = root / "in.bag"
    else:
        write_mosd_bag(root / "in_mcap", 8, storage="mcap")
        source = root / "in_mcap" / "in_mcap.mcap"
    replay_bag(ReplayJob(bag=source, out=root / "full.bag"), segmenter(), progress=False)
    return source, root / "full.bag"


def test_truncated_bag_gives_a_clear_error_and_the_frames_before_it(tmp_path, eight_frames):
    source, full = eight_frames
    cut = tmp_path / f"cut{source.suffix}"
    blob = source.read_bytes()
    cut.write_bytes(blob[: int(len(blob) * 0.6)])  # a recording killed mid-way: no index
    with pytest.raises(BagError, match="cut short|damaged"):
        replay_bag(ReplayJob(bag=cut, out=tmp_path / "out.bag"), segmenter(), progress=False)
    with BagReader(tmp_path / "out.bag") as reader:
        assert reader.indexed  # the output is a complete, indexed bag
    kept = _processed_prefix(tmp_path / "out.bag", full)
    assert 1 <= kept < 8
    report = json.loads(summary_paths(tmp_path / "out.bag")[0].read_text())
    assert report["frames_processed"] == kept and "cut short" in report["error"]
    assert report["indexed"] is False  # read front to back


@pytest.mark.parametrize("eight_frames", ["ros1"], indirect=True)  # ROS 1's record layout
def test_corrupted_chunk_gives_a_clear_error_and_the_frames_before_it(tmp_path, eight_frames):
    source, full = eight_frames
    blob = bytearray(source.read_bytes())
    # Damage one message record's header in the middle of the file (its op code): payload
    # bytes carry no checksum in a bag, record structure does.
    records = [i for i in range(len(blob)) if blob.startswith(b"op=\x02", i)]
    target = min(records, key=lambda i: abs(i - 0.6 * len(blob)))
    blob[target + 3] = 0x09
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(blob))
    with pytest.raises(BagError, match="damaged"):
        replay_bag(ReplayJob(bag=bad, out=tmp_path / "out.bag"), segmenter(), progress=False)
    assert 1 <= _processed_prefix(tmp_path / "out.bag", full) < 8


def test_a_bag_that_is_not_a_bag_is_one_line_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    code = main(["run", "--model", str(MODEL), "--bag", str(junk), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "readable ROS 2 bag" in err
    assert not (tmp_path / "junk_edgeseg").exists()
    code = main(["run", "--model", str(MODEL), "--bag", str(tmp_path / "none.bag")])
    assert code == 2 and "no such file" in capsys.readouterr().err


def test_cli_run_replays_and_reports(tmp_path, capsys):
    write_mosd_bag(tmp_path / "in.bag", 2)
    code = main(["run", "--model", str(MODEL), "--bag", str(tmp_path / "in.bag"),
                 "--ground-profile", "mosd", "--slop-ms", "10", "--threads", "1",
                 "--no-progress"])
    printed = capsys.readouterr().out
    assert code == 0 and "frames processed: 2; unmatched messages: 0" in printed
    assert len(read_bag(tmp_path / "in_edgeseg.bag")[OUT[0]]) == 2
    # with a 3 ms slop nothing pairs (the cloud is 4 ms late): counted, still exit 0
    code = main(["run", "--model", str(MODEL), "--bag", str(tmp_path / "in.bag"),
                 "--out", str(tmp_path / "none.bag"), "--slop-ms", "3", "--no-progress"])
    assert code == 0 and "frames processed: 0; unmatched messages: 4" in capsys.readouterr().out
    code = main(["run", "--model", str(MODEL), "--bag", str(tmp_path / "in.bag"),
                 "--image-topic", "/camera/depth/points", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "expected a sensor_msgs/msg/Image topic" in err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_sigint_leaves_a_valid_readable_bag(tmp_path, signum):
    """Ctrl-C, and SIGTERM alike (``kill``): the frame in hand is finished, the bag is valid."""
    count = 120
    write_mosd_bag(tmp_path / "long.bag", count)
    out = tmp_path / "out.bag"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        edgeseg_argv("run", "--model", str(MODEL), "--bag",
                     str(tmp_path / "long.bag"), "--out", str(out), "--ground-profile", "mosd",
                     "--threads", "1", "--no-progress"), env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    staged = tmp_path / ".out.bag.partial" / "out.bag"
    deadline = time.monotonic() + 60
    # wait until a few frames are on disk (the ROS 1 writer flushes 1 MB chunks)
    while time.monotonic() < deadline and proc.poll() is None:
        if staged.exists() and staged.stat().st_size > 2_000_000:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    bag = read_bag(out)
    done = len(bag[OUT[0]])
    assert 2 <= done < count
    assert all(len(bag[t]) == done for t in OUT)
    report = json.loads(summary_paths(out)[0].read_text())
    assert report["interrupted"] and report["frames_processed"] == done
    assert not staged.parent.exists()


def _quick_result(frame: Frame) -> SegmentationResult:
    """A cheap stand-in segmenter: the memory test measures the bag path, not the network."""
    return SegmentationResult(np.zeros(frame.size, np.uint8), {}, frame,
                              GroundPlane((0.0, -1.0, 0.0), 1.0), ("void",), ((0, 0, 0),),
                              frame.size)


@pytest.mark.parametrize("name", ["big.bag", "big_db3"])
def test_streaming_memory_stays_bounded(tmp_path, name):
    count = 60  # about 22 MB of input and as much output
    write_mosd_bag(tmp_path / name, count)
    size = sum(p.stat().st_size for p in [tmp_path / name, *(tmp_path / name).glob("*")]
               if p.is_file())
    assert size > 20_000_000
    tracemalloc.start()
    try:
        summary = replay_bag(ReplayJob(bag=tmp_path / name, out=tmp_path / f"out_{name}"),
                             _quick_result, progress=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert summary.frames_processed == count
    # a queued pair, one decompressed chunk and the writer's open chunk: a few MB
    assert peak < 12_000_000, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.0f} MB bag"
