"""Record RGB-D sequences as bags: what a camera driver would publish, from arrays.

``write_sequence_bag`` writes, per frame, a colour ``Image`` (rgb8) and either an organized
``PointCloud2`` (xyz + rgb) or a depth ``Image`` (16UC1 millimetres, REP 118) with its
``CameraInfo``; optionally the ground-truth labels (mono8) and the camera pose
(``geometry_msgs/PoseStamped``). Colour and depth carry stamps ``depth_offset_ms`` apart,
as two sensors of one rig do. Frames are consumed one at a time (bounded memory).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.robot.bag import BagWriter
from edgeseg.robot.kit import MessageKit
from edgeseg.robot.messages import CAMERA_INFO, CLOUD, IMAGE, coloured_cloud_message, image_message

POSE = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class SequenceTopics:
    """Topic names of a recorded sequence (the defaults follow common RGB-D drivers)."""

    image: str = "/camera/color/image_raw"
    depth: str = "/camera/depth/image_raw"
    camera_info: str = "/camera/depth/camera_info"
    cloud: str = "/camera/depth/points"
    labels: str = "/camera/labels"
    pose: str = "/camera/pose"
    colour_frame: str = "camera_color_optical_frame"
    depth_frame: str = "camera_color_optical_frame"  # registered depth: the colour frame


@dataclass(frozen=True)
class SequenceFrame:
    """One frame to record.

    stamp_ns: the colour stamp. rgb: uint8 (H, W, 3). depth_m: float32 (H, W) metres, 0 = no
    return (with ``intrinsics``) or points: float32 (H, W, 3) metres, NaN = no return.
    labels: uint8 (H, W) ground truth, or None. pose: camera position (x, y, z) metres and
    orientation quaternion (x, y, z, w) in the world frame, or None.
    """

    stamp_ns: int
    rgb: np.ndarray
    depth_m: np.ndarray | None = None
    intrinsics: Intrinsics | None = None
    points: np.ndarray | None = None
    labels: np.ndarray | None = None
    pose: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None


def depth_message(kit: MessageKit, header: Any, depth_m: np.ndarray, *,
                  depth_scale_m: float = 0.001) -> Any:
    """A 16UC1 depth ``Image``: round(depth / ``depth_scale_m``), 0 = no return, saturating
    at 65535."""
    raw = np.where(np.isfinite(depth_m) & (depth_m > 0), np.round(depth_m / depth_scale_m), 0)
    raw = np.clip(raw, 0, 65535).astype("<u2")
    h, w = raw.shape
    return kit.make(IMAGE, header=header, height=h, width=w, encoding="16UC1", is_bigendian=0,
                    step=2 * w, data=kit.array(raw.reshape(-1).view(np.uint8)))


def camera_info_message(kit: MessageKit, header: Any, intrinsics: Intrinsics) -> Any:
    """A ``CameraInfo`` for an undistorted pinhole camera."""
    k = intrinsics.matrix.reshape(-1)
    p = np.array([intrinsics.fx, 0, intrinsics.cx, 0, 0, intrinsics.fy, intrinsics.cy, 0,
                  0, 0, 1, 0], np.float64)
    r = np.eye(3).reshape(-1)
    roi = kit.cls("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0,
                                                      width=0, do_rectify=False)
    names = ("D", "K", "R", "P") if kit.dialect == "ros1" else ("d", "k", "r", "p")
    fields = dict(zip(names, (np.zeros(5), k, r, p)))
    return kit.make(CAMERA_INFO, header=header, height=intrinsics.height,
                    width=intrinsics.width, distortion_model="plumb_bob",
                    binning_x=0, binning_y=0, roi=roi, **fields)


def pose_message(kit: MessageKit, header: Any,
                 pose: tuple[tuple[float, float, float], tuple[float, float, float, float]]
                 ) -> Any:
    """A ``geometry_msgs/PoseStamped``."""
    (x, y, z), (qx, qy, qz, qw) = pose
    point = kit.cls("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))
    quat = kit.cls("geometry_msgs/msg/Quaternion")(x=float(qx), y=float(qy), z=float(qz),
                                                   w=float(qw))
    return kit.make(POSE, header=header,
                    pose=kit.cls("geometry_msgs/msg/Pose")(position=point, orientation=quat))


def write_sequence_bag(path: str | Path, frames: Iterable[SequenceFrame], *,
                       topics: SequenceTopics = SequenceTopics(), depth_offset_ms: float = 4.0,
                       storage: str = "sqlite3", overwrite: bool = False,
                       depth_scale_m: float = 0.001) -> int:
    """Write ``frames`` to the bag ``path`` (``.bag``: ROS 1, else a ROS 2 folder); returns
    the number of frames written. Geometry is a cloud where a frame has ``points``, else a
    depth image + CameraInfo. Log time = each message's stamp."""
    offset_ns = int(round(depth_offset_ms * 1e6))
    count = 0
    registered: set[str] = set()
    with BagWriter(path, storage=storage, overwrite=overwrite) as writer:
        kit = writer.kit

        def put(topic: str, msgtype: str, stamp_ns: int, msg: Any) -> None:
            if topic not in registered:
                writer.topic(topic, msgtype)
                registered.add(topic)
            writer.write(topic, stamp_ns, msg)

        for frame in frames:
            colour_header = kit.header(frame.stamp_ns, topics.colour_frame, count)
            depth_stamp = frame.stamp_ns + offset_ns
            depth_header = kit.header(depth_stamp, topics.depth_frame, count)
            put(topics.image, IMAGE, frame.stamp_ns,
                image_message(kit, colour_header, frame.rgb, "rgb8"))
            if frame.points is not None:
                put(topics.cloud, CLOUD, depth_stamp,
                    coloured_cloud_message(kit, depth_header, frame.points, frame.rgb))
            elif frame.depth_m is not None and frame.intrinsics is not None:
                put(topics.camera_info, CAMERA_INFO, depth_stamp,
                    camera_info_message(kit, depth_header, frame.intrinsics))
                put(topics.depth, IMAGE, depth_stamp,
                    depth_message(kit, depth_header, frame.depth_m, depth_scale_m=depth_scale_m))
            else:
                raise InputError(f"frame {count}: expected points, or depth_m with intrinsics, "
                                 "got neither")
            if frame.labels is not None:
                put(topics.labels, IMAGE, frame.stamp_ns,
                    image_message(kit, colour_header, frame.labels, "mono8"))
            if frame.pose is not None:
                put(topics.pose, POSE, frame.stamp_ns,
                    pose_message(kit, kit.header(frame.stamp_ns, "world", count), frame.pose))
            count += 1
    return count


def rotation_to_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """A 3x3 rotation matrix as a unit quaternion (x, y, z, w), w ≥ 0."""
    m = np.asarray(rotation, np.float64)
    if m.shape != (3, 3):
        raise InputError(f"rotation: expected a 3x3 matrix, got shape {m.shape}")
    # Shepperd's method: pivot on the largest of w, x, y, z for numerical stability.
    trace = np.trace(m)
    candidates = [trace, m[0, 0], m[1, 1], m[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    quat = np.array(q) / np.linalg.norm(q)
    if quat[3] < 0:
        quat = -quat
    return tuple(float(v) for v in quat)
