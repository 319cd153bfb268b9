"""`workbench calibrate extrinsics` and the export files (static transform, URDF, YAML)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import yaml

from workbench.camera.extrinsics import ExtrinsicsResult, transform_error
from workbench.cli import main
from workbench.io.calibration import write_camera_info
from workbench.io.extrinsics import (
    T_cam_lidar_from_static_transform,
    T_cam_lidar_from_urdf_joint,
    export_extrinsics,
    read_correspondences,
    read_extrinsics_yaml,
    static_transform_line,
)

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_extrinsics import _camera, _pairs, _truth  # noqa: E402


def _result():
    return ExtrinsicsResult(T_cam_lidar=_truth(), residual=0.4, residual_unit="px",
                            covariance=np.diag([1e-6] * 3 + [1e-4] * 3), frames=["a"],
                            method="points")


def test_exports_read_back(tmp_path):
    T = _truth()
    line = static_transform_line(T, "livox_frame", "camera_link")
    assert line.split()[6:] == ["livox_frame", "camera_link"]
    np.testing.assert_allclose(T_cam_lidar_from_static_transform(line), T, atol=1e-9)
    paths = export_extrinsics(_result(), tmp_path / "calibration")
    np.testing.assert_allclose(
        T_cam_lidar_from_static_transform(paths["static_transform"].read_text()), T, atol=1e-9)
    np.testing.assert_allclose(T_cam_lidar_from_urdf_joint(paths["urdf"].read_text()), T,
                               atol=1e-9)
    doc = read_extrinsics_yaml(paths["yaml"])
    np.testing.assert_allclose(doc["T_cam_lidar"], T, atol=1e-12)
    assert yaml.safe_load(paths["yaml"].read_text())["sigma_trans_m"] == pytest.approx([0.01] * 3)


def test_static_transform_is_the_camera_pose_in_ros_body_frames():
    # camera body 0.1 m forward and 0.2 m left of the LiDAR, yawed 90 degrees (looking left)
    line = "0.1 0.2 0 1.5707963267948966 0 0 lidar camera_link"
    T = T_cam_lidar_from_static_transform(line)
    # a LiDAR point 3 m to the left of the camera is straight ahead in the optical frame
    p = T[:3, :3] @ np.array([0.1, 3.2, 0.0]) + T[:3, 3]
    np.testing.assert_allclose(p, [0, 0, 3.0], atol=1e-12)


def test_correspondence_files(tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_text("# picked\nu,v,x,y,z\n1,2,3,4,5\n6,7,8,9,10\n")
    uv, xyz = read_correspondences(csv)
    assert uv.tolist() == [[1, 2], [6, 7]] and xyz[1].tolist() == [8, 9, 10]
    js = tmp_path / "p.json"
    js.write_text(json.dumps({"pairs": [{"uv": [1, 2], "xyz": [3, 4, 5]}]}))
    assert read_correspondences(js)[1].tolist() == [[3, 4, 5]]
    bad = tmp_path / "b.csv"
    bad.write_text("a,b\n1,2\n")
    from workbench.io.extrinsics import ExtrinsicsFileError

    with pytest.raises(ExtrinsicsFileError, match="u,v,x,y,z"):
        read_correspondences(bad)


def test_cli_points_json(tmp_path, capsys):
    uv, pl = _pairs(20, 3)
    f = tmp_path / "pairs.csv"
    f.write_text("u,v,x,y,z\n" + "\n".join(",".join(f"{v:.9f}" for v in [*a, *b])
                                           for a, b in zip(uv, pl, strict=False)))
    cam = tmp_path / "cam.yaml"
    write_camera_info(cam, _camera())
    rc = main(["calibrate", "extrinsics", "--method", "points", "--pairs", str(f), "--camera",
               str(cam), "--json", "--out", str(tmp_path / "calibration")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert {"T_cam_lidar", "residual", "sigma_rot_deg", "sigma_trans_m", "frames",
            "poorly_constrained"} <= set(out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), _truth())
    assert rot < 0.2 and trans < 0.01
    assert (tmp_path / "calibration" / "lidar_camera.yaml").exists()


def test_cli_errors(tmp_path, capsys):
    uv, pl = _pairs(4, 3)
    f = tmp_path / "pairs.csv"
    f.write_text("u,v,x,y,z\n" + "\n".join(",".join(map(str, [*a, *b])) for a, b in zip(uv, pl, strict=False)))
    cam = tmp_path / "cam.yaml"
    write_camera_info(cam, _camera())
    args = ["calibrate", "extrinsics", "--method", "points", "--camera", str(cam), "--no-export"]
    assert main(args + ["--pairs", str(f)]) == 1
    assert "need at least 6 correspondences, got 4" in capsys.readouterr().err
    assert main(args + ["--pairs", str(tmp_path / "missing.csv")]) == 2
    assert main(args) == 2
    assert main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(tmp_path),
                 "--frames", "1", "--init", "1 2 3"]) == 2


def _far_pairs(tmp_path):
    """Pairs 30-40 m away with 0.5 px noise: they fix the rotation, not the translation."""
    rng = np.random.default_rng(5)
    cam, T = _camera(), _truth()
    uv_true = np.column_stack([rng.uniform(20, 620, 12), rng.uniform(20, 460, 12)])
    pc = cam.unproject(uv_true) * rng.uniform(30.0, 40.0, 12)[:, None]
    pl = (pc - T[:3, 3]) @ T[:3, :3]
    uv = cam.project(pc)[0] + rng.normal(0, 0.5, (12, 2))
    f = tmp_path / "far.csv"
    f.write_text("u,v,x,y,z\n" + "\n".join(",".join(f"{v:.9f}" for v in [*a, *b])
                                           for a, b in zip(uv, pl, strict=True)))
    cam_file = tmp_path / "cam.yaml"
    write_camera_info(cam_file, cam)
    return f, cam_file


def test_cli_poorly_constrained_exits_1_and_exports_nothing(tmp_path, capsys):
    f, cam = _far_pairs(tmp_path)
    out_dir = tmp_path / "calibration"
    args = ["calibrate", "extrinsics", "--method", "points", "--pairs", str(f), "--camera",
            str(cam), "--json", "--out", str(out_dir)]
    assert main(args) == 1
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["poorly_constrained"] and not out["exported"]
    assert all(a.startswith("trans_") for a in out["poorly_constrained"])
    assert "poorly constrained: nothing exported" in cap.err
    assert "at several distances" in cap.err  # what data would fix it
    assert not out_dir.exists() or not any(out_dir.iterdir())
    assert main(args + ["--force"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["exported"] and (out_dir / "lidar_camera.yaml").exists()


def test_cli_binary_pairs_file_is_one_line_error(tmp_path, capsys):
    f = tmp_path / "pairs.csv"
    f.write_bytes(bytes(range(256)) * 8)
    cam = tmp_path / "cam.yaml"
    write_camera_info(cam, _camera())
    assert main(["calibrate", "extrinsics", "--method", "points", "--pairs", str(f), "--camera",
                 str(cam), "--no-export"]) == 2
    err = capsys.readouterr().err
    assert "not a text file" in err and len(err.strip().splitlines()) == 1
    from workbench.io.extrinsics import ExtrinsicsFileError

    with pytest.raises(ExtrinsicsFileError, match="u,v,x,y,z"):
        read_correspondences(f)
