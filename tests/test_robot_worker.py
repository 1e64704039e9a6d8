"""``LiveWorker``: a bounded queue that drops the oldest frame, latency from sensor stamp to
result, segmenter errors counted; the ROS 2 node's configuration checks."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from edgeseg.errors import InputError, PlaneNotFoundError
from edgeseg.frame import Frame
from edgeseg.geometry.plane import GroundPlane
from edgeseg.robot.worker import LiveWorker
from edgeseg.runtime import SegmentationResult


def _frame(name: str) -> Frame:
    points = np.ones((2, 2, 3), np.float32)
    return Frame(points=points, rgb=np.zeros((2, 2, 3), np.uint8), name=name)


class GatedSegmenter:
    """Segments only when the test lets it (one frame per ``release``), records the order."""

    def __init__(self) -> None:
        self.gate = threading.Semaphore(0)
        self.started = threading.Event()
        self.seen: list[str] = []

    def __call__(self, frame: Frame) -> SegmentationResult:
        self.started.set()
        self.gate.acquire()
        if frame.name == "bad":
            raise PlaneNotFoundError("expected a floor, got none")
        self.seen.append(frame.name)
        return SegmentationResult(np.zeros(frame.size, np.uint8), {}, frame,
                                  GroundPlane((0.0, -1.0, 0.0), 1.0), ("void",), ((0, 0, 0),),
                                  frame.size)


def test_a_slow_frame_never_builds_a_backlog_the_oldest_waiting_frame_is_dropped():
    segment = GatedSegmenter()
    results: list[tuple[str, float]] = []
    now = [0]
    worker = LiveWorker(segment, lambda item, result, ms: results.append((item.frame.name, ms)),
                        queue_size=1, clock_ns=lambda: now[0])
    with worker:
        assert worker.submit(_frame("f0"), stamp_ns=0)
        assert segment.started.wait(5)  # f0 is in work and blocks
        assert worker.submit(_frame("f1"), stamp_ns=100_000_000)
        assert not worker.submit(_frame("f2"), stamp_ns=200_000_000)  # pushes f1 out
        assert not worker.submit(_frame("f3"), stamp_ns=300_000_000)  # pushes f2 out
        now[0] = 350_000_000
        segment.gate.release()
        segment.gate.release()
        assert worker.drain(5)
        stats = worker.stats()
    assert segment.seen == ["f0", "f3"]  # always the newest waiting frame
    assert (stats.submitted, stats.processed, stats.dropped, stats.failed) == (4, 2, 2, 0)
    assert [name for name, _ in results] == ["f0", "f3"]
    assert [ms for _, ms in results] == pytest.approx([350.0, 50.0])
    assert stats.latency["count"] == 2 and stats.latency["max_ms"] == pytest.approx(350.0)
    assert stats.latency["mean_ms"] == pytest.approx(200.0)


def test_a_rejected_frame_is_counted_and_the_worker_goes_on():
    segment = GatedSegmenter()
    errors = []
    worker = LiveWorker(segment, lambda *a: None, queue_size=4, clock_ns=lambda: 0,
                        on_error=lambda item, err: errors.append((item.frame.name, str(err))))
    with worker:
        for name in ("bad", "ok"):
            worker.submit(_frame(name), stamp_ns=0)
        segment.gate.release()
        segment.gate.release()
        assert worker.drain(5)
    stats = worker.stats()
    assert (stats.processed, stats.failed, stats.dropped) == (1, 1, 0)
    assert errors == [("bad", "expected a floor, got none")]


def test_stop_counts_the_frames_still_waiting_as_dropped():
    segment = GatedSegmenter()
    worker = LiveWorker(segment, lambda *a: None, queue_size=3).start()
    worker.submit(_frame("a"), 0)
    assert segment.started.wait(5)
    worker.submit(_frame("b"), 0)
    worker.submit(_frame("c"), 0)
    segment.gate.release()  # let "a" finish so the thread can see the stop
    worker.stop()
    assert worker.stats().dropped == 2
    with pytest.raises(InputError, match="at least 1"):
        LiveWorker(segment, lambda *a: None, queue_size=0)


def test_ros2_node_is_optional_and_checks_its_topics():
    from edgeseg.robot import ros2_node

    with pytest.raises(InputError, match="cloud_topic or depth_topic"):
        ros2_node.NodeConfig(cloud_topic=None)
    with pytest.raises(InputError, match="camera_info_topic"):
        ros2_node.NodeConfig(cloud_topic=None, depth_topic="/depth")
    config = ros2_node.NodeConfig(cloud_topic=None, depth_topic="/d", camera_info_topic="/i")
    assert config.worker_queue_size == 1
    if not ros2_node.rclpy_available():
        with pytest.raises(InputError, match="rclpy"):
            ros2_node.spin_node(lambda f: None, config)
