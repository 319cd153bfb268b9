"""Calibration files: ROS camera_info YAML (ost.yaml) and OpenCV FileStorage YAML.

Files we write are read back by independent readers (a plain ``yaml.safe_load`` with the ROS
field names, ``cv2.FileStorage``); files OpenCV writes (and OpenCV's published calibration of
its chessboard images) are read by us.
"""

from __future__ import annotations

import json
import string

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.camera import CalibrationFileError, CameraModel
from workbench.errors import DataMissingError, WorkbenchError
from workbench.io.calibration import (
    camera_from_camera_info_dict,
    camera_info_dict,
    load_opencv_yaml,
    read_camera_info,
    read_opencv_yaml,
    write_camera_info,
    write_opencv_yaml,
)

ROS_FIELDS = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
              "distortion_coefficients", "rectification_matrix", "projection_matrix"]

#: What ROS camera_calibration writes (its ost.yaml layout, values rounded as it prints them).
OST_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 535.91573,    0.     ,  342.28315,
            0.     ,  535.91573,  235.57083,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.266373, -0.038589, 0.001783, -0.000281, 0.238392]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 499.15604,    0.     ,  338.75281,    0.     ,
            0.     ,  505.24231,  234.86374,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
"""


def cameras() -> list[CameraModel]:
    K = [[535.9157339616, 0.0, 342.2831547331], [0.0, 535.9157339616, 235.5708290979],
         [0.0, 0.0, 1.0]]
    P = [[499.15604, 0, 338.75281, 0], [0, 505.24231, 234.86374, 0], [0, 0, 1, 0]]
    return [
        CameraModel(K, [-0.2663726091, -0.0385888989, 0.0017831947, -0.0002812210, 0.2383915308],
                    640, 480, "plumb_bob", name="left", P=P),
        CameraModel(K, [1.2e-5, -3.1, 1e-3, -2e-4, 5.5, 0.9, -2.25, 4.0], 1280, 720,
                    "rational_polynomial", name="wide cam #2"),
        CameraModel([[287.1, 0.2, 640.5], [0, 286.9, 400.25], [0, 0, 1]],
                    [0.0341, -0.0127, 0.00312, -0.00081], 1280, 800, "equidistant",
                    name="fisheye", R=cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]),
    ]


def assert_same_camera(a: CameraModel, b: CameraModel) -> None:
    assert (a.width, a.height, a.distortion_model, a.name) == (
        b.width, b.height, b.distortion_model, b.name)
    for key in "KDRP":
        assert np.array_equal(getattr(a, key), getattr(b, key)), key


# ------------------------------------------------------------------------------ camera_info


@pytest.mark.parametrize("cam", cameras(), ids=lambda c: c.distortion_model)
def test_camera_info_read_back_by_a_plain_yaml_loader(tmp_path, cam):
    path = write_camera_info(tmp_path / "ost.yaml", cam)
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == ROS_FIELDS
    assert (doc["image_width"], doc["image_height"]) == (cam.width, cam.height)
    assert doc["camera_name"] == cam.name and doc["distortion_model"] == cam.distortion_model
    for key, shape, value in (("camera_matrix", (3, 3), cam.K),
                              ("distortion_coefficients", (1, len(cam.D)), cam.D),
                              ("rectification_matrix", (3, 3), cam.R),
                              ("projection_matrix", (3, 4), cam.P)):
        m = doc[key]
        assert (m["rows"], m["cols"]) == shape, key
        assert all(type(v) is float for v in m["data"]), key  # YAML 1.1 reads every value a float
        assert m["data"] == np.ravel(value).tolist(), key
    assert_same_camera(read_camera_info(path), cam)


def test_camera_calibration_ost_yaml_is_read(tmp_path):
    path = tmp_path / "ost.yaml"
    path.write_text(OST_YAML)
    cam = read_camera_info(path)
    assert cam.size == (640, 480) and cam.name == "narrow_stereo"
    assert cam.K.tolist() == [[535.91573, 0, 342.28315], [0, 535.91573, 235.57083], [0, 0, 1]]
    assert cam.D.tolist() == [-0.266373, -0.038589, 0.001783, -0.000281, 0.238392]
    assert cam.P[0, 0] == 499.15604 and cam.P[1, 2] == 234.86374
    assert np.array_equal(cam.R, np.eye(3))


def test_camera_info_dict_is_json_ready_and_round_trips():
    for cam in cameras():
        d = camera_info_dict(cam)
        assert list(d) == ROS_FIELDS
        back = camera_from_camera_info_dict(json.loads(json.dumps(d)), "calib_truth.json")
        assert_same_camera(back, cam)


def test_camera_info_optional_fields_take_defaults(tmp_path):
    doc = yaml.safe_load(OST_YAML)
    for key in ("rectification_matrix", "projection_matrix", "camera_name", "distortion_model"):
        del doc[key]
    cam = camera_from_camera_info_dict(doc)
    assert cam.distortion_model == "plumb_bob" and cam.name == "camera"
    assert np.array_equal(cam.R, np.eye(3)) and np.array_equal(cam.P[:, :3], cam.K)


# ------------------------------------------------------------------------------ OpenCV FileStorage


@pytest.mark.parametrize("cam", cameras(), ids=lambda c: c.distortion_model)
def test_filestorage_read_back_by_cv2(tmp_path, cam):
    extra = {"avg_reprojection_error": 0.3926, "per_view_reprojection_errors":
             np.array([0.19, 1.18, 0.17], np.float32), "flags": 2, "T_cam_lidar": np.eye(4),
             "board": {"spec": "chessboard:9x6", "square": 0.025}}
    path = write_opencv_yaml(tmp_path / "cam.yml", cam, extra=extra)
    assert path.read_text().startswith("%YAML:1.0\n")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        assert fs.isOpened()
        assert np.array_equal(fs.getNode("camera_matrix").mat(), cam.K)
        assert np.array_equal(fs.getNode("distortion_coefficients").mat(), cam.D.reshape(1, -1))
        assert np.array_equal(fs.getNode("rectification_matrix").mat(), cam.R)
        assert np.array_equal(fs.getNode("projection_matrix").mat(), cam.P)
        assert fs.getNode("image_width").real() == cam.width
        assert fs.getNode("image_height").real() == cam.height
        assert fs.getNode("camera_name").string() == cam.name
        assert fs.getNode("distortion_model").string() == cam.distortion_model
        assert fs.getNode("avg_reprojection_error").real() == 0.3926
        per_view = fs.getNode("per_view_reprojection_errors").mat()
        assert per_view.dtype == np.float32 and per_view.ravel().tolist() == pytest.approx(
            [0.19, 1.18, 0.17], abs=1e-7)
        assert fs.getNode("flags").real() == 2
        assert np.array_equal(fs.getNode("T_cam_lidar").mat(), np.eye(4))
        assert fs.getNode("board").getNode("spec").string() == "chessboard:9x6"
    finally:
        fs.release()
    assert_same_camera(read_opencv_yaml(path), cam)
    nodes = load_opencv_yaml(path)
    assert nodes["per_view_reprojection_errors"].dtype == np.float32
    assert nodes["board"] == {"spec": "chessboard:9x6", "square": 0.025}


@pytest.mark.parametrize("fisheye_flag", [False, True])
def test_a_file_written_by_cv2_filestorage_is_read(tmp_path, fisheye_flag):
    K = np.array([[812.5, 0, 639.7], [0, 811.25, 359.1], [0, 0, 1]])
    D = np.array([[0.05], [-0.01], [0.002], [-0.0004]]) if fisheye_flag else np.array(
        [[-0.31, 0.12, 0.0011, -0.0007, -0.02]])
    path = tmp_path / "opencv.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D)
    if fisheye_flag:
        fs.write("fisheye_model", 1)
    fs.write("avg_reprojection_error", 0.25)
    fs.release()
    cam = read_opencv_yaml(path)
    assert cam.size == (1280, 720) and cam.name == "opencv"
    assert cam.distortion_model == ("equidistant" if fisheye_flag else "plumb_bob")
    assert np.array_equal(cam.K, K) and np.array_equal(cam.D, D.ravel())
    assert load_opencv_yaml(path)["avg_reprojection_error"] == 0.25


def test_opencv_published_calibration_is_read(shared_file):
    """left_intrinsics.yml, OpenCV's calibration of its chessboard images; the figures are the
    ones published with the data (../shared/data/README.md)."""
    path = shared_file("opencv_calib/chessboard/left_intrinsics.yml")
    cam = read_opencv_yaml(path)
    assert cam.size == (640, 480) and cam.distortion_model == "plumb_bob"
    assert round(cam.fx, 3) == round(cam.fy, 3) == 535.916
    assert (round(cam.cx, 3), round(cam.cy, 3)) == (342.283, 235.571)
    np.testing.assert_allclose(cam.D, [-0.26637, -0.038589, 0.0017832, -0.00028122, 0.23839],
                               rtol=5e-5)
    nodes = load_opencv_yaml(path)
    assert round(nodes["avg_reprojection_error"], 4) == 0.3926
    per_view = nodes["per_view_reprojection_errors"].ravel()
    assert per_view.dtype == np.float32 and len(per_view) == 13
    assert int(np.argmax(per_view)) == 1 and round(float(per_view[1]), 2) == 1.18  # left02.jpg
    assert nodes["extrinsic_parameters"].shape == (13, 6)
    assert (nodes["board_width"], nodes["board_height"]) == (9, 6)


# ------------------------------------------------------------------------------ round trips


@st.composite
def random_cameras(draw):
    model = draw(st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant"]))
    f = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
    fx = draw(st.floats(1e-3, 1e5))
    K = [[fx, draw(f), draw(f) * 100], [0, draw(st.floats(1e-3, 1e5)), draw(f) * 100], [0, 0, 1]]
    D = [draw(f) * draw(st.sampled_from([1, 1e-7, 1e7])) for _ in range(
        {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}[model])]
    name = draw(st.text(string.printable + "äé", min_size=1, max_size=12))
    w, h = draw(st.integers(1, 10000)), draw(st.integers(1, 10000))
    return CameraModel(K, D, w, h, model, name=name, P=np.array(
        [draw(f) for _ in range(12)]).reshape(3, 4))


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cam=random_cameras())
def test_round_trips_are_exact(tmp_path, cam):
    a = read_camera_info(write_camera_info(tmp_path / "a.yaml", cam))
    assert_same_camera(a, cam)
    assert yaml.safe_load((tmp_path / "a.yaml").read_text())["camera_name"] == cam.name
    b = read_opencv_yaml(write_opencv_yaml(tmp_path / "b.yml", cam))
    assert_same_camera(b, cam)
    fs = cv2.FileStorage(str(tmp_path / "b.yml"), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat().ravel(), cam.D)
    fs.release()


# ------------------------------------------------------------------------------ bad files


def _ost(tmp_path, text: str):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("edit", "match"), [
    (lambda t: t[: t.index("distortion_model")],
     r"bad.yaml: distortion_coefficients: missing field"),
    (lambda t: t.replace("distortion_model: plumb_bob\n", "").replace("cols: 5", "cols: 4")
     .replace(", 0.238392]", "]"), r"bad.yaml: distortion_model: missing field"),
    (lambda t: t[: t.index("camera_matrix")], r"bad.yaml: camera_matrix: missing field"),
    (lambda t: t[: t.index("  data: [-0.26")], r"bad.yaml: distortion_coefficients.data: missing"),
    (lambda t: t[:40], r"bad.yaml: line 3: not valid YAML"),
    (lambda t: t[: t.index("0.238392")], r"bad.yaml: line \d+: not valid YAML"),
    (lambda t: t.replace("plumb_bob", "kannala_brandt"),
     r"bad.yaml: distortion_model: unknown model 'kannala_brandt' \(expected one of plumb_bob"),
    (lambda t: t.replace("plumb_bob", "equidistant"),
     r"bad.yaml: distortion_coefficients: equidistant takes 4 coefficients, got 5"),
    (lambda t: t.replace("cols: 5", "cols: 4"),
     r"bad.yaml: distortion_coefficients.data: rows \* cols = 1 \* 4 = 4 but data holds 5"),
    (lambda t: t.replace("  rows: 3\n  cols: 4", "  rows: 4\n  cols: 3"),
     r"bad.yaml: projection_matrix: expected 3 rows and 4 cols, got 4x3"),
    (lambda t: t.replace("image_width: 640", "image_width: '640'"),
     r"bad.yaml: image_width: expected a positive integer, got '640'"),
    (lambda t: t.replace("0.     ,    1.     ]", "0.     ,    x     ]", 1),
     r"bad.yaml: camera_matrix.data: expected a list of numbers"),
    (lambda t: t.replace("535.91573,    0.", "-535.91573,    0.", 1), r"bad.yaml: K: expected fx > 0"),
    (lambda t: "just a string\n", r"bad.yaml: not a camera_info file"),
    (lambda t: "%YAML:1.0\n---\nimage_width: 640\n", r"bad.yaml: an OpenCV FileStorage file"),
])
def test_bad_camera_info_names_file_and_field(tmp_path, edit, match):
    with pytest.raises(CalibrationFileError, match=match):
        read_camera_info(_ost(tmp_path, edit(OST_YAML)))


OPENCV_YAML = """\
%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3591573396163199e+02, 0., 3.4228315473308373e+02, 0.,
       5.3591573396163199e+02, 2.3557082909788173e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.6637260909660682e-01, -3.8588898922304653e-02,
       1.7831947042852964e-03, -2.8122100441115472e-04,
       2.3839153080878486e-01 ]
"""


@pytest.mark.parametrize(("edit", "match"), [
    (lambda t: t[: t.index("distortion_coefficients")], r"x.yml: distortion_coefficients: missing"),
    (lambda t: t[: t.index("1. ]")], r"x.yml: line \d+: not valid YAML"),
    (lambda t: t.replace("rows: 5", "rows: 6"),
     r"x.yml: distortion_coefficients.data: 6 \* 1 = 6 values expected, data holds 5 \(line 11\)"),
    (lambda t: t.replace("rows: 3\n   cols: 3", "rows: 1\n   cols: 9"),
     r"x.yml: camera_matrix: expected 3 rows and 3 cols, got 1x9"),
    (lambda t: t.replace("dt: d", "dt: q", 1), r"x.yml: camera_matrix.dt: expected an OpenCV type"),
    (lambda t: t.replace("image_height: 480\n", ""), r"x.yml: image_height: missing field"),
    (lambda t: t + "distortion_model: fisheye\n", r"x.yml: distortion_model: unknown model"),
    (lambda t: t + "distortion_model: equidistant\n",
     r"x.yml: distortion_coefficients: equidistant takes 4 coefficients, got 5"),
    (lambda t: t.replace("%YAML:1.0", "%YAML:2.0"), r"x.yml: line 1: unsupported header"),
    (lambda t: "", r"x.yml: empty file"),
])
def test_bad_opencv_yaml_names_file_and_field(tmp_path, edit, match):
    path = tmp_path / "x.yml"
    path.write_text(edit(OPENCV_YAML))
    with pytest.raises(CalibrationFileError, match=match):
        read_opencv_yaml(path)


def test_opencv_yaml_template_itself_reads():
    """The text the bad-file cases edit is a valid file (else they would prove nothing)."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.yml"
        path.write_text(OPENCV_YAML)
        cam = read_opencv_yaml(path)
        assert cam.distortion_model == "plumb_bob" and cam.fx == 535.91573396163199
        cv_fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        assert np.array_equal(cv_fs.getNode("camera_matrix").mat(), cam.K)
        cv_fs.release()


def test_missing_and_unwritable_files(tmp_path):
    with pytest.raises(DataMissingError, match="nope.yaml: no such file"):
        read_camera_info(tmp_path / "nope.yaml")
    with pytest.raises(DataMissingError, match="nope.yml: no such file"):
        read_opencv_yaml(tmp_path / "nope.yml")
    cam = cameras()[0]
    with pytest.raises(CalibrationFileError, match="cannot write"):
        write_camera_info(tmp_path / "no" / "such" / "dir.yaml", cam)


def test_a_failed_write_leaves_the_old_file(tmp_path):
    cam = cameras()[0]
    path = write_opencv_yaml(tmp_path / "cam.yml", cam)
    before = path.read_bytes()
    with pytest.raises(CalibrationFileError, match="cannot write"):
        write_opencv_yaml(path, cam, extra={"bad": object()})
    with pytest.raises(CalibrationFileError, match="camera_matrix: is written from the camera"):
        write_opencv_yaml(path, cam, extra={"camera_matrix": np.eye(3)})
    with pytest.raises(CalibrationFileError, match="3d: a FileStorage node name"):
        write_opencv_yaml(path, cam, extra={"3d": 1})
    with pytest.raises(WorkbenchError, match="expected a CameraModel"):
        write_camera_info(path, "not a camera")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.yml"]


def test_duplicate_key_in_camera_info_names_both_lines(tmp_path):
    """ruamel raised its DuplicateKeyError (marking the mapping's start, not the first key)."""
    text = OST_YAML.replace("camera_name: narrow_stereo\n",
                            "camera_name: narrow_stereo\nimage_width: 1280\n")
    with pytest.raises(CalibrationFileError,
                       match=r"bad\.yaml:4: duplicate key 'image_width' \(first at line 1\)"):
        read_camera_info(_ost(tmp_path, text))
    text = OST_YAML.replace("  rows: 1\n  cols: 5\n", "  rows: 1\n  cols: 5\n  rows: 5\n")
    with pytest.raises(CalibrationFileError,
                       match=r"bad\.yaml:14: duplicate key 'rows' \(first at line 12\)"):
        read_camera_info(_ost(tmp_path, text))


def test_duplicate_key_in_opencv_yaml_names_both_lines(tmp_path):
    path = tmp_path / "x.yml"
    path.write_text(OPENCV_YAML + "image_height: 720\n")  # lines counted with the %YAML header
    with pytest.raises(CalibrationFileError,
                       match=r"x\.yml:18: duplicate key 'image_height' \(first at line 4\)"):
        read_opencv_yaml(path)


@pytest.mark.parametrize(("dt", "value"), [("f", "1e308"), ("u", "300"), ("i", ".nan"),
                                           ("u", "-1"), ("s", "1.5")])
def test_opencv_matrix_value_that_does_not_fit_its_dt(tmp_path, dt, value):
    """float -> dt casts wrapped or overflowed silently (a RuntimeWarning at most)."""
    path = tmp_path / "x.yml"
    path.write_text(OPENCV_YAML + f"extra: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: {dt}\n"
                    f"   data: [ 1, {value} ]\n")
    with pytest.raises(CalibrationFileError, match=rf"x\.yml: extra\.data: value .* does not "
                                                   rf"fit dt '{dt}' .*\(line 18\)"):
        load_opencv_yaml(path)
    path.write_text(OPENCV_YAML + "extra: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: f\n"
                    "   data: [ .nan, -.inf ]\n")  # NaN and inf are float values
    assert np.isnan(load_opencv_yaml(path)["extra"][0, 0])
