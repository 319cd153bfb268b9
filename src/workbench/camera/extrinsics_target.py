"""Target-based LiDAR-camera extrinsics: a planar board seen by both sensors in several poses.

Per pose, the camera gives the board pose ``T_cam_board`` (board corners + PnP), hence its plane
``n^T p = d`` in the camera frame (``n`` the board's z axis). The LiDAR gives the board's points:
the plane segment (RANSAC, then the largest connected part) whose extent matches the board
outline. The joint solve over all poses minimises, in metres,

.. math::

    \\sum_i \\sum_{q \\in B_i} \\big(n_i^T (R q + t) - d_i\\big)^2
    + w_e^2 \\sum_i \\sum_{q \\in H_i} \\mathrm{sd}_i(R q + t)^2

the point-to-plane distances of the LiDAR board points and the signed distances ``sd`` of the
boundary points ``H_i`` (convex hull of the board points in its plane) to the board outline.
The plane terms fix the rotation and the translation along the normals; the edge terms the
translation within the plane when the normals alone do not. The board poses must not all be
parallel.

The board's LiDAR points: RANSAC planes, each re-taken at the scan's own noise (a 2 cm range
noise against a 3 cm RANSAC threshold otherwise keeps a thin slanted slab of the board), split
into connected parts, the part of the board's size. Up to 5000 points per pose enter the solve
(with 400 the MID-70's noise left 0.3 degrees about the viewing axis). The uncertainty is the
Gauss-Newton covariance plus a jackknife over poses.

Measured on a generated calibration session (``workbench sim calib``, chessboard 7x5 of 0.1 m
squares, 5 poses, MID-70 with 2 cm range noise): 0.14 degrees and 0.2 cm from the truth.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import ConvexHull, QhullError

from ..geometry import check_transform, invert_transform
from ..lidar.cluster import euclidean_clusters
from ..lidar.ground import segment_plane
from ..types import Cloud
from .extrinsics import (
    POOR_ROT_DEG,
    POOR_TRANS_M,
    ExtrinsicsError,
    ExtrinsicsResult,
    _normalized,
    _numeric_jacobian,
    gauss_newton_covariance,
    perturb_transform,
)
from .models import CameraModel

__all__ = ["board_pose_from_image", "board_points_in_cloud", "calibrate_extrinsics_target",
           "MIN_TARGET_POSES"]

#: Fewest board poses the target method accepts.
MIN_TARGET_POSES = 3


def board_pose_from_image(image: np.ndarray, board, camera: CameraModel
                          ) -> tuple[np.ndarray, float] | None:
    """The board pose ``T_cam_board`` from its detected corners (PnP), or None when not found.

    Returns
    -------
    T_cam_board : (4, 4) ndarray
    rms_px : float
        RMS reprojection error of the corners.
    """
    det = board.detect(image)
    if det is None or len(det) < 4:
        return None
    obj = board.object_points()[np.asarray(det.ids, dtype=np.int64)]
    uv = np.asarray(det.corners, dtype=np.float64).reshape(-1, 2)
    xy = _normalized(camera, uv)
    ok, rvec, tvec = cv2.solvePnP(obj.reshape(-1, 1, 3), xy.reshape(-1, 1, 2), np.eye(3), None,
                                  flags=cv2.SOLVEPNP_IPPE if len(obj) >= 4 else 0)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), xy.reshape(-1, 1, 2), np.eye(3),
                                      None, rvec, tvec)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    proj, _ = camera.project(obj @ T[:3, :3].T + T[:3, 3])
    rms = float(np.sqrt(np.mean(np.sum((proj - uv) ** 2, axis=1))))
    return T, rms


def _plane_frame(normal: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal in-plane axes of a plane with unit ``normal``."""
    a = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(normal, a)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)], axis=1)


def _widen_plane_inliers(pts: np.ndarray, inl: np.ndarray, distance: float,
                         rounds: int = 3) -> np.ndarray:
    """Inliers of a RANSAC plane re-taken at the scan's own noise.

    A range noise comparable to ``distance`` (the MID-70's 2 cm against 3 cm) leaves a thin
    slab of the board, often cut at a slant. The plane is refitted (least squares) to the
    inliers, the noise measured as the robust spread of the distances of the points near it,
    and the inliers re-taken within ``max(distance, 3 sigma)``, a few times.
    """
    for _ in range(rounds):
        q = pts[inl]
        c = q.mean(axis=0)
        n = np.linalg.svd(q - c, full_matrices=False)[2][2]
        d = (pts - c) @ n
        near = np.abs(d) < 3 * distance
        sigma = 1.4826 * float(np.median(np.abs(d[near]))) if near.any() else 0.0
        new = np.abs(d) < max(distance, 3.0 * sigma)
        if new.sum() < 10 or np.array_equal(new, inl):
            break
        inl = new
    return inl


def board_points_in_cloud(points: np.ndarray, board_size: tuple[float, float], *,
                          distance: float = 0.03, max_planes: int = 6,
                          region: tuple[np.ndarray, np.ndarray] | None = None,
                          size_tolerance: float = 0.25, seed: int = 0) -> np.ndarray | None:
    """Indices of the board's points in a LiDAR scan, or None when no plane fits the board.

    Planes are taken one after another by RANSAC; each plane's inliers are split into
    connected parts (``2 * distance`` apart... at most 0.15 m) and a part is the board when its
    extent along its two principal in-plane axes is within ``size_tolerance`` (relative) of the
    board's ``(width, height)`` (either way round) and not larger.

    Parameters
    ----------
    points : (N, 3) ndarray
    board_size : (float, float)
        Outer size of the physical board (pattern plus margin), metres.
    region : ((3,), (3,)) ndarray, optional
        Box ``(min, max)`` in the LiDAR frame the board is in (default: everywhere).
    """
    pts = np.asarray(points, dtype=np.float64)
    idx = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if region is not None:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in region)
        idx = idx[np.all((pts[idx] >= lo) & (pts[idx] <= hi), axis=1)]
    big, small = max(board_size), min(board_size)
    diag = float(np.hypot(big, small))
    best = None
    for _ in range(max_planes):
        if len(idx) < 20:
            break
        plane, inl = segment_plane(pts[idx], distance, 200, seed=seed)
        if not np.all(np.isfinite(plane)) or inl.sum() < 10:
            break
        inl = _widen_plane_inliers(pts[idx], inl, distance)
        cand = idx[inl]
        parts = euclidean_clusters(pts[cand], min(0.15, max(4 * distance, 0.05)), min_size=10)
        for part in parts:
            q = pts[cand[part]]
            c = q - q.mean(axis=0)
            _, s, vt = np.linalg.svd(c, full_matrices=False)
            ext = np.ptp(c @ vt[:2].T, axis=0)
            e_big, e_small = max(ext), min(ext)
            span = float(np.hypot(*ext))
            if span > diag * (1 + size_tolerance) or e_big < big * (1 - size_tolerance) * 0.5:
                continue
            score = abs(e_big - big) + abs(e_small - small)
            if e_big <= big * (1 + size_tolerance) and (best is None or score < best[0]):
                best = (score, cand[part])
        idx = idx[~inl]
    return None if best is None else np.sort(best[1])


def _signed_rect_distance(xy: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Signed distance of 2D points to a rectangle's boundary (negative inside)."""
    dx = np.maximum(x0 - xy[:, 0], xy[:, 0] - x1)
    dy = np.maximum(y0 - xy[:, 1], xy[:, 1] - y1)
    outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
    inside = np.minimum(np.maximum(dx, dy), 0)
    return outside + inside


def calibrate_extrinsics_target(views: Sequence[tuple[np.ndarray, Cloud | np.ndarray]], board,
                                camera: CameraModel, *, margin: float | None = None,
                                frame_names: Sequence[str] | None = None,
                                T_cam_boards: Sequence[np.ndarray | None] | None = None,
                                region: tuple[np.ndarray, np.ndarray] | None = None,
                                plane_distance: float = 0.03, edge_weight: float = 0.5,
                                min_poses: int = MIN_TARGET_POSES,
                                min_normal_spread_deg: float = 5.0,
                                poor_rot_deg: float = POOR_ROT_DEG,
                                poor_trans_m: float = POOR_TRANS_M,
                                max_points_per_pose: int = 5000) -> ExtrinsicsResult:
    """``T_cam_lidar`` from a planar board seen by the camera and the LiDAR in several poses.

    Parameters
    ----------
    views : sequence of (image, cloud)
        Per pose the camera image (BGR or grey) and the LiDAR scan.
    board : workbench.camera.Board
    camera : CameraModel
    margin : float, optional
        White border of the physical board around the printed pattern (m); default one square
        (as :meth:`Board.render`).
    T_cam_boards : sequence of (4, 4) ndarray or None, optional
        Known board poses instead of detecting the board in the images (None entries are
        detected).
    region : ((3,), (3,)), optional
        Box in the LiDAR frame that holds the board.
    edge_weight : float
        Weight of the outline terms against the plane terms.
    min_poses : int
        Fewest usable poses.
    min_normal_spread_deg : float
        Poses whose normals all lie within this angle of each other are degenerate.

    Returns
    -------
    ExtrinsicsResult
        ``residual``: RMS point-to-plane distance (m); ``details["per_pose_m"]``,
        ``details["skipped"]`` (pose name -> reason), ``details["pnp_px"]``.

    Raises
    ------
    ExtrinsicsError
        Fewer than ``min_poses`` usable poses (with the reason each skipped pose was skipped),
        all normals parallel, or no solution.
    """
    views = list(views)
    names = list(frame_names) if frame_names is not None else [str(i) for i in range(len(views))]
    m = board.square if margin is None else float(margin)
    x0, y0, x1, y1 = board.extent()
    x0, y0, x1, y1 = x0 - m, y0 - m, x1 + m, y1 + m
    size = (x1 - x0, y1 - y0)
    poses, skipped, pnp_px = [], {}, {}
    for k, (name, (image, cloud)) in enumerate(zip(names, views, strict=False)):
        T_cb = None if T_cam_boards is None else T_cam_boards[k]
        if T_cb is None:
            got = board_pose_from_image(image, board, camera)
            if got is None:
                skipped[name] = f"board {board.spec} not found in the image"
                continue
            T_cb, pnp_px[name] = got
        else:
            T_cb = check_transform(T_cb, f"T_cam_boards[{k}]")
        pts = cloud.points if isinstance(cloud, Cloud) else np.asarray(cloud, dtype=np.float64)
        sel = board_points_in_cloud(pts, size, distance=plane_distance, region=region)
        if sel is None or len(sel) < 10:
            skipped[name] = f"no plane of the board's size ({size[0]:.3f} x {size[1]:.3f} m) in " \
                            f"the cloud"
            continue
        q = np.asarray(pts, dtype=np.float64)[sel]
        c = q - q.mean(axis=0)
        normal_l = np.linalg.svd(c, full_matrices=False)[2][2]
        if normal_l @ q.mean(axis=0) > 0:
            normal_l = -normal_l  # face the LiDAR
        try:
            hull = ConvexHull(c @ _plane_frame(normal_l)).vertices
        except QhullError:
            hull = np.arange(len(q))
        n_c = T_cb[:3, 2].copy()
        if n_c @ T_cb[:3, 3] > 0:
            n_c = -n_c  # face the camera
        rng = np.random.default_rng(k)
        sub = q if len(q) <= max_points_per_pose else q[rng.choice(len(q), max_points_per_pose,
                                                                   replace=False)]
        poses.append({"name": name, "T_cam_board": T_cb, "n_cam": n_c,
                      "d_cam": float(n_c @ T_cb[:3, 3]), "n_lidar": normal_l, "q": sub,
                      "hull": q[hull], "centroid": q.mean(axis=0)})
    used = [p["name"] for p in poses]
    if len(poses) < min_poses:
        why = "; ".join(f"{k}: {v}" for k, v in skipped.items())
        raise ExtrinsicsError(f"target method: need at least {min_poses} board poses, got "
                              f"{len(poses)}" + (f" (skipped {why})" if why else ""))
    Nc = np.array([p["n_cam"] for p in poses])
    Nl = np.array([p["n_lidar"] for p in poses])
    cosmin = float(np.min(Nc @ Nc.T))
    spread = float(np.degrees(np.arccos(np.clip(cosmin, -1, 1))))
    if spread < min_normal_spread_deg:
        raise ExtrinsicsError(
            f"target method: degenerate board poses: the {len(poses)} board normals are within "
            f"{spread:.2f} degrees of each other (parallel planes leave the rotation about the "
            f"normal and the in-plane translation free); tilt the board between poses by at "
            f"least {min_normal_spread_deg:g} degrees")
    # initial rotation: align the normals (Kabsch), translation: board centres
    H = Nl.T @ Nc
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R0 = Vt.T @ D @ U.T
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    t0 = np.mean([p["T_cam_board"][:3, :3] @ centre_b + p["T_cam_board"][:3, 3]
                  - R0 @ p["centroid"] for p in poses], axis=0)
    T0 = np.eye(4)
    T0[:3, :3] = R0
    T0[:3, 3] = t0
    T_board_cams = [invert_transform(p["T_cam_board"]) for p in poses]

    def resid(x, T_ref, use):
        T = perturb_transform(T_ref, x)
        out = []
        for k in use:
            p, Tbc = poses[k], T_board_cams[k]
            qc = p["q"] @ T[:3, :3].T + T[:3, 3]
            out.append(qc @ p["n_cam"] - p["d_cam"])
            hc = p["hull"] @ T[:3, :3].T + T[:3, 3]
            hb = hc @ Tbc[:3, :3].T + Tbc[:3, 3]
            out.append(edge_weight * _signed_rect_distance(hb[:, :2], x0, y0, x1, y1))
        return np.concatenate(out)

    everything = list(range(len(poses)))
    sol = least_squares(resid, np.zeros(6), args=(T0, everything), method="trf", loss="soft_l1",
                        f_scale=0.05, x_scale=np.array([0.01] * 3 + [0.05] * 3))
    T1 = perturb_transform(T0, sol.x)
    sol = least_squares(resid, np.zeros(6), args=(T1, everything), method="lm")
    T = perturb_transform(T1, sol.x)
    r = resid(np.zeros(6), T, everything)
    J = _numeric_jacobian(lambda d: resid(d, T, everything), np.zeros(6))
    cov = gauss_newton_covariance(J, r)
    # the camera side (each pose's PnP) has errors of its own that the LiDAR residuals do not
    # see: add the jackknife covariance over poses (leave one pose out, solve again)
    if len(poses) >= 4:
        xs = np.array([least_squares(resid, np.zeros(6), args=(T, [k for k in everything
                                                                    if k != j]),
                                     method="lm").x for j in everything])
        n = len(xs)
        dev = xs - xs.mean(axis=0)
        cov = cov + (n - 1) / n * dev.T @ dev
    per_pose = {}
    plane_res = []
    for p in poses:
        qc = p["q"] @ T[:3, :3].T + T[:3, 3]
        d = qc @ p["n_cam"] - p["d_cam"]
        per_pose[p["name"]] = float(np.sqrt(np.mean(d ** 2)))
        plane_res.append(d)
    plane_res = np.concatenate(plane_res)
    return ExtrinsicsResult(
        T_cam_lidar=T, residual=float(np.sqrt(np.mean(plane_res ** 2))), residual_unit="m",
        covariance=cov, frames=used, method="target", poor_rot_deg=poor_rot_deg,
        poor_trans_m=poor_trans_m,
        details={"per_pose_m": per_pose, "skipped": skipped, "pnp_px": pnp_px,
                 "normal_spread_deg": spread, "n_board_points": {
                     p["name"]: len(p["q"]) for p in poses}})
