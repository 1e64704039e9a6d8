"""Streaming (edgeseg.runtime.stream, Segmenter.stream, the live worker and ``edgeseg run``):
order kept, bounded in-flight work, errors at their place, threads stopped, and labels
identical to sequential calls of the same segmenter."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from edgeseg.data.reader import DatasetReader
from edgeseg.errors import EdgesegError, InputError
from edgeseg.frame import Frame
from edgeseg.pretrained import default_model_path
from edgeseg.robot.worker import LiveWorker
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime.stream import run_pipelined

DATA = Path(__file__).parent / "data" / "warehouse"
CONFIG = RuntimeConfig(engine="onnxruntime", threads=2)


def test_pipeline_keeps_order_and_bounds_the_work_in_flight() -> None:
    rng = np.random.default_rng(0)
    delays = rng.uniform(0, 0.003, (3, 40))
    pulled, done = [], []

    def source():
        for i in range(40):
            # what was read minus what came out: at most 3 stages x (queue + 1 in hand) + 1
            assert len(pulled) - len(done) <= 3 * (1 + 1) + 1
            pulled.append(i)
            yield i

    def stage(k):
        def run(x):
            time.sleep(delays[k, x % 40])
            return x * 10 + k if k == 0 else x + k
        return run

    for out in run_pipelined(source(), [stage(0), stage(1), stage(2)], queue_size=1):
        done.append(out)
    assert done == [i * 10 + 3 for i in range(40)]


def test_pipeline_yields_caught_errors_in_place_and_raises_others_after_earlier_items() -> None:
    def fragile(x):
        if x == 2:
            raise InputError("expected x != 2, got 2")
        return x

    out = list(run_pipelined(range(5), [fragile, lambda x: x + 100], catch=(InputError,)))
    assert out[:2] == [100, 101] and isinstance(out[2], InputError) and out[3:] == [103, 104]
    seen = []
    with pytest.raises(ZeroDivisionError):
        for x in run_pipelined(range(5), [lambda x: 1 // (3 - x), lambda x: x]):
            seen.append(x)
    assert len(seen) == 3

    def broken_source():
        yield 1
        raise OSError("bag damaged")

    with pytest.raises(OSError, match="damaged"):
        list(run_pipelined(broken_source(), [lambda x: x]))


def test_closing_the_stream_early_stops_its_threads() -> None:
    before = threading.active_count()
    stream = run_pipelined(iter(range(10**9)), [lambda x: x, lambda x: x], queue_size=2)
    assert [next(stream) for _ in range(5)] == [0, 1, 2, 3, 4]
    stream.close()
    assert threading.active_count() == before


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    reader = DatasetReader(DATA, split="test")
    return [reader[i] for i in range(len(reader))]


def test_segmenter_stream_equals_sequential_calls(frames) -> None:
    model = default_model_path("runtime")
    sequence = frames + frames[:3]
    sequential = Segmenter.from_onnx(model, CONFIG)
    expected = [sequential(f) for f in sequence]
    streamed = list(Segmenter.from_onnx(model, CONFIG).stream(sequence, queue_size=1))
    assert [r.frame.name for r in streamed] == [f.name for f in sequence]
    for a, b in zip(streamed, expected):
        np.testing.assert_array_equal(a.labels, b.labels)
        assert a.plane.coefficients == b.plane.coefficients
        assert list(a.timings_ms) == ["scale", "preprocess", "infer", "crf", "upsample", "total"]
        assert a.timings_ms["total"] == pytest.approx(sum(v for k, v in a.timings_ms.items()
                                                          if k != "total"))


def test_segmenter_stream_errors_at_their_place(frames) -> None:
    seg = Segmenter.from_onnx(default_model_path("runtime"), CONFIG)
    tiny = Frame(points=frames[0].points[:8, :8], rgb=frames[0].rgb[:8, :8], name="tiny")
    out = list(seg.stream([frames[0], tiny, frames[1]], errors="yield"))
    assert out[0].frame is frames[0] and out[2].frame is frames[1]
    assert isinstance(out[1], EdgesegError) and "at least 32 px" in str(out[1])
    with pytest.raises(InputError, match="at least 32 px"):
        list(seg.stream([frames[0], tiny, frames[1]]))
    with pytest.raises(InputError, match="expected 'raise' or 'yield'"):
        list(seg.stream([frames[0]], errors="skip"))


def test_live_worker_streams_a_segmenter_with_the_labels_of_sequential_calls(frames) -> None:
    model = default_model_path("runtime")
    sequential = Segmenter.from_onnx(model, CONFIG)
    expected = [sequential(f).labels for f in frames]
    results = []
    worker = LiveWorker(Segmenter.from_onnx(model, CONFIG),
                        lambda item, result, ms: results.append((item.context, result.labels)),
                        queue_size=len(frames))
    with worker:
        for i, frame in enumerate(frames):
            worker.submit(frame, time.time_ns(), context=i)
        assert worker.drain(120)
    stats = worker.stats()
    assert (stats.processed, stats.dropped, stats.failed) == (len(frames), 0, 0)
    assert [i for i, _ in results] == list(range(len(frames)))
    for (_, labels), want in zip(results, expected):
        np.testing.assert_array_equal(labels, want)


def test_cli_run_takes_the_bundled_model_when_model_is_omitted(tmp_path, capsys) -> None:
    pytest.importorskip("rosbags")
    from edgeseg.cli.main import main
    from tests.robot_bags import read_bag, write_mosd_bag

    write_mosd_bag(tmp_path / "in.bag", 2)
    code = main(["run", "--bag", str(tmp_path / "in.bag"), "--ground-profile", "mosd",
                 "--threads", "1", "--no-progress"])
    assert code == 0 and "frames processed: 2" in capsys.readouterr().out
    assert len(read_bag(tmp_path / "in_edgeseg.bag")["/edgeseg/labels"]) == 2
