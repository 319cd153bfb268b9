"""all_seaing's cluster filters: point count, PCA length, hull area, range.

all_seaing's ``obstacle_detector`` node keeps a Euclidean cluster as an obstacle
only when it passes four tests, in this order (a cluster that fails one is dropped;
every bound is strict, a value equal to the bound passes):

1. ``obstacle_filter_pts_max``: dropped when it has more points (the clustering's own
   ``obstacle_size_min`` / ``obstacle_size_max`` apply before; ``min_points`` here
   plays the former's part for clusters from elsewhere);
2. ``obstacle_filter_length_max``: dropped when its PCA length is larger, the extent
   of the points along the principal axis of their 3D covariance (the eigenvector of
   the largest eigenvalue: all_seaing's ``minimumOrientedBBox`` ``axes_length[2]``);
3. ``range_max``: dropped when the centroid (the mean of its points) is farther from
   the robot (the ``base_link`` origin; here ``origin``, in the cloud's frame);
4. ``obstacle_filter_area_max``: dropped when the area of the convex hull of its
   xy footprint is larger (all_seaing flattens the cluster to its lowest z and runs
   PCL's ``ConvexHull``). A cluster of fewer than 3 points, or of collinear points,
   has area 0 (all_seaing leaves it uncomputed).

The filters run on clusters as :func:`~workbench.lidar.euclidean_clusters` returns
them and keep their order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParamsError, ShapeError
from ..geometry import polygon_area
from ..types import check_points
from .box_fits import _finite_xyz, hull_xy

__all__ = [
    "ClusterFilterResult",
    "centroid_range",
    "cluster_measures",
    "filter_clusters",
    "hull_area",
    "pca_length",
]


def _finite(points: np.ndarray) -> np.ndarray:
    return _finite_xyz(points, "a cluster")


def pca_length(points: np.ndarray) -> float:
    """Extent of the cluster along the principal axis of its 3D covariance (metres).

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.

    Returns
    -------
    float
        ``max - min`` of the points projected on the eigenvector of the largest
        eigenvalue of their covariance; 0 for a single point.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 3, 7)
    >>> round(pca_length(np.column_stack([t, t, np.zeros_like(t)])), 6)
    4.242641
    """
    pts = _finite(points)
    d = pts - pts.mean(axis=0)
    cov = d.T @ d / len(d)
    if not np.any(cov):
        return 0.0
    w, vecs = np.linalg.eigh(cov)
    proj = d @ vecs[:, int(np.argmax(w))]
    return float(proj.max() - proj.min())


def hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of the cluster's xy footprint (square metres).

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.

    Returns
    -------
    float
        0 for fewer than 3 distinct xy points or collinear ones.

    Examples
    --------
    >>> import numpy as np
    >>> hull_area(np.array([[0.0, 0, 0], [2, 0, 1], [2, 1, 0], [0, 1, 5], [1, 0.5, 0]]))
    2.0
    """
    hull = hull_xy(_finite(points))
    return abs(float(polygon_area(hull))) if len(hull) >= 3 else 0.0


def centroid_range(points: np.ndarray, origin: Sequence[float] = (0.0, 0.0, 0.0)) -> float:
    """Distance from ``origin`` to the cluster's centroid (the mean of its points), metres.

    Parameters
    ----------
    points : (N, 3) array_like
        The cluster (non-finite points ignored), N >= 1.
    origin : (3,) array_like
        The robot's position in the cloud's frame.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise ShapeError(f"origin: expected 3 finite values, got {np.asarray(origin).tolist()}")
    return float(np.linalg.norm(_finite(points).mean(axis=0) - o))


def cluster_measures(
    points: np.ndarray,
    clusters: Sequence[np.ndarray],
    origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> dict[str, np.ndarray]:
    """The four filtered quantities of every cluster.

    Parameters
    ----------
    points : (N, 3) array_like
        The clustered cloud.
    clusters : sequence of (n_i,) int ndarray
        Point indices of each cluster.
    origin : (3,) array_like
        The robot's position in the cloud's frame (for the range).

    Returns
    -------
    dict of str to (K,) ndarray
        ``n_points`` (finite points), ``pca_length``, ``range``, ``hull_area``.
    """
    pts = check_points(points)
    out = {k: np.zeros(len(clusters)) for k in ("pca_length", "range", "hull_area")}
    n_points = np.zeros(len(clusters), dtype=np.int64)
    for k, idx in enumerate(clusters):
        sel = pts[np.asarray(idx, dtype=np.int64)]
        sel = sel[np.isfinite(sel).all(axis=1)]
        n_points[k] = len(sel)
        if len(sel) == 0:
            continue
        out["pca_length"][k] = pca_length(sel)
        out["range"][k] = centroid_range(sel, origin)
        out["hull_area"][k] = hull_area(sel)
    return {"n_points": n_points, **out}


@dataclass(frozen=True)
class ClusterFilterResult:
    """What :func:`filter_clusters` kept.

    Attributes
    ----------
    clusters : list of (n_i,) ndarray of int64
        The kept clusters, in their input order.
    keep : (K,) bool ndarray
        For each input cluster, whether it was kept.
    reasons : list of str
        For each input cluster, the first test it failed (``"points"``, ``"length"``,
        ``"range"``, ``"area"``) or ``""`` when kept.
    measures : dict of str to (K,) ndarray
        :func:`cluster_measures` of every input cluster.
    """

    clusters: list[np.ndarray]
    keep: np.ndarray
    reasons: list[str]
    measures: dict[str, np.ndarray]


def _bound(name: str, value: float | None) -> float:
    if value is None:
        return np.inf
    v = float(value)
    if not v >= 0:
        raise ParamsError(f"{name}: expected a value >= 0 or None, got {value}")
    return v


def filter_clusters(
    points: np.ndarray,
    clusters: Sequence[np.ndarray],
    *,
    min_points: int | None = None,
    max_points: int | None = None,
    max_length: float | None = None,
    max_range: float | None = None,
    max_area: float | None = None,
    origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> ClusterFilterResult:
    """Drop clusters as all_seaing's obstacle detector does (module docstring).

    Parameters
    ----------
    points : (N, 3) array_like
        The clustered cloud.
    clusters : sequence of (n_i,) int ndarray
        Point indices of each cluster.
    min_points : int, optional
        Dropped with fewer finite points.
    max_points : int, optional
        ``obstacle_filter_pts_max``: dropped with more points.
    max_length : float, optional
        ``obstacle_filter_length_max`` (metres): dropped with a longer PCA length.
    max_range : float, optional
        ``range_max`` (metres): dropped when the centroid is farther from ``origin``.
    max_area : float, optional
        ``obstacle_filter_area_max`` (square metres): dropped with a larger hull area.
    origin : (3,) array_like
        The robot's position in the cloud's frame.

    Returns
    -------
    ClusterFilterResult
        None for a bound means no test.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[1.0, 0, 0], [1.1, 0, 0], [30, 0, 0], [30.1, 0, 0]])
    >>> res = filter_clusters(pts, [np.array([0, 1]), np.array([2, 3])], max_range=20)
    >>> [c.tolist() for c in res.clusters], res.reasons
    ([[0, 1]], ['', 'range'])
    """
    lo = 0 if min_points is None else int(min_points)
    if lo < 0:
        raise ParamsError(f"min_points: expected an integer >= 0 or None, got {min_points}")
    bounds = {
        "points": _bound("max_points", max_points),
        "length": _bound("max_length", max_length),
        "range": _bound("max_range", max_range),
        "area": _bound("max_area", max_area),
    }
    m = cluster_measures(points, clusters, origin)
    failed = {
        "points": (m["n_points"] < lo) | (m["n_points"] > bounds["points"]),
        "length": m["pca_length"] > bounds["length"],
        "range": m["range"] > bounds["range"],
        "area": m["hull_area"] > bounds["area"],
    }
    reasons = []
    for k in range(len(clusters)):
        reasons.append(next((name for name, f in failed.items() if f[k]), ""))
    keep = np.array([r == "" for r in reasons], dtype=bool)
    kept = [np.asarray(c, dtype=np.int64) for c, ok in zip(clusters, keep, strict=True) if ok]
    return ClusterFilterResult(kept, keep, reasons, m)
