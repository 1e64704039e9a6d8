"""Read a ROS 2 MCAP file front to back without its summary: the recovery path for cut-off
recordings.

An MCAP file ends with a summary (channel and chunk indexes) and a footer; ``ros2 bag record``
writes them when it closes, so a killed recording or a truncated copy has neither and
rosbags refuses it. The data section before the cut is a plain sequence of records
``<op u8><length u64><content>``: Schema (3), Channel (4), Message (5) and Chunk (6, holding
those records, compressed with lz4/zstd or not). This reader walks them in file order, one
decompressed chunk in memory at a time, and stops with a ``BagError`` at the first record
that is cut or does not parse.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

from edgeseg.robot.raw import BagError, RawMessage, read_exact

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END, OP_FOOTER = 3, 4, 5, 6, 0x0F, 2


def _string(buf: BytesIO) -> str:
    (length,) = struct.unpack("<I", read_exact(buf, 4, "string length"))
    return read_exact(buf, length, "string").decode("utf-8")


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        out = data
    elif compression == "lz4":
        from lz4.frame import decompress

        out = decompress(data)
    elif compression == "zstd":
        try:
            from compression import zstd  # Python 3.14
        except ImportError:
            from backports import zstd  # what rosbags installs before 3.14
        out = zstd.decompress(data)
    else:
        raise BagError(f"expected chunk compression '', lz4 or zstd, got {compression!r}")
    if len(out) != size:
        raise BagError(f"expected a chunk of {size} bytes, got {len(out)}")
    return out


def _records(src: BinaryIO) -> Iterator[tuple[int, bytes]]:
    """(op, content) of each record until a clean end (the data end / footer, or EOF)."""
    while True:
        head = src.read(9)
        if not head:
            return
        if len(head) != 9:
            raise BagError("expected a record header, got a cut-off record (the bag is cut short)")
        op, length = struct.unpack("<BQ", head)
        if op in (OP_DATA_END, OP_FOOTER):
            return
        yield op, read_exact(src, length, f"record {op:#x}")


def scan_mcap(path: str | Path) -> Iterator[RawMessage]:
    """Yield every message of a ROS 2 MCAP file in file order, summary or not.

    Raises ``BagError`` where the file stops making sense (after yielding all that came
    before it).
    """
    path = Path(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with path.open("rb") as src:
        if src.read(len(MAGIC)) != MAGIC:
            raise BagError(f"{path}: expected an MCAP file, got another file")
        while True:
            offset = src.tell()
            try:
                record = next(_records(src), None)
                if record is None:
                    return
                op, content = record
                if op == OP_CHUNK:
                    buf = BytesIO(content)
                    _, _, size, _ = struct.unpack("<QQQI", read_exact(buf, 28, "chunk header"))
                    compression = _string(buf)
                    (length,) = struct.unpack("<Q", read_exact(buf, 8, "chunk length"))
                    inner = BytesIO(_decompress(compression, read_exact(buf, length, "chunk"),
                                                size))
                    records = list(_records(inner))
                else:
                    records = [record]
                messages = []
                for op, content in records:
                    buf = BytesIO(content)
                    if op == OP_SCHEMA:
                        (schema_id,) = struct.unpack("<H", read_exact(buf, 2, "schema id"))
                        schemas[schema_id] = _string(buf)
                    elif op == OP_CHANNEL:
                        channel_id, schema_id = struct.unpack("<HH", read_exact(buf, 4, "ids"))
                        topic = _string(buf)
                        channels[channel_id] = (topic, schemas.get(schema_id, ""))
                    elif op == OP_MESSAGE:
                        channel_id, _, log_time, _ = struct.unpack(
                            "<HIQQ", read_exact(buf, 22, "message header"))
                        if channel_id not in channels:
                            raise BagError(f"expected a known channel, got message channel "
                                           f"{channel_id}")
                        topic, msgtype = channels[channel_id]
                        messages.append(RawMessage(topic, msgtype, log_time, buf.read()))
            except (BagError, struct.error, UnicodeDecodeError, OSError, ValueError,
                    RuntimeError) as err:  # lz4/zstd report bad data as RuntimeError/ValueError
                raise BagError(f"{path}: damaged at byte {offset}: {err}") from None
            yield from messages
