"""PCD I/O: PCL's own files and PCL's own decoding as the reference.

PCL parity goes through Debian's ``pcl_convert_pcd_ascii_binary``: PCL loads a
file and writes an ASCII copy (precision 17, which is exact for float32 and
float64), and a small parser written here, independent of
``workbench.io.pcd``, reads that copy with ``np.loadtxt``.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import lzf
import numpy as np
import pytest
from conftest import SHARED_PCL_CLOUDS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from workbench.errors import PCDError
from workbench.io import pcd
from workbench.io.pcd import ENCODINGS, PCDHeader, read_pcd, read_pcd_header, write_pcd
from workbench.types import Cloud

SHARED_PCDS = SHARED_PCL_CLOUDS
PCL_DTYPES = [
    np.int8, np.int16, np.int32, np.int64,
    np.uint8, np.uint16, np.uint32, np.uint64,
    np.float32, np.float64,
]  # fmt: skip
MODES = {"ascii": "0", "binary": "1", "binary_compressed": "2"}


# --------------------------------------------------------------------------- helpers


def parse_ascii_pcd(path: Path) -> tuple[dict[str, list[str]], dict[str, np.ndarray]]:
    """Independent reader of an ASCII PCD file (as PCL writes it): header dict, field arrays."""
    lines = Path(path).read_text().splitlines()
    meta: dict[str, list[str]] = {}
    skip = len(lines)
    for i, line in enumerate(lines):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        meta[parts[0]] = parts[1:]
        if parts[0] == "DATA":
            skip = i + 1
            break
    assert meta["DATA"] == ["ascii"]
    names = meta["FIELDS"]
    sizes = [int(s) for s in meta["SIZE"]]
    types = meta["TYPE"]
    counts = [int(c) for c in meta.get("COUNT", ["1"] * len(names))]
    n = int(meta["POINTS"][0])
    nvals = sum(counts)
    if n:
        table = np.loadtxt(path, dtype=str, skiprows=skip, ndmin=2, comments=None)
        assert table.shape == (n, nvals)
    else:
        table = np.empty((0, nvals), dtype=str)
    out: dict[str, np.ndarray] = {}
    col = 0
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        dt = np.dtype({"I": "i", "U": "u", "F": "f"}[kind] + str(size))
        block = table[:, col : col + count]
        col += count
        if kind == "F":
            values = block.astype(np.float64).astype(dt)
        else:
            values = np.array([[int(v) for v in row] for row in block], dtype=dt).reshape(n, count)
        if name != "_":
            out[name] = values[:, 0] if count == 1 else values
    return meta, out


def pcl_ascii_copy(pcl_tool, src: Path, tmp_path: Path):
    """Have PCL load ``src`` and write it as ASCII; parse that copy independently."""
    dst = tmp_path / f"pcl_ascii_{src.stem}.pcd"
    pcl_tool("pcl_convert_pcd_ascii_binary", src, dst, "0", "17")
    return parse_ascii_pcd(dst)


def assert_exact(ours: np.ndarray, ref: np.ndarray, what: str) -> None:
    """Same dtype, shape and values (NaN equal to NaN; -0.0 kept apart from 0.0)."""
    if ours.dtype != ref.dtype and ours.dtype.itemsize == ref.dtype.itemsize:
        # PCL writes an F 4 field named "rgb" as U 4 in ASCII: compare the bits.
        ours = ours.view(ref.dtype)
    assert ours.dtype == ref.dtype, f"{what}: dtype {ours.dtype} != {ref.dtype}"
    assert ours.shape == ref.shape, f"{what}: shape {ours.shape} != {ref.shape}"
    if ours.dtype.kind == "f":
        assert np.array_equal(ours, ref, equal_nan=True), f"{what}: values differ"
        finite = ~np.isnan(ref)
        assert np.array_equal(np.signbit(ours[finite]), np.signbit(ref[finite])), f"{what}: sign"
    else:
        assert np.array_equal(ours, ref), f"{what}: values differ"


def assert_matches_reference(cloud: Cloud, ref: dict[str, np.ndarray]) -> None:
    assert list(ref) == ["x", "y", "z", *cloud.fields]
    for axis, name in enumerate("xyz"):
        assert_exact(cloud.points[:, axis], ref[name].astype(cloud.points.dtype), name)
    for name, values in cloud.fields.items():
        assert_exact(values, ref[name], name)


def assert_same_cloud(a: Cloud, b: Cloud) -> None:
    assert_exact(a.points, b.points, "points")
    assert list(a.fields) == list(b.fields)
    for name in a.fields:
        assert_exact(a.fields[name], b.fields[name], name)
    assert (a.width, a.height) == (b.width, b.height)
    assert np.array_equal(a.viewpoint, b.viewpoint)


def write_text(path: Path, text: str) -> Path:
    path.write_bytes(text.encode())
    return path


def header_text(
    fields="x y z",
    size="4 4 4",
    type_="F F F",
    count="1 1 1",
    width="2",
    height="1",
    points="2",
    data="ascii",
    viewpoint="0 0 0 1 0 0 0",
) -> str:
    """A v0.7 header; pass None to leave a line out."""
    rows = ["# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7"]
    for key, value in [
        ("FIELDS", fields), ("SIZE", size), ("TYPE", type_), ("COUNT", count),
        ("WIDTH", width), ("HEIGHT", height), ("VIEWPOINT", viewpoint),
        ("POINTS", points), ("DATA", data),
    ]:  # fmt: skip
        if value is not None:
            rows.append(f"{key} {value}".rstrip())
    return "\n".join(rows) + "\n"


def mixed_cloud(n: int = 12, height: int = 1, int64_limit: int | None = None) -> Cloud:
    """A cloud with one field of every PCL type, a COUNT 3 field, NaNs and extremes."""
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)).astype(np.float32)
    if n > 2:
        pts[1] = np.nan
        pts[2, 0] = -0.0
    fields = {}
    for dt in map(np.dtype, PCL_DTYPES):
        if dt.kind == "f":
            v = rng.normal(size=n).astype(dt) * dt.type(1e3)
            if n > 3:
                v[3] = np.nan
                v[0] = np.finfo(dt).max
                v[1] = np.finfo(dt).smallest_subnormal
        else:
            info = np.iinfo(dt)
            lo, hi = int(info.min), int(info.max)
            if int64_limit is not None and dt.itemsize == 8:
                lo, hi = max(lo, -int64_limit), min(hi, int64_limit)
            v = rng.integers(lo, hi, size=n, dtype=dt, endpoint=True)
            if n > 1:
                v[0], v[1] = lo, hi
        fields[f"f_{dt.name}"] = v
    fields["normal"] = rng.normal(size=(n, 3)).astype(np.float32)
    fields["hist"] = rng.integers(0, 60000, size=(n, 5), dtype=np.uint16)
    return Cloud(
        points=pts,
        fields=fields,
        width=n // height,
        height=height,
        viewpoint=[1.5, -2.25, 0.125, 0.0, 1.0, 0.0, 0.0],
    )


@st.composite
def clouds(draw, max_points: int = 24, int64_limit: int | None = None, viewpoints: bool = True):
    """Random clouds: N in {0, 1, ...}, organized shapes, every PCL dtype, COUNT > 1, NaNs."""
    n = draw(st.sampled_from([0, 1]) | st.integers(2, max_points))
    height = 1
    divisors = [d for d in range(2, n + 1) if n % d == 0]
    if divisors and draw(st.booleans()):
        height = draw(st.sampled_from(divisors))
    xyz = np.dtype(draw(st.sampled_from([np.float32, np.float64])))
    pts = draw(hnp.arrays(xyz, (n, 3), elements=hnp.from_dtype(xyz)))
    fields = {}
    for i in range(draw(st.integers(0, 4))):
        dt = np.dtype(draw(st.sampled_from(PCL_DTYPES)))
        count = draw(st.sampled_from([1, 1, 2, 3]))
        if dt.kind in "iu" and dt.itemsize == 8 and int64_limit is not None:
            info = np.iinfo(dt)
            elements = st.integers(
                max(int(info.min), -int64_limit), min(int(info.max), int64_limit)
            )
        else:
            elements = hnp.from_dtype(dt)
        shape = (n,) if count == 1 else (n, count)
        fields[f"f{i}_{dt.name}"] = draw(hnp.arrays(dt, shape, elements=elements))
    viewpoint = [0, 0, 0, 1, 0, 0, 0]
    if viewpoints:
        finite = st.floats(allow_nan=False, allow_infinity=False)
        viewpoint = draw(hnp.arrays(np.float64, 7, elements=finite))
    cloud = Cloud(points=pts, fields=fields, width=n // height, height=height, viewpoint=viewpoint)
    return cloud, xyz


# --------------------------------------------------------------------------- PCL's files


@pytest.mark.pcl
@pytest.mark.parametrize("name", SHARED_PCDS)
def test_shared_file_matches_pcl_decoding(name, shared_file, pcl_tool, tmp_path):
    path = shared_file(f"pcl/{name}")
    header = read_pcd_header(path)
    cloud = read_pcd(path)
    assert len(cloud) == header.points == header.width * header.height
    assert (cloud.width, cloud.height) == (header.width, header.height)
    meta, ref = pcl_ascii_copy(pcl_tool, path, tmp_path)
    assert int(meta["POINTS"][0]) == len(cloud)
    assert (int(meta["WIDTH"][0]), int(meta["HEIGHT"][0])) == (cloud.width, cloud.height)
    assert np.array_equal(np.array(meta["VIEWPOINT"], dtype=np.float64), cloud.viewpoint)
    assert_matches_reference(cloud, ref)


@pytest.mark.pcl
@pytest.mark.parametrize("encoding", ["binary", "binary_compressed"])
@pytest.mark.parametrize(
    "name", ["bun0.pcd", "colored_cloud.pcd", "table_scene_mug_stereo_textured.pcd"]
)
def test_reads_what_pcl_writes(name, encoding, shared_file, pcl_tool, tmp_path):
    """PCL's binary writers pad the file to a page with zeros; that must not matter."""
    src = shared_file(f"pcl/{name}")
    dst = tmp_path / f"pcl_{encoding}.pcd"
    pcl_tool("pcl_convert_pcd_ascii_binary", src, dst, MODES[encoding])
    assert read_pcd_header(dst).data == encoding
    assert_same_cloud(read_pcd(dst), read_pcd(src))


def test_bun0_published_figure(shared_file):
    cloud = read_pcd(shared_file("pcl/bun0.pcd"))
    assert len(cloud) == 397
    assert cloud.points.dtype == np.float32
    assert list(cloud.fields) == ["normal_x", "normal_y", "normal_z", "curvature"]
    assert all(v.dtype == np.float32 and v.shape == (397,) for v in cloud.fields.values())
    np.testing.assert_array_equal(
        cloud.points[0], np.array([0.0054215998, 0.11349, 0.040748999], np.float32)
    )


def test_organized_mug_keeps_shape_and_nans(shared_file):
    path = shared_file("pcl/table_scene_mug_stereo_textured.pcd")
    header = read_pcd_header(path)
    assert header.data == "binary_compressed"
    assert (header.fields, header.sizes, header.types) == (
        ("x", "y", "z", "rgba"), (4, 4, 4, 4), ("F", "F", "F", "U")
    )  # fmt: skip
    cloud = read_pcd(path)
    assert (cloud.width, cloud.height, len(cloud)) == (640, 480, 307200)
    assert cloud.is_organized
    assert cloud.fields["rgba"].dtype == np.uint32
    assert np.isnan(cloud.points).any()
    np.testing.assert_array_equal(cloud.viewpoint, [0, 0, 0, 0, 1, 0, 0])


def test_colored_cloud(shared_file):
    cloud = read_pcd(shared_file("pcl/colored_cloud.pcd"))
    assert (cloud.width, cloud.height) == (1, 1000)
    assert list(cloud.fields) == ["rgb", "normal_x", "normal_y", "normal_z", "curvature"]
    assert cloud.fields["rgb"].dtype == np.uint32


def test_version_5_header_without_viewpoint(shared_file):
    path = shared_file("pcl/bunny.pcd")
    header = read_pcd_header(path)
    assert header.version == ".5"
    assert header.viewpoint == (0, 0, 0, 1, 0, 0, 0)
    cloud = read_pcd(path)
    assert len(cloud) == 397 and cloud.fields == {}
    np.testing.assert_array_equal(cloud.viewpoint, [0, 0, 0, 1, 0, 0, 0])


# --------------------------------------------------------------------------- our files, read by PCL


@pytest.mark.pcl
@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("n,height", [(0, 1), (1, 1), (12, 1), (12, 3)])
def test_pcl_reads_our_files(encoding, n, height, pcl_tool, tmp_path):
    # PCL 1.13 parses 8-byte integers in ASCII through a double: keep them within 2**53 there.
    limit = 2**53 if encoding == "ascii" else None
    cloud = mixed_cloud(n, height, int64_limit=limit)
    path = tmp_path / f"ours_{encoding}.pcd"
    write_pcd(path, cloud, encoding=encoding)
    meta, ref = pcl_ascii_copy(pcl_tool, path, tmp_path)
    assert int(meta["POINTS"][0]) == n
    assert (int(meta["WIDTH"][0]), int(meta["HEIGHT"][0])) == (cloud.width, cloud.height)
    assert meta["VIEWPOINT"] == ["1.5", "-2.25", "0.125", "0", "1", "0", "0"]
    assert_matches_reference(cloud, ref)


@pytest.mark.pcl
@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    data=clouds(max_points=16, int64_limit=2**53, viewpoints=False),
    encoding=st.sampled_from(ENCODINGS),
)
def test_pcl_reads_our_random_files(data, encoding, pcl_tool, tmp_path):
    cloud, xyz = data
    path = tmp_path / "random.pcd"
    write_pcd(path, cloud, encoding=encoding, xyz_dtype=xyz)
    meta, ref = pcl_ascii_copy(pcl_tool, path, tmp_path)
    assert int(meta["POINTS"][0]) == len(cloud)
    assert_matches_reference(cloud, ref)


@pytest.mark.pcl
def test_pcl_reads_full_range_64bit_integers_in_binary(pcl_tool, tmp_path):
    cloud = mixed_cloud(8)
    for encoding in ("binary", "binary_compressed"):
        path = tmp_path / f"{encoding}.pcd"
        write_pcd(path, cloud, encoding=encoding)
        _, ref = pcl_ascii_copy(pcl_tool, path, tmp_path)
        assert ref["f_uint64"][1] == np.iinfo(np.uint64).max
        assert ref["f_int64"][0] == np.iinfo(np.int64).min
        assert_matches_reference(cloud, ref)


@pytest.mark.pcl
@pytest.mark.parametrize("encoding", ENCODINGS)
def test_empty_cloud_like_pcl(encoding, pcl_tool, tmp_path):
    """0 points: we write header-only ascii/binary and 8 zero bytes of sizes when compressed."""
    empty = Cloud(np.empty((0, 3), np.float32), {"intensity": np.empty(0, np.float32)})
    ours = tmp_path / "ours.pcd"
    write_pcd(ours, empty, encoding=encoding)
    back = read_pcd(ours)
    assert len(back) == 0 and back.fields["intensity"].shape == (0,)
    assert (back.width, back.height) == (0, 1)
    meta, ref = pcl_ascii_copy(pcl_tool, ours, tmp_path)
    assert meta["POINTS"] == ["0"]
    assert_matches_reference(empty, ref)
    # and what PCL itself writes for an empty cloud reads as empty
    theirs = tmp_path / "theirs.pcd"
    pcl_tool("pcl_convert_pcd_ascii_binary", ours, theirs, MODES[encoding])
    assert len(read_pcd(theirs)) == 0


# --------------------------------------------------------------------------- round trips


@settings(max_examples=300, deadline=None)
@given(data=clouds(), encoding=st.sampled_from(ENCODINGS))
def test_round_trip_is_exact(data, encoding, tmp_path_factory):
    cloud, xyz = data
    path = tmp_path_factory.mktemp("rt") / "cloud.pcd"
    write_pcd(path, cloud, encoding=encoding, xyz_dtype=xyz)
    back = read_pcd(path)
    assert_same_cloud(back, cloud)
    assert read_pcd_header(path).data == encoding


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_round_trip_mixed_cloud(encoding, tmp_path):
    cloud = mixed_cloud(30, height=5)
    path = tmp_path / "c.pcd"
    write_pcd(path, cloud, encoding=encoding)
    back = read_pcd(path)
    assert_same_cloud(back, cloud)
    assert back.fields["normal"].shape == (30, 3)
    header = read_pcd_header(path)
    i = header.fields.index("hist")
    assert (header.types[i], header.sizes[i], header.counts[i]) == ("U", 2, 5)
    assert header.point_step == 12 + 1 + 2 + 4 + 8 + 1 + 2 + 4 + 8 + 4 + 8 + 12 + 10


def test_ascii_floats_are_shortest_text(tmp_path):
    cloud = Cloud(
        np.array([[0.1, np.nan, -0.0]], np.float32),
        {"d": np.array([0.1]), "i": np.array([-7], np.int16)},
    )
    path = tmp_path / "a.pcd"
    write_pcd(path, cloud, encoding="ascii")
    assert path.read_text().splitlines()[-1] == "0.1 nan -0.0 0.1 -7"
    write_pcd(path, cloud, encoding="ascii", xyz_dtype=np.float64)
    # float32(0.1) as float64 needs all its digits
    assert path.read_text().splitlines()[-1].startswith("0.10000000149011612 nan -0.0 ")
    header = read_pcd_header(path)
    assert header.sizes[:3] == (8, 8, 8)
    assert read_pcd(path).points.dtype == np.float64


def test_header_fields(tmp_path):
    cloud = mixed_cloud(6, height=2)
    path = tmp_path / "h.pcd"
    write_pcd(path, cloud, encoding="binary")
    header = read_pcd_header(path)
    assert isinstance(header, PCDHeader)
    assert header.version == "0.7"
    assert header.fields[:4] == ("x", "y", "z", "f_int8")
    assert (header.width, header.height, header.points) == (3, 2, 6)
    assert header.viewpoint == (1.5, -2.25, 0.125, 0.0, 1.0, 0.0, 0.0)
    raw = path.read_bytes()
    assert raw[: header.header_length].endswith(b"DATA binary\n")
    assert len(raw) - header.header_length == 6 * header.point_step


def test_header_comments_blank_lines_crlf_and_columns(tmp_path):
    text = (
        "# a comment\r\n\r\nVERSION .7\r\nCOLUMNS x y z\r\n# another\r\nSIZE 4 4 4\r\n"
        "TYPE F F F\r\nWIDTH 2\r\nPOINTS 2\r\nDATA ascii\r\n1 2 3\r\n\r\n4 5 6\r\n"
    )
    path = write_text(tmp_path / "c.pcd", text)
    header = read_pcd_header(path)
    assert header.counts == (1, 1, 1) and header.height == 1 and header.header_lines == 10
    np.testing.assert_array_equal(read_pcd(path).points, [[1, 2, 3], [4, 5, 6]])


def test_version_5_without_width_and_height(tmp_path):
    text = "VERSION .5\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n1 2 3\n"
    cloud = read_pcd(write_text(tmp_path / "v5.pcd", text))
    assert (cloud.width, cloud.height, len(cloud)) == (1, 1, 1)


def test_padding_fields_are_dropped_in_every_encoding(tmp_path):
    n = 4
    xyz = np.arange(12, dtype=np.float32).reshape(n, 3)
    rgb = np.array([1, 2, 3, 4], np.uint32)
    pad = np.full((n, 3), 0xAB, np.uint8)
    head = header_text(
        fields="x y z _ rgb", size="4 4 4 1 4", type_="F F F U U", count="1 1 1 3 1",
        width=str(n), points=str(n), data="{}",
    )  # fmt: skip
    rec = np.empty(n, dtype=[("p", "<f4", 3), ("_", "u1", 3), ("rgb", "<u4")])
    rec["p"], rec["_"], rec["rgb"] = xyz, pad, rgb
    raw = b"".join(a.tobytes() for a in (xyz[:, 0], xyz[:, 1], xyz[:, 2], pad, rgb))
    block = lzf.compress(raw, len(raw) + 64)
    bodies = {
        "ascii": "".join(
            f"{p[0]} {p[1]} {p[2]} 0 0 0 {c}\n" for p, c in zip(xyz, rgb, strict=True)
        ).encode(),
        "binary": rec.tobytes(),
        "binary_compressed": struct.pack("<II", len(block), len(raw)) + block,
    }
    for encoding, body in bodies.items():
        path = tmp_path / f"pad_{encoding}.pcd"
        path.write_bytes(head.format(encoding).encode() + body)
        cloud = read_pcd(path)
        assert list(cloud.fields) == ["rgb"], encoding
        np.testing.assert_array_equal(cloud.points, xyz)
        np.testing.assert_array_equal(cloud.fields["rgb"], rgb)


def test_mixed_xyz_types_become_float64(tmp_path):
    text = header_text(size="4 8 4", type_="F F F", points="1", width="1") + "1 2 3\n"
    cloud = read_pcd(write_text(tmp_path / "m.pcd", text))
    assert cloud.points.dtype == np.float64


# --------------------------------------------------------------------------- bad files


def raises_pcd(path, match: str, line: int | None = None, reader=read_pcd) -> PCDError:
    with pytest.raises(PCDError) as info:
        reader(path)
    err = info.value
    assert match in err.problem, err.problem
    if line is not None:
        assert err.line == line, (err.line, err.problem)
        assert f":{line}:" in str(err)
    assert err.path == str(path)
    return err


@pytest.mark.parametrize(
    "text,match,line",
    [
        (header_text(size="4 4"), "SIZE has 2 values but FIELDS names 3 fields", 4),
        (header_text(type_="F F F F"), "TYPE has 4 values but FIELDS names 3", 5),
        (header_text(count="1 1"), "COUNT has 2 values", 6),
        (header_text(size="4 4 2"), "TYPE F with SIZE 2 is not a PCL type", 5),
        (header_text(type_="F F I", size="4 4 3"), "TYPE I with SIZE 3 is not a PCL type", 5),
        (header_text(type_="F F U", size="4 4 16"), "TYPE U with SIZE 16", 5),
        (header_text(type_="F F X"), "TYPE X is not one of I, U, F", 5),
        (header_text(size="4 4 four"), "SIZE value 'four' is not a positive integer", 4),
        (header_text(count="1 1 0"), "COUNT value '0' is not a positive integer", 6),
        (header_text(points="3"), "WIDTH*HEIGHT = 2*1 = 2 does not match POINTS 3", 10),
        (header_text(width="2", height="2"), "does not match POINTS 2", 10),
        (header_text(width="-2"), "WIDTH must be one non-negative integer", 7),
        (header_text(width=None), "HEIGHT given (1) but no WIDTH", 7),
        (header_text(viewpoint="0 0 0 1 0 0"), "VIEWPOINT has 6 values, expected 7", 9),
        (header_text(viewpoint="0 0 0 1 0 0 a"), "VIEWPOINT values are not numbers", 9),
        (header_text(data="binary_zip"), "DATA 'binary_zip' is not one of", 11),
        (header_text(fields=None), "header has no FIELDS line before DATA", 10),
        (header_text(points=None), "header has no POINTS line before DATA", 10),
        (header_text(fields="x y x"), "field 'x' appears twice in FIELDS", 3),
        (header_text().replace("WIDTH 2\n", "WIDTH 2\nRANGE 5\n"), "unknown header key 'RANGE'", 8),
        (
            header_text().replace("HEIGHT 1\n", "HEIGHT 1\nWIDTH 2\n"),
            "duplicate header key WIDTH",
            9,
        ),
        (header_text().replace("DATA ascii\n", ""), "header ends without a DATA line", 10),
        ("FIELDS\nDATA ascii\n", "FIELDS names no fields", 1),
        ("hello world\nthis is text\n", "not a PCD file: header starts with 'hello'", 1),
        ("# only a comment\n\n", "not a PCD file: no header lines", None),
        ("", "empty file", None),
    ],
)
def test_bad_header(text, match, line, tmp_path):
    rows = "1 2 3\n4 5 6\n" if "DATA" in text else ""
    path = write_text(tmp_path / "bad.pcd", text + rows)
    raises_pcd(path, match, line, reader=read_pcd_header)
    raises_pcd(path, match, line)


def test_binary_junk_is_not_a_pcd(tmp_path):
    path = tmp_path / "junk.pcd"
    path.write_bytes(bytes(range(256)) * 8)
    raises_pcd(path, "not a PCD file", 1)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(300))
    raises_pcd(path, "not a PCD file", 1)


def test_non_ascii_header_line(tmp_path):
    path = tmp_path / "u.pcd"
    text = header_text().replace("FIELDS x y z", "FIELDS x y z caf\xe9") + "1 2 3\n4 5 6\n"
    path.write_bytes(text.encode("latin-1"))
    raises_pcd(path, "header line is not ASCII text", 3)
    # a comment may hold any bytes, as in PCL
    path.write_bytes(("# caf\xe9\n" + header_text() + "1 2 3\n4 5 6\n").encode("latin-1"))
    assert len(read_pcd(path)) == 2


def test_missing_xyz_names_the_field(tmp_path):
    text = header_text(fields="x y intensity") + "1 2 3\n4 5 6\n"
    path = write_text(tmp_path / "noz.pcd", text)
    assert read_pcd_header(path).fields == ("x", "y", "intensity")
    err = raises_pcd(path, "no z field in FIELDS")
    assert "x, y and z" in err.problem
    text = header_text(fields="normal_x normal_y normal_z") + "1 2 3\n4 5 6\n"
    raises_pcd(write_text(tmp_path / "n.pcd", text), "no x, y, z fields")


def test_xyz_with_count_is_rejected(tmp_path):
    text = header_text(count="1 1 2") + "1 2 3 3\n4 5 6 6\n"
    raises_pcd(write_text(tmp_path / "c.pcd", text), "field 'z' has COUNT 2, expected 1")


def test_missing_file_and_directory(tmp_path):
    raises_pcd(tmp_path / "nope.pcd", "no such file")
    raises_pcd(tmp_path, "is a directory")


def test_truncated_binary(tmp_path):
    path = tmp_path / "t.pcd"
    write_pcd(path, mixed_cloud(5), encoding="binary")
    header = read_pcd_header(path)
    path.write_bytes(path.read_bytes()[:-7])
    need = 5 * header.point_step
    raises_pcd(path, f"truncated binary data: expected {need} bytes of data", None)
    raises_pcd(path, f"got {need - 7}")


def test_binary_trailing_bytes_are_ignored_like_pcl(tmp_path):
    path = tmp_path / "t.pcd"
    cloud = mixed_cloud(5)
    write_pcd(path, cloud, encoding="binary")
    path.write_bytes(path.read_bytes() + bytes(4000))
    assert_same_cloud(read_pcd(path), cloud)


@pytest.mark.parametrize(
    "rows,match,line",
    [
        ("1 2 3\n4 5\n", "ascii data row 2 has 2 values, expected 3", 13),
        ("1 2 3 9\n4 5 6\n", "ascii data row 1 has 4 values, expected 3", 12),
        ("1 2 3\n\n4 5 abc\n", "ascii data row 2: 'abc' is not a number", 14),
        ("1 2 3\n", "truncated ascii data: expected 2 rows (POINTS), got 1", None),
        ("", "truncated ascii data: expected 2 rows (POINTS), got 0", None),
    ],
)
def test_bad_ascii_rows(rows, match, line, tmp_path):
    path = write_text(tmp_path / "a.pcd", header_text() + rows)
    raises_pcd(path, match, line)


@pytest.mark.parametrize(
    "value,match",
    [
        ("2.5", "'2.5' is not an integer (field 'ring')"),
        ("nan", "'nan' is not an integer"),
        ("300", "'300' is out of range for field 'ring' (uint8: 0..255)"),
        ("-1", "'-1' is out of range"),
    ],
)
def test_bad_ascii_integer(value, match, tmp_path):
    head = header_text(fields="x y z ring", size="4 4 4 1", type_="F F F U", count="1 1 1 1")
    path = write_text(tmp_path / "i.pcd", head + "1 2 3 7\n4 5 6 " + value + "\n")
    raises_pcd(path, match, 13)


def test_ascii_extra_lines_after_points_are_ignored_like_pcl(tmp_path):
    path = write_text(tmp_path / "a.pcd", header_text() + "1 2 3\n4 5 6\n7 8 9\n")
    np.testing.assert_array_equal(read_pcd(path).points, [[1, 2, 3], [4, 5, 6]])


def _compressed_parts(tmp_path) -> tuple[bytes, int, int, bytes, Path]:
    path = tmp_path / "c.pcd"
    write_pcd(path, mixed_cloud(20), encoding="binary_compressed")
    header = read_pcd_header(path)
    raw = path.read_bytes()
    head, body = raw[: header.header_length], raw[header.header_length :]
    csize, usize = struct.unpack_from("<II", body)
    assert usize == 20 * header.point_step and len(body) == 8 + csize
    return head, csize, usize, body[8:], path


def test_compressed_uncompressed_size_mismatch(tmp_path):
    head, csize, usize, block, path = _compressed_parts(tmp_path)
    path.write_bytes(head + struct.pack("<II", csize, usize + 4) + block)
    raises_pcd(path, f"corrupt compressed block: it stores an uncompressed size of {usize + 4}")


def test_compressed_block_truncated(tmp_path):
    head, csize, usize, block, path = _compressed_parts(tmp_path)
    path.write_bytes(head + struct.pack("<II", csize, usize) + block[:-10])
    raises_pcd(path, f"expected {csize} bytes of compressed data, got {csize - 10}")
    path.write_bytes(head + b"\x01\x00")
    raises_pcd(path, "expected 8 bytes of sizes, got 2")


def test_compressed_lzf_garbage(tmp_path):
    head, csize, usize, block, path = _compressed_parts(tmp_path)
    bad = bytes([0xFF]) * csize  # back-references before the start of the output
    path.write_bytes(head + struct.pack("<II", csize, usize) + bad)
    raises_pcd(path, "corrupt compressed block: LZF decompression failed")


def test_compressed_block_too_short_when_decompressed(tmp_path):
    head, _, usize, _, path = _compressed_parts(tmp_path)
    small = lzf.compress(bytes(usize // 2), usize)
    path.write_bytes(head + struct.pack("<II", len(small), usize) + small)
    raises_pcd(path, f"LZF data decompressed to {usize // 2} bytes, expected {usize}")


def test_errors_are_never_bare(tmp_path):
    """Every truncation of a valid file of every encoding raises PCDError or reads."""
    cloud = mixed_cloud(4)
    for encoding in ENCODINGS:
        path = tmp_path / f"full_{encoding}.pcd"
        write_pcd(path, cloud, encoding=encoding)
        raw = path.read_bytes()
        cut = tmp_path / "cut.pcd"
        for n in range(0, len(raw), 7):
            cut.write_bytes(raw[:n])
            try:
                read_pcd(cut)
            except PCDError:
                pass


# --------------------------------------------------------------------------- bad writes


def _listing(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


@pytest.mark.parametrize(
    "fields,match",
    [
        ({"c": np.zeros(3, np.complex64)}, "dtype complex64 has no PCD type"),
        ({"o": np.array([1, "a", None], dtype=object)}, "dtype object has no PCD type"),
        ({"b": np.zeros(3, bool)}, "dtype bool has no PCD type"),
        ({"h": np.zeros(3, np.float16)}, "dtype float16 has no PCD type"),
        ({"s": np.array(["a", "b", "c"])}, "has no PCD type"),
        ({"two words": np.zeros(3, np.float32)}, "must not contain whitespace"),
        ({"_": np.zeros(3, np.float32)}, "is reserved"),
        ({"x": np.zeros(3, np.float32)}, "is reserved"),
        ({"t": np.zeros((3, 2, 2), np.float32)}, "expected shape (3,) or (3, k)"),
        ({"e": np.zeros((3, 0), np.float32)}, "expected shape (3,) or (3, k)"),
    ],
)
def test_failed_write_leaves_existing_file_untouched(fields, match, tmp_path):
    path = tmp_path / "keep.pcd"
    write_pcd(path, mixed_cloud(3), encoding="ascii")
    before, listing = path.read_bytes(), _listing(tmp_path)
    bad = Cloud(np.zeros((3, 3), np.float32), fields)
    for encoding in ENCODINGS:
        with pytest.raises(PCDError) as info:
            write_pcd(path, bad, encoding=encoding)
        assert match in info.value.problem
        assert path.read_bytes() == before
        assert _listing(tmp_path) == listing


def test_bad_write_arguments(tmp_path):
    path = tmp_path / "a.pcd"
    cloud = mixed_cloud(3)
    with pytest.raises(PCDError, match="unknown encoding 'zip'"):
        write_pcd(path, cloud, encoding="zip")
    with pytest.raises(PCDError, match="xyz_dtype must be float32 or float64"):
        write_pcd(path, cloud, xyz_dtype=np.int32)
    with pytest.raises(PCDError, match="viewpoint must be finite"):
        write_pcd(path, Cloud(np.zeros((1, 3)), viewpoint=[np.nan, 0, 0, 1, 0, 0, 0]))
    with pytest.raises(PCDError, match="expected a Cloud"):
        write_pcd(path, np.zeros((3, 3)))  # type: ignore[arg-type]
    with pytest.raises(PCDError, match="cannot write"):
        write_pcd(tmp_path / "no_such_dir" / "a.pcd", cloud)
    assert _listing(tmp_path) == []


def test_failure_while_replacing_cleans_up(tmp_path, monkeypatch):
    path = tmp_path / "keep.pcd"
    write_pcd(path, mixed_cloud(3))
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pcd.os, "replace", broken_replace)
    with pytest.raises(PCDError, match="No space left on device"):
        write_pcd(path, mixed_cloud(9), encoding="binary_compressed")
    assert path.read_bytes() == before
    assert _listing(tmp_path) == ["keep.pcd"]


def test_write_replaces_and_keeps_permissions(tmp_path):
    path = tmp_path / "p.pcd"
    write_pcd(path, mixed_cloud(3))
    os.chmod(path, 0o640)
    write_pcd(path, mixed_cloud(5), encoding="ascii")
    assert len(read_pcd(path)) == 5
    assert (os.stat(path).st_mode & 0o777) == 0o640
    assert _listing(tmp_path) == ["p.pcd"]


def test_write_accepts_str_paths_and_big_endian(tmp_path):
    cloud = Cloud(np.ones((2, 3), np.float32), {"v": np.array([1, 2], dtype=">i4")})
    path = str(tmp_path / "s.pcd")
    write_pcd(path, cloud, encoding="binary")
    back = read_pcd(path)
    assert back.fields["v"].dtype == np.dtype("<i4")
    np.testing.assert_array_equal(back.fields["v"], [1, 2])


def test_ascii_value_outside_float32_is_an_error(tmp_path):
    """1e308 in an F 4 field became inf with a RuntimeWarning; now the row and value are named."""
    head = ("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 {}\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n")
    path = tmp_path / "big.pcd"
    for size, ok in ((4, False), (8, True)):  # all-F fast path
        path.write_text(head.format(size) + "1 2 3 4\n5 6 7 1e308\n")
        if ok:
            assert read_pcd(path).fields["intensity"][1] == 1e308
        else:
            with pytest.raises(PCDError, match=r"big\.pcd:12: ascii data row 2: '1e308' is "
                                               r"outside the range of F 4"):
                read_pcd(path)
    path.write_text(head.format(4).replace("TYPE F F F F", "TYPE F F F U")
                    + "1 2 3e39 4\n5 6 7 1\n")  # the per-column path
    with pytest.raises(PCDError, match=r"big\.pcd:11: ascii data row 1: '3e39' is outside"):
        read_pcd(path)
    path.write_text(head.format(4) + "1 2 nan inf\n5 6 7 -inf\n")  # nan / inf stay allowed
    assert np.isinf(read_pcd(path).fields["intensity"]).all()
