"""Box fits beside the deployed step search: PCA, exact minimum-area footprint, L-shape.

All three fit a rectangle to the cluster's bird's-eye view (x, y) and take the
height from the points' z range, so they return the same :class:`~workbench.types.Box3D`
as the deployed :func:`~workbench.lidar.obb_step_search` (rotation about z only).
They differ in how the yaw is chosen; the rectangle is then the tightest one at
that yaw (the extents of the points along the two axes, centred on them):

* :func:`pca_box`: the principal axis of the xy covariance (largest eigenvalue).
  Fast and stable, but the principal axis of a partial view (one long side and a
  short one) or of a square is not a side of the object.
* :func:`min_area_box`: the exact minimum-area enclosing rectangle. Its rectangle
  has a side collinear with an edge of the convex hull (Freeman & Shapira 1975),
  so every hull edge direction is tested at once (rotating calipers on the hull
  from ``scipy.spatial.ConvexHull``). This is the limit of the step search as the
  step goes to zero.
* :func:`lshape_box`: Zhang, Xu, Dong & Dolan, *Efficient L-Shape Fitting for
  Vehicle Detection Using Laser Scanners* (IEEE IV 2017), Algorithm 2: search
  ``theta`` in ``[0, pi/2)`` by ``step_deg``, project the points on
  ``e1 = (cos theta, sin theta)`` and ``e2 = (-sin theta, cos theta)``
  (``C1``, ``C2``), score the angle with one criterion and keep the best:

  - ``"area"`` (Algorithm 3): ``-(max C1 - min C1) (max C2 - min C2)``;
  - ``"closeness"`` (Algorithm 4): per axis, ``D1`` is whichever of
    ``max C1 - C1`` and ``C1 - min C1`` has the smaller Euclidean norm (the
    side the points lie along), likewise ``D2``; score ``sum 1 / max(min(D1, D2), d0)``;
  - ``"variance"`` (Algorithm 5): with the same ``D1``, ``D2``, the points nearer
    to the first side, ``E1 = {D1_i : D1_i < D2_i}``, and to the second,
    ``E2 = {D2_i : D2_i < D1_i}``; score ``-var(E1) - var(E2)`` (population
    variance, 0 for an empty set).

  ``nearest_edge=True`` takes, per point, the nearer of the two sides instead of one
  side per axis (Autoware's ``shape_estimation`` and PythonRobotics do this).

Output convention of the three fits (:func:`canonical_box`): the box's x axis is its
longer side (``size[0] >= size[1]``) and ``yaw`` is in ``[-pi/2, pi/2)``; a rectangle's
yaw is only defined modulo pi (and modulo pi/2 with the sides swapped), which BEV
IoU ignores. Degenerate clusters give degenerate boxes, never an error: one point
(or duplicates of it) a box of size 0 at the point, collinear points a box of width 0
along their line. Non-finite points are ignored; no finite point is a
:class:`~workbench.errors.ShapeError`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..errors import ParamsError, ShapeError
from ..types import Box3D, check_points

__all__ = [
    "LSHAPE_CRITERIA",
    "canonical_box",
    "hull_xy",
    "lshape_box",
    "lshape_scores",
    "min_area_box",
    "pca_box",
]

#: The L-shape criteria of Zhang et al. 2017.
LSHAPE_CRITERIA = ("area", "closeness", "variance")

_CHUNK = 1 << 22  # projected values computed at once (angles x points)


def _finite_xyz(points: np.ndarray, what: str = "a box") -> np.ndarray:
    """The finite rows of an (N, 3) cluster as float64; ShapeError naming ``what`` if none."""
    pts = check_points(points)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ShapeError(f"{what} needs at least one finite point, got none")
    return pts.astype(np.float64)


def _wrap_half(yaw: float) -> float:
    """``yaw`` wrapped into ``[-pi/2, pi/2)``."""
    w = (yaw + np.pi / 2) % np.pi - np.pi / 2
    return 0.0 + float(w)  # no negative zero


def canonical_box(box: Box3D) -> Box3D:
    """The same rectangle with ``size[0] >= size[1]`` and ``yaw`` in ``[-pi/2, pi/2)``.

    Parameters
    ----------
    box : Box3D

    Returns
    -------
    Box3D
        Same centre, footprint and height; other attributes copied.

    Examples
    --------
    >>> import numpy as np
    >>> b = canonical_box(Box3D(np.zeros(3), np.array([1.0, 2.0, 0.5]), yaw=np.pi / 3))
    >>> b.size.tolist(), round(float(np.degrees(b.yaw)), 6)
    ([2.0, 1.0, 0.5], -30.0)
    """
    size = np.array(box.size, dtype=np.float64)
    yaw = float(box.yaw)
    if size[1] > size[0]:
        size[[0, 1]] = size[[1, 0]]
        yaw += np.pi / 2
    return Box3D(box.center, size, _wrap_half(yaw), box.label, box.score, box.track_id, box.frame)


def _rect_at(pts: np.ndarray, c: float, s: float, frame: str) -> Box3D:
    """The tightest box around ``pts`` whose x axis is ``(c, s)``, canonical."""
    xy = pts[:, :2]
    u = xy @ np.array([c, s])
    v = xy @ np.array([-s, c])
    u0, u1, v0, v1 = u.min(), u.max(), v.min(), v.max()
    um, vm = (u0 + u1) / 2.0, (v0 + v1) / 2.0
    z0, z1 = pts[:, 2].min(), pts[:, 2].max()
    center = np.array([um * c - vm * s, um * s + vm * c, (z0 + z1) / 2.0])
    size = np.array([u1 - u0, v1 - v0, z1 - z0])
    return canonical_box(Box3D(center, size, float(np.arctan2(s, c)), frame=frame))


def _principal_direction(xy: np.ndarray) -> tuple[float, float]:
    """Unit principal axis ``(c, s)`` of the xy points; ``(1, 0)`` when they coincide."""
    d = xy - xy.mean(axis=0)
    cov = d.T @ d / len(d)
    if not np.any(cov):
        return 1.0, 0.0
    w, vecs = np.linalg.eigh(cov)
    v = vecs[:, int(np.argmax(w))]
    return float(v[0]), float(v[1])


def pca_box(points: np.ndarray, *, frame: str = "lidar") -> Box3D:
    """Box along the principal axis of the cluster's xy footprint.

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.
    frame : str
        Frame of the points, copied to the box.

    Returns
    -------
    Box3D
        Canonical (:func:`canonical_box`): the yaw of the principal axis (the
        eigenvector of the largest eigenvalue of the xy covariance), the
        points' extents along it and across it, centred on them.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(-1, 1, 21)
    >>> line = np.column_stack([t * np.cos(0.5), t * np.sin(0.5), np.zeros_like(t)])
    >>> box = pca_box(line)
    >>> round(box.yaw, 6), box.size.round(6).tolist()
    (0.5, [2.0, 0.0, 0.0])
    """
    pts = _finite_xyz(points)
    c, s = _principal_direction(pts[:, :2])
    return _rect_at(pts, c, s, frame)


def hull_xy(points: np.ndarray) -> np.ndarray:
    """Convex hull of the xy footprint, counter-clockwise, without repeated vertices.

    Parameters
    ----------
    points : (N, 3) or (N, 2) array_like
        Finite points.

    Returns
    -------
    (H, 2) ndarray
        The hull's vertices (``scipy.spatial.ConvexHull``). For a degenerate
        footprint: the single point (H = 1) or the two ends of the segment the
        points lie on (H = 2).
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or len(arr) == 0:
        raise ShapeError(f"points: expected shape (N, 3) or (N, 2) with N >= 1, got {arr.shape}")
    if len(arr) >= 3:
        try:
            return arr[ConvexHull(arr[:, :2]).vertices, :2]
        except (QhullError, ValueError):  # fewer than 3 distinct points, or collinear
            pass
    xy = np.unique(arr[:, :2], axis=0)
    if len(xy) == 1:
        return xy
    # collinear: the two ends are the farthest pair; the point farthest from any point is one
    # end and the point farthest from it the other. On a line every difference is t * direction,
    # so the max-norm orders them as the distance does without squaring (which underflows for
    # tiny extents, as a covariance does)
    i = int(np.argmax(np.abs(xy - xy[0]).max(axis=1)))
    j = int(np.argmax(np.abs(xy - xy[i]).max(axis=1)))
    ends = xy[[i, j]] if i != j else xy[[0, i]]
    return ends[np.lexsort((ends[:, 1], ends[:, 0]))]


def _degenerate_box(pts: np.ndarray, hull: np.ndarray, frame: str) -> Box3D:
    """A point's box (size 0) or a segment's (width 0, along it) for a hull of 1 or 2 vertices."""
    if len(hull) == 1:
        return _rect_at(pts, 1.0, 0.0, frame)
    d = hull[1] - hull[0]
    n = float(np.hypot(*d))
    return _rect_at(pts, d[0] / n, d[1] / n, frame)


def min_area_box(points: np.ndarray, *, frame: str = "lidar") -> Box3D:
    """The exact minimum-area footprint rectangle (rotating calipers on the hull).

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.
    frame : str
        Frame of the points, copied to the box.

    Returns
    -------
    Box3D
        Canonical; among rectangles of equal area the one of the first hull edge
        (counter-clockwise from Qhull's first vertex). Collinear points give the
        segment (width 0), one point a box of size 0.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.geometry import rot_z
    >>> rng = np.random.default_rng(0)
    >>> inside = rng.uniform([-1, -0.5, 0], [1, 0.5, 1], (200, 3))
    >>> corners = np.array([[-1, -0.5, 0], [1, -0.5, 0], [1, 0.5, 1], [-1, 0.5, 1]])
    >>> box = min_area_box(np.vstack([inside, corners]) @ rot_z(np.radians(-70)).T)
    >>> round(float(np.degrees(box.yaw)), 6), box.size.round(6).tolist()
    (-70.0, [2.0, 1.0, 1.0])
    """
    pts = _finite_xyz(points)
    hull = hull_xy(pts)
    if len(hull) <= 2:
        return _degenerate_box(pts, hull, frame)
    edges = np.roll(hull, -1, axis=0) - hull
    length = np.hypot(edges[:, 0], edges[:, 1])
    keep = length > 0
    c, s = edges[keep, 0] / length[keep], edges[keep, 1] / length[keep]
    h = hull - hull.mean(axis=0)
    best_area, best = np.inf, 0
    step = max(1, _CHUNK // len(h))
    for lo in range(0, len(c), step):  # one pass for any hull of fewer than 2048 vertices
        cc, ss = c[lo : lo + step, None], s[lo : lo + step, None]
        u = cc * h[None, :, 0] + ss * h[None, :, 1]  # (E, H)
        v = -ss * h[None, :, 0] + cc * h[None, :, 1]
        area = (u.max(axis=1) - u.min(axis=1)) * (v.max(axis=1) - v.min(axis=1))
        k = int(np.argmin(area))
        if area[k] < best_area:
            best_area, best = float(area[k]), lo + k
    return _rect_at(pts, float(c[best]), float(s[best]), frame)


def _check_lshape(criterion: str, step_deg: float, d0: float) -> None:
    if criterion not in LSHAPE_CRITERIA:
        raise ParamsError(f"criterion: expected one of {LSHAPE_CRITERIA}, got {criterion!r}")
    if not (np.isfinite(step_deg) and 0 < step_deg <= 90):
        raise ParamsError(f"step_deg: expected degrees in (0, 90], got {step_deg}")
    if not (np.isfinite(d0) and d0 > 0):
        raise ParamsError(f"d0: expected a distance > 0 in metres, got {d0}")


def _side_distances(C: np.ndarray, nearest_edge: bool) -> np.ndarray:
    """(K, N) distance of each point to the chosen side of each angle's projection."""
    hi = C.max(axis=1, keepdims=True) - C
    lo = C - C.min(axis=1, keepdims=True)
    if nearest_edge:
        return np.minimum(hi, lo)
    use_hi = (hi * hi).sum(axis=1) <= (lo * lo).sum(axis=1)  # the smaller-norm side
    return np.where(use_hi[:, None], hi, lo)


def _masked_var(D: np.ndarray, mask: np.ndarray) -> np.ndarray:
    n = mask.sum(axis=1)
    safe = np.maximum(n, 1)
    mean = np.where(mask, D, 0.0).sum(axis=1) / safe
    var = np.where(mask, (D - mean[:, None]) ** 2, 0.0).sum(axis=1) / safe
    return np.where(n > 0, var, 0.0)


def lshape_scores(
    points: np.ndarray,
    criterion: str = "variance",
    *,
    step_deg: float = 1.0,
    d0: float = 0.01,
    nearest_edge: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Zhang et al.'s score of every searched angle (Algorithm 2, line 7).

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.
    criterion : {"area", "closeness", "variance"}
    step_deg : float
        Angle step of the search in degrees, in (0, 90].
    d0 : float
        Closeness criterion: smallest distance counted (metres).
    nearest_edge : bool
        Per point, the nearer side instead of one side per axis.

    Returns
    -------
    theta : (K,) ndarray
        Angles searched, radians, ``k * step_deg`` in ``[0, pi/2)``.
    score : (K,) ndarray
        The criterion at each angle (higher is better).
    """
    _check_lshape(criterion, step_deg, d0)
    pts = _finite_xyz(points)
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)
    if criterion == "area":  # extents along any axis are attained at hull vertices
        xy = hull_xy(xy)
    theta = np.radians(np.arange(0.0, 90.0, float(step_deg)))
    theta = theta[theta < np.pi / 2]
    score = np.empty(len(theta))
    step = max(1, _CHUNK // len(xy))
    for lo in range(0, len(theta), step):
        t = theta[lo : lo + step, None]
        c, s = np.cos(t), np.sin(t)
        C1 = c * xy[None, :, 0] + s * xy[None, :, 1]  # (K, N)
        C2 = -s * xy[None, :, 0] + c * xy[None, :, 1]
        if criterion == "area":
            q = -(np.ptp(C1, axis=1) * np.ptp(C2, axis=1))
        else:
            D1 = _side_distances(C1, nearest_edge)
            D2 = _side_distances(C2, nearest_edge)
            if criterion == "closeness":
                q = (1.0 / np.maximum(np.minimum(D1, D2), d0)).sum(axis=1)
            else:
                q = -_masked_var(D1, D1 < D2) - _masked_var(D2, D2 < D1)
        score[lo : lo + step] = q
    return theta, score


def lshape_box(
    points: np.ndarray,
    criterion: str = "variance",
    *,
    step_deg: float = 1.0,
    d0: float = 0.01,
    nearest_edge: bool = False,
    frame: str = "lidar",
) -> Box3D:
    """L-shape fit (Zhang et al. 2017): the searched yaw that scores best.

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.
    criterion : {"area", "closeness", "variance"}
        The paper's criterion (module docstring); the paper finds variance the most
        accurate of the three.
    step_deg : float
        Angle step of the search, degrees (the paper's delta).
    d0 : float
        Closeness criterion: smallest distance counted (metres).
    nearest_edge : bool
        Per point, the nearer side instead of one side per axis.
    frame : str
        Frame of the points, copied to the box.

    Returns
    -------
    Box3D
        Canonical: the tightest rectangle at the best angle (the first one on ties).
        Collinear points give the segment's box exactly (as :func:`min_area_box`).

    Notes
    -----
    Closeness and variance model what a scan sees: points on the object's boundary,
    on the sides facing the sensor. Points filling the footprint (a cloud merged
    from all round, seen from above) are fitted better by the area criterion or
    :func:`min_area_box`.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.geometry import rot_z
    >>> a = np.column_stack([np.linspace(0, 2, 21), np.zeros(21), np.zeros(21)])
    >>> b = np.column_stack([np.zeros(11), np.linspace(0, 1, 11), np.zeros(11)])
    >>> el = np.vstack([a, b]) @ rot_z(np.radians(20)).T  # two sides of a 2 x 1 box
    >>> box = lshape_box(el)
    >>> round(float(np.degrees(box.yaw)), 6), box.size.round(6).tolist()
    (20.0, [2.0, 1.0, 0.0])
    """
    theta, score = lshape_scores(
        points, criterion, step_deg=step_deg, d0=d0, nearest_edge=nearest_edge
    )
    pts = _finite_xyz(points)
    hull = hull_xy(pts)
    if len(hull) <= 2:  # one point, or collinear points (an I-shaped view): no search
        return _degenerate_box(pts, hull, frame)
    best = float(theta[int(np.argmax(score))])
    return _rect_at(pts, float(np.cos(best)), float(np.sin(best)), frame)
