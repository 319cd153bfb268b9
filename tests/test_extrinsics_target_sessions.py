"""The target method on generated calibration sessions (``workbench sim calib``): each ends
within 0.3 degrees and 1 cm of the generator's own T_cam_lidar (``calib_truth.json``) or says
why not (ExtrinsicsError; the CLI exits 1 and exports nothing); the README's session
(chessboard 9x6 of 0.06 m squares, 15 views, seed 0) through the CLI; its board corners as the
pairs file of the points method (``workbench calibrate pairs``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from workbench.camera import Board
from workbench.camera.extrinsics import ExtrinsicsError, transform_error
from workbench.camera.extrinsics_target import calibrate_extrinsics_target
from workbench.cli import main
from workbench.io.calibration import read_camera_info
from workbench.io.recording import Recording
from workbench.sim import simulate_calibration_session

#: (board, square m, views, seed): both boards, both squares, both view counts, five seeds
SESSIONS = [("chessboard:9x6", 0.06, 5, 1), ("chessboard:7x5", 0.1, 5, 0),
            ("chessboard:7x5", 0.06, 15, 2), ("chessboard:9x6", 0.1, 5, 3),
            ("chessboard:7x5", 0.06, 5, 7)]


def _truth(session: Path) -> np.ndarray:
    return np.array(json.loads((session / "calib_truth.json").read_text())["T_cam_lidar"])


@pytest.mark.parametrize("spec, square, views, seed", SESSIONS)
def test_target_on_generated_sessions(tmp_path, spec, square, views, seed):
    board = Board.parse(spec, square=square)
    s = simulate_calibration_session(tmp_path / "s", board, views, seed=seed, supersample=1,
                                     progress=False)
    rec = Recording.open(s)
    frames = [(rec.image(i), rec.cloud(c)) for c, i, _ in rec.pair_frames().pairs]
    try:
        res = calibrate_extrinsics_target(frames, board, read_camera_info(s / "camera_info.yaml"))
    except ExtrinsicsError as exc:  # allowed, with its reason
        assert "target method:" in str(exc)
        return
    rot, trans, _ = transform_error(res.T_cam_lidar, _truth(s))
    assert rot < 0.3 and trans < 0.01, (rot, trans, res.details["skipped"])


@pytest.fixture(scope="module")
def readme_session(tmp_path_factory) -> Path:
    """The README's session: chessboard 9x6 of 0.06 m squares, 15 views, the default seed."""
    out = tmp_path_factory.mktemp("readme") / "session"
    return simulate_calibration_session(out, Board.parse("chessboard:9x6", square=0.06), 15,
                                        seed=0, progress=False)


README_ARGS = ["--board", "chessboard:9x6", "--square", "0.06"]


def test_readme_session_through_the_cli(readme_session, tmp_path, capsys):
    out_dir = tmp_path / "calibration"
    rc = main(["calibrate", "extrinsics", "--method", "target", str(readme_session),
               *README_ARGS, "--json", "--out", str(out_dir)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    out = json.loads(cap.out)  # stdout is pure JSON; the progress bar went to stderr
    assert "target views" in cap.err
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), _truth(readme_session))
    assert rot < 0.3 and trans < 0.01, (rot, trans)
    assert out["poorly_constrained"] == [] and out["exported"]
    assert (out_dir / "lidar_camera.yaml").exists()
    # --quiet: no progress bar
    assert main(["calibrate", "extrinsics", "--method", "target", str(readme_session),
                 *README_ARGS, "--json", "--no-export", "--quiet"]) == 0
    assert "target views" not in capsys.readouterr().err


def test_too_few_views_exit_1_and_export_nothing(readme_session, tmp_path, capsys):
    out_dir = tmp_path / "calibration"
    rc = main(["calibrate", "extrinsics", "--method", "target", str(readme_session),
               *README_ARGS, "--frames", "0,1", "--out", str(out_dir), "--quiet"])
    assert rc == 1
    assert "need at least 3 board poses, got 2" in capsys.readouterr().err
    assert not out_dir.exists() or not any(out_dir.iterdir())


def test_pairs_file_from_the_session_gives_the_points_method(readme_session, tmp_path, capsys):
    # the corners laid into the board's fitted LiDAR outline are good to about a centimetre
    # (views whose outline the LiDAR's field of view cuts are left out): measured 0.23 degrees
    # and 0.9 cm on this session (0.2-1.6 degrees, 0.5-2.2 cm over nine sessions)
    pairs = tmp_path / "pairs.csv"
    assert main(["calibrate", "pairs", str(readme_session), *README_ARGS, "--out", str(pairs),
                 "--json", "--quiet"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["pairs"] == 54 * len(info["views"]) and len(info["views"]) >= 10
    rc = main(["calibrate", "extrinsics", "--method", "points", str(readme_session), "--pairs",
               str(pairs), "--json", "--no-export", "--force"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), _truth(readme_session))
    assert rot < 0.5 and trans < 0.015, (rot, trans)
