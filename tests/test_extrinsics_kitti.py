"""Targetless refine on KITTI 000001 + 000002 (one calibration): Tr_velo_to_cam is the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.camera.extrinsics import perturb_transform, transform_error
from workbench.camera.extrinsics_refine import refine_extrinsics
from workbench.cli import main
from workbench.io.kitti import read_kitti_frame

_CACHE: dict = {}


@pytest.fixture
def kitti_frames(shared_file):
    for i in ("000001", "000002"):
        for sub, ext in (("velodyne", "bin"), ("image_2", "png"), ("calib", "txt")):
            shared_file(f"kitti/training/{sub}/{i}.{ext}")
    root = shared_file("kitti/training/calib/000001.txt").parents[1]
    if "frames" not in _CACHE:  # read once for the module's tests
        _CACHE["frames"] = [read_kitti_frame(root, i) for i in (1, 2)]
    return root, _CACHE["frames"]


def test_kitti_refine_recovers_rotation(kitti_frames):
    _, frames = kitti_frames
    T_true = frames[0].T_cam_lidar
    rng = np.random.default_rng(5)
    w = rng.normal(size=3)
    t = rng.normal(size=3)
    x0 = np.r_[w / np.linalg.norm(w) * np.radians(1.5), t / np.linalg.norm(t) * 0.04]
    T0 = perturb_transform(T_true, x0)
    res = refine_extrinsics([(f.image, f.cloud) for f in frames], frames[0].camera, T0,
                            n_bootstrap=0)
    rot, trans, _ = transform_error(res.T_cam_lidar, T_true)
    rot0, trans0, _ = transform_error(T0, T_true)
    assert rot < 0.5 and rot < rot0 / 2, (rot0, rot)
    # the translation is weakly observed by two highway frames: it must not get worse
    assert trans < trans0 + 0.01, (trans0, trans)


def test_kitti_cli_reports_in_the_frame_of_tr_velo_to_cam(kitti_frames, capsys):
    root, frames = kitti_frames
    Tr = np.vstack([frames[0].calib.Tr_velo_to_cam, [0, 0, 0, 1]])
    rc = main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(root), "--frames",
               "000001,000002", "--json", "--no-export", "--bootstrap", "0"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), Tr)
    assert rot < 0.5 and trans < 0.05
    assert out["frames"] == ["000001", "000002"] and out["ms_per_frame"] > 0
    assert main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(root),
                 "--frames", "000000,000001", "--no-export"]) == 2
