"""``MessageKit``: how to build ROS messages for one backend (rosbags ROS 1 / ROS 2, or rclpy).

The conversion functions in ``edgeseg.robot.messages`` build messages through a kit, so the
same code fills a bag (rosbags dataclasses, which have no field defaults and want numpy
arrays for ``uint8[]``) and a live ROS 2 node (rclpy classes, which have defaults).
Message type names are ROS 2 style everywhere (``sensor_msgs/msg/Image``): rosbags uses them
for ROS 1 bags too.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

ROS1, ROS2 = "ros1", "ros2"

# Fields a ROS 2 (Humble and later) Marker has and a ROS 1 Marker lacks; rosbags dataclasses
# have no defaults, so the kit fills them with their empty values.
_MARKER_ROS2_ONLY = ("texture_resource", "texture", "uv_coordinates", "mesh_file")


def stamp_to_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp_ns(msg: Any) -> int:
    """The header stamp of a stamped message in nanoseconds."""
    return stamp_to_ns(msg.header.stamp)


@dataclass(frozen=True)
class MessageKit:
    """Message classes and the few per-backend differences.

    cls(name): the class of a message type (``"sensor_msgs/msg/Image"``).
    dialect: ``"ros1"`` or ``"ros2"`` (ROS 1 headers carry ``seq``; CameraInfo's matrices
    are ``K``/``P`` in ROS 1, ``k``/``p`` in ROS 2).
    serialize(msg, msgtype) -> bytes, for bags (None for a live backend).
    defaults: whether the classes fill omitted fields themselves (rclpy) or not (rosbags).
    to_array: how a numpy array becomes an array field's value (None: kept as numpy, which
    rosbags wants).
    """

    cls: Callable[[str], type]
    dialect: str
    serialize: Callable[[Any, str], bytes] | None = None
    defaults: bool = False
    to_array: Callable[[np.ndarray], Any] | None = None

    def time(self, stamp_ns: int) -> Any:
        """A ``builtin_interfaces/Time`` for ``stamp_ns``."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self.cls("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)

    def header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        """A ``std_msgs/Header`` (ROS 1 ``seq`` included where the dialect has it)."""
        fields = {"stamp": self.time(stamp_ns), "frame_id": frame_id}
        if self.dialect == ROS1:
            fields["seq"] = seq
        return self.cls("std_msgs/msg/Header")(**fields)

    def copy_header(self, header: Any) -> Any:
        """The input's header rebuilt for this kit (same stamp and frame id)."""
        return self.header(stamp_to_ns(header.stamp), str(header.frame_id),
                           int(getattr(header, "seq", 0)))

    def array(self, values: np.ndarray) -> Any:
        """An array field's value (``uint8[] data``) for this backend."""
        return values if self.to_array is None else self.to_array(values)

    def make(self, name: str, **fields: Any) -> Any:
        """Build message ``name``; for rosbags, Marker's ROS 2-only fields get empty values."""
        cls = self.cls(name)
        if not self.defaults and name == "visualization_msgs/msg/Marker":
            present = {f.name for f in dataclasses.fields(cls)}
            for key in _MARKER_ROS2_ONLY:
                if key in present and key not in fields:
                    fields[key] = self._empty_marker_field(key, fields["header"])
        return cls(**fields)

    def _empty_marker_field(self, key: str, header: Any) -> Any:
        if key == "texture_resource":
            return ""
        if key == "uv_coordinates":
            return []
        if key == "texture":
            return self.cls("sensor_msgs/msg/CompressedImage")(
                header=header, format="", data=np.zeros(0, np.uint8))
        return self.cls("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8))


@lru_cache(maxsize=2)
def _typestore(dialect: str) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if dialect == ROS1 else Stores.ROS2_HUMBLE)


def bag_kit(dialect: str) -> MessageKit:
    """The kit for writing ``dialect`` bags with rosbags (ROS 1 Noetic / ROS 2 Humble types)."""
    if dialect not in (ROS1, ROS2):
        raise ValueError(f"expected dialect 'ros1' or 'ros2', got {dialect!r}")
    store = _typestore(dialect)
    serialize = store.serialize_ros1 if dialect == ROS1 else store.serialize_cdr
    return MessageKit(cls=lambda name: store.types[name], dialect=dialect, serialize=serialize)


def bag_typestore(dialect: str) -> Any:
    """The rosbags typestore of ``dialect`` (message definitions for writing connections)."""
    return _typestore(dialect)
