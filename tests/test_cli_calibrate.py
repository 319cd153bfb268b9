"""``workbench calibrate intrinsics``: JSON, the files it writes read back by other readers,
exit codes."""

from __future__ import annotations

import glob
import json

import cv2
import numpy as np
import pytest
import yaml

from workbench.cli import build_parser, main
from workbench.cli.calibrate import SUBCOMMANDS


@pytest.fixture
def chess_glob(shared_file):
    folder = shared_file("opencv_calib/chessboard/left01.jpg").parent
    return str(folder / "left*.jpg")


@pytest.fixture
def published(shared_file):
    fs = cv2.FileStorage(str(shared_file("opencv_calib/chessboard/left_intrinsics.yml")), cv2.FILE_STORAGE_READ)
    K, rms = fs.getNode("camera_matrix").mat(), fs.getNode("avg_reprojection_error").real()
    fs.release()
    return K, rms


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_calibrate_group_registers_every_action():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    group = sub.choices["calibrate"]
    actions = next(a for a in group._actions if a.dest == "calibrate_command")
    assert "intrinsics" in SUBCOMMANDS and set(actions.choices) == set(SUBCOMMANDS)


def test_json_and_files(capsys, tmp_path, chess_glob, published):
    K_pub, rms_pub = published
    code, out, err = run(
        capsys, "calibrate", "intrinsics", "--images", chess_glob, "--board", "chessboard:9x6",
        "--square", "0.025", "--fix-aspect", "--out", str(tmp_path / "ost.yaml"),
        "--opencv", str(tmp_path / "cam.yml"), "--json", "--quiet",
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(out)
    assert {"rms", "K", "D", "image_size", "per_view", "rejected", "coverage"} <= doc.keys()
    K = np.array(doc["K"])
    assert K.shape == (3, 3) and len(doc["D"]) == 5 and doc["image_size"] == [640, 480]
    for i, j in ((0, 0), (0, 2), (1, 2)):
        assert abs(K[i, j] - K_pub[i, j]) < 0.005 * K_pub[i, j]
    assert abs(doc["rms"] - rms_pub) < 0.05
    assert len(doc["per_view"]) == 13 and max(doc["per_view"], key=doc["per_view"].get) == "left02.jpg"
    assert doc["rejected"] == [] and set(doc["coverage"]) == {"x", "y", "size", "skew"}
    # camera_info: a plain YAML loader with the ROS field names
    info = yaml.safe_load((tmp_path / "ost.yaml").read_text())
    assert info["image_width"] == 640 and info["image_height"] == 480
    assert info["distortion_model"] == "plumb_bob"
    assert np.allclose(np.reshape(info["camera_matrix"]["data"], (3, 3)), K, rtol=1e-12)
    assert np.allclose(info["distortion_coefficients"]["data"], doc["D"], rtol=1e-12)
    assert np.shape(info["projection_matrix"]["data"]) == (12,)
    # OpenCV FileStorage, read back by cv2.FileStorage
    fs = cv2.FileStorage(str(tmp_path / "cam.yml"), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    assert np.allclose(fs.getNode("camera_matrix").mat(), K, rtol=1e-12)
    assert np.allclose(fs.getNode("distortion_coefficients").mat().ravel(), doc["D"], rtol=1e-12)
    assert abs(fs.getNode("avg_reprojection_error").real() - doc["rms"]) < 1e-9
    assert int(fs.getNode("image_width").real()) == 640
    assert np.allclose(fs.getNode("per_view_reprojection_errors").mat().ravel(), list(doc["per_view"].values()))
    fs.release()
    assert sorted(doc["written"]) == sorted([str(tmp_path / "ost.yaml"), str(tmp_path / "cam.yml")])


def test_params_round_trip(capsys, tmp_path, chess_glob):
    from workbench.io.shared import shared_data_dir
    from workbench.params import ParamsFile, ProjectionParams, camera_from_projection_params

    src = shared_data_dir().parent / "reference" / "ai4di" / "launch_params.yaml"
    if not src.exists():
        pytest.skip(f"missing {src}")
    out_file = tmp_path / "params.yaml"
    code, out, err = run(
        capsys, "calibrate", "intrinsics", "--images", chess_glob, "--board", "chessboard:9x6",
        "--square", "0.025", "--fix-aspect", "--params", str(src), "--params-out", str(out_file),
        "--json", "--quiet",
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(out)
    before, after = ParamsFile.load(src), ParamsFile.load(out_file)
    changed = {path.rsplit(".", 1)[-1] for path, _, _ in before.diff(after)}
    assert changed == {"K", "D"}  # nothing else changed
    for ns in after.namespaces_with("projection_node"):
        p = after.node_params(ProjectionParams, ns)
        cam = camera_from_projection_params(p, 640, 480)
        assert np.allclose(cam.K, doc["K"], rtol=1e-12) and np.allclose(cam.D, doc["D"], rtol=1e-12)


def test_human_report_and_charuco(capsys, shared_file):
    folder = shared_file("opencv_calib/charuco/img_00.jpg").parent
    code, out, err = run(
        capsys, "calibrate", "intrinsics", "--images", str(folder), "--board",
        "charuco:5x7:DICT_6X6_250", "--square", "0.04", "--marker", "0.02", "--quiet",
    )  # fmt: skip
    assert code == 0, err
    assert "4 views used" in out and "RMS reprojection error" in out and "coverage" in out


def _blank_images(folder, n, size=(480, 640)):
    folder.mkdir(exist_ok=True)
    for k in range(n):
        cv2.imwrite(str(folder / f"b{k}.png"), np.full(size, 180, np.uint8))
    return str(folder / "*.png")


def test_exit_1_when_it_cannot_calibrate(capsys, tmp_path, chess_glob):
    out_file = tmp_path / "ost.yaml"
    code, out, err = run(capsys, "calibrate", "intrinsics", "--images", _blank_images(tmp_path / "b", 3),
                         "--board", "chessboard:9x6", "--square", "0.025", "--out", str(out_file), "--quiet")
    assert code == 1 and out == "" and len(err.strip().splitlines()) == 1
    assert "found in none of the 3 images" in err and not out_file.exists()
    two = chess_glob.replace("left*.jpg", "left0[12].jpg")
    code, out, err = run(capsys, "calibrate", "intrinsics", "--images", two, "--board", "chessboard:9x6",
                         "--square", "0.025", "--quiet")
    assert code == 1 and "at least 3 views" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--board", "chessboard:9"], "chessboard:COLSxROWS|charuco:COLSxROWS:DICT"),
        (["--board", "charuco:5x7:DICT_6X6_250"], "marker"),
        (["--board", "chessboard:9x6", "--model", "equidistant", "--fix-aspect"], "equidistant"),
        (["--board", "chessboard:9x6", "--model", "equidistant", "--params", "a", "--params-out", "b"], "plumb_bob"),
    ],
)
def test_exit_2_on_bad_arguments(capsys, chess_glob, extra, needle):
    code, out, err = run(capsys, "calibrate", "intrinsics", "--images", chess_glob, "--square", "0.025",
                         "--quiet", *extra)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and out == ""


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--board", "chessboard:9x6", "--params", "x.yaml"], "--params-out"),
        (["--board", "chessboard:9x6", "--model", "fisheye"], "invalid choice"),
        (["--board", "chessboard:9x6", "--square", "big"], "expected a number, got 'big'"),
        (["--board", "chessboard:9x6", "--square", "-1"], "expected a number > 0"),
    ],
)
def test_exit_2_from_argparse(capsys, chess_glob, extra, needle):
    assert main(["calibrate", "intrinsics", "--images", chess_glob, "--square", "0.025",
                 "--quiet", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_exit_2_on_bad_files(capsys, tmp_path, chess_glob):
    code, _, err = run(capsys, "calibrate", "intrinsics", "--images", str(tmp_path / "none*.jpg"),
                       "--board", "chessboard:9x6", "--square", "0.025", "--quiet")
    assert code == 2 and "no image files match" in err
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "a.jpg").write_bytes(b"not an image")
    code, _, err = run(capsys, "calibrate", "intrinsics", "--images", str(tmp_path / "junk" / "*.jpg"),
                       "--board", "chessboard:9x6", "--square", "0.025", "--quiet")
    assert code == 2 and "a.jpg" in err
    mixed = tmp_path / "mixed"
    _blank_images(mixed, 1, size=(240, 320))
    first = sorted(glob.glob(chess_glob))[0]
    (mixed / "a.jpg").write_bytes(open(first, "rb").read())
    code, _, err = run(capsys, "calibrate", "intrinsics", "--images", str(mixed), "--board", "chessboard:9x6",
                       "--square", "0.025", "--quiet")
    assert code == 2 and "320x240" in err and "640x480" in err
    code, _, err = run(capsys, "calibrate", "intrinsics", "--images", chess_glob, "--board", "chessboard:9x6",
                       "--square", "0.025", "--quiet", "--params", str(tmp_path / "nope.yaml"),
                       "--params-out", str(tmp_path / "o.yaml"))
    assert code == 2 and "nope.yaml" in err and not (tmp_path / "o.yaml").exists()


def test_bench_calibrate_runs(capsys, shared_file):
    shared_file("opencv_calib/chessboard/left01.jpg")
    code, out, err = run(capsys, "bench", "calibrate", "--repeat", "1", "--json", "--quiet")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc["stages"]) == {"total", "detect", "solve"} and doc["images"] == 13
    assert all(s["ours_ms"] > 0 and s["opencv_ms"] > 0 for s in doc["stages"].values())
    # same corners, same solver: the same RMS as OpenCV with cornerSubPix (window 11)
    assert abs(doc["rms"]["ours"] - doc["rms"]["opencv_subpix"]) < 1e-4
