"""Streamed bag reading and crash-safe bag writing (ROS 1 ``.bag``, ROS 2 ``.db3``/``.mcap``).

Reading goes through rosbags' ``AnyReader``: messages come one at a time (ROS 1: one
decompressed chunk in memory; ROS 2: a database cursor or one MCAP chunk), never the whole
bag. A ROS 1 bag without a usable index or an MCAP file without its summary (a cut-off
recording) is read front to back by ``edgeseg.robot.ros1_scan`` / ``mcap_scan``. Any decoding
failure becomes a ``BagError`` naming how far the bag was read.

Writing goes to a temporary sibling and is renamed onto the target when the writer closes,
which it does on success, on an error and on Ctrl-C alike: the target is always a complete,
indexed bag of everything written so far.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from edgeseg.robot.kit import ROS1, ROS2, bag_kit, bag_typestore
from edgeseg.robot.mcap_scan import scan_mcap
from edgeseg.robot.raw import BagError, RawMessage, scan_topics
from edgeseg.robot.ros1_scan import scan_ros1

ROS2_SUFFIXES = (".db3", ".mcap")


@dataclass(frozen=True)
class BagMessage:
    """A deserialized message: topic, type, bag log time (ns), the message object."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


def bag_dialect(path: Path) -> str:
    """``"ros1"`` for a ``.bag`` file, ``"ros2"`` for a ``.db3``/``.mcap`` file or a rosbag2
    directory."""
    if path.suffix == ".bag":
        return ROS1
    if path.suffix in ROS2_SUFFIXES or path.is_dir():
        return ROS2
    raise BagError(f"{path}: expected a ROS 1 .bag, a ROS 2 .db3/.mcap file or a rosbag2 "
                   f"folder, got {path.suffix or 'no suffix'}")


class BagReader:
    """Open a bag for streaming. Use as a context manager; ``topics`` maps topic → type."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"--bag: expected an existing bag, got {self.path} (no such file)")
        self.dialect = bag_dialect(self.path)
        self.topics: dict[str, str] = {}
        self.storage = "mcap" if self._is_mcap() else "sqlite3"
        self._reader: Any = None
        self._scan: Callable[[], Iterator[RawMessage]] | None = None  # front-to-back reading
        self.damage: BagError | None = None  # what ended a front-to-back topic scan

    def _mcap_files(self) -> list[Path]:
        if self.path.suffix == ".mcap":
            return [self.path]
        return sorted(p for p in self.path.iterdir() if p.suffix == ".mcap") \
            if self.path.is_dir() else []

    def _is_mcap(self) -> bool:
        return bool(self._mcap_files())

    def _scanner(self) -> Callable[[], Iterator[RawMessage]] | None:
        """Front-to-back reading for the formats that allow it (ROS 1, MCAP), else None."""
        if self.dialect == ROS1:
            return lambda: scan_ros1(self.path)
        files = self._mcap_files()
        if files:
            return lambda: (m for f in files for m in scan_mcap(f))
        return None

    def __enter__(self) -> BagReader:
        from rosbags.highlevel import AnyReader

        try:
            self._reader = AnyReader([self.path], default_typestore=bag_typestore(ROS2))
            self._reader.open()
        except Exception as err:  # rosbags raises several types for a damaged file
            self._reader = None
            scan = self._scanner()
            kind = "ROS 1" if self.dialect == ROS1 else "ROS 2"
            if scan is None:
                raise BagError(f"{self.path}: expected a readable {kind} bag, got: "
                               f"{_describe(err)}") from None
            # No usable index: read front to back (the messages before the damage survive).
            self.topics, self.damage = scan_topics(scan)
            if not self.topics:
                raise BagError(f"{self.path}: expected a readable {kind} bag, got: "
                               f"{_describe(err)}") from None
            self._scan = scan
            return self
        self.topics = {c.topic: c.msgtype for c in self._reader.connections}
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def message_counts(self) -> dict[str, int]:
        """Topic → message count from the index (empty when read front to back)."""
        if self._reader is None:
            return {}
        counts: dict[str, int] = {}
        for c in self._reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
        return counts

    @property
    def indexed(self) -> bool:
        """False when the bag is read front to back (its index was missing or damaged)."""
        return self._reader is not None

    def messages(self, topics: Iterable[str]) -> Iterator[BagMessage]:
        """The messages of ``topics`` in log-time order (file order for an index-less ROS 1
        bag), deserialized one by one. Raises ``BagError`` at damage, after the messages
        before it."""
        wanted = set(topics)
        count = 0
        if self._reader is None:
            assert self._scan is not None, "messages() outside the with block"
            store = bag_typestore(self.dialect)
            decode = store.deserialize_ros1 if self.dialect == ROS1 else store.deserialize_cdr
            try:
                for raw in self._scan():
                    if raw.topic in wanted:
                        msg = _deserialize(decode, raw.data, raw.msgtype, self.path, count)
                        count += 1
                        yield BagMessage(raw.topic, raw.msgtype, raw.log_time_ns, msg)
            except BagError as err:
                raise BagError(f"{err} (after {count} messages)") from None
            return
        reader = self._reader
        connections = [c for c in reader.connections if c.topic in wanted]
        stream = reader.messages(connections=connections)
        while True:
            try:
                item = next(stream, None)
            except Exception as err:  # the reader's error types vary with the storage
                raise BagError(f"{self.path}: damaged after {count} messages: "
                               f"{_describe(err)}") from None
            if item is None:
                return
            connection, log_time, raw = item
            msg = _deserialize(reader.deserialize, raw, connection.msgtype, self.path, count)
            count += 1
            yield BagMessage(connection.topic, connection.msgtype, int(log_time), msg)


    def serialized_messages(self) -> Iterator[RawMessage]:
        """Every message of an indexed bag in log-time order, still serialized (a copy of a
        bag needs no decoding: ``BagWriter.write_serialized``)."""
        if self._reader is None:
            raise BagError(f"{self.path}: expected an indexed bag to copy, got one read front "
                           "to back")
        for connection, log_time, raw in self._reader.messages():
            yield RawMessage(connection.topic, connection.msgtype, int(log_time), bytes(raw))


def _deserialize(fn: Any, raw: bytes, msgtype: str, path: Path, count: int) -> Any:
    try:
        return fn(raw, msgtype)
    except Exception as err:  # a damaged payload fails anywhere in the deserializer
        raise BagError(f"{path}: damaged after {count} messages: a {msgtype} that does not "
                       f"deserialize ({_describe(err)})") from None


def _describe(err: BaseException) -> str:
    text = " ".join(str(a) for a in err.args) if err.args else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


class BagWriter:
    """Write a bag at ``path`` (``.bag``: ROS 1; else a rosbag2 folder with ``storage``
    ``"sqlite3"`` or ``"mcap"``). Context manager; see the module docstring for safety.

    ``topic(name, msgtype)`` registers a topic; ``write(name, log_time_ns, msg)`` serializes
    and appends. ``kit`` builds messages for this bag's dialect.
    """

    def __init__(self, path: str | Path, *, storage: str = "sqlite3",
                 overwrite: bool = False) -> None:
        self.path = Path(path)
        self.dialect = ROS1 if self.path.suffix == ".bag" else ROS2
        if storage not in ("sqlite3", "mcap"):
            raise BagError(f"--storage: expected sqlite3 or mcap, got {storage!r}")
        self.storage = storage
        if self.path.exists() and not overwrite:
            raise BagError(f"--out: expected a new path, got {self.path}, which exists (pass "
                           "--overwrite to replace it; nothing was changed)")
        self.kit = bag_kit(self.dialect)
        # A private folder beside the target: the bag inside has its final name (a rosbag2
        # folder names its storage file after itself) and one rename publishes it.
        self.staging = self.path.with_name(f".{self.path.name}.partial")
        self.partial = self.staging / self.path.name
        self._writer: Any = None
        self._connections: dict[str, Any] = {}
        self.messages_written = 0

    def __enter__(self) -> BagWriter:
        _remove(self.staging)
        self.staging.mkdir(parents=True)
        if self.dialect == ROS1:
            from rosbags.rosbag1 import Writer as Writer1

            self._writer = Writer1(self.partial)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(self.partial, version=9, storage_plugin=plugin)
        self._writer.open()
        return self

    def topic(self, name: str, msgtype: str) -> None:
        """Register ``name`` carrying ``msgtype`` (ROS 2-style name)."""
        self._connections[name] = self._writer.add_connection(
            name, msgtype, typestore=bag_typestore(self.dialect))

    def write(self, name: str, log_time_ns: int, msg: Any) -> None:
        """Serialize ``msg`` and append it to topic ``name`` at ``log_time_ns``."""
        connection = self._connections[name]
        self._writer.write(connection, int(log_time_ns),
                           self.kit.serialize(msg, connection.msgtype))
        self.messages_written += 1

    def write_serialized(self, name: str, log_time_ns: int, data: bytes) -> None:
        """Append an already serialized message (of this bag's dialect) to topic ``name``."""
        self._writer.write(self._connections[name], int(log_time_ns), data)
        self.messages_written += 1

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        # Close (write the index / metadata) whatever happened: the bag stays readable.
        self._writer.close()
        self._writer = None
        _remove(self.path)
        os.replace(self.partial, self.path)
        self.staging.rmdir()


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def default_output_path(bag: Path) -> Path:
    """``IN.bag`` → ``IN_edgeseg.bag``; a ROS 2 bag (file or folder) → folder ``IN_edgeseg``."""
    stem = bag.stem if bag.is_file() else bag.name
    suffix = ".bag" if bag.suffix == ".bag" else ""
    return bag.with_name(f"{stem}_edgeseg{suffix}")
