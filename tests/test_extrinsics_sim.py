"""LiDAR-camera extrinsics on the scene generator's output (workbench.sim): a calibration
session (`workbench sim calib`) for the target and points methods and a recording with a camera
(`workbench sim --camera`) for the refine, through the Python API and the CLI.

The truth is the generator's own (``calib_truth.json`` / the recording's ground truth): the
T_cam_lidar it rendered and scanned with.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from workbench.camera import Board
from workbench.camera.extrinsics import (
    calibrate_extrinsics_points,
    perturb_transform,
    transform_error,
)
from workbench.camera.extrinsics_refine import refine_extrinsics
from workbench.camera.extrinsics_target import calibrate_extrinsics_target
from workbench.cli import main
from workbench.io.calibration import read_camera_info
from workbench.io.recording import Recording
from workbench.sim import make_scene, scan_with_labels, simulate, simulate_calibration_session

BOARD = Board.parse("chessboard:7x5", square=0.1)


def _bracketed(res, T_true, k: float = 3.0) -> None:
    x = transform_error(res.T_cam_lidar, T_true)[2]
    sig = np.concatenate([np.radians(res.sigma_rot_deg), res.sigma_trans_m])
    assert np.all(np.abs(x) <= k * sig), (x, sig)


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """Five board poses seen by the camera and the MID-70 (its 2 cm range noise)."""
    out = tmp_path_factory.mktemp("extr") / "session"
    return simulate_calibration_session(out, BOARD, 5, seed=1, supersample=1, progress=False)


@pytest.fixture(scope="module")
def session_data(session):
    truth = json.loads((session / "calib_truth.json").read_text())
    rec = Recording.open(session)
    cam = read_camera_info(session / "camera_info.yaml")
    views = [(rec.image(i), rec.cloud(i)) for i in range(rec.n_images)]
    return truth, cam, views


def test_target_method_on_a_calibration_session(session_data):
    truth, cam, views = session_data
    T_true = np.array(truth["T_cam_lidar"])
    res = calibrate_extrinsics_target(views, BOARD, cam)
    rot, trans, _ = transform_error(res.T_cam_lidar, T_true)
    assert rot < 0.2 and trans < 0.01, (rot, trans)
    assert len(res.frames) == 5 and not res.details["skipped"]
    _bracketed(res, T_true)


def test_points_method_on_a_calibration_session(session_data):
    # the pixels are the corners OpenCV finds in the images; the LiDAR points are the same
    # corners where the generator put the board, picked with 5 mm of noise
    truth, cam, views = session_data
    T_true = np.array(truth["T_cam_lidar"])
    rng = np.random.default_rng(0)
    uv, xyz = [], []
    for view, (img, _) in zip(truth["views"], views, strict=True):
        det = BOARD.detect(img)
        assert det is not None
        obj = BOARD.object_points()[np.asarray(det.ids, dtype=np.int64)]
        T_lb = np.array(view["T_lidar_board"])
        uv.append(np.asarray(det.corners, dtype=np.float64).reshape(-1, 2))
        xyz.append(obj @ T_lb[:3, :3].T + T_lb[:3, 3] + rng.normal(0, 0.005, obj.shape))
    res = calibrate_extrinsics_points(np.concatenate(uv), np.concatenate(xyz), cam)
    rot, trans, _ = transform_error(res.T_cam_lidar, T_true)
    assert rot < 0.2 and trans < 0.01, (rot, trans)
    _bracketed(res, T_true)


def test_cli_target_on_the_session_folder(session, tmp_path, capsys):
    T_true = np.array(json.loads((session / "calib_truth.json").read_text())["T_cam_lidar"])
    rc = main(["calibrate", "extrinsics", "--method", "target", str(session), "--board",
               BOARD.spec, "--square", "0.1", "--json", "--out", str(tmp_path / "calibration")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), T_true)
    assert rot < 0.2 and trans < 0.01, (rot, trans)
    assert len(out["frames"]) == 5 and len(out["sigma_rot_deg"]) == 3
    assert (tmp_path / "calibration" / "lidar_camera.yaml").exists()


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """Three frames of the default room scene, a 64-beam spinning LiDAR and a camera."""
    out = tmp_path_factory.mktemp("extr") / "rec"
    return simulate(out, frames=3, seed=7, lidar="hdl64", camera="plumb_bob", supersample=1,
                    progress=False)


def _rec_truth(rec_dir: Path) -> np.ndarray:
    return np.array(json.loads((rec_dir / "ground_truth.json").read_text())["camera"]
                    ["T_cam_lidar"])


def _guess(T_true: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = rng.normal(size=3)
    t = rng.normal(size=3)
    return perturb_transform(T_true, np.r_[w / np.linalg.norm(w) * np.radians(2.0),
                                           t / np.linalg.norm(t) * 0.05])


def _refined(rec_dir: Path, n_frames: int):
    """The truth, guess 0 and the refine (rendered-scene options) on a recording's pairs."""
    rec = Recording.open(rec_dir)
    cam = read_camera_info(rec.camera_path)
    T_true = _rec_truth(rec_dir)
    frames = [(rec.image(ii), rec.cloud(ci)) for ci, ii, _ in rec.pair_frames().pairs]
    assert len(frames) == n_frames
    T0 = _guess(T_true, 0)
    return T_true, T0, refine_extrinsics(frames, cam, T0, seed=0, **RENDERED)


@pytest.fixture(scope="module")
def rec_refined(recording):
    return _refined(recording, 3)


#: The refine's options for a rendered room: its crates and walls differ in colour more than
#: in brightness (colour edges), the crate tops fix the height (edges between scan lines), and
#: its LiDAR intensity has no texture (intensity steps of 6 noise sigmas, not 4).
RENDERED = {"colour": True, "across_weight": 1.0, "edge_kwargs": {"intensity_factor": 6.0}}


def test_refine_on_a_recording_brackets_and_flags(rec_refined):
    # three frames of one room (only the people move): better than the guess, the real error
    # within 3 sigma, and an axis off by more than 2 cm named poorly constrained
    T_true, T0, res = rec_refined
    rot, trans, x = transform_error(res.T_cam_lidar, T_true)
    rot0, _, _ = transform_error(T0, T_true)
    assert rot < rot0 / 2, (rot0, rot)
    _bracketed(res, T_true)
    for name, err in zip(("trans_x", "trans_y", "trans_z"), x[3:], strict=True):
        assert abs(err) <= 0.02 or name in res.poorly_constrained, (name, err)


#: A targetless calibration drive: the sensor weaves down the room facing the objects (heading
#: fixed), one frame every 1.2 m; the same as ``workbench sim DIR --lidar hdl64 --camera
#: plumb_bob --frames 10 --rate 0.5 --path "1,0;3,1.2;5,-1.2;7,1.2;9,-1.2;11,0" --speed 0.6
#: --heading fixed``.
DRIVE = "1,0;3,1.2;5,-1.2;7,1.2;9,-1.2;11,0"


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    from workbench.sim.path import SensorPath, parse_waypoints

    out = tmp_path_factory.mktemp("extr") / "drive"
    return simulate(out, frames=10, seed=7, lidar="hdl64", camera="plumb_bob", supersample=1,
                    rate_hz=0.5, progress=False,
                    path=SensorPath(parse_waypoints(DRIVE), speed=0.6, heading="fixed"))


@pytest.fixture(scope="module")
def drive_refined(drive):
    return _refined(drive, 10)


def test_refine_on_a_calibration_drive_meets_the_target(drive_refined):
    # ten frames from places 1.2 m apart: from 2 degrees and 5 cm off back within 0.3 degrees
    # and 2 cm, every axis constrained, the real error within 3 sigma
    T_true, T0, res = drive_refined
    rot, trans, _ = transform_error(res.T_cam_lidar, T_true)
    assert transform_error(T0, T_true)[:2] == pytest.approx((2.0, 0.05))
    assert rot < 0.3 and trans < 0.02, (rot, trans)
    assert res.details["held_axes"] == []
    _bracketed(res, T_true)


def test_cli_refine_on_the_recording_folder(recording, capsys):
    T_true = _rec_truth(recording)
    T0 = _guess(T_true, 1)
    init = " ".join(f"{v:.12g}" for v in T0[:3].ravel())
    rc = main(["calibrate", "extrinsics", "--method", "refine", str(recording), "--init", init,
               "--json", "--no-export", "--bootstrap", "2", "--colour-edges",
               "--across-weight", "1", "--intensity-factor", "6", "--nid-weight", "0",
               "--quiet"])
    # the verdict (exit 1 when an axis is poorly constrained) follows the uncertainty; this
    # test checks the estimate: the generated room's intensity has no texture (no NID term)
    assert rc in (0, 1)
    out = json.loads(capsys.readouterr().out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), T_true)
    rot0, trans0, _ = transform_error(T0, T_true)
    assert rot < rot0 / 2, (rot0, rot)
    assert len(out["frames"]) == 3 and out["ms_per_frame"] > 0
    assert (rc == 1) == bool(out["poorly_constrained"]) and not out["exported"]


def test_textured_lidar_intensity_follows_the_camera_albedo():
    # the same rays and noise draws with and without the texture: on a wall the return is
    # dimmed by the skirting board's 0.55 below 10 cm (the albedo factor the camera renders
    # there) and by about nothing above it (plaster within +-5 %); objects keep their own
    scene = make_scene(7)
    plain, lab0 = scan_with_labels(scene, 0.0, "hdl64", np.random.default_rng(0))
    tex, lab1 = scan_with_labels(scene, 0.0, "hdl64", np.random.default_rng(0), textured=True)
    assert len(tex) > 0.9 * len(plain)
    assert not np.array_equal(plain.fields["intensity"], tex.fields["intensity"])
    # match the points of the two scans (a return lost by the change of strength drops out)
    key0 = {tuple(p): i for i, p in enumerate(np.asarray(plain.points))}
    pairs = np.array([(key0[tuple(p)], j) for j, p in enumerate(np.asarray(tex.points))
                      if tuple(p) in key0])
    i0, i1 = pairs[:, 0], pairs[:, 1]
    assert len(pairs) > 0.9 * len(tex)
    assert np.array_equal(lab0[i0], lab1[i1])
    I0 = plain.fields["intensity"][i0].astype(np.float64)
    I1 = tex.fields["intensity"][i1].astype(np.float64)
    T = scene.mount.T_room_lidar
    q = np.asarray(tex.points, dtype=np.float64)[i1] @ T[:3, :3].T + T[:3, 3]
    bright = I0 > 60  # well above the noise and rounding
    obj = lab1[i1] >= 0
    assert obj.any() and np.abs(I1[obj] - I0[obj]).max() <= 1e-9
    wall = (lab1[i1] < 0) & (q[:, 2] > 0.02) & bright
    low, high = wall & (q[:, 2] < 0.09), wall & (q[:, 2] > 0.11)
    assert low.sum() > 50 and high.sum() > 50, (low.sum(), high.sum())
    assert abs(np.median(I1[low] / I0[low]) - 0.55) < 0.02
    assert abs(np.median(I1[high] / I0[high]) - 1.0) < 0.05


def test_textured_lidar_intensity_on_a_board_is_its_black_and_white():
    # a chessboard 2 m ahead of the LiDAR, facing it: with the texture its returns are the
    # printed face's black (albedo 0.04) and white (0.92) instead of the plate's uniform 0.7
    from workbench.sim.calib_session import BOARD_TRACK_ID, SESSION_MOUNT, SESSION_ROOM
    from workbench.sim.scene import BoardPlacement, Scene

    T_lidar_board = np.eye(4)
    T_lidar_board[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # face towards the sensor
    T_lidar_board[:3, 3] = (2.0, 0.3, 0.3)
    plate = BoardPlacement(T_room_board=SESSION_MOUNT.T_room_lidar @ T_lidar_board,
                           spec=BOARD.spec, square=BOARD.square, marker=BOARD.marker,
                           track_id=BOARD_TRACK_ID, reflectivity=0.7)
    scene = Scene(room=SESSION_ROOM, mount=SESSION_MOUNT, seed=1, boards=(plate,))
    plain, lab0 = scan_with_labels(scene, 0.0, "hdl64", np.random.default_rng(0))
    tex, lab1 = scan_with_labels(scene, 0.0, "hdl64", np.random.default_rng(0), textured=True)
    assert np.array_equal(plain.points, tex.points)  # nothing this bright is lost
    on = lab0 == BOARD_TRACK_ID
    assert on.sum() > 1000
    ratio = tex.fields["intensity"][on] / plain.fields["intensity"][on]
    black = np.abs(ratio - 0.04 / 0.7) < 0.03
    white = np.abs(ratio - 0.92 / 0.7) < 0.03
    assert black.mean() > 0.25 and white.mean() > 0.25 and (black | white).mean() > 0.9


@pytest.mark.parametrize("flag, value", [("--across-weight", "-1"), ("--intensity-factor", "0"),
                                         ("--nid-weight", "-1")])
def test_cli_refine_rejects_bad_edge_options(recording, capsys, flag, value):
    T0 = _guess(_rec_truth(recording), 1)
    init = " ".join(f"{v:.12g}" for v in T0[:3].ravel())
    rc = main(["calibrate", "extrinsics", "--method", "refine", str(recording), "--init", init,
               "--no-export", flag, value])
    assert rc == 2
    assert flag in capsys.readouterr().err
