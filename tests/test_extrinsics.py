"""LiDAR-camera extrinsics on generated data with a known T_cam_lidar: points, target, refine.

Every scene is built here from a CameraModel and known transforms (projected 3D points, a
rendered board and ray-cast LiDAR scans), so the truth is independent of the code under test.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_hex

from workbench.camera import Board, CameraModel
from workbench.camera.extrinsics import (
    ExtrinsicsError,
    calibrate_extrinsics_points,
    perturb_transform,
    transform_error,
)
from workbench.camera.extrinsics_refine import lidar_edge_points, nid, refine_extrinsics
from workbench.camera.extrinsics_target import calibrate_extrinsics_target
from workbench.geometry import invert_transform, make_transform, rpy_to_matrix
from workbench.types import Cloud
from workbench.viz import plot_refine_frames

#: optical <- ROS body: (X, Y, Z) = (-y, -z, x)
R_OPT_BODY = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])


def _camera(model: str = "plumb_bob") -> CameraModel:
    K = [[520.0, 0, 322.0], [0, 518.0, 243.0], [0, 0, 1]]
    D = [-0.12, 0.05, 0.0004, -0.0003, 0.0] if model == "plumb_bob" else [0.02, -0.01, 0.003,
                                                                          -0.001]
    return CameraModel(K=K, D=D, width=640, height=480, distortion_model=model)


def _truth() -> np.ndarray:
    R = rpy_to_matrix(np.radians(0.7), np.radians(-2.0), np.radians(1.3))  # body rotation
    T_body_lidar = make_transform(R.T, [0.06, -0.11, -0.08])
    return make_transform(R_OPT_BODY) @ T_body_lidar


def _bracketed(res, T_true, k: float = 3.0) -> None:
    """The real error on every axis is within k sigma."""
    x = transform_error(res.T_cam_lidar, T_true)[2]
    sig = np.concatenate([np.radians(res.sigma_rot_deg), res.sigma_trans_m])
    assert np.all(np.abs(x) <= k * sig + 1e-12), (x, sig)


# ----------------------------------------------------------------------------- points
def _pairs(n: int, seed: int, noise_px: float = 0.3, cam=None, T=None):
    rng = np.random.default_rng(seed)
    cam = cam or _camera()
    T = _truth() if T is None else T
    uv_true = np.column_stack([rng.uniform(20, 620, n), rng.uniform(20, 460, n)])
    rays = cam.unproject(uv_true)
    pc = rays * rng.uniform(2.0, 12.0, n)[:, None]
    pl = (pc - T[:3, 3]) @ T[:3, :3]
    uv = cam.project(pc)[0] + rng.normal(0, noise_px, (n, 2))
    return uv, pl


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_points_method_recovers_the_truth(model):
    cam = _camera(model)
    uv, pl = _pairs(30, 1, cam=cam)
    uv[:3] += 40.0  # three mis-picked pairs: RANSAC must reject them
    res = calibrate_extrinsics_points(uv, pl, cam)
    rot, trans, _ = transform_error(res.T_cam_lidar, _truth())
    assert rot < 0.2 and trans < 0.01, (rot, trans)
    assert not res.details["inliers"][:3].any() and res.details["inliers"][3:].all()
    assert 0.15 < res.residual < 0.6  # noise 0.3 px per coordinate -> RMS of 2D error ~0.42
    assert res.residual_unit == "px" and res.method == "points"
    assert res.sigma_rot_deg.shape == (3,) and res.sigma_trans_m.shape == (3,)


def test_points_sigma_brackets_the_error_over_seeds():
    misses = 0
    for seed in range(10):
        uv, pl = _pairs(12, 100 + seed, noise_px=0.5)
        res = calibrate_extrinsics_points(uv, pl, _camera())
        x = transform_error(res.T_cam_lidar, _truth())[2]
        sig = np.concatenate([np.radians(res.sigma_rot_deg), res.sigma_trans_m])
        misses += int(np.any(np.abs(x) > 3 * sig))
    assert misses <= 1


def test_points_errors():
    uv, pl = _pairs(5, 2)
    with pytest.raises(ExtrinsicsError, match="need at least 6 correspondences, got 5"):
        calibrate_extrinsics_points(uv, pl, _camera())
    line = np.outer(np.linspace(2, 8, 8), [1.0, 0.2, 0.1])
    uvl = np.column_stack([np.linspace(10, 600, 8), np.linspace(10, 400, 8)])
    with pytest.raises(ExtrinsicsError, match="collinear"):
        calibrate_extrinsics_points(uvl, line, _camera())


# ----------------------------------------------------------------------------- target
_RAYS: dict = {}


def _render_board(cam: CameraModel, board: Board, T_cam_board: np.ndarray, margin: float
                  ) -> np.ndarray:
    """Image of the board (grey 90 background): each pixel is the mean of 2x2 rays meeting the
    board plane (anti-aliased, so that corner detection is not biased by the rendering)."""
    ppm = 2000.0
    tex, (ox, oy) = board.render(ppm, margin=margin)
    k = 2
    key = (id(cam), k)
    if key not in _RAYS:  # the same rays for every pose
        off = (np.arange(k) + 0.5) / k - 0.5
        u, v = np.meshgrid(np.arange(cam.width * k) / k + off[0], np.arange(cam.height * k) / k
                           + off[0])
        _RAYS.clear()
        _RAYS[key] = cam.unproject(np.column_stack([u.ravel(), v.ravel()]))
    rays = _RAYS[key]
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    n = R[:, 2]
    s = (n @ t) / (rays @ n)
    b = (rays * s[:, None] - t) @ R
    j = np.floor((b[:, 0] - ox) * ppm).astype(np.int64)
    i = np.floor((b[:, 1] - oy) * ppm).astype(np.int64)
    ok = (s > 0) & (j >= 0) & (j < tex.shape[1]) & (i >= 0) & (i < tex.shape[0])
    img = np.full(len(rays), 90.0)
    img[ok] = tex[i[ok], j[ok]]
    img = img.reshape(cam.height, k, cam.width, k).mean(axis=(1, 3))
    return np.rint(img).astype(np.uint8)


def _lidar_scan(T_lidar_board: np.ndarray, outline: np.ndarray, seed: int,
                noise: float = 0.004) -> np.ndarray:
    """A 0.2-degree ray grid hitting the board (inside its outline) or a wall at x = 7 m."""
    az, el = np.meshgrid(np.radians(np.arange(-35, 35, 0.2)), np.radians(np.arange(-18, 18, 0.25)))
    d = np.column_stack([np.cos(el.ravel()) * np.cos(az.ravel()),
                         np.cos(el.ravel()) * np.sin(az.ravel()), np.sin(el.ravel())])
    R, t = T_lidar_board[:3, :3], T_lidar_board[:3, 3]
    n = R[:, 2]
    s = (n @ t) / (d @ n)
    b = (d * s[:, None] - t) @ R
    x0, y0 = outline[:, :2].min(axis=0)
    x1, y1 = outline[:, :2].max(axis=0)
    on_board = (s > 0) & (b[:, 0] >= x0) & (b[:, 0] <= x1) & (b[:, 1] >= y0) & (b[:, 1] <= y1)
    s_wall = 7.0 / d[:, 0]
    rng_ = np.where(on_board, s, s_wall)
    rng_ = rng_ + np.random.default_rng(seed).normal(0, noise, len(rng_))
    return d * rng_[:, None]


BOARD = Board.parse("chessboard:7x5", square=0.1)
POSES = [  # board pose in the camera's body frame: (x forward, y left, z up), roll pitch yaw deg
    ((2.6, 0.3, 0.0), (0, 0, 25)), ((2.8, -0.4, 0.2), (10, 20, -20)), ((3.0, 0.0, -0.1), (-15, -15, 5)),
    ((2.4, 0.5, 0.3), (20, 10, 35)), ((3.2, -0.3, -0.2), (0, -25, -30)),
]


def _T_cam_board(pos, rpy) -> np.ndarray:
    """Board facing the camera (board z towards the camera), centred at ``pos`` (body frame)."""
    # board axes in the body frame facing the camera: x -> -y (right), y -> -z (down), z -> -x
    R_face = np.array([[0.0, 0, -1], [-1, 0, 0], [0, -1, 0]])
    R_body = rpy_to_matrix(*np.radians(rpy)) @ R_face
    x0, y0, x1, y1 = BOARD.extent()
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0])
    T_body_board = make_transform(R_body, np.asarray(pos) - R_body @ c)
    return make_transform(R_OPT_BODY) @ T_body_board


_CAM = _camera()


def _target_views(poses, seed: int = 0):
    cam = _CAM
    T = _truth()
    views = []
    for k, (pos, rpy) in enumerate(poses):
        Tcb = _T_cam_board(pos, rpy)
        img = _render_board(cam, BOARD, Tcb, BOARD.square)
        scan = _lidar_scan(invert_transform(T) @ Tcb, BOARD.outline(BOARD.square), seed + k)
        views.append((img, Cloud(scan)))
    return cam, views


@pytest.fixture(scope="module")
def target_views():
    return _target_views(POSES)


def test_target_method_recovers_the_truth(target_views):
    cam, views = target_views
    res = calibrate_extrinsics_target(views, BOARD, cam)
    rot, trans, _ = transform_error(res.T_cam_lidar, _truth())
    assert rot < 0.2 and trans < 0.01, (rot, trans)
    assert res.frames == ["0", "1", "2", "3", "4"] and res.method == "target"
    assert res.residual < 0.01 and res.residual_unit == "m"
    assert max(res.details["pnp_px"].values()) < 0.5
    _bracketed(res, _truth())


def test_target_errors(target_views):
    cam, views = target_views
    with pytest.raises(ExtrinsicsError, match="need at least 3 board poses, got 1"):
        calibrate_extrinsics_target(views[:1], BOARD, cam)
    blank = (np.full((480, 640), 90, np.uint8), views[1][1])
    with pytest.raises(ExtrinsicsError, match="not found in the image"):
        calibrate_extrinsics_target([views[0], blank, views[2]], BOARD, cam)
    parallel = [((2.6 + 0.2 * k, 0.3 - 0.2 * k, 0.1 * k), (0, 0, 25)) for k in range(3)]
    cam, pviews = _target_views(parallel, seed=7)
    with pytest.raises(ExtrinsicsError, match="degenerate board poses"):
        calibrate_extrinsics_target(pviews, BOARD, cam)


# ----------------------------------------------------------------------------- refine
def _rect_scene(seed: int):
    """Upright rectangles (grey levels) at 3-12 m before a wall at 20 m, on a striped floor.

    Returns (rectangles, floor z) in the LiDAR frame: each rectangle (centre x, y, half width,
    z bottom, z top, grey).
    """
    rng = np.random.default_rng(seed)
    n = 9
    x = rng.uniform(3, 12, n)
    y = x * np.tan(np.radians(rng.uniform(-28, 28, n)))
    hw = rng.uniform(0.15, 0.6, n)
    zb = rng.uniform(-1.2, -0.3, n)
    zt = zb + rng.uniform(0.6, 2.0, n)
    grey = rng.uniform(150, 250, n)
    return np.column_stack([x, y, hw, zb, zt, grey])


FLOOR_Z = -1.5


def _floor_grey(x, y):
    """Floor stripes across x every 1.5 m (and along y every 2 m): paint 200, asphalt 60."""
    paint = ((np.floor(x / 1.5) % 2) == 0) ^ ((np.floor(y / 2.0) % 2) == 0)
    return np.where(paint, 200.0, 60.0)


def _cast(d, rects, o=None):
    """Ray casting of (N, 3) directions from ``o`` (LiDAR frame): range and grey of each hit."""
    o = np.zeros(3) if o is None else o
    best = np.full(len(d), np.inf)
    grey = np.zeros(len(d))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (20.0 - o[0]) / d[:, 0]  # wall at x = 20
        ok = s > 0
        best = np.where(ok, s, best)
        grey = np.where(ok, 120.0, grey)
        s = (FLOOR_Z - o[2]) / d[:, 2]
        p = o + d * s[:, None]
        ok = (s > 0) & (s < best)
        best = np.where(ok, s, best)
        grey = np.where(ok, _floor_grey(p[:, 0], p[:, 1]), grey)
        for cx, cy, hw, zb, zt, g in rects:  # facing the sensor: plane x = cx
            s = (cx - o[0]) / d[:, 0]
            p = o + d * s[:, None]
            ok = (s > 0) & (s < best) & (np.abs(p[:, 1] - cy) <= hw) & (p[:, 2] >= zb) & (
                p[:, 2] <= zt)
            best = np.where(ok, s, best)
            grey = np.where(ok, g, grey)
    return best, grey


def _refine_frames(n_frames: int = 3, seed: int = 0):
    cam = _camera()
    T_lc = invert_transform(_truth())
    u, v = np.meshgrid(np.arange(cam.width) + 0.0, np.arange(cam.height) + 0.0)
    rays_l = cam.unproject(np.column_stack([u.ravel(), v.ravel()])) @ T_lc[:3, :3].T
    el = np.radians(np.linspace(-16, 10, 32))  # 32 rings, 0.2 degree azimuth steps
    az = np.radians(np.arange(-60, 60, 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.column_stack([(np.cos(E) * np.cos(A)).ravel(), (np.cos(E) * np.sin(A)).ravel(),
                         np.sin(E).ravel()])
    ring = np.repeat(np.arange(len(el)), len(az)).astype(np.float32)
    frames = []
    for f in range(n_frames):
        rects = _rect_scene(seed + f)
        _, g_img = _cast(rays_l, rects, T_lc[:3, 3])
        img = np.clip(g_img, 0, 255).astype(np.uint8).reshape(cam.height, cam.width)
        r, g = _cast(d, rects)
        ok = np.isfinite(r) & (r < 30)
        cloud = Cloud(d[ok] * r[ok, None], fields={"intensity": g[ok] / 255.0,
                                                   "ring": ring[ok]})
        frames.append((img, cloud))
    return cam, frames


@pytest.fixture(scope="module")
def refine_frames():
    return _refine_frames()


def test_lidar_edges_lie_on_rectangle_outlines(refine_frames):
    _, frames = refine_frames
    pts, kind = lidar_edge_points(frames[0][1])
    assert (kind == 0).sum() > 50 and (kind == 1).sum() > 50
    rects = _rect_scene(0)
    dep = pts[kind == 0]
    # a depth edge is the near side of a jump: on a rectangle, within one azimuth step of a side
    on_side = np.zeros(len(dep), bool)
    for cx, cy, hw, _zb, _zt, _g in rects:
        near_x = np.abs(dep[:, 0] - cx) < 0.01
        side = np.minimum(np.abs(dep[:, 1] - (cy - hw)), np.abs(dep[:, 1] - (cy + hw)))
        on_side |= near_x & (side < np.radians(0.25) * cx)
    assert on_side.mean() > 0.95


def _guess(seed: int, deg: float = 2.0, m: float = 0.05) -> np.ndarray:
    """The truth set off by ``deg`` degrees and ``m`` metres in seeded random directions."""
    rng = np.random.default_rng(seed)
    w = rng.normal(size=3)
    t = rng.normal(size=3)
    x0 = np.r_[w / np.linalg.norm(w) * np.radians(deg), t / np.linalg.norm(t) * m]
    return perturb_transform(_truth(), x0)


@pytest.fixture(scope="module")
def refined(refine_frames):
    """Refines of the generated frames from five seeded guesses 2 degrees and 5 cm off."""
    cam, frames = refine_frames
    return [refine_extrinsics(frames, cam, _guess(seed), seed=seed) for seed in range(5)]


def test_refine_from_2_degrees_and_5_cm(refined):
    for res in refined:
        rot, trans, _ = transform_error(res.T_cam_lidar, _truth())
        assert rot < 0.3 and trans < 0.02, (rot, trans)
        assert res.details["ms_per_frame"] > 0 and res.method == "refine"
        assert res.frames == ["0", "1", "2"]
        assert res.details["final_cost"] < res.details["start_cost"]


def test_refine_sigma_brackets_the_error(refined):
    # the truth of a generated scene against the reported per-axis sigma (3 sigma)
    for res in refined:
        _bracketed(res, _truth())
        assert res.details["held_axes"] == []  # every axis is observed by these scenes


def test_refine_flags_an_axis_the_scene_does_not_constrain(refine_frames):
    # depth edges only: the upright outlines of the rectangles say nothing about the height
    # (camera y) of the LiDAR, and scan lines crossing them fix no vertical position
    cam, frames = refine_frames
    res = refine_extrinsics(frames, cam, _guess(0), use_intensity=False, seed=0)
    assert "trans_y" in res.poorly_constrained
    assert res.sigma_trans_m[1] > 0.03
    _bracketed(res, _truth())


def test_refine_names_a_frame_that_faces_no_structure(refine_frames):
    # a fourth frame of a plain wall over a plain floor: no depth or intensity steps in view
    cam, frames = refine_frames
    el = np.radians(np.linspace(-16, 10, 32))
    E, A = np.meshgrid(el, np.radians(np.arange(-60, 60, 0.2)), indexing="ij")
    d = np.column_stack([(np.cos(E) * np.cos(A)).ravel(), (np.cos(E) * np.sin(A)).ravel(),
                         np.sin(E).ravel()])
    r, _ = _cast(d, [])
    ok = np.isfinite(r) & (r < 30)
    bare = Cloud(d[ok] * r[ok, None], fields={
        "intensity": np.full(int(ok.sum()), 0.5),
        "ring": np.repeat(np.arange(32), E.shape[1]).astype(np.float32)[ok]})
    image = np.full_like(frames[0][0], 120)
    res = refine_extrinsics([*frames, (image, bare)], cam, _guess(1), seed=1, n_bootstrap=3,
                            n_restarts=2)
    assert res.details["weak_frames"] == ["3"]
    counts = {k: v["edge_points"] for k, v in res.details["per_frame"].items()}
    assert counts["3"] < 20 and min(counts["0"], counts["1"], counts["2"]) > 200, counts
    assert "few edges in view (point the sensor at structure): 3" in res.summary()
    bars = plot_refine_frames(res).patches
    assert [b.get_height() for b in bars] == [counts[k] for k in "0123"]
    assert [to_hex(b.get_facecolor()) for b in bars][2:] == ["#1f77b4", "#d62728"]
    plt.close("all")
    rot, trans, _ = transform_error(res.T_cam_lidar, _truth())
    assert rot < 0.3 and trans < 0.02, (rot, trans)


def test_refine_errors(refine_frames):
    cam, frames = refine_frames
    away = Cloud(frames[0][1].points * np.array([-1.0, 1.0, 1.0]))  # everything behind
    with pytest.raises(ExtrinsicsError, match=r"cloud does not overlap the image: 0 of \d+ "
                                              r"points project inside"):
        refine_extrinsics([(frames[0][0], away)], cam, _truth())
    with pytest.raises(ExtrinsicsError, match="need at least 2 frames, got 1"):
        refine_extrinsics(frames[:1], cam, _truth(), min_frames=2)
    bare = [(img, Cloud(c.points)) for img, c in frames]  # no intensity field
    with pytest.raises(ExtrinsicsError, match="frame 0: the reflectance term .* 'intensity'"):
        refine_extrinsics(bare, cam, _truth(), nid_weight=10.0)
    with pytest.raises(ExtrinsicsError, match="nid_weight must be >= 0"):
        refine_extrinsics(frames, cam, _truth(), nid_weight=-1.0)


def test_nid_against_sklearn_mutual_information():
    # values at the bin centres fall in one bin each, so the soft histogram is the plain one:
    # NID = 1 - I(A; B) / H(A, B), I from scikit-learn's contingency-table mutual information
    from scipy.stats import entropy
    from sklearn.metrics import mutual_info_score

    rng = np.random.default_rng(3)
    a = rng.integers(0, 16, 4000)
    b = np.where(rng.random(4000) < 0.6, a, rng.integers(0, 16, 4000))  # 60 % shared
    joint = np.histogram2d(a, b, bins=16, range=[[-0.5, 15.5]] * 2)[0]
    expected = 1 - mutual_info_score(a, b) / entropy(joint.ravel())
    assert nid(a / 15, b / 15, bins=16) == pytest.approx(expected, abs=1e-9)
    # a monotone relabelling keeps the information; independent samples share almost none
    assert nid(a / 15, 1 - a / 15) == pytest.approx(0.0, abs=1e-12)
    assert nid(a / 15, rng.integers(0, 16, 4000) / 15) > 0.95


def test_extrinsics_file_with_a_duplicate_key_is_refused(tmp_path):
    from workbench.errors import WorkbenchError
    from workbench.io.extrinsics import read_extrinsics_yaml

    path = tmp_path / "x.yaml"
    rows = "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"
    path.write_text(f"T_cam_lidar: {rows}\nparent_frame: lidar\nT_cam_lidar: {rows}\n")
    with pytest.raises(WorkbenchError, match=r"x.yaml:3: duplicate key 'T_cam_lidar' \(first at line 1\)"):
        read_extrinsics_yaml(path)
    path.write_bytes(b"\xff\xfe binary")
    with pytest.raises(WorkbenchError, match="x.yaml"):
        read_extrinsics_yaml(path)
