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

The board's LiDAR points (:func:`board_candidates_in_cloud`): RANSAC planes (up to 12: in a
room the walls, floor and ceiling can all hold more points than a small board), each re-taken
at the scan's own noise (a 2 cm range noise against a 3 cm RANSAC threshold otherwise keeps a
thin slanted slab of the board), split into connected parts; a part is a candidate when the
minimum-area rectangle of its points, moved along their rays onto its plane (which removes
the range noise that widens a tilted board by 10-15 cm), has the board's two sides within
20 %. A fragment of a wall or of the floor can have the board's size too (a 0.72 x 0.54 m
board matched a 0.64 x 0.54 m piece of ceiling better than its own noisy outline, which made
the 9x6 / 0.06 m sessions end 28-64 degrees off): the candidate of each view is the one whose
normal and centre agree with the camera's board pose through one rigid ``T_cam_lidar`` over
all views (:func:`_pick_consistent`, a consensus over triples of views); a view where none
agrees is skipped with the reason. Up to 5000 points per pose enter the solve (with 400 the
MID-70's noise left 0.3 degrees about the viewing axis); the outline points are the hull of
the ray-projected points, less those well inside the board after a first solve (where the
LiDAR's field of view cuts the board). The uncertainty is the Gauss-Newton covariance plus a
jackknife over poses.

Measured on generated calibration sessions (``workbench sim calib``, MID-70 with 2 cm range
noise; ``tests/test_extrinsics_target_sessions.py``): chessboards 9x6 and 7x5 of 0.06 and
0.1 m squares, 5 and 15 views, nine seeds: 0.04-0.23 degrees and 0.06-0.24 cm from the truth
(the README's 9x6 / 0.06 m / 15 views: 0.04 degrees, 0.06 cm).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import ConvexHull, QhullError
from tqdm.auto import tqdm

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

__all__ = ["BoardCandidate", "board_candidates_in_cloud", "board_corner_pairs",
           "board_pose_from_image", "board_points_in_cloud", "calibrate_extrinsics_target",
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
    got = _detect_and_pose(image, board, camera)
    return None if got is None else got[:2]


def _detect_and_pose(image: np.ndarray, board, camera: CameraModel):
    """``(T_cam_board, rms_px, detection)`` of :func:`board_pose_from_image`, or None."""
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
    return T, rms, det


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


def _ray_projected(q: np.ndarray, normal: np.ndarray, d: float) -> np.ndarray:
    """Points moved along their rays from the sensor origin onto the plane ``n^T p = d``.

    A LiDAR's range noise is along the ray: projecting each point back onto the fitted plane
    along its own ray removes it, where an orthogonal projection leaves its in-plane part
    (``sigma sin(incidence)``, which widens a tilted board by several centimetres). Points
    whose ray grazes the plane keep the orthogonal projection.
    """
    den = q @ normal
    ok = np.abs(den) > 1e-3 * np.linalg.norm(q, axis=1)
    s = np.where(ok, d / np.where(ok, den, 1.0), 1.0)
    out = q * s[:, None]
    ortho = q - np.outer(q @ normal - d, normal)
    return np.where(ok[:, None] & (s > 0.5)[:, None] & (s < 2.0)[:, None], out, ortho)


@dataclass(frozen=True, eq=False)
class BoardCandidate:
    """A plane segment of a LiDAR scan with the board's size.

    Attributes
    ----------
    indices : (M,) int64
        Indices of its points in the scan.
    normal : (3,) ndarray
        Unit normal of the fitted plane, towards the sensor.
    centre : (3,) ndarray
        Centre of the fitted rectangle (minimum-area rectangle of the points moved along
        their rays onto the plane), LiDAR frame.
    size : (float, float)
        Sides of that rectangle, larger first (m).
    on_plane : (M, 3) ndarray
        The points moved along their rays onto the plane.
    mismatch : float
        ``|big / board_big - 1| + |small / board_small - 1|``.
    """

    indices: np.ndarray
    normal: np.ndarray
    centre: np.ndarray
    size: tuple[float, float]
    on_plane: np.ndarray
    mismatch: float


def board_candidates_in_cloud(points: np.ndarray, board_size: tuple[float, float], *,
                              distance: float = 0.03, max_planes: int = 12,
                              region: tuple[np.ndarray, np.ndarray] | None = None,
                              size_tolerance: float = 0.2, seed: int = 0
                              ) -> list[BoardCandidate]:
    """Plane segments of a LiDAR scan (sensor at the origin) whose outline has the board's size.

    Planes are taken one after another by RANSAC (up to ``max_planes``: a room's walls,
    floor and ceiling come first when the board has fewer points than each), each re-taken
    at the scan's own noise and split into connected parts. A part is a candidate when the
    minimum-area rectangle of its points, moved along their rays onto its plane
    (:func:`_ray_projected`), has both sides within ``size_tolerance`` (relative) of the
    board's. A fragment of a wall or of the floor can pass this test; the caller picks
    among the candidates by their agreement with the camera's board poses.

    Parameters
    ----------
    points : (N, 3) ndarray
        The scan in the sensor's frame (the origin is where the rays start).
    board_size : (float, float)
        Outer size of the physical board (pattern plus margin), metres.
    region : ((3,), (3,)) ndarray, optional
        Box ``(min, max)`` in the LiDAR frame the board is in (default: everywhere).

    Returns
    -------
    list of BoardCandidate
        Best match of the sizes first.
    """
    pts = np.asarray(points, dtype=np.float64)
    idx = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if region is not None:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in region)
        idx = idx[np.all((pts[idx] >= lo) & (pts[idx] <= hi), axis=1)]
    big, small = max(board_size), min(board_size)
    out: list[BoardCandidate] = []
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
            sel = cand[part]
            q = pts[sel]
            c = q.mean(axis=0)
            n = np.linalg.svd(q - c, full_matrices=False)[2][2]
            if n @ c > 0:
                n = -n  # face the sensor
            on = _ray_projected(q, n, float(n @ c))
            F = _plane_frame(n)
            (cx, cy), (w, h), _ = cv2.minAreaRect(((on - c) @ F).astype(np.float32))
            e_big, e_small = max(w, h), min(w, h)
            if not (abs(e_big / big - 1) <= size_tolerance
                    and abs(e_small / small - 1) <= size_tolerance):
                continue
            centre = c + F @ np.array([cx, cy])
            centre = centre - n * (n @ centre - n @ c)
            out.append(BoardCandidate(
                indices=np.sort(sel), normal=n, centre=centre, size=(float(e_big),
                                                                     float(e_small)),
                on_plane=on[np.argsort(sel)],
                mismatch=float(abs(e_big / big - 1) + abs(e_small / small - 1))))
        idx = idx[~inl]
    return sorted(out, key=lambda b: b.mismatch)


def board_points_in_cloud(points: np.ndarray, board_size: tuple[float, float], *,
                          distance: float = 0.03, max_planes: int = 12,
                          region: tuple[np.ndarray, np.ndarray] | None = None,
                          size_tolerance: float = 0.2, seed: int = 0) -> np.ndarray | None:
    """Indices of the best-sized board candidate's points in a LiDAR scan, or None.

    The first of :func:`board_candidates_in_cloud` (same parameters). On its own a scan
    cannot tell the board from a fragment of a wall of the same size;
    :func:`calibrate_extrinsics_target` picks among all candidates by their agreement with
    the camera's board poses.
    """
    got = board_candidates_in_cloud(points, board_size, distance=distance,
                                    max_planes=max_planes, region=region,
                                    size_tolerance=size_tolerance, seed=seed)
    return got[0].indices if got else None


def _kabsch(a: np.ndarray, b: np.ndarray, na: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """``(R, t)`` best taking points ``a`` onto ``b`` and unit normals ``na`` onto ``nb``."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ma).T @ (b - mb) + na.T @ nb
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, mb - R @ ma


def _pick_consistent(cands: list[list[BoardCandidate]], n_cam: np.ndarray, c_cam: np.ndarray,
                     *, max_angle_deg: float, max_centre_m: float, max_hypotheses: int = 3000,
                     seed: int = 0) -> tuple[list[int | None], list[tuple[float, float] | None]]:
    """The candidate of each view that agrees with one rigid ``T_cam_lidar`` over the views.

    A board's normal and centre seen by the LiDAR, taken to the camera by the true
    ``T_cam_lidar``, are the camera's (PnP) normal and centre; a fragment of a wall or of the
    floor with the board's size is not. Hypotheses: the rigid fit (:func:`_kabsch`) of the
    centres and normals of three views' candidates, every choice over every triple (random
    ones beyond ``max_hypotheses``); the one that most views agree with (normal within
    ``max_angle_deg``, centre within ``max_centre_m``) wins, is refitted on them, and picks
    each view's candidate.

    Returns
    -------
    chosen : list of int or None
        Per view the index into its candidates (None: none agrees).
    misfit : list of (float, float) or None
        Per view the normal angle (degrees) and centre distance (m) of its closest
        candidate under the winning hypothesis (None: no candidates or no hypothesis).
    """
    views = [v for v, c in enumerate(cands) if c]
    nv = len(cands)
    if len(views) < 3:
        return [0 if c else None for c in cands], [None] * nv
    cos_max = np.cos(np.radians(max_angle_deg))
    rng = np.random.default_rng(seed)
    hyps = [(tri, combo) for tri in itertools.combinations(views, 3)
            for combo in itertools.product(*(range(len(cands[v])) for v in tri))]
    if len(hyps) > max_hypotheses:
        hyps = [hyps[i] for i in np.sort(rng.choice(len(hyps), max_hypotheses, replace=False))]

    def evaluate(R, t):
        best = [None] * nv
        for v in views:
            errs = []
            for j, b in enumerate(cands[v]):
                ang = float(np.degrees(np.arccos(np.clip((R @ b.normal) @ n_cam[v], -1, 1))))
                dist = float(np.linalg.norm(R @ b.centre + t - c_cam[v]))
                errs.append((ang / max_angle_deg + dist / max_centre_m, j, ang, dist))
            best[v] = min(errs)
        ok = [v for v in views if best[v][2] <= max_angle_deg and best[v][3] <= max_centre_m]
        return ok, best

    top = None
    for tri, combo in hyps:
        b3 = [cands[v][j] for v, j in zip(tri, combo, strict=True)]
        R, t = _kabsch(np.array([b.centre for b in b3]), c_cam[list(tri)],
                       np.array([b.normal for b in b3]), n_cam[list(tri)])
        if any((R @ b.normal) @ n_cam[v] < cos_max for b, v in zip(b3, tri, strict=True)):
            continue
        ok, best = evaluate(R, t)
        key = (len(ok), -sum(best[v][0] for v in ok))
        if top is None or key > top[0]:
            top = (key, ok, best)
    if top is None:
        return [None] * nv, [None] * nv
    ok, best = top[1], top[2]
    if len(ok) >= 3:  # refit on every view that agrees, and take the views again
        b_ok = [cands[v][best[v][1]] for v in ok]
        R, t = _kabsch(np.array([b.centre for b in b_ok]), c_cam[ok],
                       np.array([b.normal for b in b_ok]), n_cam[ok])
        ok2, best2 = evaluate(R, t)
        if len(ok2) >= len(ok):
            ok, best = ok2, best2
    chosen = [best[v][1] if v in ok else None for v in range(nv)]
    misfit = [None if best[v] is None else (best[v][2], best[v][3]) for v in range(nv)]
    return chosen, misfit


def _signed_rect_distance(xy: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Signed distance of 2D points to a rectangle's boundary (negative inside)."""
    dx = np.maximum(x0 - xy[:, 0], xy[:, 0] - x1)
    dy = np.maximum(y0 - xy[:, 1], xy[:, 1] - y1)
    outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
    inside = np.minimum(np.maximum(dx, dy), 0)
    return outside + inside


def _board_poses(views, board, camera: CameraModel, names, *, T_cam_boards, region,
                 plane_distance: float, size_tolerance: float, max_candidates: int,
                 max_angle_deg: float, max_points_per_pose: int, progress: bool, size,
                 centre_b: np.ndarray):
    """Per view the camera's board pose and the board's LiDAR points (module doc).

    Returns ``(poses, skipped, pnp_px)``: a dict per usable view (``name``, ``T_cam_board``,
    ``n_cam``, ``d_cam``, ``n_lidar``, ``q`` (points of the plane term), ``hull`` (outline
    points on the plane), ``centroid`` (centre of the LiDAR rectangle), ``size``,
    ``indices``, ``detection``), the reason each other view was skipped, the PnP RMS (px).
    """
    skipped, pnp_px, dets = {}, {}, {}
    seen = []  # (name, T_cam_board, candidates, cloud points) of the views with a board
    for k, (name, (image, cloud)) in enumerate(tqdm(
            list(zip(names, views, strict=False)), desc="target views", unit="view",
            disable=not progress, leave=False)):
        T_cb = None if T_cam_boards is None else T_cam_boards[k]
        if T_cb is None:
            got = _detect_and_pose(image, board, camera)
            if got is None:
                skipped[name] = f"board {board.spec} not found in the image"
                continue
            T_cb, pnp_px[name], dets[name] = got
        else:
            T_cb = check_transform(T_cb, f"T_cam_boards[{k}]")
        pts = cloud.points if isinstance(cloud, Cloud) else np.asarray(cloud, dtype=np.float64)
        found = board_candidates_in_cloud(pts, size, distance=plane_distance, region=region,
                                          size_tolerance=size_tolerance)
        if not found:
            skipped[name] = (f"no plane of the board's size ({size[0]:.3f} x {size[1]:.3f} m, "
                             f"+-{size_tolerance:.0%}) in the cloud")
            continue
        seen.append((name, T_cb, found[:max_candidates], pts))
    # the board among each view's candidates: the one that agrees with the others through
    # one rigid T_cam_lidar (a wall or floor fragment of the board's size does not)
    n_cam = []
    for _, T_cb, _, _ in seen:
        n_c = T_cb[:3, 2].copy()
        n_cam.append(-n_c if n_c @ T_cb[:3, 3] > 0 else n_c)  # face the camera
    n_cam = np.array(n_cam).reshape(-1, 3)
    c_cam = np.array([T_cb[:3, :3] @ centre_b + T_cb[:3, 3] for _, T_cb, _, _ in seen]
                     ).reshape(-1, 3)
    chosen, misfit = _pick_consistent([c for _, _, c, _ in seen], n_cam, c_cam,
                                      max_angle_deg=max_angle_deg,
                                      max_centre_m=max(0.1, 0.2 * float(np.hypot(*size))))
    poses = []
    for k, ((name, T_cb, found, pts), j) in enumerate(zip(seen, chosen, strict=True)):
        if j is None:
            why = "" if misfit[k] is None else (
                f"; the closest is off by {misfit[k][0]:.1f} degrees and {misfit[k][1]:.2f} m")
            skipped[name] = (f"none of the {len(found)} plane(s) of the board's size in the "
                             f"cloud agrees with the board poses of the other views{why}")
            continue
        b = found[j]
        q = np.asarray(pts, dtype=np.float64)[b.indices]
        c = b.on_plane - b.on_plane.mean(axis=0)
        try:
            hull = ConvexHull(c @ _plane_frame(b.normal)).vertices
        except QhullError:
            hull = np.arange(len(q))
        rng = np.random.default_rng(k)
        sub = q if len(q) <= max_points_per_pose else q[rng.choice(len(q), max_points_per_pose,
                                                                   replace=False)]
        poses.append({"name": name, "T_cam_board": T_cb, "n_cam": n_cam[k],
                      "d_cam": float(n_cam[k] @ T_cb[:3, 3]), "n_lidar": b.normal, "q": sub,
                      "hull": b.on_plane[hull], "centroid": b.centre, "size": b.size,
                      "indices": b.indices, "detection": dets.get(name)})
    return poses, skipped, pnp_px


def _board_outline(board, margin: float | None):
    """The board's outer rectangle ``(x0, y0, x1, y1)`` in the board frame (the pattern plus
    ``margin``, default one square), its size and its centre."""
    m = board.square if margin is None else float(margin)
    x0, y0, x1, y1 = board.extent()
    x0, y0, x1, y1 = x0 - m, y0 - m, x1 + m, y1 + m
    return (x0, y0, x1, y1), (x1 - x0, y1 - y0), np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])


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
                                max_points_per_pose: int = 5000, size_tolerance: float = 0.2,
                                max_candidates: int = 4, max_angle_deg: float = 5.0,
                                outline_trim_m: float = 0.03,
                                progress: bool = False) -> ExtrinsicsResult:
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
    (x0, y0, x1, y1), size, centre_b = _board_outline(board, margin)
    poses, skipped, pnp_px = _board_poses(
        views, board, camera, names, T_cam_boards=T_cam_boards, region=region,
        plane_distance=plane_distance, size_tolerance=size_tolerance,
        max_candidates=max_candidates, max_angle_deg=max_angle_deg,
        max_points_per_pose=max_points_per_pose, progress=progress, size=size,
        centre_b=centre_b)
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
    # start: the rigid fit of the LiDAR board centres and normals onto the camera's
    R0, t0 = _kabsch(np.array([p["centroid"] for p in poses]),
                     np.array([p["T_cam_board"][:3, :3] @ centre_b + p["T_cam_board"][:3, 3]
                               for p in poses]), Nl, Nc)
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
    # hull points well inside the board outline are where the LiDAR's view of the board ends
    # (its field of view, an occluder), not the board's edge: drop them
    for p, Tbc in zip(poses, T_board_cams, strict=True):
        hb = (p["hull"] @ T1[:3, :3].T + T1[:3, 3]) @ Tbc[:3, :3].T + Tbc[:3, 3]
        keep = _signed_rect_distance(hb[:, :2], x0, y0, x1, y1) > -outline_trim_m
        p["hull"] = p["hull"][keep]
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


def _fit_outline(xy: np.ndarray, size: tuple[float, float], start: tuple, trim: float
                 ) -> tuple[np.ndarray, float]:
    """Centre ``(2,)`` and angle of the rectangle of the known ``size`` that best fits the
    outline points ``xy`` (signed distances), the points well inside it (``trim``) dropped."""
    w, h = size

    def resid(p, pts):
        c, s_ = np.cos(p[2]), np.sin(p[2])
        loc = (pts - p[:2]) @ np.array([[c, -s_], [s_, c]])
        return _signed_rect_distance(loc, -w / 2, -h / 2, w / 2, h / 2)

    p = np.asarray(start, dtype=np.float64)
    pts = xy
    for _ in range(2):
        p = least_squares(resid, p, args=(pts,), loss="soft_l1", f_scale=0.01).x
        keep = resid(p, xy) > -trim
        if keep.sum() < 4:
            break
        pts = xy[keep]
    return p[:2], float(p[2])


def board_corner_pairs(views: Sequence[tuple[np.ndarray, Cloud | np.ndarray]], board,
                       camera: CameraModel, *, margin: float | None = None,
                       frame_names: Sequence[str] | None = None,
                       region: tuple[np.ndarray, np.ndarray] | None = None,
                       plane_distance: float = 0.03, size_tolerance: float = 0.2,
                       full_board_tolerance: float = 0.05, outline_trim_m: float = 0.03,
                       progress: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pixel <-> LiDAR-point pairs of the board's corners, for the points method.

    Per view the pixels are the corners detected in the image; the LiDAR points are the same
    corners placed on the board found in the scan (as :func:`calibrate_extrinsics_target`
    finds it): the rectangle of the board's known size fitted to the outline of its points
    on their plane (:func:`_fit_outline`), the board's corner grid laid into it. The LiDAR
    outline leaves the board's 180-degree turn (and a square board's quarter turns) open; the
    turn taken is the one that makes the camera-to-LiDAR rotation the same in every view, the
    camera's board poses deciding between those few discrete choices only. A view whose
    LiDAR rectangle is more than ``full_board_tolerance`` (relative) smaller than the board
    (the field of view or an occluder cuts it) gives no pairs: its corners would be shifted.

    Returns
    -------
    uv : (N, 2) ndarray
        Distorted pixels.
    xyz : (N, 3) ndarray
        LiDAR frame, metres.
    info : dict
        ``views`` (names of the views used), ``skipped`` (name -> reason), ``per_view``
        (name -> number of pairs).

    Raises
    ------
    ExtrinsicsError
        No view gives pairs.
    """
    views = list(views)
    names = list(frame_names) if frame_names is not None else [str(i) for i in range(len(views))]
    _, size, centre_b = _board_outline(board, margin)
    poses, skipped, _ = _board_poses(
        views, board, camera, names, T_cam_boards=None, region=region,
        plane_distance=plane_distance, size_tolerance=size_tolerance, max_candidates=4,
        max_angle_deg=5.0, max_points_per_pose=10 ** 9, progress=progress, size=size,
        centre_b=centre_b)
    fitted = []
    for p in poses:
        big, small = p["size"]
        if big < max(size) * (1 - full_board_tolerance) or \
                small < min(size) * (1 - full_board_tolerance):
            skipped[p["name"]] = (f"the board's LiDAR outline ({big:.3f} x {small:.3f} m) is "
                                  f"cut (field of view or an occluder): no corner pairs")
            continue
        n = p["n_lidar"]
        F = _plane_frame(n)
        o = p["centroid"]
        xy = (p["hull"] - o) @ F
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy.astype(np.float32))
        ang = np.radians(ang) + (0.0 if (w >= h) == (size[0] >= size[1]) else np.pi / 2)
        c2, a = _fit_outline(xy, size, (cx, cy, ang), outline_trim_m)
        # the board frame in the LiDAR frame: z into the plate (away from the sensor), x along
        # the fitted side of the board's x extent, one of the turns that keep the outline
        z = -n
        turns = [0.0, np.pi] if size[0] != size[1] else [0.0, np.pi / 2, np.pi, 1.5 * np.pi]
        cands = []
        for tr in turns:
            x = F @ np.array([np.cos(a + tr), np.sin(a + tr)])
            R = np.stack([x, np.cross(z, x), z], axis=1)
            cands.append(R)
        fitted.append((p, o + F @ c2, cands))
    if not fitted:
        why = "; ".join(f"{k}: {v}" for k, v in skipped.items())
        raise ExtrinsicsError("corner pairs: no view gives pairs" + (f" ({why})" if why else ""))

    def rot_angle(R):
        return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    best = None
    for R_ref in fitted[0][2]:
        R_cl = fitted[0][0]["T_cam_board"][:3, :3] @ R_ref.T
        pick, cost = [], 0.0
        for p, _, cands in fitted:
            errs = [rot_angle(p["T_cam_board"][:3, :3] @ R.T @ R_cl.T) for R in cands]
            pick.append(int(np.argmin(errs)))
            cost += min(errs)
        if best is None or cost < best[0]:
            best = (cost, pick)
    obj = board.object_points()
    uv, xyz, per_view = [], [], {}
    for (p, centre, cands), j in zip(fitted, best[1], strict=True):
        det = p["detection"]
        ids = np.asarray(det.ids, dtype=np.int64)
        uv.append(np.asarray(det.corners, dtype=np.float64).reshape(-1, 2))
        xyz.append(centre + (obj[ids] - centre_b) @ cands[j].T)
        per_view[p["name"]] = len(ids)
    return np.concatenate(uv), np.concatenate(xyz), {
        "views": list(per_view), "skipped": skipped, "per_view": per_view}
