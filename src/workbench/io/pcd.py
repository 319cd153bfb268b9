"""Read and write PCL's ``.pcd`` point-cloud files.

The three encodings PCL writes are supported both ways: ``ascii`` (one point
per line), ``binary`` (packed little-endian records, one per point) and
``binary_compressed`` (the fields stored column by column, structure of
arrays, then LZF-compressed behind two little-endian uint32 words: compressed
size, uncompressed size). Headers of VERSION ``.5``, ``.6``, ``.7`` and
``0.7`` are read; ``.5`` files have no VIEWPOINT and may leave WIDTH and
HEIGHT out.

Types follow PCL 1.13: ``I`` and ``U`` with SIZE 1, 2, 4 or 8 (int8 ...
uint64) and ``F`` with SIZE 4 or 8 (float32, float64). PCL 1.13 reads and
writes 8-byte integers, but parses them from ASCII text through a double, so
values beyond 2**53 come out rounded when PCL itself reads an ASCII file; use
a binary encoding for such fields if PCL has to read them.

Every problem with a file raises :class:`~workbench.errors.PCDError` naming
the file, the problem and, for the header and ASCII rows, the line.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from workbench.types import Cloud
>>> cloud = Cloud(np.zeros((2, 3), np.float32), {"intensity": np.array([1, 2], np.uint16)})
>>> path = os.path.join(tempfile.mkdtemp(), "two.pcd")
>>> write_pcd(path, cloud, encoding="binary_compressed")
>>> back = read_pcd(path)
>>> back.fields["intensity"].dtype, len(back)
(dtype('uint16'), 2)
"""

from __future__ import annotations

import contextlib
import os
import struct
from dataclasses import dataclass
from typing import BinaryIO

import lzf
import numpy as np

from ..errors import PCDError
from ..types import Cloud
from .atomic import atomic_write_bytes

__all__ = ["ENCODINGS", "PCDHeader", "read_pcd", "read_pcd_header", "write_pcd"]

#: The DATA encodings of the PCD format, as spelled in the header.
ENCODINGS = ("ascii", "binary", "binary_compressed")

# (TYPE, SIZE) -> little-endian numpy dtype, exactly the types PCL 1.13 knows.
_PCL_TYPES: dict[tuple[str, int], np.dtype] = {
    ("I", 1): np.dtype("i1"),
    ("I", 2): np.dtype("<i2"),
    ("I", 4): np.dtype("<i4"),
    ("I", 8): np.dtype("<i8"),
    ("U", 1): np.dtype("u1"),
    ("U", 2): np.dtype("<u2"),
    ("U", 4): np.dtype("<u4"),
    ("U", 8): np.dtype("<u8"),
    ("F", 4): np.dtype("<f4"),
    ("F", 8): np.dtype("<f8"),
}
_VALID_TYPES_TEXT = "I1 I2 I4 I8 U1 U2 U4 U8 F4 F8"
_HEADER_KEYS = (
    "VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT",
    "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA",
)  # fmt: skip
_DEFAULT_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
_MAX_HEADER_LINE = 1 << 16
_PADDING = "_"
_WHITESPACE = np.array([9, 10, 11, 12, 13, 32], dtype=np.uint8)


@dataclass(frozen=True)
class PCDHeader:
    """The header of a PCD file.

    Parameters
    ----------
    version : str
        The VERSION value as written (``"0.7"``, ``".7"``, ``".5"``; ``""`` if absent).
    fields : tuple of str
        Field names in file order, padding fields (``"_"``) included.
    sizes : tuple of int
        Bytes per value of each field (SIZE).
    types : tuple of str
        ``"I"``, ``"U"`` or ``"F"`` per field (TYPE).
    counts : tuple of int
        Values per point of each field (COUNT; 1 when the header has none).
    width, height : int
        Organisation: ``height > 1`` for an organized (image-like) cloud.
    viewpoint : tuple of float
        Sensor pose ``tx ty tz qw qx qy qz`` (``0 0 0 1 0 0 0`` when absent).
    points : int
        Number of points (POINTS), equal to ``width * height``.
    data : str
        Encoding of the data, one of :data:`ENCODINGS`.
    header_length : int
        Bytes from the start of the file to the first byte of data.
    header_lines : int
        Lines of the header, the DATA line included.
    """

    version: str
    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    points: int
    data: str
    header_length: int
    header_lines: int = 0

    @property
    def point_step(self) -> int:
        """Bytes of one point in the binary encoding (sum of SIZE * COUNT)."""
        return sum(s * c for s, c in zip(self.sizes, self.counts, strict=True))

    @property
    def dtypes(self) -> tuple[np.dtype, ...]:
        """Little-endian numpy dtype of one value of each field."""
        return tuple(_PCL_TYPES[(t, s)] for t, s in zip(self.types, self.sizes, strict=True))


# --------------------------------------------------------------------------- reading


def read_pcd_header(path: str | os.PathLike) -> PCDHeader:
    """Read and check the header of a PCD file without reading its data.

    Parameters
    ----------
    path : str or path-like
        The ``.pcd`` file.

    Returns
    -------
    PCDHeader
        The parsed header.

    Raises
    ------
    PCDError
        If the file cannot be opened or its header is not a valid PCD header.
    """
    with _open_for_reading(path) as f:
        return _parse_header(f, path)


def read_pcd(path: str | os.PathLike) -> Cloud:
    """Read a PCD file (ascii, binary or binary_compressed) into a :class:`Cloud`.

    ``x``, ``y``, ``z`` become ``points`` (float32 when all three are stored as
    ``F 4``, float64 otherwise); every other field goes to ``cloud.fields`` in
    file order with its file dtype, as an ``(N,)`` array, or ``(N, COUNT)``
    when COUNT > 1. Padding fields named ``_`` are dropped. Organized clouds
    keep their width and height, and NaN points are kept.

    Parameters
    ----------
    path : str or path-like
        The ``.pcd`` file.

    Returns
    -------
    Cloud
        ``points`` of shape ``(N, 3)`` with ``N = WIDTH * HEIGHT``, the extra
        fields, ``width``, ``height`` and the ``(7,)`` ``viewpoint``.

    Raises
    ------
    PCDError
        If the file is missing, is not a PCD file, has a bad header, lacks one
        of x, y, z, or its data is truncated, malformed or corrupt.
    """
    with _open_for_reading(path) as f:
        header = _parse_header(f, path)
        xyz = _check_xyz(header, path)
        try:
            body = f.read()
        except OSError as exc:
            raise PCDError(path, f"cannot read: {exc.strerror or exc}") from exc

    if header.data == "ascii":
        columns = _decode_ascii(body, header, path)
    elif header.data == "binary":
        columns = _decode_binary(body, header, path)
    else:
        columns = _decode_compressed(body, header, path)

    xyz_dtype = np.float32 if all(header.dtypes[i] == np.float32 for i in xyz) else np.float64
    points = np.empty((header.points, 3), dtype=xyz_dtype)
    for axis, i in enumerate(xyz):
        points[:, axis] = columns[i]
    fields = {
        name: columns[i]
        for i, name in enumerate(header.fields)
        if name != _PADDING and i not in xyz
    }
    return Cloud(
        points=points,
        fields=fields,
        width=header.width,
        height=header.height,
        viewpoint=np.array(header.viewpoint, dtype=np.float64),
    )


@contextlib.contextmanager
def _open_for_reading(path: str | os.PathLike):
    try:
        f = open(path, "rb")
    except FileNotFoundError as exc:
        raise PCDError(path, "no such file") from exc
    except IsADirectoryError as exc:
        raise PCDError(path, "is a directory, not a PCD file") from exc
    except OSError as exc:
        raise PCDError(path, f"cannot open: {exc.strerror or exc}") from exc
    with f:
        yield f


def _parse_header(f: BinaryIO, path: str | os.PathLike) -> PCDHeader:
    """Read header lines up to and including DATA and check them."""
    seen: dict[str, tuple[list[str], int]] = {}
    lineno = 0
    while True:
        try:
            raw = f.readline(_MAX_HEADER_LINE)
        except OSError as exc:
            raise PCDError(path, f"cannot read: {exc.strerror or exc}") from exc
        if not raw:
            if lineno == 0:
                raise PCDError(path, "empty file (expected a PCD header)")
            if not seen:
                raise PCDError(
                    path, "not a PCD file: no header lines, only blank lines or comments"
                )
            raise PCDError(path, "header ends without a DATA line", lineno)
        lineno += 1
        if len(raw) == _MAX_HEADER_LINE and not raw.endswith(b"\n"):
            if not seen:
                raise PCDError(path, "not a PCD file: it does not start with a text header", lineno)
            raise PCDError(path, f"header line longer than {_MAX_HEADER_LINE} bytes", lineno)
        if raw.lstrip().startswith(b"#"):
            continue  # a comment, whatever its bytes
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            if not seen:
                raise PCDError(
                    path, "not a PCD file: it does not start with a text header", lineno
                ) from None
            raise PCDError(path, "header line is not ASCII text", lineno) from None
        if not text or text.startswith("#"):
            continue
        key, *values = text.split()
        if key not in _HEADER_KEYS:
            if not seen:
                raise PCDError(
                    path,
                    f"not a PCD file: header starts with {key[:30]!r}, "
                    "expected a key such as VERSION or FIELDS",
                    lineno,
                )
            raise PCDError(
                path,
                f"unknown header key {key[:30]!r} (known keys: {' '.join(_HEADER_KEYS)})",
                lineno,
            )
        if key == "COLUMNS":
            key = "FIELDS"
        if key in seen:
            raise PCDError(
                path, f"duplicate header key {key} (first on line {seen[key][1]})", lineno
            )
        seen[key] = (values, lineno)
        if key == "DATA":
            break
    header_length = f.tell()
    data_line = lineno

    def missing(key: str) -> PCDError:
        return PCDError(path, f"header has no {key} line before DATA", data_line)

    if "FIELDS" not in seen:
        raise missing("FIELDS")
    names, fields_line = seen["FIELDS"]
    if not names:
        raise PCDError(path, "FIELDS names no fields", fields_line)
    n = len(names)
    real = [name for name in names if name != _PADDING]
    dup = next((name for name in real if real.count(name) > 1), None)
    if dup is not None:
        raise PCDError(path, f"field {dup!r} appears twice in FIELDS", fields_line)

    def per_field(key: str, default: str) -> tuple[list[str], int | None]:
        if key not in seen:
            return [default] * n, None
        values, line = seen[key]
        if len(values) != n:
            raise PCDError(
                path,
                f"{key} has {len(values)} values but FIELDS names {n} fields ({' '.join(names)})",
                line,
            )
        return values, line

    # PCL's own defaults for old files: SIZE 4, TYPE F, COUNT 1.
    size_text, size_line = per_field("SIZE", "4")
    type_text, type_line = per_field("TYPE", "F")
    count_text, count_line = per_field("COUNT", "1")
    sizes = [_positive_int(path, "SIZE", v, size_line) for v in size_text]
    counts = [_positive_int(path, "COUNT", v, count_line) for v in count_text]
    types = []
    for name, t, s in zip(names, type_text, sizes, strict=True):
        if (t, s) not in _PCL_TYPES:
            problem = (
                f"field {name!r}: TYPE {t} is not one of I, U, F"
                if t not in ("I", "U", "F")
                else f"field {name!r}: TYPE {t} with SIZE {s} is not a PCL type"
            )
            raise PCDError(path, f"{problem} (valid: {_VALID_TYPES_TEXT})", type_line or size_line)
        types.append(t)

    if "DATA" not in seen:  # pragma: no cover - the loop only ends on DATA
        raise missing("DATA")
    data_values, _ = seen["DATA"]
    if len(data_values) != 1 or data_values[0] not in ENCODINGS:
        raise PCDError(
            path,
            f"DATA {' '.join(data_values)!r} is not one of {', '.join(ENCODINGS)}",
            data_line,
        )

    if "POINTS" not in seen:
        raise missing("POINTS")
    points = _single_int(path, "POINTS", seen["POINTS"])
    width = _single_int(path, "WIDTH", seen["WIDTH"]) if "WIDTH" in seen else None
    height = _single_int(path, "HEIGHT", seen["HEIGHT"]) if "HEIGHT" in seen else None
    if height is not None and width is None:
        raise PCDError(path, f"HEIGHT given ({height}) but no WIDTH", seen["HEIGHT"][1])
    if width is None or (width == 0 and height == 0):  # PCD v.5 and older
        width, height = points, 1
    elif height is None:
        height = 1
    if width * height != points:
        raise PCDError(
            path,
            f"WIDTH*HEIGHT = {width}*{height} = {width * height} does not match POINTS {points}",
            seen["POINTS"][1],
        )

    viewpoint = _DEFAULT_VIEWPOINT
    if "VIEWPOINT" in seen:
        values, line = seen["VIEWPOINT"]
        if len(values) != 7:
            raise PCDError(
                path, f"VIEWPOINT has {len(values)} values, expected 7 (tx ty tz qw qx qy qz)", line
            )
        try:
            viewpoint = tuple(float(v) for v in values)
        except ValueError:
            raise PCDError(
                path, f"VIEWPOINT values are not numbers: {' '.join(values)}", line
            ) from None

    version = seen["VERSION"][0][0] if seen.get("VERSION", ([], 0))[0] else ""
    return PCDHeader(
        version=version,
        fields=tuple(names),
        sizes=tuple(sizes),
        types=tuple(types),
        counts=tuple(counts),
        width=width,
        height=height,
        viewpoint=viewpoint,
        points=points,
        data=data_values[0],
        header_length=header_length,
        header_lines=lineno,
    )


def _positive_int(path, key: str, text: str, line: int | None) -> int:
    if not text.isdigit() or int(text) < 1:
        raise PCDError(path, f"{key} value {text!r} is not a positive integer", line)
    return int(text)


def _single_int(path, key: str, entry: tuple[list[str], int]) -> int:
    values, line = entry
    if len(values) != 1 or not values[0].isdigit():
        raise PCDError(
            path, f"{key} must be one non-negative integer, got {' '.join(values)!r}", line
        )
    return int(values[0])


def _check_xyz(header: PCDHeader, path) -> tuple[int, int, int]:
    """Indices of the x, y, z fields; raise when one is missing or not scalar."""
    missing = [a for a in ("x", "y", "z") if a not in header.fields]
    if missing:
        raise PCDError(
            path,
            f"no {', '.join(missing)} field{'s' if len(missing) > 1 else ''} in FIELDS "
            f"(the file has: {' '.join(header.fields)}); a point cloud needs x, y and z",
        )
    idx = tuple(header.fields.index(a) for a in ("x", "y", "z"))
    for a, i in zip("xyz", idx, strict=True):
        if header.counts[i] != 1:
            raise PCDError(path, f"field {a!r} has COUNT {header.counts[i]}, expected 1")
    return idx  # type: ignore[return-value]


def _decode_binary(body: bytes, header: PCDHeader, path) -> list[np.ndarray]:
    step = header.point_step
    need = header.points * step
    if len(body) < need:
        raise PCDError(
            path,
            f"truncated binary data: expected {need} bytes of data "
            f"({header.points} points x {step} bytes), got {len(body)}",
        )
    names = [f"f{i}" for i in range(len(header.fields))]
    formats = [
        (dt, (c,)) if c > 1 else dt for dt, c in zip(header.dtypes, header.counts, strict=True)
    ]
    offsets = np.cumsum([0] + [s * c for s, c in zip(header.sizes, header.counts, strict=True)])
    record = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets[:-1].tolist(), "itemsize": step}
    )
    rec = np.frombuffer(body, dtype=record, count=header.points)
    return [np.array(rec[name]) for name in names]  # copies: contiguous and writable


def _decode_compressed(body: bytes, header: PCDHeader, path) -> list[np.ndarray]:
    step = header.point_step
    expected = header.points * step
    if len(body) < 8:
        if header.points == 0 and not body:
            return _empty_columns(header)
        raise PCDError(
            path,
            f"truncated binary_compressed data: expected 8 bytes of sizes, got {len(body)}",
        )
    compressed_size, uncompressed_size = struct.unpack_from("<II", body, 0)
    if uncompressed_size != expected:
        raise PCDError(
            path,
            f"corrupt compressed block: it stores an uncompressed size of {uncompressed_size} "
            f"bytes, but the header needs {expected} ({header.points} points x {step} bytes)",
        )
    if len(body) - 8 < compressed_size:
        raise PCDError(
            path,
            f"truncated binary_compressed data: expected {compressed_size} bytes of "
            f"compressed data, got {len(body) - 8}",
        )
    if expected == 0:
        return _empty_columns(header)
    block = body[8 : 8 + compressed_size]
    try:
        raw = lzf.decompress(block, expected)
    except ValueError as exc:
        raise PCDError(path, f"corrupt compressed block: LZF decompression failed ({exc})") from exc
    if raw is None or len(raw) != expected:
        got = "more" if raw is None else str(len(raw))
        raise PCDError(
            path,
            f"corrupt compressed block: LZF data decompressed to {got} bytes, expected {expected}",
        )
    columns = []
    offset = 0
    for dt, c in zip(header.dtypes, header.counts, strict=True):
        nbytes = header.points * dt.itemsize * c
        col = np.frombuffer(raw, dtype=dt, count=header.points * c, offset=offset)
        columns.append(col.reshape(header.points, c).copy() if c > 1 else col.copy())
        offset += nbytes
    return columns


def _empty_columns(header: PCDHeader) -> list[np.ndarray]:
    return [
        np.empty((0, c) if c > 1 else (0,), dtype=dt)
        for dt, c in zip(header.dtypes, header.counts, strict=True)
    ]


def _decode_ascii(body: bytes, header: PCDHeader, path) -> list[np.ndarray]:
    n = header.points
    nvals = sum(header.counts)
    first_line = header.header_lines + 1
    if n == 0:
        return _empty_columns(header)

    # Tokens per line, vectorized, to find rows with the wrong number of values.
    b = np.frombuffer(body, dtype=np.uint8)
    space = np.isin(b, _WHITESPACE)
    start = ~space
    start[1:] &= space[:-1]
    newline = b == 10
    line_of_byte = np.cumsum(newline) - newline
    per_line = np.bincount(line_of_byte[start], minlength=1)
    rows = np.flatnonzero(per_line)  # 0-based line index (within the data) of each row
    if len(rows) < n:
        raise PCDError(
            path,
            f"truncated ascii data: expected {n} rows (POINTS), got {len(rows)}",
        )
    rows = rows[:n]
    bad = np.flatnonzero(per_line[rows] != nvals)
    if len(bad):
        i = int(bad[0])
        raise PCDError(
            path,
            f"ascii data row {i + 1} has {per_line[rows[i]]} values, expected {nvals} "
            f"(fields {' '.join(header.fields)})",
            first_line + int(rows[i]),
        )

    tokens = body.decode("latin-1").split()[: n * nvals]

    def fail(value_index: int, why: str) -> PCDError:
        row = value_index // nvals
        return PCDError(
            path,
            f"ascii data row {row + 1}: {why}",
            first_line + int(rows[row]),
        )

    kinds = [t for t, name in zip(header.types, header.fields, strict=True) if name != _PADDING]
    if all(k == "F" for k in kinds):
        table = _parse_floats(tokens, 0, 1, fail).reshape(n, nvals)
        columns = []
        pos = 0
        for dt, c, name in zip(header.dtypes, header.counts, header.fields, strict=True):
            block = table[:, pos : pos + c]
            pos += c
            if name == _PADDING:
                columns.append(np.zeros((n, c) if c > 1 else n, dtype=dt))
                continue
            _check_float_range(block, dt, tokens, nvals, pos - c, fail)
            block = block.astype(dt)
            columns.append(block if c > 1 else block[:, 0].copy())
        return columns

    columns = []
    pos = 0
    for t, dt, c, name in zip(
        header.types, header.dtypes, header.counts, header.fields, strict=True
    ):
        if name == _PADDING:
            columns.append(np.zeros((n, c) if c > 1 else n, dtype=dt))
            pos += c
            continue
        parts = []
        for k in range(c):
            col_tokens = tokens[pos + k :: nvals]
            if t == "F":
                vals = _parse_floats(col_tokens, pos + k, nvals, fail)
                _check_float_range(vals[:, None], dt, tokens, nvals, pos + k, fail)
                parts.append(vals.astype(dt))
            else:
                parts.append(_parse_ints(col_tokens, dt, name, pos + k, nvals, fail))
        pos += c
        columns.append(np.stack(parts, axis=1) if c > 1 else parts[0])
    return columns


def _check_float_range(block: np.ndarray, dt: np.dtype, tokens: list[str], nvals: int,
                       first_col: int, fail) -> None:
    """A finite value that would become inf in an F 4 (or F 2) field is an error."""
    if dt == np.float64:
        return
    with np.errstate(over="ignore"):
        big = np.argwhere(np.isfinite(block) & np.isinf(block.astype(dt)))
    if big.size:
        index = int(big[0, 0]) * nvals + first_col + int(big[0, 1])
        raise fail(index, f"{tokens[index][:40]!r} is outside the range of F {dt.itemsize} "
                   f"({dt})")


def _parse_floats(tokens: list[str], first: int, stride: int, fail) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        for j, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise fail(first + j * stride, f"{tok[:40]!r} is not a number") from None
        raise  # pragma: no cover - numpy and float() agree on what is a number


def _parse_ints(tokens: list[str], dt: np.dtype, name: str, first: int, stride: int, fail):
    info = np.iinfo(dt)
    try:
        values = np.array(tokens, dtype=np.uint64 if dt == np.uint64 else np.int64)
    except (ValueError, OverflowError):
        values = None
    if values is not None:
        out_of_range = (values < info.min) | (values > info.max)
        if not out_of_range.any():
            return values.astype(dt)
        j = int(np.flatnonzero(out_of_range)[0])
    else:
        for j, tok in enumerate(tokens):  # noqa: B007 - j is used after the loop
            try:
                v = int(tok)
            except ValueError:
                raise fail(
                    first + j * stride, f"{tok[:40]!r} is not an integer (field {name!r})"
                ) from None
            if not info.min <= v <= info.max:
                break
        else:  # pragma: no cover - numpy and int() agree on what is an integer
            raise fail(first, f"invalid integer values in field {name!r}")
    raise fail(
        first + j * stride,
        f"{tokens[j][:40]!r} is out of range for field {name!r} "
        f"({dt.name}: {info.min}..{info.max})",
    )


# --------------------------------------------------------------------------- writing


def write_pcd(
    path: str | os.PathLike,
    cloud: Cloud,
    encoding: str = "binary",
    xyz_dtype: type | np.dtype = np.float32,
) -> None:
    """Write a :class:`Cloud` as a PCD v0.7 file that PCL reads.

    The fields are x, y, z, then every entry of ``cloud.fields`` in order, with
    the PCL TYPE/SIZE of its dtype (int8..int64 -> ``I 1..8``, uint8..uint64 ->
    ``U 1..8``, float32/float64 -> ``F 4/8``) and COUNT ``k`` for an ``(N, k)``
    array. ASCII values are the shortest text that reads back to the same
    float32/float64 value (NaN as ``nan``). The file is written to a temporary
    file in the same folder and then renamed over ``path``, so a failure
    leaves an existing file untouched.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    cloud : Cloud
        ``points`` of shape ``(N, 3)``; ``fields`` of ``(N,)`` or ``(N, k)`` arrays.
    encoding : {"ascii", "binary", "binary_compressed"}
        DATA encoding.
    xyz_dtype : {numpy.float32, numpy.float64}
        Type x, y, z are stored as (``F 4`` or ``F 8``).

    Raises
    ------
    PCDError
        If the encoding, a field name or a field dtype cannot be written
        (complex, object, bool, float16, strings...), or the file cannot be written.
    """
    payload = _encode(path, cloud, encoding, xyz_dtype)
    _atomic_write(path, payload)


def _encode(path, cloud: Cloud, encoding: str, xyz_dtype) -> bytes:
    if encoding not in ENCODINGS:
        raise PCDError(
            path, f"unknown encoding {encoding!r}, expected one of {', '.join(ENCODINGS)}"
        )
    if not isinstance(cloud, Cloud):
        raise PCDError(path, f"expected a Cloud to write, got {type(cloud).__name__}")
    try:
        xyz_dt = np.dtype(xyz_dtype)
    except TypeError as exc:
        raise PCDError(path, f"xyz_dtype {xyz_dtype!r} is not a numpy dtype") from exc
    if xyz_dt not in (np.float32, np.float64):
        raise PCDError(path, f"xyz_dtype must be float32 or float64, got {xyz_dt}")
    vp = np.asarray(cloud.viewpoint, dtype=np.float64)
    if not np.isfinite(vp).all():
        raise PCDError(path, f"viewpoint must be finite, got {vp.tolist()}")

    n = len(cloud.points)
    pts = np.asarray(cloud.points)
    columns: list[tuple[str, np.ndarray, str, int, int]] = []  # name, (N,)|(N,k), TYPE, SIZE, COUNT
    for axis, name in enumerate("xyz"):
        columns.append(
            (name, pts[:, axis].astype(xyz_dt.newbyteorder("<")), "F", xyz_dt.itemsize, 1)
        )
    for name, value in cloud.fields.items():
        columns.append(_field_column(path, name, value, n))

    header = "\n".join(
        [
            "# .PCD v0.7 - Point Cloud Data file format",
            "VERSION 0.7",
            "FIELDS " + " ".join(c[0] for c in columns),
            "SIZE " + " ".join(str(c[3]) for c in columns),
            "TYPE " + " ".join(c[2] for c in columns),
            "COUNT " + " ".join(str(c[4]) for c in columns),
            f"WIDTH {cloud.width}",
            f"HEIGHT {cloud.height}",
            "VIEWPOINT " + " ".join(_format_number(v) for v in vp.tolist()),
            f"POINTS {n}",
            f"DATA {encoding}",
            "",
        ]
    ).encode("ascii")

    arrays = [c[1] for c in columns]
    if encoding == "ascii":
        return header + _ascii_rows(arrays, n)
    if encoding == "binary":
        record = np.dtype(
            [
                (f"f{i}", a.dtype, a.shape[1:]) if a.ndim > 1 else (f"f{i}", a.dtype)
                for i, a in enumerate(arrays)
            ]
        )
        rec = np.empty(n, dtype=record)
        for i, a in enumerate(arrays):
            rec[f"f{i}"] = a
        return header + rec.tobytes()
    raw = b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)
    if raw:
        # Room for incompressible data (LZF grows it by at most 1 byte per 32).
        block = lzf.compress(raw, len(raw) + len(raw) // 16 + 64)
        if block is None:  # pragma: no cover - the bound above always suffices
            raise PCDError(path, "LZF compression failed")
    else:
        block = b""
    return header + struct.pack("<II", len(block), len(raw)) + block


def _field_column(
    path, name: object, value: object, n: int
) -> tuple[str, np.ndarray, str, int, int]:
    if not isinstance(name, str) or not name or not name.isascii() or not name.isprintable():
        raise PCDError(path, f"field name {name!r} must be non-empty printable ASCII text")
    if any(ch.isspace() for ch in name):
        raise PCDError(path, f"field name {name!r} must not contain whitespace")
    if name in ("x", "y", "z", _PADDING):
        raise PCDError(
            path, f"field name {name!r} is reserved (x, y, z are the points; _ is padding)"
        )
    arr = np.asarray(value)
    kind = arr.dtype.kind
    pcl_type = {"i": "I", "u": "U", "f": "F"}.get(kind)
    if pcl_type is None or (pcl_type, arr.dtype.itemsize) not in _PCL_TYPES:
        raise PCDError(
            path,
            f"field {name!r}: dtype {arr.dtype} has no PCD type (supported: int8..int64, "
            "uint8..uint64, float32, float64)",
        )
    if arr.ndim not in (1, 2) or len(arr) != n or (arr.ndim == 2 and arr.shape[1] == 0):
        raise PCDError(path, f"field {name!r}: expected shape ({n},) or ({n}, k), got {arr.shape}")
    count = arr.shape[1] if arr.ndim == 2 else 1
    arr = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
    return name, arr, pcl_type, arr.dtype.itemsize, count


def _format_number(v: float) -> str:
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def _ascii_rows(arrays: list[np.ndarray], n: int) -> bytes:
    if n == 0:
        return b""
    cols: list[list[str]] = []
    for a in arrays:
        # numpy's float->str cast is the shortest text that round-trips the
        # float32/float64 value (Dragon4), and "nan" for NaN.
        text = a.astype(str)
        if text.ndim == 1:
            cols.append(text.tolist())
        else:
            cols.extend(text[:, k].tolist() for k in range(text.shape[1]))
    lines = [" ".join(row) for row in zip(*cols, strict=True)]
    return ("\n".join(lines) + "\n").encode("ascii")


def _atomic_write(path: str | os.PathLike, payload: bytes) -> None:
    try:
        atomic_write_bytes(path, payload)
    except OSError as exc:
        folder = os.path.dirname(os.path.abspath(os.fspath(path)))
        raise PCDError(path, f"cannot write in {folder}: {exc.strerror or exc}") from exc
