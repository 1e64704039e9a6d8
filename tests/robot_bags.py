"""Bags for the robot tests, built from the real mOSD frames (organized clouds with RGB)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from edgeseg.frame import Frame
from edgeseg.io import load_frame
from edgeseg.robot.bag import BagWriter
from edgeseg.robot.messages import CLOUD, IMAGE, coloured_cloud_message, image_message
from edgeseg.robot.recording import SequenceTopics

DATA = Path(__file__).parent / "data"
START_NS = 1_700_000_000 * 10**9
PERIOD_NS = 100_000_000  # 10 Hz
CLOUD_OFFSET_NS = 4_000_000  # the cloud is stamped 4 ms after its colour image
COLOUR_FRAME, CLOUD_FRAME = "camera_color_optical_frame", "camera_depth_optical_frame"
TOPICS = SequenceTopics()


def mosd_arrays(step: int = 4) -> list[tuple[np.ndarray, np.ndarray]]:
    """(points float32 (H, W, 3), rgb uint8 (H, W, 3)) of test0 and test31, every ``step``th
    pixel (160x120 for step 4: small and fast)."""
    out = []
    for name in ("test0", "test31"):
        frame = load_frame(DATA / "mosd" / f"{name}.pcd")
        assert frame.rgb is not None
        out.append((np.ascontiguousarray(frame.points[::step, ::step]),
                    np.ascontiguousarray(frame.rgb[::step, ::step])))
    return out


def frame_stamps(index: int) -> tuple[int, int]:
    """(colour stamp, cloud stamp) of frame ``index``, ns."""
    colour = START_NS + index * PERIOD_NS
    return colour, colour + CLOUD_OFFSET_NS


def write_mosd_bag(path: Path, count: int, *, storage: str = "sqlite3",
                   skip_colour: Iterable[int] = (), skip_cloud: Iterable[int] = (),
                   first_scene: int = 0, step: int = 4) -> list[Frame]:
    """A bag of ``count`` frames alternating test0/test31 (from test31 with ``first_scene``
    1), every ``step``th pixel (``mosd_arrays``): colour ``Image`` (rgb8) and organized
    ``PointCloud2`` (xyz + rgb) on different frame ids, stamps 4 ms apart, with the listed
    colour/cloud messages left out. Returns every frame that has both halves."""
    arrays = mosd_arrays(step)
    skip_colour, skip_cloud = set(skip_colour), set(skip_cloud)
    frames = []
    with BagWriter(path, storage=storage) as writer:
        kit = writer.kit
        writer.topic(TOPICS.image, IMAGE)
        writer.topic(TOPICS.cloud, CLOUD)
        for i in range(count):
            points, rgb = arrays[(i + first_scene) % 2]
            colour_ns, cloud_ns = frame_stamps(i)
            if i not in skip_colour:
                writer.write(TOPICS.image, colour_ns,
                             image_message(kit, kit.header(colour_ns, COLOUR_FRAME, i), rgb, "rgb8"))
            if i not in skip_cloud:
                writer.write(TOPICS.cloud, cloud_ns, coloured_cloud_message(
                    kit, kit.header(cloud_ns, CLOUD_FRAME, i), points, rgb))
            if i not in skip_colour and i not in skip_cloud:
                frames.append(Frame(points=points, rgb=rgb, name=str(cloud_ns)))
    return frames


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of a bag read back with rosbags: topic → [(log time, message)]."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, log_time, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (log_time, reader.deserialize(raw, connection.msgtype)))
    return out
