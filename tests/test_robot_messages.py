"""ROS message conversion: Image / PointCloud2 / CameraInfo in, label / overlay / cloud /
MarkerArray out, through rosbags' own serializers for both ROS 1 and ROS 2."""

from __future__ import annotations

import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.robot.kit import ROS1, ROS2, bag_kit, bag_typestore
from edgeseg.robot.messages import (
    CLOUD,
    IMAGE,
    MARKER_ARRAY,
    camera_info_to_intrinsics,
    cloud_to_arrays,
    coloured_cloud_message,
    image_to_depth_m,
    image_to_rgb,
    label_message,
    marker_array_message,
    markers_to_objects,
    overlay_message,
)
from edgeseg.robot.recording import camera_info_message, depth_message, rotation_to_quaternion
from edgeseg.runtime.objects import DetectedObject

pytest.importorskip("rosbags")

DIALECTS = (ROS1, ROS2)


def _roundtrip(dialect: str, msg, msgtype: str):
    """Serialize with the dialect's wire format and read it back (what a bag stores)."""
    store = bag_typestore(dialect)
    kit = bag_kit(dialect)
    raw = kit.serialize(msg, msgtype)
    back = store.deserialize_ros1 if dialect == ROS1 else store.deserialize_cdr
    return back(raw, msgtype)


def _raw_image(kit, encoding: str, pixels: np.ndarray, pad: int = 0, big: bool = False):
    h, w = pixels.shape[:2]
    row = pixels.reshape(h, -1).view(np.uint8) if not big else \
        pixels.astype(pixels.dtype.newbyteorder(">")).reshape(h, -1).view(np.uint8)
    data = np.zeros((h, row.shape[1] + pad), np.uint8)
    data[:, : row.shape[1]] = row
    return kit.make(IMAGE, header=kit.header(5, "cam"), height=h, width=w, encoding=encoding,
                    is_bigendian=int(big), step=data.shape[1], data=data.reshape(-1))


@pytest.mark.parametrize("dialect", DIALECTS)
def test_colour_encodings_come_back_as_rgb_with_row_padding(dialect):
    kit = bag_kit(dialect)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    for encoding, pixels in (("rgb8", rgb), ("bgr8", rgb[..., ::-1].copy())):
        msg = _roundtrip(dialect, _raw_image(kit, encoding, pixels, pad=3), IMAGE)
        np.testing.assert_array_equal(image_to_rgb(msg), rgb)
    grey = rgb[..., 0].copy()
    msg = _roundtrip(dialect, _raw_image(kit, "mono8", grey[..., None], pad=1), IMAGE)
    np.testing.assert_array_equal(image_to_rgb(msg), np.repeat(grey[..., None], 3, axis=2))
    with pytest.raises(InputError, match="colour encoding"):
        image_to_rgb(_raw_image(kit, "16UC1", np.zeros((2, 2, 1), np.uint16)))


def test_depth_encodings_come_back_in_metres():
    kit = bag_kit(ROS2)
    mm = np.array([[0, 1000, 1500], [65535, 2, 300]], np.uint16)
    for big in (False, True):
        msg = _raw_image(kit, "16UC1", mm[..., None], pad=2, big=big)
        np.testing.assert_allclose(image_to_depth_m(msg), mm.astype(np.float32) * 0.001,
                                   rtol=1e-6)
    metres = np.array([[np.nan, 1.25, -1.0], [np.inf, 0.0, 3.5]], np.float32)
    out = image_to_depth_m(_raw_image(kit, "32FC1", metres[..., None]))
    np.testing.assert_array_equal(out, [[0, 1.25, 0], [0, 0, 3.5]])
    # the recorder's writer and this reader agree (mm rounding)
    depth = np.array([[0.0, 1.2344], [2.5, np.nan]], np.float32)
    back = image_to_depth_m(_roundtrip(ROS1, depth_message(bag_kit(ROS1), bag_kit(ROS1).header(
        1, "c"), depth), IMAGE))
    np.testing.assert_allclose(back, [[0, 1.234], [2.5, 0]], atol=1e-6)


@pytest.mark.parametrize("dialect", DIALECTS)
def test_camera_info_gives_the_intrinsics(dialect):
    kit = bag_kit(dialect)
    intrinsics = Intrinsics(525.0, 526.0, 319.5, 239.5, 640, 480)
    msg = _roundtrip(dialect, camera_info_message(kit, kit.header(0, "c"), intrinsics),
                     "sensor_msgs/msg/CameraInfo")
    assert camera_info_to_intrinsics(msg) == intrinsics


@pytest.mark.parametrize("dialect", DIALECTS)
def test_coloured_cloud_roundtrip_keeps_nan_and_packs_rgb_like_pcl(dialect):
    kit = bag_kit(dialect)
    rng = np.random.default_rng(1)
    points = rng.normal(size=(4, 6, 3)).astype(np.float32)
    points[1, 2] = np.nan
    colours = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
    header = kit.header(1_700_000_000_123_456_789, "camera_optical", 7)
    msg = _roundtrip(dialect, coloured_cloud_message(kit, header, points, colours), CLOUD)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (4, 6, 16, 96)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "rgb"]
    assert msg.header.frame_id == "camera_optical"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert not msg.is_dense
    back_points, back_colours = cloud_to_arrays(msg)
    np.testing.assert_array_equal(back_points, points)  # NaN compare equal in this helper
    np.testing.assert_array_equal(back_colours, colours)
    # PCL's packing: 0x00RRGGBB in the float's bits
    packed = msg.data.view(np.uint8).reshape(4, 6, 16)[0, 0, 12:16].view("<u4")[0]
    r, g, b = colours[0, 0]
    assert packed == (int(r) << 16) | (int(g) << 8) | int(b)


def test_cloud_with_padding_and_uint32_rgba_field_is_read():
    kit = bag_kit(ROS2)
    h, w, step = 3, 2, 32  # 32-byte points: x y z pad rgba pad... as many drivers do
    data = np.zeros((h, w, step), np.uint8)
    xyz = np.arange(h * w * 3, dtype=np.float32).reshape(h, w, 3)
    data[..., 0:12] = xyz.view(np.uint8).reshape(h, w, 12)
    rgba = np.full((h, w), 0xFF102030, np.uint32)
    data[..., 16:20] = rgba.view(np.uint8).reshape(h, w, 4)
    field = kit.cls("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=o, datatype=d, count=1)
              for n, o, d in (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("rgba", 16, 6))]
    msg = kit.make(CLOUD, header=kit.header(0, "c"), height=h, width=w, fields=fields,
                   is_bigendian=False, point_step=step, row_step=step * w,
                   data=data.reshape(-1), is_dense=True)
    points, colours = cloud_to_arrays(_roundtrip(ROS2, msg, CLOUD))
    np.testing.assert_array_equal(points, xyz)
    assert (colours == [0x10, 0x20, 0x30]).all()
    unorganized = kit.make(CLOUD, header=kit.header(0, "c"), height=1, width=6, fields=fields,
                           is_bigendian=False, point_step=step, row_step=step * 6,
                           data=data.reshape(-1), is_dense=True)
    with pytest.raises(InputError, match="organized"):
        cloud_to_arrays(unorganized)


@pytest.mark.parametrize("dialect", DIALECTS)
def test_label_and_overlay_images_carry_the_input_header(dialect):
    kit = bag_kit(dialect)
    header = kit.header(42_000_000_007, "camera_color_optical_frame", 3)
    labels = np.arange(12, dtype=np.uint8).reshape(3, 4)
    overlay = np.random.default_rng(2).integers(0, 256, (3, 4, 3), dtype=np.uint8)
    lab = _roundtrip(dialect, label_message(kit, header, labels), IMAGE)
    ove = _roundtrip(dialect, overlay_message(kit, header, overlay), IMAGE)
    assert (lab.encoding, lab.step, ove.encoding, ove.step) == ("mono8", 4, "rgb8", 12)
    np.testing.assert_array_equal(lab.data.reshape(3, 4), labels)
    np.testing.assert_array_equal(image_to_rgb(ove), overlay)
    for msg in (lab, ove):
        assert msg.header.frame_id == "camera_color_optical_frame"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == 42_000_000_007
    with pytest.raises(InputError, match="uint8"):
        label_message(kit, header, labels.astype(np.int32))


@pytest.mark.parametrize("dialect", DIALECTS)
def test_marker_array_has_a_box_and_a_label_per_object(dialect):
    kit = bag_kit(dialect)
    def detected(index, name, centroid, extent):
        return DetectedObject(name, index, 400, (0, 0, 10, 10), 100, centroid, extent, centroid,
                              1.0, None, None, None, None)

    objects = [detected(1, "pallet", (0.5, 0.2, 2.0), (1.2, 0.15, 0.8)),
               detected(2, "person", (-1.0, -0.3, 3.0), (0.5, 1.7, 0.4))]
    colours = [(0, 0, 0), (255, 160, 0), (220, 20, 60)]
    header = kit.header(9, "depth_frame")
    msg = _roundtrip(dialect, marker_array_message(kit, header, objects, colours), MARKER_ARRAY)
    assert len(msg.markers) == 1 + 2 * len(objects)
    assert msg.markers[0].action == 3  # DELETEALL clears the previous frame's boxes
    assert all(m.header.frame_id == "depth_frame" for m in msg.markers)
    cube = msg.markers[1]
    assert cube.type == 1 and cube.action == 0
    assert (cube.color.r, cube.color.g, cube.color.b) == pytest.approx((1.0, 160 / 255, 0.0))
    assert markers_to_objects(msg) == [(o.class_name, pytest.approx(o.centroid_m),
                                        pytest.approx(o.extent_m)) for o in objects]


def test_rotation_to_quaternion_matches_known_rotations():
    assert rotation_to_quaternion(np.eye(3)) == pytest.approx((0, 0, 0, 1))
    half = np.sqrt(0.5)
    rz90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    assert rotation_to_quaternion(rz90) == pytest.approx((0, 0, half, half))
    rx180 = np.diag([1.0, -1.0, -1.0])
    assert rotation_to_quaternion(rx180) == pytest.approx((1, 0, 0, 0))
