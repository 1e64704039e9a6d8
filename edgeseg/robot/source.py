"""Synchronised RGB-D frames from a bag: topic choice, approximate-time pairing, conversion.

Two input forms (thesis § 4.5 used the first):

- colour ``Image`` + organized ``PointCloud2`` (registered to the image, same size); the
  image may be left out when the cloud carries packed ``rgb``;
- colour ``Image`` + depth ``Image`` (registered to colour) + ``CameraInfo`` (the most recent
  one seen is used; pairs before the first are counted as unmatched).

Colour and depth/cloud are paired by ``ApproximateTimeSynchronizer`` on header stamps.
A pair that cannot become a frame (sizes differ, unsupported encoding) is counted as
dropped with its reason; it never stops the stream.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import depth_to_points
from edgeseg.robot.bag import BagReader
from edgeseg.robot.kit import header_stamp_ns
from edgeseg.robot.messages import (
    CAMERA_INFO,
    CLOUD,
    IMAGE,
    camera_info_to_intrinsics,
    cloud_to_arrays,
    image_to_depth_m,
    image_to_rgb,
)
from edgeseg.robot.sync import ApproximateTimeSynchronizer, SyncCounts


@dataclass(frozen=True)
class TopicSelection:
    """Input topics: ``image`` + ``cloud``, or ``image`` + ``depth`` + ``camera_info``."""

    image: str | None = None
    cloud: str | None = None
    depth: str | None = None
    camera_info: str | None = None

    @property
    def geometry(self) -> str:
        """The topic giving 3-D: the cloud or the depth image."""
        topic = self.cloud or self.depth
        assert topic is not None
        return topic

    def topics(self) -> list[str]:
        """Every topic to read."""
        return [t for t in (self.image, self.cloud, self.depth, self.camera_info) if t]


def _of_type(topics: dict[str, str], msgtype: str) -> list[str]:
    return sorted(t for t, m in topics.items() if m == msgtype)


def resolve_topics(available: dict[str, str], requested: TopicSelection) -> TopicSelection:
    """Check ``requested`` against the bag's topics (topic → type) and fill in what the bag
    makes unambiguous: with no geometry topic given, its only PointCloud2 topic; with no image
    topic, its only Image topic (cloud form) or the Image topic that is not the depth one."""
    def check(name: str, topic: str | None, msgtype: str) -> None:
        if topic is None:
            return
        if topic not in available:
            raise InputError(f"{name}: expected a topic of the bag, got {topic!r} (topics: "
                             f"{', '.join(f'{t} [{m}]' for t, m in sorted(available.items()))})")
        if available[topic] != msgtype:
            raise InputError(f"{name}: expected a {msgtype} topic, got {topic!r} carrying "
                             f"{available[topic]}")

    image, cloud, depth, info = (requested.image, requested.cloud, requested.depth,
                                 requested.camera_info)
    if cloud and (depth or info):
        raise InputError("topics: expected --cloud-topic or --depth-topic/--camera-info-topic, "
                         "got both")
    if (depth is None) != (info is None):
        raise InputError("topics: expected --depth-topic together with --camera-info-topic, "
                         "got one of them")
    images = _of_type(available, IMAGE)
    if cloud is None and depth is None:
        clouds = _of_type(available, CLOUD)
        if len(clouds) != 1:
            raise InputError(f"topics: expected --cloud-topic, or --depth-topic with "
                             f"--camera-info-topic (the bag has {len(clouds)} PointCloud2 "
                             f"topics: {clouds}; Image topics: {images})")
        cloud = clouds[0]
    if image is None:
        others = [t for t in images if t != depth]
        if len(others) == 1:
            image = others[0]
        elif depth is not None or others:
            raise InputError(f"--image-topic: expected one colour Image topic, got {others} "
                             "(name it with --image-topic)")
    check("--image-topic", image, IMAGE)
    check("--cloud-topic", cloud, CLOUD)
    check("--depth-topic", depth, IMAGE)
    check("--camera-info-topic", info, CAMERA_INFO)
    if image is not None and image == depth:
        raise InputError(f"topics: expected different colour and depth topics, got {image!r} "
                         "for both")
    return TopicSelection(image, cloud, depth, info)


@dataclass(frozen=True)
class SyncedFrame:
    """A frame and where it came from: the colour and geometry messages' headers (stamps
    and frame ids), the bag log time of the later message (ns), and its frame stamp (ns)."""

    frame: Frame
    colour_header: Any
    geometry_header: Any
    log_time_ns: int
    stamp_ns: int


@dataclass
class SourceStats:
    """What the source saw: pairs made, frames made, drops by reason, time per stage (s)."""

    messages: Counter = field(default_factory=Counter)
    pairs: int = 0
    frames: int = 0
    dropped: Counter = field(default_factory=Counter)
    no_camera_info: int = 0
    sync: SyncCounts | None = None
    read_s: float = 0.0
    convert_s: float = 0.0

    @property
    def unmatched(self) -> int:
        """Colour/geometry messages that never found their partner (plus pairs that came
        before any CameraInfo)."""
        return (self.sync.unmatched if self.sync else 0) + self.no_camera_info


class BagFrameSource:
    """Iterate the synchronised frames of an open ``BagReader``.

    slop_ns / queue_size: the synchroniser's. depth_scale_m: 16UC1 depth units.
    extra: topic → callback(BagMessage) for further topics read in the same pass (e.g. poses).
    """

    def __init__(self, reader: BagReader, topics: TopicSelection, *, slop_ns: int,
                 queue_size: int = 10, depth_scale_m: float = 0.001,
                 extra: dict[str, Callable[[Any], None]] | None = None) -> None:
        self.reader = reader
        self.topics = topics
        self.depth_scale_m = depth_scale_m
        self.extra = dict(extra or {})
        self.stats = SourceStats()
        self.paired = topics.image is not None
        self.sync = ApproximateTimeSynchronizer(2, slop_ns=slop_ns, queue_size=queue_size) \
            if self.paired else None
        self._camera_info: Any = None

    def __iter__(self) -> Iterator[SyncedFrame]:
        try:
            yield from self._frames()
        finally:  # also when the bag breaks off: the summary counts what was left unpaired
            if self.sync is not None:
                self.stats.sync = self.sync.counts()

    def _frames(self) -> Iterator[SyncedFrame]:
        topics = self.topics
        stream = self.reader.messages(topics.topics() + list(self.extra))
        clock = time.perf_counter
        while True:
            t0 = clock()
            item = next(stream, None)
            self.stats.read_s += clock() - t0
            if item is None:
                break
            self.stats.messages[item.topic] += 1
            if item.topic in self.extra:
                self.extra[item.topic](item)
                continue
            if item.topic == topics.camera_info:
                self._camera_info = item.msg
                continue
            if not self.paired:
                synced = self._convert(None, item.msg, item.log_time_ns)
                if synced is not None:
                    yield synced
                continue
            assert self.sync is not None
            index = 0 if item.topic == topics.image else 1
            pair = self.sync.add(index, header_stamp_ns(item.msg), (item.msg, item.log_time_ns))
            if pair is None:
                continue
            (colour, colour_time), (geometry, geometry_time) = pair
            self.stats.pairs += 1
            synced = self._convert(colour, geometry, max(colour_time, geometry_time))
            if synced is not None:
                yield synced

    def _convert(self, colour: Any, geometry: Any, log_time_ns: int) -> SyncedFrame | None:
        t0 = time.perf_counter()
        try:
            frame = self._frame(colour, geometry)
        except InputError as err:
            self.stats.dropped[_reason(err)] += 1
            return None
        finally:
            self.stats.convert_s += time.perf_counter() - t0
        if frame is None:
            return None
        self.stats.frames += 1
        header = (colour if colour is not None else geometry).header
        return SyncedFrame(frame, header, geometry.header, log_time_ns, header_stamp_ns(geometry))

    def _frame(self, colour: Any, geometry: Any) -> Frame | None:
        if self.topics.depth is not None and self._camera_info is None:
            self.stats.no_camera_info += 1
            return None
        return frame_from_messages(colour, geometry, camera_info=self._camera_info,
                                   depth_scale_m=self.depth_scale_m)


def frame_from_messages(colour: Any, geometry: Any, *, camera_info: Any = None,
                        depth_scale_m: float = 0.001) -> Frame:
    """A ``Frame`` from a colour Image (or None: colour from the cloud's rgb) and a geometry
    message: an organized PointCloud2, or a depth Image with its ``camera_info``. Named
    after the geometry stamp (ns); ``timestamp_s`` is that stamp."""
    stamp_ns = header_stamp_ns(geometry)
    if hasattr(geometry, "fields"):  # a PointCloud2; an Image has no fields
        points, cloud_rgb = cloud_to_arrays(geometry)
        rgb = image_to_rgb(colour) if colour is not None else cloud_rgb
        if rgb is None:
            raise InputError("expected an --image-topic or a cloud with an rgb field, got a "
                             "cloud without colour")
        intrinsics = None
    else:
        if camera_info is None or colour is None:
            raise InputError("expected a colour image and CameraInfo with a depth image, got "
                             f"{'no CameraInfo' if camera_info is None else 'no colour image'}")
        intrinsics = camera_info_to_intrinsics(camera_info)
        depth = image_to_depth_m(geometry, depth_scale_m=depth_scale_m)
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise InputError(f"expected CameraInfo for the depth size {depth.shape[1]}x"
                             f"{depth.shape[0]}, got {intrinsics.width}x{intrinsics.height}")
        points = depth_to_points(depth, intrinsics)
        rgb = image_to_rgb(colour)
    if rgb.shape[:2] != points.shape[:2]:
        raise InputError(f"expected colour registered to depth (same size), got colour "
                         f"{rgb.shape[1]}x{rgb.shape[0]} and depth {points.shape[1]}x"
                         f"{points.shape[0]}")
    return Frame(points=points, rgb=rgb, intrinsics=intrinsics, timestamp_s=stamp_ns * 1e-9,
                 name=f"{stamp_ns}")


def _reason(err: InputError) -> str:
    """A drop reason for the summary: the message up to its first comma (it names the kind)."""
    return str(err).split(", got")[0]
