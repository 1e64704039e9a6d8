"""An optional ROS 2 node: live topics → synchroniser → ``LiveWorker`` → published results.

Needs a ROS 2 install (``rclpy``, ``sensor_msgs``, ``visualization_msgs``); nothing here is
imported by the rest of edgeseg, and ``rclpy`` is imported only when a node is built, so CI
and plain installs never need it. The node is thesis § 4.5's "Segmenter" + "Visualizer":

- subscribes to a colour ``Image`` and an organized ``PointCloud2`` (or a depth ``Image`` +
  ``CameraInfo``), sensor-data QoS, pairs them with ``ApproximateTimeSynchronizer``;
- hands each pair to a ``LiveWorker`` (queue of 1, drop-oldest), so a slow frame never
  builds a backlog;
- publishes ``<prefix>/labels`` (mono8), ``<prefix>/overlay`` (rgb8), ``<prefix>/cloud``
  (PointCloud2 xyz + rgb) and ``<prefix>/objects`` (MarkerArray), stamped like the input.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

import numpy as np

from edgeseg.errors import EdgesegError, InputError
from edgeseg.robot.kit import ROS2, MessageKit, header_stamp_ns
from edgeseg.robot.messages import (
    coloured_cloud_message,
    label_message,
    marker_array_message,
    overlay_message,
)
from edgeseg.robot.replay import OutputTopics
from edgeseg.robot.segment import FrameSegmenter
from edgeseg.robot.source import frame_from_messages
from edgeseg.robot.sync import ApproximateTimeSynchronizer
from edgeseg.robot.worker import LiveWorker, WorkItem
from edgeseg.runtime import SegmentationResult


def rclpy_available() -> bool:
    """Whether ``rclpy`` can be imported (a sourced ROS 2 environment)."""
    return importlib.util.find_spec("rclpy") is not None


def _rclpy_class(name: str) -> type:
    """``"sensor_msgs/msg/Image"`` → ``sensor_msgs.msg.Image``."""
    package, message = name.split("/")[0], name.split("/")[-1]
    return getattr(importlib.import_module(f"{package}.msg"), message)


def _rclpy_array(values: np.ndarray) -> Any:
    import array

    if values.dtype == np.uint8:
        return array.array("B", values.tobytes())  # one copy, no per-element conversion
    return values.tolist()


def rclpy_kit() -> MessageKit:
    """The kit that builds rclpy messages (ROS 2 field names, defaults filled by rclpy)."""
    return MessageKit(cls=_rclpy_class, dialect=ROS2, defaults=True, to_array=_rclpy_array)


@dataclass(frozen=True)
class NodeConfig:
    """Topics and pairing of the node. Either ``cloud_topic`` or ``depth_topic`` +
    ``camera_info_topic``; ``image_topic`` may be None with a cloud that carries rgb."""

    image_topic: str | None = "/camera/color/image_raw"
    cloud_topic: str | None = "/camera/depth/points"
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    slop_ms: float = 30.0
    sync_queue_size: int = 10
    worker_queue_size: int = 1
    depth_scale_m: float = 0.001
    output: OutputTopics = OutputTopics()

    def __post_init__(self) -> None:
        if (self.cloud_topic is None) == (self.depth_topic is None):
            raise InputError("node topics: expected cloud_topic or depth_topic, got "
                             f"{'both' if self.cloud_topic else 'neither'}")
        if self.depth_topic is not None and (self.camera_info_topic is None
                                             or self.image_topic is None):
            raise InputError("node topics: expected image_topic and camera_info_topic with "
                             "depth_topic, got a missing one")


def build_node(segment: FrameSegmenter, config: NodeConfig, *,
               name: str = "edgeseg_segmenter") -> Any:
    """Create the rclpy node (``rclpy.init()`` must have been called). Returns the node; its
    ``worker`` attribute holds the ``LiveWorker`` (stats, stop)."""
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2
    from visualization_msgs.msg import MarkerArray

    kit = rclpy_kit()

    class SegmenterNode(Node):  # type: ignore[misc, valid-type]
        def __init__(self) -> None:
            super().__init__(name)
            out = config.output
            self.pub_labels = self.create_publisher(Image, out.labels, 2)
            self.pub_overlay = self.create_publisher(Image, out.overlay, 2)
            self.pub_cloud = self.create_publisher(PointCloud2, out.cloud, 2)
            self.pub_objects = self.create_publisher(MarkerArray, out.objects, 2)
            self.camera_info: Any = None
            self.sync = ApproximateTimeSynchronizer(
                2, slop_ns=int(round(config.slop_ms * 1e6)), queue_size=config.sync_queue_size)
            self.worker = LiveWorker(segment, self.publish, queue_size=config.worker_queue_size,
                                     clock_ns=lambda: self.get_clock().now().nanoseconds,
                                     on_error=self.rejected).start()
            geometry_type = PointCloud2 if config.cloud_topic else Image
            geometry_topic = config.cloud_topic or config.depth_topic
            self.create_subscription(geometry_type, geometry_topic, self.on_geometry,
                                     qos_profile_sensor_data)
            if config.image_topic is not None:
                self.create_subscription(Image, config.image_topic, self.on_colour,
                                         qos_profile_sensor_data)
            if config.camera_info_topic is not None:
                self.create_subscription(CameraInfo, config.camera_info_topic,
                                         self.on_camera_info, qos_profile_sensor_data)

        def on_camera_info(self, msg: Any) -> None:
            self.camera_info = msg

        def on_colour(self, msg: Any) -> None:
            self.offer(self.sync.add(0, header_stamp_ns(msg), msg))

        def on_geometry(self, msg: Any) -> None:
            if config.image_topic is None:
                self.offer((None, msg))
            else:
                self.offer(self.sync.add(1, header_stamp_ns(msg), msg))

        def offer(self, pair: tuple[Any, Any] | None) -> None:
            if pair is None:
                return
            colour, geometry = pair
            try:
                frame = frame_from_messages(colour, geometry, camera_info=self.camera_info,
                                            depth_scale_m=config.depth_scale_m)
            except EdgesegError as err:
                self.get_logger().warning(f"frame skipped: {err}")
                return
            self.worker.submit(frame, header_stamp_ns(geometry),
                               ((colour or geometry).header, geometry.header))

        def publish(self, item: WorkItem, result: SegmentationResult, latency_ms: float) -> None:
            colour_header, geometry_header = item.context
            points, colours = result.colored_cloud()
            self.pub_labels.publish(label_message(kit, colour_header, result.labels))
            self.pub_overlay.publish(overlay_message(kit, colour_header, result.overlay()))
            self.pub_cloud.publish(coloured_cloud_message(kit, geometry_header, points, colours))
            self.pub_objects.publish(marker_array_message(kit, geometry_header, result.objects(),
                                                          result.class_colours))

        def rejected(self, item: WorkItem, error: EdgesegError) -> None:
            self.get_logger().warning(f"frame {item.frame.name} not segmented: {error}")

        def destroy_node(self) -> None:
            self.worker.stop()
            super().destroy_node()

    return SegmenterNode()


def spin_node(segment: FrameSegmenter, config: NodeConfig) -> dict[str, Any]:
    """Run the node until Ctrl-C; returns the worker's statistics."""
    if not rclpy_available():
        raise InputError("the ROS 2 node: expected rclpy (source a ROS 2 setup.bash), got none")
    import rclpy

    rclpy.init()
    node = build_node(segment, config)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        stats = node.worker.stats()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return dataclasses.asdict(stats)
