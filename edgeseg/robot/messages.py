"""ROS messages ↔ arrays: ``sensor_msgs`` Image, PointCloud2, CameraInfo in; label, overlay,
coloured cloud and ``visualization_msgs/MarkerArray`` out.

Readers take any object with the message's fields (rosbags dataclasses or rclpy messages).
Writers take plain arrays plus the input's header and build messages through a
``MessageKit``; every output carries the input header's stamp and frame id.
Frames: clouds are in the sensor's optical frame (x right, y down, z forward), metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.robot.kit import MessageKit
from edgeseg.runtime.objects import DetectedObject

IMAGE, CLOUD, CAMERA_INFO = ("sensor_msgs/msg/Image", "sensor_msgs/msg/PointCloud2",
                             "sensor_msgs/msg/CameraInfo")
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

# sensor_msgs/PointField datatypes
_FLOAT32, _UINT32 = 7, 6
_COLOUR_ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "bgra8")
_DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
# rviz does not draw a box with a zero side: a flat object's box is at least this thick.
MIN_MARKER_SIDE_M = 0.01


def _image_array(msg: Any, channels: int, dtype: np.dtype) -> np.ndarray:
    """The pixels of an Image message as (H, W, channels) ``dtype``, honouring ``step``."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    row = w * channels * itemsize
    data = np.frombuffer(memoryview(msg.data), np.uint8) if not isinstance(msg.data, np.ndarray) \
        else msg.data.view(np.uint8).reshape(-1)
    if step < row or data.size < step * h:
        raise InputError(f"Image {msg.encoding}: expected {h} rows of at least {row} bytes "
                         f"(step {step}), got {data.size} bytes")
    rows = data[: step * h].reshape(h, step)[:, :row]
    big = bool(msg.is_bigendian) and itemsize > 1
    typed = np.dtype(dtype).newbyteorder(">" if big else "<")
    out = np.ascontiguousarray(rows).view(typed).reshape(h, w, channels)
    return out.astype(dtype, copy=False) if big else out


def image_to_rgb(msg: Any) -> np.ndarray:
    """A colour ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) as uint8 (H, W, 3) RGB."""
    encoding = str(msg.encoding).lower()
    if encoding not in _COLOUR_ENCODINGS:
        raise InputError(f"Image: expected a colour encoding {_COLOUR_ENCODINGS}, got "
                         f"{msg.encoding!r}")
    if encoding == "mono8":
        grey = _image_array(msg, 1, np.uint8)
        return np.repeat(grey, 3, axis=2)
    pixels = _image_array(msg, 4 if encoding.endswith("a8") else 3, np.uint8)
    if encoding.startswith("bgr"):
        return np.ascontiguousarray(pixels[..., 2::-1])
    return np.ascontiguousarray(pixels[..., :3])


def image_to_depth_m(msg: Any, *, depth_scale_m: float = 0.001) -> np.ndarray:
    """A depth ``sensor_msgs/Image`` as float32 (H, W) metres along the optical axis,
    0 where there is no return. 16UC1/mono16: raw x ``depth_scale_m`` (REP 118: millimetres);
    32FC1: metres, NaN/inf/≤ 0 = no return."""
    encoding = str(msg.encoding)
    if encoding not in _DEPTH_ENCODINGS:
        raise InputError(f"depth Image: expected an encoding in {_DEPTH_ENCODINGS}, got "
                         f"{encoding!r}")
    if encoding == "32FC1":
        depth = _image_array(msg, 1, np.float32)[..., 0].copy()
        depth[~(np.isfinite(depth) & (depth > 0))] = 0.0
        return depth
    raw = _image_array(msg, 1, np.uint16)[..., 0]
    return raw.astype(np.float32) * np.float32(depth_scale_m)


def camera_info_to_intrinsics(msg: Any) -> Intrinsics:
    """The pinhole intrinsics of a ``sensor_msgs/CameraInfo`` (its ``K`` / ``k`` matrix)."""
    k = getattr(msg, "k", None)
    if k is None:
        k = msg.K
    k = np.asarray(k, np.float64)
    if k.size != 9 or not k[0] > 0:
        raise InputError(f"CameraInfo: expected a 3x3 camera matrix with fx > 0, got {k.tolist()}")
    return Intrinsics.from_matrix(k.reshape(3, 3), int(msg.width), int(msg.height))


def cloud_to_arrays(msg: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """An organized ``sensor_msgs/PointCloud2`` as (points float32 (H, W, 3) metres, NaN = no
    return; colours uint8 (H, W, 3) RGB from a packed ``rgb``/``rgba`` field, or None)."""
    h, w = int(msg.height), int(msg.width)
    if h < 2:
        raise InputError(f"PointCloud2: expected an organized cloud (height > 1), got {h}x{w}")
    fields = {str(f.name): f for f in msg.fields}
    for name in "xyz":
        if name not in fields or int(fields[name].datatype) != _FLOAT32:
            raise InputError(f"PointCloud2: expected float32 fields x, y, z, got "
                             f"{[(n, int(f.datatype)) for n, f in fields.items()]}")
    colour_name = "rgb" if "rgb" in fields else "rgba" if "rgba" in fields else None
    names, formats, offsets = ["x", "y", "z"], ["f4", "f4", "f4"], [int(fields[n].offset)
                                                                     for n in "xyz"]
    if colour_name is not None:
        names.append("rgb")
        formats.append("u4")  # float32 or uint32 on the wire: the same four bytes
        offsets.append(int(fields[colour_name].offset))
    order = ">" if bool(msg.is_bigendian) else "<"
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    dtype = np.dtype({"names": names, "formats": [order + f for f in formats],
                      "offsets": offsets, "itemsize": point_step})
    data = np.frombuffer(memoryview(msg.data), np.uint8) if not isinstance(msg.data, np.ndarray) \
        else msg.data.view(np.uint8).reshape(-1)
    if row_step < w * point_step or data.size < row_step * h:
        raise InputError(f"PointCloud2: expected {h} rows of {row_step} bytes, got {data.size} "
                         "bytes")
    rows = data[: row_step * h].reshape(h, row_step)[:, : w * point_step]
    structured = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    points = np.empty((h, w, 3), np.float32)
    for i, name in enumerate("xyz"):
        points[..., i] = structured[name]
    colours = None
    if colour_name is not None:
        packed = structured["rgb"].astype(np.uint32)
        colours = np.empty((h, w, 3), np.uint8)
        for i, shift in enumerate((16, 8, 0)):
            colours[..., i] = (packed >> shift) & 255
    return points, colours


# ---- writers ---------------------------------------------------------------------------


def image_message(kit: MessageKit, header: Any, pixels: np.ndarray, encoding: str) -> Any:
    """A ``sensor_msgs/Image`` of uint8 ``pixels`` (H, W) for mono8 or (H, W, 3) for rgb8."""
    expected = {"mono8": 2, "rgb8": 3}[encoding]
    if pixels.dtype != np.uint8 or pixels.ndim != expected or (expected == 3 and
                                                               pixels.shape[2] != 3):
        raise InputError(f"{encoding} image: expected uint8 {'(H, W)' if expected == 2 else '(H, W, 3)'}"
                         f", got {pixels.dtype} {pixels.shape}")
    h, w = pixels.shape[:2]
    channels = 1 if expected == 2 else 3
    data = np.ascontiguousarray(pixels).reshape(-1)
    return kit.make("sensor_msgs/msg/Image", header=kit.copy_header(header), height=h, width=w,
                    encoding=encoding, is_bigendian=0, step=w * channels, data=kit.array(data))


def label_message(kit: MessageKit, header: Any, labels: np.ndarray) -> Any:
    """The label image: mono8, one class index per pixel (255 = none)."""
    return image_message(kit, header, labels, "mono8")


def overlay_message(kit: MessageKit, header: Any, overlay: np.ndarray) -> Any:
    """The colourised overlay: rgb8."""
    return image_message(kit, header, overlay, "rgb8")


def coloured_cloud_message(kit: MessageKit, header: Any, points: np.ndarray,
                           colours: np.ndarray) -> Any:
    """An organized ``sensor_msgs/PointCloud2``: x, y, z float32 + packed ``rgb`` (float32
    field holding 0x00RRGGBB, as PCL, rviz and Foxglove read it); 16 bytes a point.

    points: float32 (H, W, 3) metres, NaN = no return (kept: the cloud stays organized).
    colours: uint8 (H, W, 3) RGB.
    """
    if points.dtype != np.float32 or points.ndim != 3 or points.shape[2] != 3 \
            or colours.shape != points.shape or colours.dtype != np.uint8:
        raise InputError(f"coloured cloud: expected float32 (H, W, 3) points and uint8 colours of "
                         f"the same shape, got {points.dtype} {points.shape} and {colours.dtype} "
                         f"{colours.shape}")
    h, w = points.shape[:2]
    # Bytes of each point: x y z as little-endian float32, then B G R 0 (0x00RRGGBB as a
    # little-endian uint32). Byte copies are faster than packing the colour as uint32.
    packed = np.empty((h, w, 16), np.uint8)
    packed[..., :12] = np.ascontiguousarray(points, dtype="<f4").view(np.uint8).reshape(h, w, 12)
    for byte, channel in ((12, 2), (13, 1), (14, 0)):
        packed[..., byte] = colours[..., channel]
    packed[..., 15] = 0
    field = kit.cls("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=4 * i, datatype=_FLOAT32, count=1)
              for i, n in enumerate(("x", "y", "z", "rgb"))]
    dense = bool(np.isfinite(points).all())
    return kit.make(CLOUD, header=kit.copy_header(header), height=h, width=w, fields=fields,
                    is_bigendian=False, point_step=16, row_step=16 * w,
                    data=kit.array(packed.reshape(-1)), is_dense=dense)


def marker_array_message(kit: MessageKit, header: Any, objects: Sequence[DetectedObject],
                         colours_rgb: Sequence[Sequence[int]], *,
                         namespace: str = "edgeseg", lifetime_s: float = 0.5) -> Any:
    """A ``visualization_msgs/MarkerArray``: a DELETEALL, then per object a translucent CUBE
    (its box: ``centroid_m`` and ``extent_m``, camera frame, sides at least
    ``MIN_MARKER_SIDE_M``) in its class colour (``colours_rgb[class_index]``) and a
    TEXT_VIEW_FACING class name above it, in the input's frame."""
    marker_cls = kit.cls("visualization_msgs/msg/Marker")
    point = kit.cls("geometry_msgs/msg/Point")
    quat = kit.cls("geometry_msgs/msg/Quaternion")
    pose_cls = kit.cls("geometry_msgs/msg/Pose")
    vec = kit.cls("geometry_msgs/msg/Vector3")
    rgba = kit.cls("std_msgs/msg/ColorRGBA")
    duration = kit.cls("builtin_interfaces/msg/Duration")
    sec, nanosec = divmod(int(round(lifetime_s * 1e9)), 1_000_000_000)

    def marker(marker_id: int, kind: int, action: int, position: tuple[float, float, float],
               scale: tuple[float, float, float], colour: tuple[float, float, float, float],
               text: str = "") -> Any:
        return kit.make(
            "visualization_msgs/msg/Marker", header=kit.copy_header(header), ns=namespace,
            id=marker_id, type=kind, action=action,
            pose=pose_cls(position=point(x=float(position[0]), y=float(position[1]),
                                         z=float(position[2])),
                          orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=vec(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
            color=rgba(r=colour[0], g=colour[1], b=colour[2], a=colour[3]),
            lifetime=duration(sec=sec, nanosec=nanosec), frame_locked=False, points=[],
            colors=[], text=text, mesh_resource="", mesh_use_embedded_materials=False)

    markers = [marker(0, marker_cls.CUBE, marker_cls.DELETEALL, (0, 0, 0), (1, 1, 1),
                      (0.0, 0.0, 0.0, 0.0))]
    for i, obj in enumerate(objects):
        r, g, b = (c / 255.0 for c in colours_rgb[obj.class_index])
        size = tuple(max(float(e), MIN_MARKER_SIDE_M) for e in obj.extent_m)
        markers.append(marker(2 * i + 1, marker_cls.CUBE, marker_cls.ADD, obj.centroid_m, size,
                              (r, g, b, 0.5)))
        # y points down in the optical frame: "above" the box is -y.
        above = (obj.centroid_m[0], obj.centroid_m[1] - size[1] / 2 - 0.1, obj.centroid_m[2])
        markers.append(marker(2 * i + 2, marker_cls.TEXT_VIEW_FACING, marker_cls.ADD, above,
                              (0.0, 0.0, 0.15), (1.0, 1.0, 1.0, 1.0), obj.class_name))
    return kit.make(MARKER_ARRAY, markers=markers)


def markers_to_objects(msg: Any) -> list[tuple[str, tuple[float, float, float],
                                               tuple[float, float, float]]]:
    """Read back (class name, centroid, extent) per object from ``marker_array_message``."""
    out = []
    markers = [m for m in msg.markers if int(m.action) != 3]  # 3 = DELETEALL
    boxes = [m for m in markers if int(m.type) == 1]  # 1 = CUBE
    texts = {int(m.id): str(m.text) for m in markers if int(m.type) == 9}
    for box in boxes:
        p, s = box.pose.position, box.scale
        out.append((texts.get(int(box.id) + 1, ""), (p.x, p.y, p.z), (s.x, s.y, s.z)))
    return out
