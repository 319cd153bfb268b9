"""Targetless refine on KITTI 000001 + 000002 (one calibration): Tr_velo_to_cam is the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.camera.extrinsics import perturb_transform, transform_error
from workbench.camera.extrinsics_refine import refine_extrinsics
from workbench.cli import main
from workbench.io.kitti import read_kitti_frame

pytestmark = pytest.mark.slow  # make test-fast leaves these out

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


def _refined(frames, seed: int, **kwargs):
    """Refine from a seeded guess 1-2 degrees and 3-5 cm off KITTI's own Tr_velo_to_cam."""
    key = ("refined", seed, tuple(sorted(kwargs.items())))
    if key not in _CACHE:
        T_true = frames[0].T_cam_lidar
        rng = np.random.default_rng(seed)
        w = rng.normal(size=3)
        t = rng.normal(size=3)
        x0 = np.r_[w / np.linalg.norm(w) * np.radians(rng.uniform(1, 2)),
                   t / np.linalg.norm(t) * rng.uniform(0.03, 0.05)]
        T0 = perturb_transform(T_true, x0)
        res = refine_extrinsics([(f.image, f.cloud) for f in frames], frames[0].camera, T0,
                                seed=seed, **kwargs)
        _CACHE[key] = (T0, res)
    return _CACHE[key]


@pytest.mark.parametrize("seed", [100, 103])
def test_kitti_refine_with_reflectance_meets_the_target(kitti_frames, seed):
    # edges and the NID of LiDAR intensity against image grey: within 0.5 deg and 3 cm of
    # KITTI's own calibration, the real error within 3 sigma on every axis
    _, frames = kitti_frames
    T_true = frames[0].T_cam_lidar
    T0, res = _refined(frames, seed, nid_weight=10.0)
    rot, trans, x = transform_error(res.T_cam_lidar, T_true)
    assert rot < 0.5 and trans < 0.03, (rot, trans, x)
    sig = np.concatenate([np.radians(res.sigma_rot_deg), res.sigma_trans_m])
    assert np.all(np.abs(x) <= 3 * sig), (x, sig)
    assert res.details["held_axes"] == []


@pytest.mark.parametrize("seed", [100, 101])
def test_kitti_refine_edges_only(kitti_frames, seed):
    _, frames = kitti_frames
    T_true = frames[0].T_cam_lidar
    T0, res = _refined(frames, seed)
    rot, trans, x = transform_error(res.T_cam_lidar, T_true)
    rot0, _, _ = transform_error(T0, T_true)
    assert rot < 0.5 and rot < rot0 / 2, (rot0, rot)
    # the reported uncertainty brackets the real error on every axis (3 sigma) ...
    sig = np.concatenate([np.radians(res.sigma_rot_deg), res.sigma_trans_m])
    assert np.all(np.abs(x) <= 3 * sig), (x, sig)
    # ... and an axis off by more than the 3 cm target is named poorly constrained: two
    # frames (one on a highway, with a scan that is not motion-compensated) do not fix the
    # translation of the LiDAR to a few centimetres
    for name, err in zip(("trans_x", "trans_y", "trans_z"), x[3:], strict=True):
        assert abs(err) <= 0.03 or name in res.poorly_constrained, (name, err)


def test_kitti_cli_reports_in_the_frame_of_tr_velo_to_cam(kitti_frames, capsys):
    root, frames = kitti_frames
    Tr = np.vstack([frames[0].calib.Tr_velo_to_cam, [0, 0, 0, 1]])
    # edges only (cheap); exit 1 when the uncertainty names an axis poorly constrained (the
    # translation, edges only on these two frames), the estimate printed all the same
    rc = main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(root), "--frames",
               "000001,000002", "--json", "--no-export", "--bootstrap", "0", "--nid-weight",
               "0", "--quiet"])
    assert rc in (0, 1)
    out = json.loads(capsys.readouterr().out)
    rot, trans, _ = transform_error(np.array(out["T_cam_lidar"]), Tr)
    assert rot < 0.5 and trans < 0.05
    assert out["frames"] == ["000001", "000002"] and out["ms_per_frame"] > 0
    assert (rc == 1) == bool(out["poorly_constrained"]) and out["nid_weight"] == 0
    assert main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(root),
                 "--frames", "000000,000001", "--no-export"]) == 2


def _calib_file_T(path) -> np.ndarray:
    """``Tr_velo_to_cam`` read straight from a KITTI calib file (the truth, independently of
    workbench.io.kitti)."""
    for line in path.read_text().splitlines():
        if line.startswith("Tr_velo_to_cam:"):
            return np.vstack([np.array(line.split()[1:], dtype=float).reshape(3, 4),
                              [0, 0, 0, 1]])
    raise AssertionError(f"{path}: no Tr_velo_to_cam")


def test_kitti_cli_default_uses_the_reflectance_term(kitti_frames, tmp_path, capsys):
    # no --nid-weight: KITTI's clouds carry intensity, so "auto" is 10; from a guess 1-2
    # degrees and 3-5 cm off the calib file's Tr_velo_to_cam, back within 0.5 deg and 3 cm
    root, _ = kitti_frames
    Tr = _calib_file_T(root / "calib" / "000001.txt")
    rng = np.random.default_rng(102)
    w, t = rng.normal(size=3), rng.normal(size=3)
    x0 = np.r_[w / np.linalg.norm(w) * np.radians(rng.uniform(1, 2)),
               t / np.linalg.norm(t) * rng.uniform(0.03, 0.05)]
    T0 = perturb_transform(Tr, x0)
    out_dir = tmp_path / "calibration"
    rc = main(["calibrate", "extrinsics", "--method", "refine", "--kitti", str(root), "--frames",
               "000001,000002", "--init", " ".join(f"{v:.12g}" for v in T0[:3].ravel()),
               "--json", "--out", str(out_dir)])
    cap = capsys.readouterr()
    out = json.loads(cap.out)  # stdout is only the JSON; progress went to stderr
    assert "refine" in cap.err
    assert out["nid_weight"] == 10
    rot, trans, x = transform_error(np.array(out["T_cam_lidar"]), Tr)
    assert rot < 0.5 and trans < 0.03, (rot, trans, x)
    # the verdict follows the reported uncertainty: exit 1 and nothing exported when it names
    # an axis poorly constrained (the two frames' translation sigma is conservative)
    assert (rc == 1) == bool(out["poorly_constrained"]) and rc in (0, 1)
    assert out["exported"] == (rc == 0) == (out_dir / "lidar_camera.yaml").exists()
