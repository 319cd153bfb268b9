"""nav2 maps (YAML + PGM) read as map_server loads them; the real AI4DI maps."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.errors import DataMissingError, WorkbenchError
from workbench.io.maps import MapFileError, OccupancyMap, read_nav2_map, read_pgm

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
MAPS = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "ai4di" / "maps"


def maps_dir() -> Path:
    if not MAPS.is_dir():
        if IN_CI:
            pytest.fail(f"reference maps missing: {MAPS} (required when CI=true)")
        pytest.skip(f"reference maps missing: {MAPS}")
    return MAPS


def write_map(folder: Path, pixels: list[list[int]], *, negate=0, mode=None, header=None,
              extra="") -> Path:
    h, w = len(pixels), len(pixels[0])
    head = header if header is not None else f"P5\n# hand-made\n{w} {h}\n255\n".encode()
    (folder / "m.pgm").write_bytes(head + bytes(v for row in pixels for v in row))
    text = ("image: m.pgm\nresolution: 0.25\norigin: [-1.0, 2.0, 0.0]\n"
            f"occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: {negate}\n"
            + (f"mode: {mode}\n" if mode else "") + extra)
    (folder / "m.yaml").write_text(text)
    return folder / "m.yaml"


# image rows top to bottom; 0 black (occupied), 254 white (free), 205 grey (unknown)
PIXELS = [[0, 0, 254],
          [205, 254, 254]]


def test_trinary_values_orientation_and_origin(tmp_path):
    m = read_nav2_map(write_map(tmp_path, PIXELS))
    # occ = (255 - v) / 255: 0 -> 1.0 > 0.65 occupied; 254 -> 0.004 < 0.196 free;
    # 205 -> 0.196078 (not < 0.196, not > 0.65) unknown. Row 0 = the image's bottom row.
    assert m.data.tolist() == [[-1, 0, 0], [100, 100, 0]]
    assert (m.width, m.height, m.resolution) == (3, 2, 0.25)
    assert m.origin.tolist() == [-1.0, 2.0, 0.0] and m.mode == "trinary" and not m.negate
    # the lower-left pixel covers x in [-1, -0.75), y in [2, 2.25)
    assert m.values_at([[-0.9, 2.1], [-0.9, 2.3], [-0.3, 2.3], [-1.01, 2.1], [-0.9, 2.5]]
                       ).tolist() == [-1, 100, 0, -1, -1]
    assert m.to_image().tolist() == [[100, 100, 0], [-1, 0, 0]]
    assert m.extent == (-1.0, -0.25, 2.0, 2.5)


def test_negate_and_the_other_modes(tmp_path):
    m = read_nav2_map(write_map(tmp_path, PIXELS, negate=1))
    # negate: occ = v / 255: 0 free, 254 occupied, 205 -> 0.804 occupied
    assert m.data.tolist() == [[100, 100, 100], [0, 0, 100]]
    s = read_nav2_map(write_map(tmp_path, [[0, 128, 254]], mode="scale"))
    # 128: occ = 127 / 255 = 0.498 -> rint((0.498 - 0.196) / (0.65 - 0.196) * 100) = 67
    assert s.data.tolist() == [[100, round((127 / 255 - 0.196) / (0.65 - 0.196) * 100), 0]]
    r = read_nav2_map(write_map(tmp_path, [[0, 100, 101, 255]], mode="raw"))
    assert r.data.tolist() == [[0, 100, -1, -1]]


def test_ascii_and_16_bit_pgm(tmp_path):
    (tmp_path / "a.pgm").write_text("P2\n# c\n2 1\n255\n0 254\n")
    img, maxval = read_pgm(tmp_path / "a.pgm")
    assert img.tolist() == [[0, 254]] and maxval == 255
    (tmp_path / "b.pgm").write_bytes(b"P5 2 1 65535\n" + bytes([0, 0, 0xFF, 0x00]))
    img, maxval = read_pgm(tmp_path / "b.pgm")
    assert img.tolist() == [[0, 0xFF00]] and maxval == 65535


def test_bad_map_files_are_named(tmp_path):
    with pytest.raises(DataMissingError, match="map YAML not found"):
        read_nav2_map(tmp_path / "none.yaml")
    y = write_map(tmp_path, PIXELS)
    for old, new, match in [
        ("resolution: 0.25", "resolution: -1", "resolution: expected > 0"),
        ("resolution: 0.25\n", "", "resolution: missing"),
        ("origin: [-1.0, 2.0, 0.0]", "origin: [1, 2]", r"origin: expected \[x, y, yaw\]"),
        ("negate: 0", "negate: 2", "negate: expected 0 or 1"),
        ("free_thresh: 0.196", "free_thresh: 1.5", "free_thresh: expected a probability"),
        ("image: m.pgm", "image: other.pgm", "map image not found"),
    ]:
        y.write_text(write_map(tmp_path, PIXELS).read_text().replace(old, new))
        with pytest.raises(WorkbenchError, match=match) as exc:
            read_nav2_map(y)
        assert "not found" in str(exc.value) or str(y) in str(exc.value)
    write_map(tmp_path, PIXELS, mode="fancy")
    with pytest.raises(MapFileError, match="mode: expected one of trinary, scale, raw"):
        read_nav2_map(tmp_path / "m.yaml")
    write_map(tmp_path, PIXELS, header=b"P5\n3 2\n255\n")
    (tmp_path / "m.pgm").write_bytes(b"P5\n3 2\n255\n" + bytes(3))
    with pytest.raises(MapFileError, match="truncated data: expected 6 bytes, got 3"):
        read_nav2_map(tmp_path / "m.yaml")
    (tmp_path / "m.pgm").write_bytes(b"P6\n3 2\n255\n" + bytes(18))
    with pytest.raises(MapFileError, match="not a PGM image"):
        read_nav2_map(tmp_path / "m.yaml")
    with pytest.raises(WorkbenchError, match="resolution"):
        OccupancyMap(np.zeros((2, 2)), 0.0, [0, 0, 0])


@pytest.mark.parametrize("name,resolution,origin", [
    ("SE1_102_map_5cmpx", 0.0522, [-8.179, -3.858, 0.0]),
    ("small_testbed_ceitec_map_10cmpx", 0.1, [-5.88, -3.67, 0.0]),
])
def test_real_maps(name, resolution, origin):
    folder = maps_dir()
    m = read_nav2_map(folder / f"{name}.yaml")
    # values from the YAML as written (FORMATS.md keys), image decoded by OpenCV
    assert m.resolution == resolution and m.origin.tolist() == origin
    assert (m.occupied_thresh, m.free_thresh, m.negate, m.mode) == (0.9, 0.1, False, "trinary")
    img = cv2.imread(str(folder / f"{name}.pgm"), cv2.IMREAD_UNCHANGED)
    assert (m.height, m.width) == img.shape
    occ = (255.0 - img) / 255.0
    expected = np.where(occ > 0.9, 100, np.where(occ < 0.1, 0, -1))[::-1]
    np.testing.assert_array_equal(m.data, expected)
    assert set(np.unique(m.data).tolist()) == {-1, 0, 100}


# ------------------------------------------------------------------ bad files found by fuzzing


def test_map_yaml_that_is_not_utf8_names_the_file_and_line(tmp_path):
    path = write_map(tmp_path, PIXELS)
    path.write_bytes(path.read_bytes().replace(b"resolution", b"resol\xd8tion"))
    with pytest.raises(MapFileError, match=r"m\.yaml:2: not UTF-8 text"):
        read_nav2_map(path)


def test_binary_file_given_as_the_map_yaml(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(MapFileError, match=r"m\.yaml:1: not UTF-8 text"):
        read_nav2_map(path)


def test_duplicate_key_in_the_map_yaml_names_both_lines(tmp_path):
    path = write_map(tmp_path, PIXELS, extra="resolution: 0.5\n")
    with pytest.raises(MapFileError,
                       match=r"m\.yaml:7: duplicate key 'resolution' \(first at line 2\)"):
        read_nav2_map(path)


@pytest.mark.parametrize("header", [b"P5\n3 2\n25\xc8\n", b"P5\n\x873 2\n255\n",
                                    b"P5\n3 2\n1e308\n"])
def test_pgm_header_with_non_numbers(tmp_path, header):
    with pytest.raises(MapFileError, match=r"m\.pgm: bad PGM header"):
        read_nav2_map(write_map(tmp_path, PIXELS, header=header))


@pytest.mark.parametrize("values, problem", [("0 254 nan 1 2 3", "bad P2 pixel value b'nan'"),
                                             ("0 254 -1 1 2 3", "value -1 outside 0..255"),
                                             ("0 254 256 1 2 3", "value 256 outside 0..255")])
def test_ascii_pgm_pixels_that_are_not_grey_levels(tmp_path, values, problem):
    path = write_map(tmp_path, PIXELS)
    (tmp_path / "m.pgm").write_bytes(b"P2\n3 2\n255\n" + values.encode() + b"\n")
    with pytest.raises(MapFileError, match=r"m\.pgm: .*" + problem.replace("(", r"\(")):
        read_nav2_map(path)
