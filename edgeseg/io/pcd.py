"""PCD (Point Cloud Library) files, v0.6/v0.7: ``ascii``, ``binary`` and ``binary_compressed``.

All fields are kept (Open3D's reader drops e.g. ``label``). Organized clouds come back as
(HEIGHT, WIDTH) arrays per field. ``binary_compressed`` stores the fields one after another
(structure of arrays), LZF-compressed. LZF is decoded by liblzf's C code when the
``python-lzf`` package is installed (the ``data`` extra; a 640x480 cloud reads in ~25 ms instead
of ~720 ms: ``python -m edgeseg.benchmarks.pcd``), else by the pure-Python
decoder below, which is the whole format.

A damaged or hostile file is an ``InputError`` naming the file: every size the header
declares is checked against the bytes actually there before anything is allocated.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgeseg.atomic import atomic_write_bytes
from edgeseg.errors import InputError

try:  # python-lzf: liblzf's decoder as a C extension
    import lzf as _lzf

    _LZF_DECODE = getattr(_lzf, "decompress", None)
except ImportError:  # optional: the pure-Python decoder below is the fallback
    _LZF_DECODE = None

# LZF's densest code is a 3-byte back reference of 264 bytes: no stream expands further.
LZF_MAX_RATIO = 88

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


def lzf_backend() -> str:
    """``"python-lzf"`` when the compiled decoder is used, else ``"python"``."""
    return "python-lzf" if _LZF_DECODE is not None else "python"


def lzf_decompress(data: bytes, expected_size: int, *, compiled: bool = True) -> bytes:
    """Decode an LZF stream (liblzf format) into exactly ``expected_size`` bytes.

    Uses the compiled decoder when installed (and ``compiled``), the pure-Python one
    otherwise; both raise ``InputError`` for a damaged stream or one that decodes to another
    size.
    """
    if expected_size < 0 or expected_size > LZF_MAX_RATIO * len(data) + 32:
        raise InputError(f"expected an LZF stream that can hold {expected_size} bytes, got "
                         f"{len(data)} compressed bytes")
    if not compiled or _LZF_DECODE is None or expected_size == 0:
        return lzf_decompress_python(data, expected_size)
    try:
        # One spare byte: liblzf reports "does not fit" (None) for a stream that is too long.
        out = _LZF_DECODE(data, expected_size + 1)
    except ValueError:  # python-lzf raises this for a corrupt stream
        out = None
    if out is None or len(out) != expected_size:
        # Too short, too long or corrupt: the Python decoder says which, in the same words.
        return lzf_decompress_python(data, expected_size)
    return out


def lzf_decompress_python(data: bytes, expected_size: int) -> bytes:
    """The pure-Python LZF decoder (liblzf format): exactly ``expected_size`` bytes."""
    out = bytearray(expected_size)
    ip, op, n_in = 0, 0, len(data)
    try:
        while ip < n_in:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:  # literal run of ctrl + 1 bytes
                run = ctrl + 1
                if ip + run > n_in:
                    raise IndexError  # truncated literal
                if op + run > expected_size:
                    op += run
                    break  # more output than declared: reported below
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
            if op + length > expected_size:
                op += length
                break  # more output than declared: reported below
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
        more = "at least " if op > expected_size else ""
        raise InputError(f"expected {expected_size} decompressed bytes, got {more}{op}")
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


def _header_ints(header: dict[str, str], key: str, default: str | None, path: Path) -> list[int]:
    text = header.get(key, default)
    if text is None:
        raise InputError(f"{path}: expected a {key} header line, got none")
    try:
        return [int(v) for v in text.split()]
    except ValueError:
        raise InputError(f"{path}: {key}: expected integers, got {text!r}") from None


def read_pcd(path: str | Path, *, compiled_lzf: bool = True) -> PointCloudFile:
    """Read a PCD file keeping every field. Raises ``InputError`` (naming the file and the
    header line or data section at fault) for malformed, truncated or inconsistent files.
    compiled_lzf: False forces the pure-Python LZF decoder (benchmarks, tests)."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as err:
        raise InputError(f"{path}: expected a readable PCD file, got {err.strerror}") from None
    header, pos = _parse_header(blob, path)
    if "FIELDS" not in header:
        raise InputError(f"{path}: expected a FIELDS header line, got keys {sorted(header)}")
    names = header["FIELDS"].split()
    sizes = _header_ints(header, "SIZE", None, path)
    kinds = header.get("TYPE", "").split()
    counts = _header_ints(header, "COUNT", " ".join("1" * len(names)), path)
    (width,) = _single(header, "WIDTH", None, path)
    (height,) = _single(header, "HEIGHT", "1", path)
    if width <= 0 or height <= 0:
        raise InputError(f"{path}: WIDTH/HEIGHT: expected positive sizes, got {width}x{height}")
    (n_points,) = _single(header, "POINTS", str(width * height), path)
    try:
        viewpoint = tuple(float(v) for v in header.get("VIEWPOINT", "0 0 0 1 0 0 0").split())
    except ValueError:
        raise InputError(f"{path}: VIEWPOINT: expected 7 numbers, got "
                         f"{header['VIEWPOINT']!r}") from None
    if not names or not (len(names) == len(sizes) == len(kinds) == len(counts)):
        raise InputError(f"{path}: expected as many SIZE/TYPE/COUNT entries as FIELDS, got "
                         f"{len(names)}/{len(sizes)}/{len(kinds)}/{len(counts)}")
    if min(counts) < 1:
        raise InputError(f"{path}: COUNT: expected counts of at least 1, got {counts}")
    if len(set(names)) != len(names) and set(n for n in names if names.count(n) > 1) != {"_"}:
        raise InputError(f"{path}: FIELDS: expected distinct names, got {names}")
    if n_points != width * height:
        raise InputError(f"{path}: expected POINTS = WIDTH x HEIGHT, got {n_points} != "
                         f"{width}x{height}")
    try:
        dtypes = [np.dtype(_TYPES[(k, s)]) for k, s in zip(kinds, sizes)]
    except KeyError as err:
        raise InputError(f"{path}: expected TYPE/SIZE among {sorted(_TYPES)}, got {err}") from None
    if "DATA" not in header:
        raise InputError(f"{path}: expected a DATA header line, got none")
    mode = header["DATA"].lower()
    body = blob[pos:]
    record_bytes = sum(dt.itemsize * c for dt, c in zip(dtypes, counts))
    values_per_point = sum(counts)
    columns: dict[str, np.ndarray] = {}
    if mode == "ascii":
        # Every value takes at least 2 bytes ("0 "): a short body cannot hold the cloud.
        if len(body) + 1 < 2 * values_per_point * n_points:
            raise InputError(f"{path}: expected {n_points} ASCII rows of {values_per_point} values, "
                             f"got only {len(body)} data bytes")
        table = _ascii_table(body, path, n_points, values_per_point)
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
        if raw_size != record_bytes * n_points:
            raise InputError(f"{path}: expected an uncompressed size of {record_bytes * n_points} "
                             f"bytes ({n_points} points x {record_bytes}), got {raw_size}")
        if compressed_size > len(body) - 8:
            raise InputError(f"{path}: expected {compressed_size} compressed bytes, got "
                             f"{len(body) - 8}")
        try:
            raw = lzf_decompress(body[8:8 + compressed_size], raw_size, compiled=compiled_lzf)
        except InputError as err:
            raise InputError(f"{path}: {err}") from None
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


def _single(header: dict[str, str], key: str, default: str | None, path: Path) -> list[int]:
    values = _header_ints(header, key, default, path)
    if len(values) != 1:
        raise InputError(f"{path}: {key}: expected one integer, got {header.get(key)!r}")
    return values


def _ascii_table(body: bytes, path: Path, rows: int, columns: int) -> np.ndarray:
    """float64 (rows, columns) of an ASCII data section, or ``InputError`` saying what is off."""
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: expected ASCII data, got byte 0x{body[err.start]:02x} at data "
                         f"offset {err.start}") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if len(lines) != rows:
        raise InputError(f"{path}: expected {rows} ASCII data rows (POINTS), got {len(lines)}")
    try:
        table = np.loadtxt(lines, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise InputError(f"{path}: expected {columns} numbers per ASCII data row, got "
                         f"{str(err).splitlines()[0]}") from None
    if table.shape != (rows, columns):
        raise InputError(f"{path}: expected {rows} ASCII rows of {columns} values, got "
                         f"{table.shape[0]} rows of {table.shape[1]}")
    return table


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
