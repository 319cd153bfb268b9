"""LiDAR-camera extrinsics: the result type, the pose parametrisation, the uncertainty and the
points method (picked 2D-3D correspondences).

All three methods (:func:`calibrate_extrinsics_points` here,
:func:`~workbench.camera.extrinsics_target.calibrate_extrinsics_target` and
:func:`~workbench.camera.extrinsics_refine.refine_extrinsics`) return an
:class:`ExtrinsicsResult` holding ``T_cam_lidar`` (``p_cam = T_cam_lidar @ p_lidar``, camera
optical frame x right, y down, z forward).

Parametrisation and uncertainty. Every solver perturbs a pose ``T0 = [R0 | t0]`` by six numbers
``x = (w, dt)``:

.. math::

    R = \\exp([w]_\\times) R_0, \\qquad t = t_0 + \\delta t

so ``w`` is a small rotation about the camera's own x, y, z axes (radians) and ``dt`` a shift of
the LiDAR origin along the camera axes (metres). The covariance of ``x`` comes from the final
solve: Gauss-Newton ``(J^T J)^{-1} s^2`` with ``s^2`` the residual variance, or (where residuals
are correlated, as neighbouring edge points are) a bootstrap. ``sigma_rot_deg`` and
``sigma_trans_m`` are the square roots of its diagonal; an axis whose sigma exceeds the
threshold is listed in ``poorly_constrained`` (``"rot_x"`` .. ``"trans_z"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..errors import ShapeError, WorkbenchError
from ..geometry import check_transform, invert_transform
from .models import CameraModel, undistort_normalized

__all__ = [
    "AXES",
    "ExtrinsicsError",
    "ExtrinsicsResult",
    "perturb_transform",
    "transform_error",
    "calibrate_extrinsics_points",
    "check_overlap",
    "constraint_advice",
]

#: Names of the six perturbation axes, in the order of ``x = (w, dt)``.
AXES = ("rot_x", "rot_y", "rot_z", "trans_x", "trans_y", "trans_z")

#: Default thresholds above which an axis is reported as poorly constrained.
POOR_ROT_DEG = 0.5
POOR_TRANS_M = 0.03


class ExtrinsicsError(WorkbenchError):
    """Extrinsics that cannot be calibrated from the given data (too few poses or frames,
    degenerate geometry, no overlap between the cloud and the image, no board found)."""


@dataclass(frozen=True, eq=False)
class ExtrinsicsResult:
    """A LiDAR-camera calibration with its residual and per-axis uncertainty.

    Parameters
    ----------
    T_cam_lidar : (4, 4) ndarray
        LiDAR -> camera optical frame.
    residual : float
        RMS of the final residuals in ``residual_unit`` (px for points and refine, m for the
        plane distances of the target method).
    residual_unit : str
    covariance : (6, 6) ndarray
        Covariance of the perturbation ``(w [rad], dt [m])`` about ``T_cam_lidar`` (module doc).
    frames : list of str
        The frames / poses the solve used.
    method : str
        ``"points"``, ``"target"`` or ``"refine"``.
    poor_rot_deg, poor_trans_m : float
        Thresholds of ``poorly_constrained``.
    details : dict
        Method-specific figures (per-pose residuals, numbers of points, timings).
    """

    T_cam_lidar: np.ndarray
    residual: float
    residual_unit: str
    covariance: np.ndarray
    frames: list = field(default_factory=list)
    method: str = ""
    poor_rot_deg: float = POOR_ROT_DEG
    poor_trans_m: float = POOR_TRANS_M
    details: dict = field(default_factory=dict)

    @property
    def sigma_rot_deg(self) -> np.ndarray:
        """(3,) one-sigma rotation uncertainty about the camera x, y, z axes, degrees."""
        return np.degrees(np.sqrt(np.clip(np.diag(self.covariance)[:3], 0, None)))

    @property
    def sigma_trans_m(self) -> np.ndarray:
        """(3,) one-sigma translation uncertainty along the camera x, y, z axes, metres."""
        return np.sqrt(np.clip(np.diag(self.covariance)[3:], 0, None))

    @property
    def poorly_constrained(self) -> list[str]:
        """Axes (names of :data:`AXES`) whose sigma exceeds the thresholds."""
        sig = np.concatenate([self.sigma_rot_deg / self.poor_rot_deg,
                              self.sigma_trans_m / self.poor_trans_m])
        return [name for name, s in zip(AXES, sig, strict=False) if not s <= 1.0]

    def in_frame(self, T_new_cam: np.ndarray) -> ExtrinsicsResult:
        """The same calibration expressed for another camera frame fixed to this one.

        Returns the result for ``T_new_lidar = T_new_cam @ T_cam_lidar`` with the covariance
        rotated into the new frame's axes (e.g. KITTI's camera-0 frame of ``Tr_velo_to_cam``
        from the rectified camera-2 frame the image is projected in).
        """
        T = check_transform(T_new_cam, "T_new_cam")
        R = T[:3, :3]
        # R' = R exp(w) R_c = exp(R w) R R_c; t' = R t_c + t -> dt' = R dt
        A = np.zeros((6, 6))
        A[:3, :3] = R
        A[3:, 3:] = R
        return replace(self, T_cam_lidar=T @ self.T_cam_lidar,
                       covariance=A @ self.covariance @ A.T)

    def to_dict(self) -> dict:
        """The JSON form the CLI prints (``T_cam_lidar`` as a 4x4 list)."""
        return {
            "method": self.method,
            "T_cam_lidar": np.asarray(self.T_cam_lidar).tolist(),
            "residual": float(self.residual),
            "residual_unit": self.residual_unit,
            "sigma_rot_deg": self.sigma_rot_deg.tolist(),
            "sigma_trans_m": self.sigma_trans_m.tolist(),
            "frames": list(self.frames),
            "poorly_constrained": self.poorly_constrained,
            **{k: self.details[k] for k in ("held_axes", "per_frame", "weak_frames")
               if k in self.details},
        }

    def summary(self) -> str:
        """Several human-readable lines."""
        sr = ", ".join(f"{s:.3f}" for s in self.sigma_rot_deg)
        st = ", ".join(f"{s * 100:.2f}" for s in self.sigma_trans_m)
        lines = [f"method {self.method}: residual {self.residual:.4g} {self.residual_unit} "
                 f"over {len(self.frames)} frame(s)",
                 f"sigma rotation (deg, camera x y z): {sr}",
                 f"sigma translation (cm, camera x y z): {st}"]
        if self.poorly_constrained:
            lines.append("poorly constrained: " + ", ".join(self.poorly_constrained))
        if self.details.get("held_axes"):
            lines.append("held at the guess (the data say less than the guess): "
                         + ", ".join(self.details["held_axes"]))
        per_frame = self.details.get("per_frame")
        if per_frame:
            lines.append("edge points in view per frame: " + ", ".join(
                f"{k}: {v['edge_points']}" for k, v in per_frame.items()))
        if self.details.get("weak_frames"):
            lines.append("few edges in view (point the sensor at structure): "
                         + ", ".join(self.details["weak_frames"]))
        return "\n".join(lines)


def perturb_transform(T0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Apply the six-number perturbation ``x = (w, dt)`` of the module doc to ``T0``.

    Parameters
    ----------
    T0 : (4, 4) ndarray
    x : (6,) ndarray
        Rotation vector ``w`` (radians, camera axes) and translation ``dt`` (metres).

    Returns
    -------
    (4, 4) ndarray
        ``[exp(w) R0 | t0 + dt]``.

    Examples
    --------
    >>> T = perturb_transform(np.eye(4), np.array([0, 0, np.pi / 2, 1, 0, 0]))
    >>> np.round(T[:3], 6).tolist()
    [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
    """
    x = np.asarray(x, dtype=np.float64).reshape(6)
    T = np.array(T0, dtype=np.float64)
    T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix() @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + x[3:]
    return T


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Rotation and translation error of an estimate against the truth.

    Returns
    -------
    rot_deg : float
        Angle of ``R_est R_true^T`` in degrees.
    trans_m : float
        ``|t_est - t_true|`` (translation part of ``T_cam_lidar``) in metres.
    x : (6,) ndarray
        The perturbation taking ``T_true`` to ``T_est`` (to compare axis by axis with sigmas).
    """
    Te = check_transform(T_est, "T_est")
    Tt = check_transform(T_true, "T_true")
    w = Rotation.from_matrix(Te[:3, :3] @ Tt[:3, :3].T).as_rotvec()
    dt = Te[:3, 3] - Tt[:3, 3]
    return float(np.degrees(np.linalg.norm(w))), float(np.linalg.norm(dt)), np.concatenate([w, dt])


def gauss_newton_covariance(jac: np.ndarray, residuals: np.ndarray, n_params: int = 6
                            ) -> np.ndarray:
    """``(J^T J)^-1 s^2`` with ``s^2 = |r|^2 / (m - n)``; infinite where J is rank deficient."""
    J = np.asarray(jac, dtype=np.float64)
    r = np.asarray(residuals, dtype=np.float64)
    dof = max(len(r) - n_params, 1)
    s2 = float(r @ r) / dof
    JTJ = J.T @ J
    w, V = np.linalg.eigh(JTJ)
    tiny = w.max() * 1e-12 if w.max() > 0 else 1.0
    inv_w = np.where(w > tiny, 1.0 / np.where(w > tiny, w, 1.0), 1e12)
    return (V * inv_w) @ V.T * s2


def check_overlap(camera: CameraModel, T_cam_lidar: np.ndarray, points: np.ndarray,
                  name: str = "cloud") -> np.ndarray:
    """Mask of LiDAR points that project inside the image; raise when none does.

    Raises
    ------
    ExtrinsicsError
        ``"cloud does not overlap the image: 0 of N points project inside"``.
    """
    pts = np.asarray(points, dtype=np.float64)
    pc = pts @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
    uv, ok = camera.project(pc)
    inside = ok & (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width - 1) & (uv[:, 1] >= 0) & (
        uv[:, 1] <= camera.height - 1)
    inside &= np.where(ok, True, False)
    if not inside.any():
        raise ExtrinsicsError(
            f"{name} does not overlap the image: 0 of {len(pts)} points project inside")
    return inside


def _normalized(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    return undistort_normalized(camera.normalized_from_pixels(uv), camera.D,
                                camera.distortion_model)


def _check_pairs(uv: object, xyz: object) -> tuple[np.ndarray, np.ndarray]:
    uv = np.asarray(uv, dtype=np.float64)
    xyz = np.asarray(xyz, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ShapeError(f"uv: expected shape (N, 2), got {uv.shape}")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ShapeError(f"points_lidar: expected shape (N, 3), got {xyz.shape}")
    if len(uv) != len(xyz):
        raise ShapeError(f"uv and points_lidar: {len(uv)} pixels but {len(xyz)} points")
    if not (np.isfinite(uv).all() and np.isfinite(xyz).all()):
        raise WorkbenchError("correspondences must be finite numbers")
    return uv, xyz


#: Fewest correspondences the points method accepts (RANSAC minimal set 4, plus redundancy for
#: a residual and an uncertainty).
MIN_POINT_PAIRS = 6


def calibrate_extrinsics_points(uv: np.ndarray, points_lidar: np.ndarray, camera: CameraModel,
                                *, ransac_px: float = 4.0, T_init: np.ndarray | None = None,
                                frame: str = "pairs") -> ExtrinsicsResult:
    """``T_cam_lidar`` from picked pixel <-> LiDAR-point correspondences.

    ``cv2.solvePnPRansac`` on undistorted normalised coordinates (any distortion model), then
    a Levenberg-Marquardt refinement of the reprojection error in distorted pixels over the
    RANSAC inliers (``scipy.optimize.least_squares`` on the model's own projection), the
    inliers re-taken within ``max(ransac_px, 3.5 sigma)`` of the refined pose (``sigma`` the
    pixel noise from the median error: a threshold inside the noise cuts its tails and the
    covariance with them). Measured on a generated session (5 board poses, the corners OpenCV
    finds against the board corners picked in the LiDAR frame with 5 mm noise): 0.15 degrees
    and 0.4 cm.

    Parameters
    ----------
    uv : (N, 2) ndarray
        Pixels (distorted, as in the image).
    points_lidar : (N, 3) ndarray
        The same points in the LiDAR frame (metres).
    camera : CameraModel
    ransac_px : float
        RANSAC inlier threshold in pixels.
    T_init : (4, 4) ndarray, optional
        Starting pose instead of RANSAC.

    Returns
    -------
    ExtrinsicsResult
        ``residual`` = RMS reprojection error (px) of the inliers; ``details["inliers"]``
        is the inlier mask, ``details["per_point_px"]`` the per-point errors.

    Raises
    ------
    ExtrinsicsError
        Fewer than :data:`MIN_POINT_PAIRS` pairs, collinear LiDAR points, or no pose found.
    """
    uv, xyz = _check_pairs(uv, points_lidar)
    n = len(uv)
    if n < MIN_POINT_PAIRS:
        raise ExtrinsicsError(
            f"points method: need at least {MIN_POINT_PAIRS} correspondences, got {n}")
    centred = xyz - xyz.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] <= 0 or sv[1] / sv[0] < 1e-3:
        raise ExtrinsicsError(
            f"points method: the {n} LiDAR points are collinear (singular values "
            f"{', '.join(f'{s:.3g}' for s in sv)}); pick points that span an area")
    if T_init is None:
        xy = _normalized(camera, uv)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            xyz.reshape(-1, 1, 3), xy.reshape(-1, 1, 2), np.eye(3), None,
            reprojectionError=ransac_px / camera.fx, iterationsCount=500, confidence=0.999,
            flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < MIN_POINT_PAIRS:
            raise ExtrinsicsError(
                f"points method: no pose explains at least {MIN_POINT_PAIRS} of the {n} pairs "
                f"within {ransac_px} px")
        T0 = np.eye(4)
        T0[:3, :3] = cv2.Rodrigues(rvec)[0]
        T0[:3, 3] = tvec.reshape(3)
        inliers = np.zeros(n, bool)
        inliers[inl.reshape(-1)] = True
    else:
        T0 = check_transform(T_init, "T_init")
        inliers = np.ones(n, bool)

    def resid(x, sel):
        T = perturb_transform(T0, x)
        pc = xyz[sel] @ T[:3, :3].T + T[:3, 3]
        pc[:, 2] = np.maximum(pc[:, 2], 1e-6)
        proj, _ = camera.project(pc)
        return (proj - uv[sel]).ravel()

    x = np.zeros(6)
    for _ in range(3):  # refine, re-select inliers by the refined pose, refine again
        sol = least_squares(resid, x, args=(inliers,), method="lm", x_scale=1.0)
        x = sol.x
        err = np.linalg.norm(resid(x, np.ones(n, bool)).reshape(-1, 2), axis=1)
        # inliers within the RANSAC threshold or 3.5 sigma of the pixel noise, whichever is
        # larger: a threshold inside the noise cuts its tails and the covariance shrinks with
        # them (sigma from the median 2D error, Rayleigh: median = 1.177 sigma)
        sig_px = float(np.median(err[inliers])) / 1.177
        new = err < max(ransac_px, 3.5 * sig_px)
        if new.sum() < MIN_POINT_PAIRS or np.array_equal(new, inliers):
            break
        inliers = new
    sol = least_squares(resid, x, args=(inliers,), method="lm")
    T = perturb_transform(T0, sol.x)
    # re-linearise about the solution so the covariance is that of a perturbation of T
    T0 = T
    r = resid(np.zeros(6), inliers)
    J = _numeric_jacobian(lambda d: resid(d, inliers), np.zeros(6))
    cov = gauss_newton_covariance(J, r)
    per_point = np.linalg.norm(resid(np.zeros(6), np.ones(n, bool)).reshape(-1, 2), axis=1)
    rms = float(np.sqrt(np.mean(per_point[inliers] ** 2)))
    return ExtrinsicsResult(T_cam_lidar=T, residual=rms, residual_unit="px", covariance=cov,
                            frames=[frame], method="points",
                            details={"inliers": inliers, "per_point_px": per_point,
                                     "n_pairs": n, "n_inliers": int(inliers.sum())})


def _numeric_jacobian(fun, x0: np.ndarray, steps: tuple[float, float] = (1e-6, 1e-6)
                      ) -> np.ndarray:
    """Central-difference Jacobian of a residual function of the 6-vector perturbation."""
    x0 = np.asarray(x0, dtype=np.float64)
    cols = []
    for i in range(len(x0)):
        h = steps[0] if i < 3 else steps[1]
        e = np.zeros_like(x0)
        e[i] = h
        cols.append((fun(x0 + e) - fun(x0 - e)) / (2 * h))
    return np.stack(cols, axis=1)


def relative_transform(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``T_a @ inv(T_b)``: the fixed transform taking frame b's pose to frame a's."""
    return check_transform(T_a, "T_a") @ invert_transform(T_b)


#: What data would constrain each axis better, per method (camera optical axes: x right,
#: y down, z forward).
_ADVICE = {
    "target": {
        "rot_x": "tilt the board more about the camera's x axis (top towards or away from "
                 "the camera) in some views",
        "rot_y": "turn the board more about the camera's y axis (left or right edge towards "
                 "the camera) in some views",
        "rot_z": "tilt the board more, both ways, in more views (a rotation about the viewing "
                 "axis is fixed by tilted boards' normals)",
        "trans": "more views, with the board at several distances and tilted (parallel boards "
                 "leave the translation along them free)",
    },
    "points": {
        "rot": "more pairs, spread over the whole image",
        "trans": "more pairs, at several distances (near and far points)",
    },
    "refine": {
        "rot": "more frames, facing more structure (edges across the whole image)",
        "trans": "more frames facing more structure near the sensor (a few metres away: "
                 "distant edges trade a translation for a rotation)",
    },
}


def constraint_advice(result: ExtrinsicsResult) -> list[str]:
    """Per poorly constrained axis of a result, its sigma and what data would fix it.

    Returns
    -------
    list of str
        One line per axis of ``result.poorly_constrained`` (empty when none), e.g.
        ``"rot_x: sigma 0.81 deg > 0.5: tilt the board more about the camera's x axis ..."``.
    """
    table = _ADVICE.get(result.method, _ADVICE["refine"])
    sig = np.concatenate([result.sigma_rot_deg, result.sigma_trans_m])
    out = []
    for name in result.poorly_constrained:
        k = AXES.index(name)
        if k < 3:
            what = f"sigma {sig[k]:.2f} deg > {result.poor_rot_deg:g}"
        else:
            what = f"sigma {sig[k] * 100:.1f} cm > {result.poor_trans_m * 100:g}"
        hint = table.get(name) or table.get(name.split("_")[0], "more data")
        out.append(f"{name}: {what}: {hint}")
    return out
