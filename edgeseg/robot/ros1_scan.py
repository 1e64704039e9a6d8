"""Read a ROS 1 bag front to back without its index: the recovery path for truncated bags.

A ROS 1 bag keeps its index (connections, chunk positions) at the end of the file and the
header's ``index_pos`` points there; a recording that was killed, or a copy cut short, has
no usable index and rosbags refuses it. The records before the cut are still intact:
``#ROSBAG V2.0`` then records of ``<header_len><header><data_len><data>``. Chunks (op 5,
compression none/bz2/lz4) hold connection (op 7) and message (op 2) records. This reader
walks them in file order, one decompressed chunk in memory at a time, and stops with a
``BagError`` at the first record that is cut or does not parse.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

from edgeseg.robot.raw import BagError, RawMessage, read_exact

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_CHUNK, OP_CONNECTION = 0x02, 0x03, 0x05, 0x07


def _read_record(src: BinaryIO) -> tuple[dict[str, bytes], bytes] | None:
    """(header fields, data) of the next record, or None at a clean end of file."""
    head = src.read(4)
    if not head:
        return None
    if len(head) != 4:
        raise BagError("expected a record header length, got a cut-off record")
    (header_len,) = struct.unpack("<I", head)
    header = read_exact(src, header_len, "record header")
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < header_len:
        if pos + 4 > header_len:
            raise BagError("expected a header field length, got a damaged record header")
        (field_len,) = struct.unpack_from("<I", header, pos)
        pos += 4
        name, sep, value = header[pos:pos + field_len].partition(b"=")
        if not sep or pos + field_len > header_len:
            raise BagError("expected name=value header fields, got a damaged record header")
        fields[name.decode("ascii", "replace")] = value
        pos += field_len
    (data_len,) = struct.unpack("<I", read_exact(src, 4, "record data length"))
    return fields, read_exact(src, data_len, "record data")


def _op(fields: dict[str, bytes]) -> int:
    if "op" not in fields or len(fields["op"]) != 1:
        raise BagError("expected a record with an op field, got a damaged record")
    return fields["op"][0]


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "none":
        out = data
    elif compression == "bz2":
        out = bz2.decompress(data)
    elif compression == "lz4":
        from lz4.frame import decompress

        out = decompress(data)
    else:
        raise BagError(f"expected chunk compression none, bz2 or lz4, got {compression!r}")
    if len(out) != size:
        raise BagError(f"expected a chunk of {size} bytes, got {len(out)}")
    return out


def _normalize(msgtype: str) -> str:
    package, _, name = msgtype.partition("/")
    return f"{package}/msg/{name}" if "/msg/" not in msgtype else msgtype


def scan_ros1(path: str | Path) -> Iterator[RawMessage]:
    """Yield every message of a ROS 1 bag in file order, index or not.

    Raises ``BagError`` where the file stops making sense (after yielding all that came
    before it).
    """
    path = Path(path)
    connections: dict[int, tuple[str, str]] = {}
    with path.open("rb") as src:
        if src.read(len(MAGIC)) != MAGIC:
            raise BagError(f"{path}: expected a ROS 1 bag (#ROSBAG V2.0), got another file")
        while True:
            offset = src.tell()
            try:
                record = _read_record(src)
                if record is None:
                    return
                fields, data = record
                op = _op(fields)
                if op == OP_CHUNK:
                    compression = fields.get("compression", b"none").decode()
                    (size,) = struct.unpack("<I", fields["size"])
                    inner = BytesIO(_decompress(compression, data, size))
                    records = []
                    while (item := _read_record(inner)) is not None:
                        records.append(item)
                else:
                    records = [record]
            except (BagError, struct.error, KeyError, OSError, ValueError) as err:
                raise BagError(f"{path}: damaged at byte {offset}: {err}") from None
            for fields, data in records:
                op = _op(fields)
                if op == OP_CONNECTION:
                    (conn,) = struct.unpack("<I", fields["conn"])
                    info = _connection_fields(data)
                    connections[conn] = (fields["topic"].decode(), _normalize(info["type"]))
                elif op == OP_MESSAGE:
                    (conn,) = struct.unpack("<I", fields["conn"])
                    if conn not in connections:
                        raise BagError(f"{path}: damaged at byte {offset}: a message of unknown "
                                       f"connection {conn}")
                    sec, nsec = struct.unpack("<II", fields["time"])
                    topic, msgtype = connections[conn]
                    yield RawMessage(topic, msgtype, sec * 1_000_000_000 + nsec, data)


def _connection_fields(data: bytes) -> dict[str, str]:
    fields: dict[str, str] = {}
    pos = 0
    while pos + 4 <= len(data):
        (length,) = struct.unpack_from("<I", data, pos)
        pos += 4
        name, _, value = data[pos:pos + length].partition(b"=")
        fields[name.decode()] = value.decode("utf-8", "replace")
        pos += length
    if "type" not in fields:
        raise BagError("expected a connection record with a message type, got none")
    return fields


