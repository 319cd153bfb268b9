"""Camera models: pinhole with OpenCV's ``plumb_bob``, ``rational_polynomial`` and
``equidistant`` (fisheye) distortions, as ROS ``camera_info`` names them.

Points are in the camera's optical frame (x right, y down, z forward). Every function
is vectorised over ``(N, 3)`` points or ``(N, 2)`` pixels; no loop over points.

Model equations (OpenCV's ``calib3d``; ``cv2.projectPoints`` and
``cv2.fisheye.projectPoints`` give the same pixels to 1e-6 px):

.. math::

    x = X/Z,\\; y = Y/Z,\\; r^2 = x^2 + y^2 \\\\
    \\text{plumb\\_bob / rational:}\\quad
    s = \\frac{1 + k_1 r^2 + k_2 r^4 + k_3 r^6}{1 + k_4 r^2 + k_5 r^4 + k_6 r^6},\\;
    x' = x s + 2 p_1 x y + p_2 (r^2 + 2 x^2),\\;
    y' = y s + p_1 (r^2 + 2 y^2) + 2 p_2 x y \\\\
    \\text{equidistant:}\\quad \\theta = \\arctan r,\\;
    \\theta_d = \\theta (1 + k_1 \\theta^2 + k_2 \\theta^4 + k_3 \\theta^6 + k_4 \\theta^8),\\;
    x' = x \\theta_d / r \\\\
    u = f_x x' + c_x,\\; v = f_y y' + c_y
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ShapeError, WorkbenchError

__all__ = [
    "DISTORTION_MODELS",
    "CameraModel",
    "distort_normalized",
    "undistort_normalized",
]

#: ROS distortion model name -> number of coefficients.
DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}


def _check_xy(xy: object, name: str) -> np.ndarray:
    arr = np.asarray(xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ShapeError(f"{name}: expected shape (N, 2), got {arr.shape}")
    return arr


def _coeffs(D: np.ndarray, model: str) -> np.ndarray:
    n = DISTORTION_MODELS[model]
    out = np.zeros(max(n, 8))
    out[: len(D)] = D
    return out


def distort_normalized(xy: np.ndarray, D: np.ndarray, model: str = "plumb_bob") -> np.ndarray:
    """Apply a distortion to normalised image coordinates ``(X/Z, Y/Z)``.

    Parameters
    ----------
    xy : (N, 2) ndarray
        Undistorted normalised coordinates.
    D : (n,) ndarray
        Coefficients in OpenCV order (k1 k2 p1 p2 k3 [k4 k5 k6]) or k1..k4 (equidistant).
    model : {"plumb_bob", "rational_polynomial", "equidistant"}

    Returns
    -------
    (N, 2) ndarray
        Distorted normalised coordinates (multiply by K to get pixels).
    """
    xy = _check_xy(xy, "xy")
    k = _coeffs(np.asarray(D, dtype=np.float64).reshape(-1), model)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    if model == "equidistant":
        r = np.sqrt(r2)
        th = np.arctan(r)
        th2 = th * th
        thd = th * (1 + th2 * (k[0] + th2 * (k[1] + th2 * (k[2] + th2 * k[3]))))
        scale = np.where(r > 1e-12, thd / np.where(r > 1e-12, r, 1.0), 1.0)
        return np.stack([x * scale, y * scale], axis=1)
    k1, k2, p1, p2, k3, k4, k5, k6 = k[:8]
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def undistort_normalized(
    xy_d: np.ndarray, D: np.ndarray, model: str = "plumb_bob", iterations: int = 30
) -> np.ndarray:
    """Invert :func:`distort_normalized` (Newton iterations on the 2x2 Jacobian).

    Parameters
    ----------
    xy_d : (N, 2) ndarray
        Distorted normalised coordinates.
    D, model
        As in :func:`distort_normalized`.
    iterations : int
        Maximum Newton steps (it stops earlier once every point moved < 1e-14).

    Returns
    -------
    (N, 2) ndarray
        Undistorted normalised coordinates ``(X/Z, Y/Z)``.
    """
    xy_d = _check_xy(xy_d, "xy_d")
    D = np.asarray(D, dtype=np.float64).reshape(-1)
    if model == "equidistant":
        k = _coeffs(D, model)
        thd = np.hypot(xy_d[:, 0], xy_d[:, 1])
        th = thd.copy()
        for _ in range(iterations):
            th2 = th * th
            f = th * (1 + th2 * (k[0] + th2 * (k[1] + th2 * (k[2] + th2 * k[3])))) - thd
            df = 1 + th2 * (3 * k[0] + th2 * (5 * k[1] + th2 * (7 * k[2] + th2 * 9 * k[3])))
            step = f / df
            th = np.clip(th - step, 0.0, np.pi / 2 - 1e-9)
            if np.all(np.abs(step) < 1e-14):
                break
        scale = np.where(thd > 1e-12, np.tan(th) / np.where(thd > 1e-12, thd, 1.0), 1.0)
        return xy_d * scale[:, None]
    xy = xy_d.copy()
    eps = 1e-7
    for _ in range(iterations):
        f = distort_normalized(xy, D, model) - xy_d
        jx = (distort_normalized(xy + [eps, 0], D, model) - distort_normalized(
            xy - [eps, 0], D, model)) / (2 * eps)
        jy = (distort_normalized(xy + [0, eps], D, model) - distort_normalized(
            xy - [0, eps], D, model)) / (2 * eps)
        a, c = jx[:, 0], jx[:, 1]
        b, d = jy[:, 0], jy[:, 1]
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-15, 1e-15, det)
        dx = (d * f[:, 0] - b * f[:, 1]) / det
        dy = (-c * f[:, 0] + a * f[:, 1]) / det
        xy = xy - np.stack([dx, dy], axis=1)
        if np.all(np.abs(f) < 1e-14):
            break
    return xy


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera: intrinsics ``K``, distortion ``D`` and image size.

    Parameters
    ----------
    K : (3, 3) ndarray
        Camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] (the skew ``s`` is kept in
        files but, as in OpenCV's projection functions, only fx fy cx cy are used).
    D : (n,) ndarray
        Distortion coefficients of ``distortion_model`` (5, 8 or 4 values; fewer are
        padded with zeros).
    width, height : int
        Image size in pixels.
    distortion_model : {"plumb_bob", "rational_polynomial", "equidistant"}
    name : str
        ``camera_name`` of a camera_info file.
    R : (3, 3) ndarray
        Rectification rotation (identity for a monocular camera).
    P : (3, 4) ndarray, optional
        Projection matrix of the rectified image (default ``[K | 0]``).

    Examples
    --------
    >>> cam = CameraModel(K=[[500, 0, 320], [0, 500, 240], [0, 0, 1]], D=[0, 0, 0, 0, 0],
    ...                   width=640, height=480)
    >>> uv, valid = cam.project([[0.1, -0.2, 2.0], [0.0, 0.0, -1.0]])
    >>> uv[0].tolist(), valid.tolist()
    ([345.0, 190.0], [True, False])
    """

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    distortion_model: str = "plumb_bob"
    name: str = "camera"
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: np.ndarray | None = None

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape == (9,):
            K = K.reshape(3, 3)
        if K.shape != (3, 3):
            raise ShapeError(f"K: expected a 3x3 matrix (or 9 values), got shape {K.shape}")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]):
            raise WorkbenchError(
                f"K: expected fx > 0, fy > 0 and last row [0, 0, 1], got {K.tolist()}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise WorkbenchError(
                f"distortion_model: expected one of {', '.join(DISTORTION_MODELS)}, "
                f"got {self.distortion_model!r}")
        n = DISTORTION_MODELS[self.distortion_model]
        D = np.asarray(self.D, dtype=np.float64).reshape(-1)
        if len(D) > n or (self.distortion_model == "equidistant" and len(D) != n):
            raise ShapeError(
                f"D: {self.distortion_model} takes {n} coefficients, got {len(D)}")
        if self.distortion_model != "equidistant" and len(D) not in (0, 4, 5, 8) and len(D) < n:
            raise ShapeError(f"D: expected 4, 5 or 8 coefficients, got {len(D)}")
        D = np.concatenate([D, np.zeros(n - len(D))])
        if not np.all(np.isfinite(D)) or not np.all(np.isfinite(K)):
            raise WorkbenchError("K and D must be finite")
        R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        P = np.hstack([K, np.zeros((3, 1))]) if self.P is None else np.asarray(
            self.P, dtype=np.float64).reshape(3, 4)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise WorkbenchError(f"image size must be positive, got {self.width}x{self.height}")
        for key, val in (("K", K), ("D", D), ("R", R), ("P", P)):
            object.__setattr__(self, key, val)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels (OpenCV's ``imageSize`` order)."""
        return self.width, self.height

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def is_fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project points in the camera optical frame to distorted pixels.

        Parameters
        ----------
        points_cam : (N, 3) array_like
            Points, x right, y down, z forward (metres).

        Returns
        -------
        uv : (N, 2) ndarray
            Pixel coordinates (NaN where not valid).
        valid : (N,) bool ndarray
            False for points at or behind the camera (z <= 0) or not finite: they are
            flagged, never drawn.
        """
        P = np.asarray(points_cam, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ShapeError(f"points_cam: expected shape (N, 3), got {P.shape}")
        valid = np.isfinite(P).all(axis=1) & (P[:, 2] > 0)
        z = np.where(valid, P[:, 2], 1.0)
        xy = np.stack([P[:, 0] / z, P[:, 1] / z], axis=1)
        xy[~valid] = 0.0
        uv = self.pixels_from_normalized(distort_normalized(xy, self.D, self.distortion_model))
        uv[~valid] = np.nan
        return uv, valid

    def pixels_from_normalized(self, xy: np.ndarray) -> np.ndarray:
        """``(N, 2)`` distorted normalised coordinates -> pixels (fx, fy, cx, cy)."""
        xy = _check_xy(xy, "xy")
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def normalized_from_pixels(self, uv: np.ndarray) -> np.ndarray:
        """``(N, 2)`` pixels -> distorted normalised coordinates."""
        uv = _check_xy(uv, "uv")
        return np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Rays through distorted pixels: ``(N, 3)`` unit vectors in the optical frame."""
        xy = undistort_normalized(self.normalized_from_pixels(uv), self.D, self.distortion_model)
        rays = np.hstack([xy, np.ones((len(xy), 1))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)
