"""PCD (Point Cloud Library) files, v0.6/v0.7: ``ascii``, ``binary`` and ``binary_compressed``.

All fields are kept (Open3D's reader drops e.g. ``label``). Organized clouds come back as
(HEIGHT, WIDTH) arrays per field. ``binary_compressed`` stores the fields one after another
(structure of arrays), LZF-compressed; the LZF decoder below is the whole format (liblzf).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgeseg.atomic import atomic_write_bytes
from edgeseg.errors import InputError

_TYPES = {("F", 4): np.float32, ("F", 8): np.float64, ("U", 1): np.uint8, ("U", 2): np.uint16,
          ("U", 4): np.uint32, ("U", 8): np.uint64, ("I", 1): np.int8, ("I", 2): np.int16,
          ("I", 4): np.int32, ("I", 8): np.int64}


@dataclass
class PointCloudFile:
    """A PCD file's contents. ``fields[name]`` is (height, width) or (height, width, count)."""

    width: int
    height: int
    fields: dict[str, np.ndarray]
    viewpoint: tuple[float, ...] = (0, 0, 0, 1, 0, 0, 0)
    header: dict[str, str] = field(default_factory=dict)

    def points(self) -> np.ndarray:
        """The organized cloud: float32 (H, W, 3), metres, NaN = no return."""
        missing = [n for n in "xyz" if n not in self.fields]
        if missing:
            raise InputError(f"expected PCD fields x y z, missing {missing} "
                             f"(fields: {list(self.fields)})")
        return np.stack([self.fields[n].astype(np.float32) for n in "xyz"], axis=-1)

    def rgb(self) -> np.ndarray:
        """Colour as uint8 (H, W, 3) RGB from a packed ``rgba`` or ``rgb`` field."""
        name = "rgba" if "rgba" in self.fields else "rgb" if "rgb" in self.fields else None
        if name is None:
            raise InputError(f"expected an rgb or rgba field, got fields {list(self.fields)}")
        packed = np.ascontiguousarray(self.fields[name]).view(np.uint32)
        return np.stack([(packed >> s) & 255 for s in (16, 8, 0)], axis=-1).astype(np.uint8)


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decode an LZF stream (liblzf format) into exactly ``expected_size`` bytes."""
    out = bytearray(expected_size)
    ip, op, n_in = 0, 0, len(data)
    try:
        while ip < n_in:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:  # literal run of ctrl + 1 bytes
                run = ctrl + 1
                out[op:op + run] = data[ip:ip + run]
                ip += run
                op += run
                continue
            length = ctrl >> 5
            if length == 7:
                length += data[ip]
                ip += 1
            ref = op - ((ctrl & 0x1F) << 8) - data[ip] - 1
            ip += 1
            length += 2
            if ref < 0:
                raise InputError("expected a valid LZF stream, got a back reference before start")
            distance = op - ref
            if distance >= length:
                out[op:op + length] = out[ref:ref + length]
            else:  # overlapping copy repeats the last `distance` bytes
                pattern = bytes(out[ref:op])
                reps = -(-length // distance)
                out[op:op + length] = (pattern * reps)[:length]
            op += length
    except IndexError:
        raise InputError("expected a complete LZF stream, got truncated data") from None
    if op != expected_size:
        raise InputError(f"expected {expected_size} decompressed bytes, got {op}")
    return bytes(out)


def lzf_compress_literal(data: bytes) -> bytes:
    """Encode ``data`` as LZF literal runs only: valid LZF, no compression (for writing tests)."""
    chunks = []
    for start in range(0, len(data), 32):
        block = data[start:start + 32]
        chunks.append(bytes([len(block) - 1]) + block)
    return b"".join(chunks)


def _parse_header(blob: bytes, path: Path) -> tuple[dict[str, str], int]:
    header: dict[str, str] = {}
    pos = 0
    while True:
        end = blob.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{path}: expected a PCD header ending in a DATA line, got none")
        line = blob[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        header[key.upper()] = value.strip()
        if key.upper() == "DATA":
            return header, pos


def read_pcd(path: str | Path) -> PointCloudFile:
    """Read a PCD file keeping every field. Raises ``InputError`` for malformed files."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as err:
        raise InputError(f"{path}: expected a readable PCD file, got {err.strerror}") from None
    header, pos = _parse_header(blob, path)
    try:
        names = header["FIELDS"].split()
        sizes = [int(s) for s in header["SIZE"].split()]
        kinds = header["TYPE"].split()
        counts = [int(c) for c in header.get("COUNT", " ".join("1" * len(names))).split()]
        width, height = int(header["WIDTH"]), int(header.get("HEIGHT", "1"))
        n_points = int(header.get("POINTS", str(width * height)))
        viewpoint = tuple(float(v) for v in header.get("VIEWPOINT", "0 0 0 1 0 0 0").split())
    except (KeyError, ValueError) as err:
        raise InputError(f"{path}: expected FIELDS/SIZE/TYPE/WIDTH header lines, got {err}") from None
    if not (len(names) == len(sizes) == len(kinds) == len(counts)):
        raise InputError(f"{path}: expected as many SIZE/TYPE/COUNT entries as FIELDS, got "
                         f"{len(names)}/{len(sizes)}/{len(kinds)}/{len(counts)}")
    if n_points != width * height:
        raise InputError(f"{path}: expected POINTS = WIDTH x HEIGHT, got {n_points} != "
                         f"{width}x{height}")
    try:
        dtypes = [np.dtype(_TYPES[(k, s)]) for k, s in zip(kinds, sizes)]
    except KeyError as err:
        raise InputError(f"{path}: expected TYPE/SIZE among {sorted(_TYPES)}, got {err}") from None
    mode = header["DATA"].lower()
    body = blob[pos:]
    columns: dict[str, np.ndarray] = {}
    if mode == "ascii":
        table = np.loadtxt(body.decode("ascii").splitlines(), dtype=np.float64, ndmin=2)
        col = 0
        for name, dt, count in zip(names, dtypes, counts):
            columns[name] = table[:, col:col + count].astype(dt)
            col += count
    elif mode == "binary":
        record = np.dtype([(f"f{i}", dt, (c,)) for i, (dt, c) in enumerate(zip(dtypes, counts))])
        if len(body) < record.itemsize * n_points:
            raise InputError(f"{path}: expected {record.itemsize * n_points} data bytes, got "
                             f"{len(body)}")
        table = np.frombuffer(body, record, count=n_points)
        for i, name in enumerate(names):
            columns[name] = np.ascontiguousarray(table[f"f{i}"])
    elif mode == "binary_compressed":
        if len(body) < 8:
            raise InputError(f"{path}: expected compressed sizes after DATA, got {len(body)} bytes")
        compressed_size, raw_size = struct.unpack("<II", body[:8])
        raw = lzf_decompress(body[8:8 + compressed_size], raw_size)
        offset = 0
        for name, dt, count in zip(names, dtypes, counts):
            nbytes = dt.itemsize * count * n_points
            columns[name] = np.frombuffer(raw, dt, count=count * n_points,
                                          offset=offset).reshape(n_points, count).copy()
            offset += nbytes
    else:
        raise InputError(f"{path}: expected DATA ascii, binary or binary_compressed, got {mode!r}")
    fields = {}
    for name, count in zip(names, counts):
        if name == "_":  # PCL's padding fields
            continue
        array = columns[name].reshape(height, width, count)
        fields[name] = array[..., 0] if count == 1 else array
    return PointCloudFile(width, height, fields, viewpoint, header)


def write_pcd(path: str | Path, fields: dict[str, np.ndarray], data: str = "binary") -> Path:
    """Write an organized cloud; ``fields`` maps names to (H, W) arrays of one dtype each.

    data: "ascii", "binary" or "binary_compressed" (stored with LZF literal runs).
    """
    if not fields:
        raise InputError("expected at least one field to write, got none")
    shapes = {a.shape for a in fields.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise InputError(f"expected all fields as (H, W) arrays of one shape, got {shapes}")
    height, width = next(iter(shapes))
    inverse = {np.dtype(v): k for k, v in _TYPES.items()}
    kinds = [inverse[np.dtype(a.dtype)] for a in fields.values()]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(str(s) for _, s in kinds)}\n"
        f"TYPE {' '.join(k for k, _ in kinds)}\nCOUNT {' '.join('1' for _ in fields)}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {width * height}\nDATA {data}\n"
    ).encode("ascii")
    flat = [np.ascontiguousarray(a).reshape(-1) for a in fields.values()]
    if data == "ascii":
        rows = zip(*[a.tolist() for a in flat])
        body = "".join(" ".join(repr(v) if isinstance(v, float) else str(v) for v in row) + "\n"
                       for row in rows).encode("ascii")
    elif data == "binary":
        record = np.dtype([(n, a.dtype) for n, a in zip(fields, flat)])
        table = np.empty(width * height, record)
        for n, a in zip(fields, flat):
            table[n] = a
        body = table.tobytes()
    elif data == "binary_compressed":
        raw = b"".join(a.tobytes() for a in flat)
        packed = lzf_compress_literal(raw)
        body = struct.pack("<II", len(packed), len(raw)) + packed
    else:
        raise InputError(f"expected data ascii, binary or binary_compressed, got {data!r}")
    return atomic_write_bytes(path, header + body)
