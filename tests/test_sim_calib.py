"""Tests of simulated calibration sessions (workbench.sim.calib_session, `workbench sim calib`).

The renderer's geometry is validated by OpenCV itself: cv2.findChessboardCorners +
cv2.cornerSubPix (and cv2.aruco.CharucoDetector) find the board's corners in the written
JPEGs where cv2.projectPoints / cv2.fisheye.projectPoints put the true corners. Coverage is
measured with camera_calibration's formulas (FORMATS.md), written here.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.camera.boards import Board
from workbench.geometry import invert_transform, transform_points
from workbench.io.recording import Recording
from workbench.sim import (
    CALIB_SESSION_FORMAT,
    camera_T_cam_lidar,
    default_camera,
    sample_board_poses,
    simulate_calibration_session,
)

CHESS = Board.parse("chessboard:9x6", square=0.025)
CHARUCO = Board.parse("charuco:5x7:DICT_6X6_250", square=0.04, marker=0.028)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("calib")
    return {
        "plumb_bob": simulate_calibration_session(root / "pb", CHESS, 3, seed=3, progress=False),
        "equidistant": simulate_calibration_session(
            root / "fe", CHESS, 2, seed=4, camera_model="equidistant", progress=False),
    }


def _truth(folder: Path) -> dict:
    return json.loads((folder / "calib_truth.json").read_text())


def _true_corners(view: dict) -> np.ndarray:
    return np.array([c if c is not None else [np.nan, np.nan] for c in view["corners_px"]])


def _chessboard_corners(gray: np.ndarray, board: Board) -> np.ndarray | None:
    found, c = cv2.findChessboardCorners(
        gray, (board.cols, board.rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    return cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), crit).reshape(-1, 2).astype(np.float64)


# -- the renderer's geometry, checked by OpenCV ------------------------------------------------


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_opencv_finds_the_corners_where_the_truth_says(sessions, model):
    folder = sessions[model]
    truth = _truth(folder)
    errors = []
    for view in truth["views"]:
        gray = cv2.imread(str(folder / view["image"]), cv2.IMREAD_GRAYSCALE)
        found = _chessboard_corners(gray, CHESS)
        assert found is not None, view["image"]
        tc = _true_corners(view)
        # OpenCV may start the grid at either end; the truth is in object_points order
        e = min((np.linalg.norm(found - tc, axis=1), np.linalg.norm(found[::-1] - tc, axis=1)),
                key=lambda a: a.mean())
        assert e.max() < 0.3, view["image"]
        errors.append(e)
    rms = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
    assert rms < 0.1, rms


def test_charuco_corners_are_found_where_the_truth_says(tmp_path):
    folder = simulate_calibration_session(tmp_path / "ch", CHARUCO, 1, seed=5, progress=False)
    truth = _truth(folder)
    assert truth["board"] == {"spec": "charuco:5x7:DICT_6X6_250", "square": 0.04, "marker": 0.028}
    detector = cv2.aruco.CharucoDetector(cv2.aruco.CharucoBoard(
        (5, 7), 0.04, 0.028, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)))
    errors = []
    for view in truth["views"]:
        corners, ids, _, _ = detector.detectBoard(cv2.imread(str(folder / view["image"]), 0))
        assert ids is not None and len(ids) >= 20, view["image"]
        errors.append(np.linalg.norm(corners.reshape(-1, 2) - _true_corners(view)[ids.ravel()], axis=1))
    assert float(np.sqrt(np.mean(np.concatenate(errors) ** 2))) < 0.15


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_truth_corners_are_opencvs_projection_of_the_true_pose(sessions, model):
    folder = sessions[model]
    truth = _truth(folder)
    K = np.reshape(truth["camera"]["camera_matrix"]["data"], (3, 3))
    D = np.array(truth["camera"]["distortion_coefficients"]["data"])
    assert truth["camera"]["distortion_model"] == model == truth["camera_model"]
    for view in truth["views"]:
        T = np.array(view["T_cam_board"])
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        obj = CHESS.object_points().reshape(-1, 1, 3)
        if model == "equidistant":
            uv, _ = cv2.fisheye.projectPoints(obj, rvec, T[:3, 3], K, D)
        else:
            uv, _ = cv2.projectPoints(obj, rvec, T[:3, 3], K, D)
        np.testing.assert_allclose(_true_corners(view), uv.reshape(-1, 2), atol=1e-6)
        # every corner is inside the image with a margin (camera_calibration drops < 8 px)
        tc = _true_corners(view)
        assert tc.min() >= 19.5 and tc[:, 0].max() <= 640 - 20.5 and tc[:, 1].max() <= 480 - 20.5
        T_lidar_board = np.array(view["T_lidar_board"])
        np.testing.assert_allclose(
            T_lidar_board, invert_transform(np.array(truth["T_cam_lidar"])) @ T, atol=1e-12)


def test_session_layout_and_camera_file(sessions):
    folder = sessions["plumb_bob"]
    truth = _truth(folder)
    assert truth["format"] == CALIB_SESSION_FORMAT and truth["lidar"] == "mid70"
    np.testing.assert_allclose(truth["T_cam_lidar"], camera_T_cam_lidar(), atol=1e-15)
    rec = Recording.open(folder)
    assert len(rec) == rec.n_images == len(truth["views"]) == 3
    assert (folder / "image" / "timestamps.csv").read_text() == (
        folder / "pcl" / "timestamps.csv").read_text()
    for i, view in enumerate(truth["views"]):
        assert view["image"] == f"image/frame{i:06d}.jpg" and view["cloud"] == f"pcl/pcl{i:06d}.pcd"
        assert (folder / view["image"]).is_file() and (folder / view["cloud"]).is_file()
    from workbench.io.calibration import read_camera_info

    cam = read_camera_info(folder / "camera_info.yaml")
    true = default_camera("plumb_bob")
    np.testing.assert_array_equal(cam.K, true.K)
    np.testing.assert_array_equal(cam.D, true.D)
    assert cam.distortion_model == "plumb_bob" and cam.size == (640, 480)
    assert truth["camera"]["camera_matrix"]["data"] == [531.7944, 0.0, 296.3159, 0.0, 530.179,
                                                         255.4285, 0.0, 0.0, 1.0]


# -- LiDAR ------------------------------------------------------------------------------------


def test_lidar_scans_hit_the_board_with_many_points_on_its_plane(sessions, tmp_path):
    # boards in the image's middle (spread 0.4) are inside the MID-70's cone
    middle = simulate_calibration_session(tmp_path / "mid", CHESS, 2, seed=6, spread=0.4,
                                          progress=False)
    for folder in (sessions["plumb_bob"], middle):
        _check_board_points(folder)


def _check_board_points(folder: Path) -> int:
    truth = _truth(folder)
    rec = Recording.open(folder)
    x0, y0, x1, y1 = CHESS.extent()
    m = CHESS.square  # the white margin around the pattern
    covered = 0
    for i, view in enumerate(truth["views"]):
        cloud, labels = rec.cloud(i), rec.labels(i)
        on = labels == 0
        assert on.sum() == view["board_lidar_points"] >= 300, view["cloud"]
        local = transform_points(invert_transform(np.array(view["T_lidar_board"])),
                                 cloud.points[on].astype(np.float64))
        assert np.abs(local[:, 2]).max() < 6 * 0.02 + 0.005  # range noise 2 cm, plate 5 mm
        assert local[:, 0].min() > x0 - m - 0.1 and local[:, 0].max() < x1 + m + 0.1
        assert local[:, 1].min() > y0 - m - 0.1 and local[:, 1].max() < y1 + m + 0.1
        assert (labels[~on] == -1).all()
        # a plate wholly inside the MID-70's 35.2 degree cone is covered to its edges
        plate = transform_points(np.array(view["T_lidar_board"]), CHESS.outline(margin=m))
        off_axis = np.degrees(np.arccos(plate[:, 0] / np.linalg.norm(plate, axis=1)))
        if off_axis.max() < 34.0:
            covered += 1
            assert local[:, 0].min() < x0 and local[:, 0].max() > x1
            assert local[:, 1].min() < y0 and local[:, 1].max() > y1
    assert covered >= 1 or truth["spread"] == 1.0


# -- poses ------------------------------------------------------------------------------------


def _coverage_measures(c: np.ndarray, cols: int, rows: int, W: int, H: int) -> np.ndarray:
    """x, y, size, skew of one detection, as camera_calibration computes them (FORMATS.md)."""
    g = c.reshape(rows, cols, 2)
    ul, ur, dr, dl = g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]
    a, b, cc = ur - ul, dr - ur, dl - dr
    p, q = b + cc, a + b
    area = abs(p[0] * q[1] - p[1] * q[0]) / 2
    border = np.sqrt(area)
    mx, my = g.reshape(-1, 2).mean(axis=0)
    x = np.clip((mx - border / 2) / (W - border), 0, 1)
    y = np.clip((my - border / 2) / (H - border), 0, 1)
    v1, v2 = ul - ur, dr - ur
    angle = np.arccos(np.clip(v1 @ v2 / np.linalg.norm(v1) / np.linalg.norm(v2), -1, 1))
    return np.array([x, y, np.sqrt(area / (W * H)), min(1.0, 2 * abs(np.pi / 2 - angle))])


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_poses_cover_what_camera_calibration_measures(model):
    cam = default_camera(model)
    poses = sample_board_poses(cam, CHESS, 15, np.random.default_rng(1))
    M = []
    for T in poses:
        pts = transform_points(T, CHESS.object_points())
        uv = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.D)[0] \
            if model == "plumb_bob" else cv2.fisheye.projectPoints(
                pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.D)[0]
        M.append(_coverage_measures(uv.reshape(-1, 2), 9, 6, 640, 480))
        tilt = np.degrees(np.arccos(abs(T[:3, 2] @ (T[:3, 3] + T[:3, :3] @ [0.1, 0.0625, 0])
                                        / np.linalg.norm(T[:3, 3] + T[:3, :3] @ [0.1, 0.0625, 0]))))
        assert tilt <= 45.5
    M = np.array(M)
    spans = [np.ptp(M[:, 0]), np.ptp(M[:, 1]), M[:, 2].max(), M[:, 3].max()]
    # camera_calibration's "good enough": x 0.7, y 0.7, size 0.4, skew 0.5
    assert spans[0] >= 0.7 and spans[1] >= 0.7 and spans[2] >= 0.4 and spans[3] >= 0.5, spans


def test_same_seed_gives_identical_files(tmp_path):
    a = simulate_calibration_session(tmp_path / "a", CHESS, 1, seed=9, progress=False)
    b = simulate_calibration_session(tmp_path / "b", CHESS, 1, seed=9, progress=False)
    assert _files(a) == _files(b)
    c = simulate_calibration_session(tmp_path / "c", CHESS, 1, seed=10, progress=False)
    assert _files(c)["image/frame000000.jpg"] != _files(a)["image/frame000000.jpg"]
    assert _truth(c)["views"][0]["T_cam_board"] != _truth(a)["views"][0]["T_cam_board"]


def test_bad_arguments_are_clear_errors(tmp_path):
    from workbench.errors import WorkbenchError

    with pytest.raises(WorkbenchError, match="views"):
        simulate_calibration_session(tmp_path / "x", CHESS, 0, seed=0, progress=False)
    with pytest.raises(WorkbenchError, match="camera model"):
        simulate_calibration_session(tmp_path / "x", CHESS, 1, seed=0, camera_model="pinhole",
                                     progress=False)
    with pytest.raises(WorkbenchError, match="could not place"):
        simulate_calibration_session(tmp_path / "x", Board.parse("chessboard:9x6", 1.0), 1,
                                     seed=0, progress=False)
    assert not (tmp_path / "x").exists()


# -- command line ------------------------------------------------------------------------------


def test_cli_sim_calib(tmp_path, capsys):
    from workbench.cli import main

    out = tmp_path / "session"
    args = ["sim", "calib", "--board", "chessboard:7x5", "--square", "0.1", "--views", "1",
            "--camera-model", "equidistant", "--seed", "2", "--out", str(out), "--quiet", "--json"]
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["views"] == 1 and doc["camera_model"] == "equidistant" and doc["lidar"] == "mid70"
    assert min(doc["board_lidar_points"]) > 300
    truth = _truth(out)
    assert truth["board"]["spec"] == "chessboard:7x5" and len(truth["views"]) == 1
    assert len(truth["views"][0]["corners_px"]) == 35
    # a bad board spec: one line on stderr, exit 2, nothing written
    bad = tmp_path / "bad"
    assert main(["sim", "calib", "--board", "chessbord:9x6", "--square", "0.025", "--out", str(bad),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chessbord:9x6" in err[0] and not bad.exists()
    assert main(["sim", "calib", "--board", "charuco:5x7:DICT_6X6_250", "--square", "0.04",
                 "--out", str(bad), "--quiet"]) == 2  # ChArUco needs --marker
    assert "marker" in capsys.readouterr().err and not bad.exists()
    # the plain `workbench sim` still works beside the sub-command, and needs --out
    assert main(["sim", "--frames", "1", "--quiet", "--out", str(tmp_path / "rec")]) == 0
    assert (tmp_path / "rec" / "pcl" / "pcl000000.pcd").is_file()
    assert not (tmp_path / "rec" / "image").exists()
    capsys.readouterr()
    assert main(["sim", "--frames", "1", "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err
    # argparse: a missing required option
    assert main(["sim", "calib", "--board", "chessboard:9x6", "--out", str(bad)]) == 2
