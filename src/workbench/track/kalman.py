"""SORT's constant-velocity box model (Bewley et al. 2016, ``abewley/sort``).

State ``[u, v, s, r, du, dv, ds]``: box centre ``u, v``, area ``s``, aspect ratio
``r = w / h`` (held constant) and the velocities of ``u, v, s``; measurement
``[u, v, s, r]``. :func:`sort_box_filter` builds the model as a
:class:`filterpy.kalman.KalmanFilter` with SORT's exact matrices and noise
settings; :class:`BoxKalmanBank` runs the same filter for many tracks at once
(stacked states, batched matrix products, filterpy's Joseph-form update), which
is what :class:`~workbench.track.sort.Sort` uses.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from ..errors import ShapeError

__all__ = ["BoxKalmanBank", "SORT_F", "SORT_H", "SORT_P0", "SORT_Q", "SORT_R",
           "sort_box_filter", "xyxy_to_z", "x_to_xyxy"]  # fmt: skip

SORT_F = np.eye(7)
SORT_F[0, 4] = SORT_F[1, 5] = SORT_F[2, 6] = 1.0
"""(7, 7) transition: constant velocity of u, v, s (dt = 1 frame)."""
SORT_H = np.eye(4, 7)
"""(4, 7) measurement: u, v, s, r."""
SORT_R = np.eye(4)
SORT_R[2:, 2:] *= 10.0
"""(4, 4) measurement noise: 1 for u, v; 10 for s, r."""
SORT_P0 = np.eye(7)
SORT_P0[4:, 4:] *= 1000.0
SORT_P0 *= 10.0
"""(7, 7) initial covariance: 10 for the measured part, 1e4 for the unobserved velocities."""
SORT_Q = np.eye(7)
SORT_Q[-1, -1] *= 0.01
SORT_Q[4:, 4:] *= 0.01
"""(7, 7) process noise: 1 for u, v, s, r; 0.01 for du, dv; 1e-4 for ds."""


def _xyxy_to_z(b: np.ndarray) -> np.ndarray:
    # no errstate here: Sort.update sets it once per frame (a box of height 0 gives r = inf/nan)
    wh = b[:, 2:4] - b[:, :2]
    out = np.empty((len(b), 4))
    out[:, :2] = b[:, :2] + wh / 2.0
    out[:, 2] = wh[:, 0] * wh[:, 1]
    out[:, 3] = wh[:, 0] / wh[:, 1]
    return out


def _x_to_xyxy(x: np.ndarray) -> np.ndarray:
    # SORT's convert_x_to_bbox; NaN where s * r < 0 (no errstate here, see _xyxy_to_z)
    half = np.empty((len(x), 2))
    w = np.sqrt(x[:, 2] * x[:, 3])
    half[:, 0] = w
    half[:, 1] = x[:, 2] / w
    half /= 2.0
    out = np.empty((len(x), 4))
    out[:, :2] = x[:, :2] - half
    out[:, 2:] = x[:, :2] + half
    return out


def xyxy_to_z(xyxy: np.ndarray) -> np.ndarray:
    """``(N, 4)`` boxes ``x1, y1, x2, y2`` -> ``(N, 4)`` measurements ``u, v, s, r``."""
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _xyxy_to_z(b)


def x_to_xyxy(x: np.ndarray) -> np.ndarray:
    """``(N, >=4)`` states -> ``(N, 4)`` boxes ``x1, y1, x2, y2`` (NaN where ``s * r < 0``)."""
    x = np.asarray(x, dtype=np.float64)
    x = x.reshape(len(x), -1) if x.size else x.reshape(0, 7)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _x_to_xyxy(x)


def sort_box_filter(xyxy: np.ndarray) -> KalmanFilter:
    """A filterpy ``KalmanFilter`` set up as SORT's ``KalmanBoxTracker`` does for one box.

    Parameters
    ----------
    xyxy : (4,) array
        The first detection ``x1, y1, x2, y2``.
    """
    kf = KalmanFilter(dim_x=7, dim_z=4)
    kf.F = SORT_F.copy()
    kf.H = SORT_H.copy()
    kf.R = SORT_R.copy()
    kf.P = SORT_P0.copy()
    kf.Q = SORT_Q.copy()
    kf.x[:4] = xyxy_to_z(xyxy).reshape(4, 1)
    return kf


# SORT's matrices keep P block-diagonal in (u, du), (v, dv), (s, ds) and (r): F couples each
# coordinate only with its own velocity and H, Q, R, P0 are diagonal. The bank therefore runs
# the filter as four independent 2x2 filters per track, on (N, 4) columns (r's velocity is 0
# with variance 0), giving filterpy's numbers without (N, 7, 7) products.
_QP = np.diag(SORT_Q)[:4]
_QV = np.append(np.diag(SORT_Q)[4:], 0.0)
_RP = np.diag(SORT_R).copy()
_P0A = np.diag(SORT_P0)[:4]
_P0D = np.append(np.diag(SORT_P0)[4:], 0.0)


def update_rows(D: np.ndarray, z: np.ndarray) -> None:
    """filterpy's update of the ``(M, 20)`` bank rows ``D`` in place with ``(M, 4)``
    measurements ``u, v, s, r``.

    Per coordinate, with S = var(pos) + R: K = (var(pos), cov(pos, vel)) / S; the Joseph form
    filterpy evaluates reduces to var' = R Ka, cov' = R Kb, var(vel)' = var(vel) - Kb
    cov(pos, vel).
    """
    cov = D[:, 8:16].reshape(-1, 2, 4)
    K = cov / (cov[:, 0] + _RP)[:, None, :]
    y = z - D[:, :4]
    D[:, 16:20] -= K[:, 1] * cov[:, 1]
    D[:, :8] += (K * y[:, None, :]).reshape(-1, 8)
    D[:, 8:16] = (K * _RP).reshape(-1, 8)


class BoxKalmanBank:
    """SORT's box filter for ``N`` tracks at once (the numbers of ``N`` filterpy filters).

    The state is held as ``(N, 20)`` columns: position ``u, v, s, r``, velocity
    ``du, dv, ds, 0``, and per coordinate the covariance entries ``var(pos)``,
    ``cov(pos, vel)`` and ``var(vel)`` (the rest of SORT's ``P`` stays zero).
    :attr:`x` and :attr:`P` give the full filterpy-shaped arrays.
    """

    def __init__(self) -> None:
        self.data = np.zeros((0, 20))

    def __len__(self) -> int:
        return len(self.data)

    @property
    def x(self) -> np.ndarray:
        """``(N, 7)`` states ``u, v, s, r, du, dv, ds``."""
        return self.data[:, :7].copy()

    @property
    def P(self) -> np.ndarray:
        """``(N, 7, 7)`` covariances."""
        n = len(self.data)
        P = np.zeros((n, 7, 7))
        a, b, d = self.data[:, 8:12], self.data[:, 12:16], self.data[:, 16:20]
        for k in range(4):
            P[:, k, k] = a[:, k]
        for k in range(3):
            P[:, k, 4 + k] = P[:, 4 + k, k] = b[:, k]
            P[:, 4 + k, 4 + k] = d[:, k]
        return P

    def add(self, xyxy: np.ndarray) -> None:
        """Append one track per ``(M, 4)`` box, initialised as :func:`sort_box_filter`."""
        z = xyxy_to_z(xyxy)
        rows = np.zeros((len(z), 20))
        rows[:, :4] = z
        rows[:, 8:12] = _P0A
        rows[:, 16:20] = _P0D
        self.data = np.concatenate([self.data, rows])

    def keep(self, mask: np.ndarray) -> None:
        """Keep the tracks of a boolean mask or index array (drop the others)."""
        self.data = self.data[mask]

    def predict(self) -> None:
        """SORT's predict for every track: ``ds`` zeroed when the area would go non-positive."""
        D = self.data  # owned: updated in place
        D[D[:, 6] + D[:, 2] <= 0, 6] = 0.0
        D[:, :4] += D[:, 4:8]
        b, d = D[:, 12:16], D[:, 16:20]
        D[:, 8:12] += (b + d) + b + _QP  # F P F^T + Q on each 2x2 block
        b += d
        d += _QV

    def update(self, index: np.ndarray, xyxy: np.ndarray) -> None:
        """filterpy's update of the tracks ``index`` with ``(M, 4)`` boxes (its Joseph form, closed form per block)."""
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        z = _xyxy_to_z(np.asarray(xyxy, dtype=np.float64).reshape(-1, 4))
        if len(z) != len(index):
            raise ShapeError(f"BoxKalmanBank.update: {len(index)} tracks but {len(z)} boxes")
        if not len(index):
            return
        D = self.data[index]
        update_rows(D, z)
        self.data[index] = D
