"""Intrinsic calibration: OpenCV's own sample sets and their published figures, the outlier
rule, coverage (camera_calibration's formulas), recalibration from a subset, errors."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from workbench.camera import (
    Board,
    BoardDetection,
    CalibrationError,
    CalibrationInputError,
    IntrinsicsCalibrator,
    calibrate_intrinsics,
    recalibrate,
)
from workbench.errors import DataMissingError, WorkbenchError

CHESS = Board.parse("chessboard:9x6", square=0.025)
CHARUCO = Board.parse("charuco:5x7:DICT_6X6_250", square=0.04, marker=0.02)
CHESS_NAMES = [f"left{k:02d}.jpg" for k in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]


@pytest.fixture(scope="module")
def chess_files():
    from workbench.io.shared import shared_data_dir

    folder = shared_data_dir() / "opencv_calib" / "chessboard"
    files = [folder / n for n in CHESS_NAMES]
    if not all(f.exists() for f in files):
        pytest.skip(f"shared data missing: {folder}")  # the shared_file test below fails in CI
    return files


@pytest.fixture(scope="module")
def chess_result(chess_files):
    return calibrate_intrinsics(chess_files, CHESS, fix_aspect=True, progress=False)


@pytest.fixture(scope="module")
def published():
    """OpenCV's published calibration of the set (its own left_intrinsics.yml)."""
    from workbench.io.shared import shared_path

    fs = cv2.FileStorage(str(shared_path("opencv_calib/chessboard/left_intrinsics.yml")), cv2.FILE_STORAGE_READ)
    out = {
        "K": fs.getNode("camera_matrix").mat(),
        "D": fs.getNode("distortion_coefficients").mat().ravel(),
        "rms": fs.getNode("avg_reprojection_error").real(),
        "per_view": fs.getNode("per_view_reprojection_errors").mat().ravel(),
    }
    fs.release()
    return out


def test_shared_sets_present(shared_file):
    for name in CHESS_NAMES:
        shared_file(f"opencv_calib/chessboard/{name}")
    for k in range(4):
        shared_file(f"opencv_calib/charuco/img_{k:02d}.jpg")


def test_opencv_chessboard_matches_published(chess_result, published):
    r, P = chess_result, published
    cam = r.camera
    assert cam.size == (640, 480) and cam.distortion_model == "plumb_bob"
    for ours, ref in ((cam.fx, P["K"][0, 0]), (cam.cx, P["K"][0, 2]), (cam.cy, P["K"][1, 2])):
        assert abs(ours - ref) < 0.005 * ref
    assert cam.fx == cam.fy  # fixed aspect
    assert abs(r.rms - P["rms"]) < 0.05
    assert r.worst_view == CHESS_NAMES[int(np.argmax(P["per_view"]))] == "left02.jpg"
    assert r.rejected == {} and list(r.per_view) == CHESS_NAMES  # left02 (1.18 px) is kept
    # the overall RMS is OpenCV's: the corner-weighted mean of the per-view squares
    pv = np.array(list(r.per_view.values()))
    assert math.isclose(r.rms, np.sqrt(np.mean(pv**2)), rel_tol=1e-6)


def test_chessboard_poses_and_reprojection_agree_with_opencv(chess_result):
    r = chess_result
    cam = r.camera
    det = r.detections["left01.jpg"]
    ok, rvec, tvec = cv2.solvePnP(CHESS.object_points(), det.corners, cam.K, cam.D)
    T = r.T_cam_board["left01.jpg"]
    assert ok and np.allclose(T[:3, 3], tvec.ravel(), atol=1e-4)
    assert np.allclose(T[:3, :3], cv2.Rodrigues(rvec)[0], atol=1e-4)
    pts = CHESS.object_points() @ T[:3, :3].T + T[:3, 3]
    uv, valid = cam.project(pts)
    assert valid.all() and np.abs(uv - r.reprojected["left01.jpg"]).max() < 1e-6


def test_same_solution_as_bare_opencv(chess_result):
    r = chess_result
    obj = [CHESS.object_points().astype(np.float32)] * len(CHESS_NAMES)
    img = [r.detections[n].corners.astype(np.float32) for n in CHESS_NAMES]
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, (640, 480), np.eye(3), None, flags=cv2.CALIB_FIX_ASPECT_RATIO)
    assert math.isclose(rms, r.rms, rel_tol=1e-9)
    assert np.allclose(K, r.camera.K, rtol=1e-9) and np.allclose(D.ravel(), r.camera.D, atol=1e-9)


def _calibrator_with(result, extra: dict[str, np.ndarray], **kw) -> IntrinsicsCalibrator:
    cal = IntrinsicsCalibrator(CHESS, fix_aspect=True, **kw)
    cal.image_size = (640, 480)
    for n in CHESS_NAMES:
        cal.add_detection(result.detections[n], n)
    for n, corners in extra.items():
        cal.add_detection(BoardDetection(corners, np.arange(len(corners))), n)
    return cal


def test_outlier_views_rejected_and_reported(chess_result):
    # (a mirrored order is no error: it is the planar board seen from behind)
    c = chess_result.detections["left05.jpg"].corners.reshape(6, 9, 2)
    swapped = c[[0, 1, 3, 2, 4, 5]].reshape(-1, 2)  # wrong corner order: two rows swapped
    rng = np.random.default_rng(0)
    jittered = chess_result.detections["left07.jpg"].corners + rng.normal(0, 4.0, (54, 2))
    cal = _calibrator_with(chess_result, {"swapped.jpg": swapped, "misdetected.jpg": jittered})
    r = cal.calibrate()
    assert set(r.rejected) == {"swapped.jpg", "misdetected.jpg"}
    assert all(reason.startswith("outlier: ") for reason in r.rejected.values())
    assert "left02.jpg" in r.per_view and r.worst_view == "left02.jpg"
    assert abs(r.rms - chess_result.rms) < 1e-6  # back to the clean solution
    # without the rule the broken views ruin the solution
    bad = cal.calibrate(reject_outliers=False)
    assert bad.rms > 3 * chess_result.rms and not bad.rejected


def test_recalibrate_from_subset_without_detecting(chess_result, monkeypatch):
    def no_detect(self, image, subpix_window=None):
        raise AssertionError("recalibrate must not detect again")

    monkeypatch.setattr(Board, "detect", no_detect)
    keep = [n for n in CHESS_NAMES if n != "left02.jpg"]
    r = recalibrate(chess_result, keep)
    assert list(r.per_view) == keep and r.rejected == {"left02.jpg": "left out"}
    assert r.rms < chess_result.rms
    obj = [CHESS.object_points().astype(np.float32)] * len(keep)
    img = [chess_result.detections[n].corners.astype(np.float32) for n in keep]
    rms = cv2.calibrateCamera(obj, img, (640, 480), np.eye(3), None, flags=cv2.CALIB_FIX_ASPECT_RATIO)[0]
    assert math.isclose(r.rms, rms, rel_tol=1e-9)
    with pytest.raises(CalibrationInputError, match="nope.jpg"):
        recalibrate(chess_result, keep + ["nope.jpg"])
    with pytest.raises(CalibrationError, match="at least 3"):
        recalibrate(chess_result, keep[:2])


def test_models_and_options(chess_result):
    dets = chess_result.detections

    def run(**kw):
        cal = IntrinsicsCalibrator(CHESS, **kw)
        cal.image_size = (640, 480)
        for n in CHESS_NAMES:
            cal.add_detection(dets[n], n)
        return cal.calibrate()

    free = run()
    assert free.camera.fx != free.camera.fy and free.rms <= chess_result.rms + 1e-9
    zt = run(zero_tangent=True)
    assert np.all(zt.camera.D[2:4] == 0)
    rat = run(model="rational_polynomial")
    assert rat.camera.distortion_model == "rational_polynomial" and len(rat.camera.D) == 8
    assert rat.rms <= free.rms + 1e-6
    fish = run(model="equidistant")
    assert fish.camera.is_fisheye and len(fish.camera.D) == 4 and fish.rms < 1.0
    assert abs(fish.camera.fx - free.camera.fx) < 0.05 * free.camera.fx
    # each model reprojects its own poses with the workbench camera model
    for r in (free, rat, fish):
        T = r.T_cam_board["left03.jpg"]
        uv, _ = r.camera.project(CHESS.object_points() @ T[:3, :3].T + T[:3, 3])
        assert np.abs(uv - r.reprojected["left03.jpg"]).max() < 1e-5
    with pytest.raises(CalibrationInputError, match="equidistant"):
        IntrinsicsCalibrator(CHESS, model="equidistant", fix_aspect=True)
    with pytest.raises(CalibrationInputError, match="plumb_bob"):
        IntrinsicsCalibrator(CHESS, model="kannala")


def test_charuco_set_calibrates(shared_file):
    files = [shared_file(f"opencv_calib/charuco/img_{k:02d}.jpg") for k in range(4)]
    r = calibrate_intrinsics(files, CHARUCO, progress=False)
    assert len(r.per_view) == 4 and not r.rejected and r.rms < 0.5
    # reference: OpenCV's own ChArUco pipeline (CharucoDetector + matchImagePoints)
    det = cv2.aruco.CharucoDetector(CHARUCO.cv_board)
    obj, img = [], []
    for f in files:
        cc, ci, _, _ = det.detectBoard(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
        o, i = CHARUCO.cv_board.matchImagePoints(cc, ci)
        obj.append(o)
        img.append(i)
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, (640, 480), None, None)
    assert math.isclose(r.rms, rms, rel_tol=1e-6)
    assert np.allclose(r.camera.K, K, rtol=1e-6)


# ---------------------------------------------------------------------------- coverage
def _square_detection(cal, ul, side, skew_dx=0.0):
    """A 3x3 chessboard whose outer corners are ul, ul + (side, 0), ... (a parallelogram)."""
    j, i = np.meshgrid(np.arange(3), np.arange(3))
    u = ul[0] + j.ravel() * side / 2 + i.ravel() * skew_dx / 2
    v = ul[1] + i.ravel() * side / 2
    return BoardDetection(np.c_[u, v], np.arange(9))


def test_coverage_parameters_hand_computed():
    board = Board.parse("chessboard:3x3", 0.03)
    cal = IntrinsicsCalibrator(board)
    cal.image_size = (640, 480)
    x, y, size, skew = cal.get_parameters(_square_detection(cal, (220.0, 140.0), 200.0))
    # area 200^2, border 200: x = (320 - 100) / 440, y = (240 - 100) / 280
    assert math.isclose(x, 0.5) and math.isclose(y, 0.5) and abs(skew) < 1e-12
    assert math.isclose(size, math.sqrt(40000 / (640 * 480)))
    # a parallelogram: UR at (300, 100), DR 100 px lower and 50 px right -> angle acos(-1/sqrt 5)
    det = _square_detection(cal, (200.0, 100.0), 100.0, skew_dx=50.0)
    skew = cal.get_parameters(det)[3]
    assert math.isclose(skew, 2 * abs(math.pi / 2 - math.acos(-1 / math.sqrt(5))))
    # a corner within 8 px of the edge: not a sample
    assert cal.get_parameters(_square_detection(cal, (5.0, 100.0), 100.0)) is None


def test_coverage_database_and_goodenough():
    board = Board.parse("chessboard:3x3", 0.03)
    cal = IntrinsicsCalibrator(board)
    cal.image_size = (640, 480)
    cal.add_detection(_square_detection(cal, (220.0, 140.0), 200.0), "a")
    cal.add_detection(_square_detection(cal, (221.0, 140.0), 200.0), "b")  # L1 distance < 0.2
    cov = cal.compute_goodenough()
    assert cov.n_samples == 1 and not cov.good_enough
    # x spread 0.7 needs samples at x = 0 and x = 1 ... build a grid of poses
    for k, (u, v, s, dx) in enumerate(
        [(10, 10, 150, 0), (470, 10, 150, 0), (10, 320, 150, 0), (470, 320, 150, 60), (100, 60, 300, 0), (300, 200, 120, 70)]
    ):
        cal.add_detection(_square_detection(cal, (u + 10.0, v + 10.0), s, dx), f"g{k}")
    cov = cal.compute_goodenough()
    db = np.asarray(cal.database())
    ref = [min((db[:, 0].max() - db[:, 0].min()) / 0.7, 1), min((db[:, 1].max() - db[:, 1].min()) / 0.7, 1),
           min(db[:, 2].max() / 0.4, 1), min(db[:, 3].max() / 0.5, 1)]  # fmt: skip
    assert np.allclose([cov.x, cov.y, cov.size, cov.skew], ref)
    assert cov.good_enough == all(r == 1.0 for r in ref)
    assert cov.as_dict().keys() == {"x", "y", "size", "skew"}


# ---------------------------------------------------------------------------- errors
def test_too_few_views(chess_files):
    with pytest.raises(CalibrationError, match=r"2 usable views .*board found in 2 of 2 images.*at least 3"):
        calibrate_intrinsics(chess_files[:2], CHESS, progress=False)


def test_board_found_in_no_image():
    blank = [np.full((480, 640), 200, np.uint8)] * 3
    with pytest.raises(CalibrationError, match=r"found in none of the 3 images \(view000, view001, view002\)"):
        calibrate_intrinsics(blank, CHESS, progress=False)
    with pytest.raises(CalibrationError, match="no images"):
        calibrate_intrinsics([], CHESS, progress=False)


def test_collinear_corners():
    cal = IntrinsicsCalibrator(CHARUCO)
    cal.image_size = (640, 480)
    ids = np.arange(4)  # the first row of ChArUco corners only: all on one line
    for k in range(4):
        uv = np.c_[100.0 + 50 * ids + 10 * k, np.full(4, 100.0 + 30 * k)]
        cal.add_detection(BoardDetection(uv, ids), f"row{k}")
    with pytest.raises(CalibrationError, match="too few in every view"):
        cal.calibrate()
    cal2 = IntrinsicsCalibrator(CHARUCO)
    cal2.image_size = (640, 480)
    ids = np.arange(0, 24, 4)  # the first column of corners: collinear
    for k in range(3):
        uv = np.c_[np.full(6, 200.0 + 20 * k), 100.0 + 40 * np.arange(6)]
        cal2.add_detection(BoardDetection(uv, ids), f"col{k}")
    with pytest.raises(CalibrationError, match="collinear"):
        cal2.calibrate()
    assert cal2.samples["col0"].problem.startswith("collinear corners")


def test_degenerate_poses():
    op = CHESS.object_points()
    cal = IntrinsicsCalibrator(CHESS)
    cal.image_size = (640, 480)
    for k in range(4):  # fronto-parallel, only shifted: the focal length is undetermined
        cal.add_detection(BoardDetection(op[:, :2] * 1000 + [100 + 20 * k, 100 + 10 * k], np.arange(54)), f"v{k}")
    with pytest.raises(CalibrationError, match="degenerate"):
        cal.calibrate()


def test_bad_inputs(tmp_path, chess_files):
    small = cv2.imread(str(chess_files[0]))[:240, :320]
    with pytest.raises(CalibrationInputError, match=r"view001 is 320x240 but view000 is 640x480"):
        calibrate_intrinsics([cv2.imread(str(chess_files[0])), small], CHESS, progress=False)
    with pytest.raises(DataMissingError, match="missing.jpg"):
        calibrate_intrinsics([tmp_path / "missing.jpg"], CHESS, progress=False)
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(b"not a jpeg")
    with pytest.raises(CalibrationInputError, match="junk.jpg"):
        calibrate_intrinsics([junk], CHESS, progress=False)
    with pytest.raises(CalibrationInputError, match="given twice"):
        calibrate_intrinsics([chess_files[0], chess_files[0]], CHESS, progress=False)
    for exc in (CalibrationError, CalibrationInputError):
        assert issubclass(exc, WorkbenchError)


def test_to_json_document(chess_result):
    doc = chess_result.to_json()
    assert {"rms", "K", "D", "image_size", "per_view", "rejected", "coverage"} <= doc.keys()
    assert np.asarray(doc["K"]).shape == (3, 3) and len(doc["D"]) == 5 and doc["image_size"] == [640, 480]
    assert doc["coverage"].keys() == {"x", "y", "size", "skew"} and doc["rejected"] == []


# ---------------------------------------------------------------------------- generated sessions
SESSION_BOARD = Board.parse("chessboard:9x6", square=0.06)


@pytest.fixture(scope="module", params=["plumb_bob", "equidistant"])
def session(request, tmp_path_factory):
    """A generated 15-view session (true camera in calib_truth.json) and its calibration."""
    import json

    from workbench.io.calibration import camera_from_camera_info_dict
    from workbench.sim import simulate_calibration_session

    model = request.param
    out = simulate_calibration_session(tmp_path_factory.mktemp(f"calib_{model}") / "session",
                                       SESSION_BOARD, 15, 0, camera_model=model, progress=False)
    truth = json.loads((out / "calib_truth.json").read_text())
    true_cam = camera_from_camera_info_dict(truth["camera"])
    files = [out / v["image"] for v in truth["views"]]
    result = calibrate_intrinsics(files, SESSION_BOARD, model=model, progress=False)
    return model, truth, true_cam, files, result


def _true_corners(view) -> tuple[np.ndarray, np.ndarray]:
    c = np.array([[np.nan, np.nan] if p is None else p for p in view["corners_px"]], dtype=float)
    ok = ~np.isnan(c[:, 0])
    return c, ok


def test_generated_session_intrinsics_within_0p3_percent(session):
    model, truth, true_cam, files, r = session
    assert r.camera.distortion_model == model == truth["camera"]["distortion_model"]
    assert len(r.per_view) >= 14 and all(why == "board not found" for why in r.rejected.values())
    for k in ("fx", "fy", "cx", "cy"):
        est, ref = getattr(r.camera, k), getattr(true_cam, k)
        assert abs(est - ref) < 0.003 * ref, (k, est, ref)


def test_generated_session_reprojects_true_corners(session):
    model, truth, true_cam, files, r = session
    op = SESSION_BOARD.object_points()
    with_poses, refit = [], []
    for view, f in zip(truth["views"], files, strict=True):
        if f.name not in r.T_cam_board:
            continue
        c, ok = _true_corners(view)
        # the estimated model with its estimated pose of the view
        T = r.T_cam_board[f.name]
        uv, _ = r.camera.project(op @ T[:3, :3].T + T[:3, 3])
        with_poses.append(np.linalg.norm(uv[ok] - c[ok], axis=1))
        # the estimated model with the pose OpenCV fits to the true corners
        K, D = r.camera.K, r.camera.D
        if model == "equidistant":
            xy = cv2.fisheye.undistortPoints(c[ok].reshape(-1, 1, 2), K, D)
            _, rv, tv = cv2.solvePnP(op[ok], xy, np.eye(3), None)
            proj = cv2.fisheye.projectPoints(op[ok].reshape(-1, 1, 3), rv, tv, K, D)[0]
        else:
            _, rv, tv = cv2.solvePnP(op[ok], c[ok], K, D)
            proj = cv2.projectPoints(op[ok], rv, tv, K, D)[0]
        refit.append(np.linalg.norm(proj.reshape(-1, 2) - c[ok], axis=1))
    for errs in (with_poses, refit):
        e = np.concatenate(errs)
        assert np.sqrt(np.mean(e**2)) < 0.1
