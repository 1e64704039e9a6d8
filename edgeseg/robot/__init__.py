"""Robot integration without a ROS install: bags in and out, message pairing, a live worker.

- ``bag``: streamed reading of ROS 1 ``.bag`` and ROS 2 ``.db3``/``.mcap`` bags (rosbags),
  crash-safe writing; ``ros1_scan`` reads index-less (cut-off) ROS 1 bags.
- ``messages``: sensor_msgs Image / PointCloud2 / CameraInfo ↔ arrays; label, overlay,
  coloured cloud and MarkerArray outputs stamped like their inputs; ``kit`` builds messages
  for rosbags or rclpy.
- ``sync``: ``ApproximateTimeSynchronizer``, pairing as ROS's message_filters does.
- ``source``: synchronised frames of a bag; ``replay``: ``edgeseg run``; ``extract``:
  ``edgeseg extract``; ``recording``: sequences → bags (``edgeseg synth --bag``).
- ``worker``: ``LiveWorker`` (bounded queue, drop-oldest, latency stats); ``ros2_node``: the
  optional rclpy node on that worker.

Robot code imports the torch-free runtime only (``edgeseg.runtime``, ``edgeseg.io``,
``edgeseg.preprocess``, camera geometry, the dataset format); never the model, training or
export packages (a test checks it). ``rosbags`` is the ``[robot]`` extra; importing this
package does not import it.
"""

from edgeseg.robot.segment import FrameSegmenter, onnx_segmenter
from edgeseg.robot.sync import ApproximateTimeSynchronizer
from edgeseg.robot.worker import LiveWorker

__all__ = ["ApproximateTimeSynchronizer", "FrameSegmenter", "LiveWorker", "onnx_segmenter"]
