"""Boxes around clusters: the deployed clustering node's AABB and OBB search.

``OBB: false`` (:func:`aabb`): the axis-aligned box of the cluster.
**Deployed defect**: the node reports the box's max corner as its size
instead of ``max - min``; ``deployed_size=True`` reproduces that.

``OBB: true`` (:func:`obb_step_search`): a rotation search about z. The
footprint area ``dx * dy`` of the axis-aligned box is the best at angle 0;
the cluster, centred on its axis-aligned box centre, is then rotated by
``k * step`` degrees for k = 1, 2, ... while ``k * step < 180``, and an angle
replaces the best only when its axis-aligned footprint is strictly smaller
(ties keep the earlier angle; areas within a relative 1e-9 are a tie, so
that exact ties are not broken by rounding). The box reported has the centre of the
*original* axis-aligned box (not of the rotated one), the extents of the
winning rotated box (z unchanged) and ``yaw = -angle``. **Deployed defect**:
for an odd ``step`` the node rotates by ``step - 1`` degrees per pass while
reporting ``k * step``; ``deployed_odd_step=True`` reproduces that.

All angles are evaluated at once: one matrix product rotates the cluster by
every tested angle.

Beside the deployed boxes, :func:`fit_box` / :func:`fit_boxes` take a ``fit``:
``"step"`` (the deployed search), ``"aabb"``, ``"pca"``, ``"min_area"`` (exact
minimum-area footprint) or ``"lshape"`` (Zhang et al. 2017); see
:mod:`workbench.lidar.box_fits`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ParamsError
from ..types import Box3D, check_points
from .box_fits import _finite_xyz, lshape_box, min_area_box, pca_box

__all__ = ["FITS", "aabb", "fit_box", "fit_boxes", "obb_angles", "obb_step_search"]

#: The box fits :func:`fit_box` knows; ``"step"`` is the deployed one (``OBB: true``).
FITS = ("step", "aabb", "pca", "min_area", "lshape")

#: Areas closer than this (relative) count as a tie: angles that tie exactly
#: (a rectangle aligned at 30 and at 120 degrees) must not be told apart by rounding.
_TIE_RTOL = 1e-9


def aabb(points: np.ndarray, *, deployed_size: bool = False, frame: str = "lidar") -> Box3D:
    """Axis-aligned bounding box of a cluster (``OBB: false``).

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster's points (non-finite ones are ignored), N >= 1.
    deployed_size : bool
        Report the max corner as the size, as the deployed node does (defect).
    frame : str
        Frame of the points, copied to the box.

    Returns
    -------
    Box3D
        ``center = (min + max) / 2``, ``size = max - min`` (or ``max``), yaw 0.

    Examples
    --------
    >>> import numpy as np
    >>> box = aabb(np.array([[1.0, 2, 0], [3, 3, 1]]))
    >>> box.center.tolist(), box.size.tolist()
    ([2.0, 2.5, 0.5], [2.0, 1.0, 1.0])
    >>> aabb(np.array([[1.0, 2, 0], [3, 3, 1]]), deployed_size=True).size.tolist()
    [3.0, 3.0, 1.0]
    """
    pts = _finite_xyz(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = hi.copy() if deployed_size else hi - lo
    return Box3D(center=(lo + hi) / 2.0, size=size, yaw=0.0, frame=frame)


def obb_angles(step: int, *, deployed_odd_step: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The angles the deployed OBB search tests for ``step`` degrees.

    Parameters
    ----------
    step : int
        The deployed ``step`` parameter in degrees (>= 1).
    deployed_odd_step : bool
        Reproduce the defect: rotate by ``k * (step - 1)`` for an odd step.

    Returns
    -------
    reported : (K,) ndarray
        Angles reported, in degrees: ``0, step, 2 step, ...`` while ``< 180``.
    applied : (K,) ndarray
        Angles the cluster is actually rotated by, in degrees.

    Examples
    --------
    >>> obb_angles(90)[0].tolist()
    [0, 90]
    >>> [a.tolist() for a in obb_angles(45, deployed_odd_step=True)]
    [[0, 45, 90, 135], [0, 44, 88, 132]]
    """
    if isinstance(step, bool) or int(step) != step or int(step) < 1:
        raise ParamsError(f"step: expected an integer number of degrees >= 1, got {step!r}")
    step = int(step)
    k = np.arange(0, -(-180 // step))  # k * step < 180
    reported = k * step
    per_pass = step - 1 if (deployed_odd_step and step % 2 == 1) else step
    return reported, k * per_pass


def obb_step_search(
    points: np.ndarray,
    step: int,
    *,
    deployed_odd_step: bool = False,
    rotated_center: bool = False,
    frame: str = "lidar",
) -> Box3D:
    """The deployed node's oriented box: search the yaw in steps of ``step`` degrees.

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster's points (non-finite ones are ignored), N >= 1.
    step : int
        Angular step in degrees (the deployed ``step``), >= 1.
    deployed_odd_step : bool
        Reproduce the odd-step defect (rotation by ``step - 1`` per pass).
    rotated_center : bool
        Report the centre of the winning rotated box (mapped back to the
        cloud frame) instead of the deployed original-AABB centre. The
        deployed behaviour is the default.
    frame : str
        Frame of the points, copied to the box.

    Returns
    -------
    Box3D
        ``yaw = -radians(angle)`` of the winning angle, ``size`` its rotated
        extents (z extent unchanged), centre as described above.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.geometry import rot_z
    >>> u, v = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-0.5, 0.5, 21))
    >>> rect = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)]) @ rot_z(np.radians(-30)).T
    >>> box = obb_step_search(rect, 30)
    >>> round(float(np.degrees(box.yaw)), 6), box.size.round(6).tolist()
    (-30.0, [2.0, 1.0, 0.0])
    """
    pts = _finite_xyz(points)
    reported, applied = obb_angles(step, deployed_odd_step=deployed_odd_step)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2.0
    xy = (pts[:, :2] - center[:2]).T  # (2, N)
    theta = np.radians(applied.astype(np.float64))
    c, s = np.cos(theta), np.sin(theta)
    right = applied % 90 == 0  # exact values at multiples of 90 degrees, so that ties stay ties
    quarter = (applied[right] // 90) % 4
    c[right] = np.array([1.0, 0.0, -1.0, 0.0])[quarter]
    s[right] = np.array([0.0, 1.0, 0.0, -1.0])[quarter]
    rot = np.empty((2 * len(theta), 2))
    rot[0::2, 0], rot[0::2, 1] = c, -s  # x' = c x - s y
    rot[1::2, 0], rot[1::2, 1] = s, c  # y' = s x + c y
    turned = (rot @ xy).reshape(len(theta), 2, -1)  # (K, 2, N)
    tmin, tmax = turned.min(axis=2), turned.max(axis=2)
    ext = tmax - tmin  # (K, 2)
    area = ext[:, 0] * ext[:, 1]
    best = 0
    best_area = float(area[0])
    for k, a in enumerate(area.tolist()):  # strict improvement, in order
        if a < best_area * (1.0 - _TIE_RTOL):
            best, best_area = k, a
    size = np.array([ext[best, 0], ext[best, 1], hi[2] - lo[2]])
    out_center = center.copy()
    if rotated_center:
        mid = (tmin[best] + tmax[best]) / 2.0  # in the rotated frame
        cb, sb = c[best], s[best]
        out_center[:2] = center[:2] + np.array(
            [cb * mid[0] + sb * mid[1], -sb * mid[0] + cb * mid[1]]
        )
    yaw = 0.0 - np.radians(float(reported[best]))  # 0.0 - x: no negative zero
    return Box3D(center=out_center, size=size, yaw=yaw, frame=frame)


def fit_box(
    points: np.ndarray,
    fit: str = "step",
    *,
    step: int = 30,
    lshape_criterion: str = "variance",
    frame: str = "lidar",
    deployed_size: bool = False,
    deployed_odd_step: bool = False,
) -> Box3D:
    """One box around one cluster with the chosen fit.

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster's points (non-finite ones are ignored), N >= 1.
    fit : {"step", "aabb", "pca", "min_area", "lshape"}
        ``"step"``: :func:`obb_step_search` with ``step``; ``"aabb"``: :func:`aabb`;
        ``"pca"``, ``"min_area"``, ``"lshape"``: :mod:`workbench.lidar.box_fits`.
    step : int
        Degrees of the step search.
    lshape_criterion : {"area", "closeness", "variance"}
        Criterion of the L-shape fit.
    frame : str
        Frame of the points, copied to the box.
    deployed_size, deployed_odd_step : bool
        The deployed defects of ``"aabb"`` and ``"step"``.

    Returns
    -------
    Box3D
    """
    if fit == "step":
        return obb_step_search(points, step, deployed_odd_step=deployed_odd_step, frame=frame)
    if fit == "aabb":
        return aabb(points, deployed_size=deployed_size, frame=frame)
    if fit == "pca":
        return pca_box(points, frame=frame)
    if fit == "min_area":
        return min_area_box(points, frame=frame)
    if fit == "lshape":
        return lshape_box(points, lshape_criterion, frame=frame)
    raise ParamsError(f"fit: expected one of {FITS}, got {fit!r}")


def fit_boxes(
    points: np.ndarray,
    clusters: Sequence[np.ndarray],
    obb: bool,
    step: int,
    *,
    fit: str | None = None,
    lshape_criterion: str = "variance",
    frame: str = "lidar",
    deployed_size: bool = False,
    deployed_odd_step: bool = False,
) -> list[Box3D]:
    """One box per cluster, as the clustering node publishes them.

    Parameters
    ----------
    points : (N, 3) array_like
        The clustered cloud.
    clusters : sequence of (n_i,) int ndarray
        Point indices of each cluster (e.g. from :func:`euclidean_clusters`).
    obb : bool
        The deployed ``OBB``: oriented search (True) or axis-aligned box.
    step : int
        The deployed ``step`` in degrees (used when ``obb``).
    fit : {"step", "aabb", "pca", "min_area", "lshape"}, optional
        The box fit (:func:`fit_box`); None (default) is the deployed choice,
        ``"step"`` when ``obb`` else ``"aabb"``.
    lshape_criterion : {"area", "closeness", "variance"}
        Criterion of the ``"lshape"`` fit.
    frame : str
        Frame of the points, copied to the boxes.
    deployed_size, deployed_odd_step : bool
        Reproduce the deployed defects (see :func:`aabb`, :func:`obb_step_search`).

    Returns
    -------
    list of Box3D
        In cluster order, label "Unknown", ``track_id`` = index in the frame.
    """
    pts = check_points(points)
    how = ("step" if obb else "aabb") if fit is None else fit
    if how not in FITS:
        raise ParamsError(f"fit: expected one of {FITS}, got {fit!r}")
    boxes = []
    for i, idx in enumerate(clusters):
        sel = pts[np.asarray(idx, dtype=np.int64)]
        box = fit_box(sel, how, step=step, lshape_criterion=lshape_criterion, frame=frame,
                      deployed_size=deployed_size, deployed_odd_step=deployed_odd_step)
        boxes.append(
            Box3D(
                box.center, box.size, box.yaw, label="Unknown", score=0.0, track_id=i, frame=frame
            )
        )
    return boxes
