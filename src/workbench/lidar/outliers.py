"""Outlier removal with PCL 1.13's exact semantics: statistical and radius.

Both filters return a mask over the input points, like :func:`crop_box`.
They follow the typed ``pcl::StatisticalOutlierRemoval<PointT>`` and
``pcl::RadiusOutlierRemoval<PointT>`` (``filters/include/pcl/filters/impl/
*_outlier_removal.hpp``), which Debian's ``pcl_outlier_removal`` tool runs on
the cloud without its NaN points:

* **statistical**: for every point, the mean distance to its ``mean_k``
  nearest neighbours, **the point itself not counted** (PCL searches
  ``mean_k + 1`` and skips the first). Over all finite points, the mean and
  the **sample** standard deviation (divided by ``n - 1``) of these mean
  distances; a point is an outlier when its mean distance is strictly greater
  than ``mean + std_mul * stddev``.
* **radius**: a point is kept when at least ``min_neighbors`` other points
  lie within ``radius`` (the point itself not counted; a neighbour exactly at
  ``radius`` counts, as in PCL's nearest-k path for dense clouds).

The arithmetic is PCL's: FLANN's float32 squared distances
``(dx*dx + dy*dy) + dz*dz``, ``sqrt`` and sums in double, the mean distance
stored as float32, ``sq_sum`` accumulated from float32 products, sums taken
in index order. So the kept points are the same points, not only as many.

Points with a NaN or infinite coordinate are never kept and take no part in
the statistics (the tool removes them first; the typed filter gives them a
distance of 0 that does not count either, but then keeps them).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> pts = np.vstack([rng.normal(0, 0.01, (200, 3)), [[1.0, 1.0, 1.0]]])
>>> bool(statistical_outlier_removal(pts, 10, 1.0)[-1])
False
>>> bool(radius_outlier_removal(pts, 0.05, 3)[-1])
False
"""

from __future__ import annotations

import numpy as np

from ..errors import ParamsError
from ..types import Cloud, check_points
from .filters import finite_mask

__all__ = [
    "mean_neighbour_distances",
    "radius_outlier_removal",
    "statistical_outlier_removal",
    "statistical_threshold",
]

_CHUNK = 1 << 16  # query points per k-NN block (bounds the (chunk, k) results)
_KERNEL_MIN_POINTS = 16384  # from this size the compiled k-NN (workbench.lidar.knn) is used


def _points(data: Cloud | np.ndarray) -> np.ndarray:
    return data.points if isinstance(data, Cloud) else check_points(data)


def _knn_sqdist(p32: np.ndarray, k: int):
    """Yield ``(start, sq)``: float32 squared distances (m, k) to the k nearest points, ascending.

    pykdtree's exact k-d tree search (OpenMP) on the float32 points; its
    squared distances are FLANN's ``L2_Simple`` sums ``(dx*dx + dy*dy) + dz*dz``
    in float32, bit for bit. The point itself is its own first neighbour
    (distance 0).
    """
    from pykdtree.kdtree import KDTree

    tree = KDTree(p32, leafsize=16)
    for start in range(0, len(p32), _CHUNK):
        sq, _ = tree.query(p32[start : start + _CHUNK], k=k, sqr_dists=True)
        yield start, sq.reshape(-1, k)


def mean_neighbour_distances(data: Cloud | np.ndarray, mean_k: int) -> np.ndarray:
    """Mean distance of each point to its ``mean_k`` nearest neighbours (PCL's first pass).

    The point itself is not one of its neighbours (a duplicate point is, at
    distance 0). Distances are computed like PCL's: float32 squared
    distances, ``sqrt`` and the sum in double, the mean stored as float32.
    When the cloud has ``mean_k`` or fewer finite points, the mean is taken
    over the ``n - 1`` other points (PCL reads past its result there).

    Large clouds (16 384 finite points or more) go through the compiled exact
    k-NN of :mod:`workbench.lidar.knn` (about half Open3D's time on a KITTI
    frame), smaller ones through pykdtree: the same values, bit for bit.

    Parameters
    ----------
    data : Cloud or (N, 3) array_like
    mean_k : int
        Number of neighbours (``setMeanK``), at least 1.

    Returns
    -------
    (N,) ndarray of float32
        NaN for the points with a non-finite coordinate, and for every point
        of a cloud with fewer than two finite points.
    """
    pts = _points(data)
    k = _check_k(mean_k, "mean_k")
    finite = finite_mask(pts)
    out = np.full(len(pts), np.nan, dtype=np.float32)
    p32 = np.ascontiguousarray(pts[finite], dtype=np.float32)
    n = len(p32)
    if n < 2:
        return out
    k_eff = min(k, n - 1)
    if n >= _KERNEL_MIN_POINTS:
        from .knn import knn_mean_distances

        out[finite] = knn_mean_distances(p32, k_eff)
    else:
        out[finite] = _mean_distances_plain(p32, k_eff)
    return out


def _sum_sqrt(sq: np.ndarray, k: int) -> np.ndarray:
    """PCL's mean distance of rows of ascending squared distances (column 0 is the point itself).

    ``dist_sum += sqrt(nn_dists[j])`` for j = 1..k in double, in order, then ``/ k``; float64.
    """
    total = np.sqrt(sq[:, 1].astype(np.float64))
    for j in range(2, k + 1):
        total += np.sqrt(sq[:, j].astype(np.float64))
    return total / k


def _mean_distances_plain(p32: np.ndarray, k: int) -> np.ndarray:
    """Mean distances (float32) of finite float32 points to their k nearest others, pykdtree k-NN."""
    dist = np.empty(len(p32), dtype=np.float32)
    for start, sq in _knn_sqdist(p32, k + 1):
        dist[start : start + len(sq)] = _sum_sqrt(sq, k).astype(np.float32)
    return dist


def statistical_threshold(distances: np.ndarray) -> tuple[float, float, float]:
    """PCL's threshold statistics of the mean distances: mean and sample stddev.

    ``mean = sum / n`` and ``variance = (sq_sum - sum**2 / n) / (n - 1)`` in
    double over the finite entries in index order, ``sq_sum`` adding the
    float32 squares (PCL's ``distance * distance`` on floats).

    Parameters
    ----------
    distances : (N,) ndarray of float32
        From :func:`mean_neighbour_distances` (NaN entries are skipped).

    Returns
    -------
    mean, stddev : float
    n : float
        The number of finite distances used.
    """
    d32 = np.asarray(distances, dtype=np.float32)
    d32 = d32[np.isfinite(d32)]
    n = float(len(d32))
    if n == 0:
        return float("nan"), float("nan"), 0.0
    total = float(np.cumsum(d32.astype(np.float64))[-1])
    sq_total = float(np.cumsum((d32 * d32).astype(np.float64))[-1])
    mean = total / n
    with np.errstate(divide="ignore", invalid="ignore"):
        variance = np.float64(sq_total - total * total / n) / np.float64(n - 1.0)
        stddev = float(np.sqrt(variance))  # NaN for one point or a variance rounded below 0
    return mean, stddev, n


def statistical_outlier_removal(
    data: Cloud | np.ndarray,
    mean_k: int = 50,
    std_mul: float = 1.0,
    *,
    negative: bool = False,
) -> np.ndarray:
    """Mask of the points kept by ``pcl::StatisticalOutlierRemoval``.

    A point is an outlier when its mean distance to its ``mean_k`` nearest
    neighbours (itself not counted) is strictly greater than
    ``mean + std_mul * stddev`` of those mean distances over the cloud (sample
    standard deviation). When PCL's threshold is NaN (a single point, or equal
    distances whose one-pass variance rounds below zero) PCL removes nothing,
    in either mode, and neither does this function.

    Parameters
    ----------
    data : Cloud or (N, 3) array_like
    mean_k : int
        Number of neighbours (``setMeanK``; RoboND uses 50, PCL's tutorial 50).
    std_mul : float
        Standard-deviation multiplier (``setStddevMulThresh``).
    negative : bool
        Keep the outliers instead (``setNegative(true)``): the exact
        complement among the finite points (but see the NaN threshold above).

    Returns
    -------
    (N,) ndarray of bool
        True for the points that are kept.

    Examples
    --------
    >>> import numpy as np
    >>> line = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    >>> pts = np.vstack([line, [[4.5, 3.0, 0.0]]])
    >>> statistical_outlier_removal(pts, 2, 1.0).tolist()[-3:]
    [True, True, False]
    """
    pts = _points(data)
    if not np.isfinite(std_mul):
        raise ParamsError(f"std_mul: expected a finite multiplier, got {std_mul}")
    dist = mean_neighbour_distances(pts, mean_k)
    finite = finite_mask(pts)
    mean, stddev, _ = statistical_threshold(dist)
    threshold = mean + float(std_mul) * stddev
    d = dist.astype(np.float64)
    with np.errstate(invalid="ignore"):
        # PCL: remove = negative ? d <= threshold : d > threshold (a NaN threshold removes nothing)
        removed = (d <= threshold) if negative else (d > threshold)
    return finite & ~removed


def radius_outlier_removal(
    data: Cloud | np.ndarray,
    radius: float,
    min_neighbors: int,
    *,
    negative: bool = False,
) -> np.ndarray:
    """Mask of the points kept by ``pcl::RadiusOutlierRemoval``.

    A point is kept when at least ``min_neighbors`` other points lie within
    ``radius`` of it (``setMinNeighborsInRadius``; the point itself is not
    counted, a duplicate of it is). As in PCL's nearest-k test for dense
    clouds, a neighbour counts when its float32 squared distance is
    ``<= radius**2`` (in double): the ``min_neighbors + 1``-th nearest point,
    the point itself being the first, must lie within the radius.

    Parameters
    ----------
    data : Cloud or (N, 3) array_like
    radius : float
        Search radius in metres (``setRadiusSearch``), positive.
    min_neighbors : int
        Minimum number of other points within ``radius``; 0 keeps every point.
    negative : bool
        Keep the removed points instead: the exact complement among the
        finite points.

    Returns
    -------
    (N,) ndarray of bool
        True for the points that are kept.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0.0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [5.0, 0, 0]])
    >>> radius_outlier_removal(pts, 0.25, 1).tolist()   # a neighbour exactly at 0.25 counts
    [True, True, True, False]
    >>> radius_outlier_removal(pts, 0.25, 2).tolist()
    [False, True, False, False]
    """
    pts = _points(data)
    r = float(radius)
    if not (np.isfinite(r) and r > 0):
        raise ParamsError(f"radius: expected a positive distance in metres, got {radius}")
    m = int(min_neighbors)
    if m != min_neighbors or m < 0:
        raise ParamsError(f"min_neighbors: expected an integer >= 0, got {min_neighbors}")
    finite = finite_mask(pts)
    p32 = np.ascontiguousarray(pts[finite], dtype=np.float32)
    n = len(p32)
    ok = np.zeros(n, dtype=bool)
    if m == 0:
        ok[:] = True
    elif n > m:
        r2 = r * r  # PCL: double nn_dists_max = search_radius_ * search_radius_
        # PCL: nearestKSearch(k = min_pts + 1); kept unless nn_dists_max < nn_dists[k - 1]
        for start, sq in _knn_sqdist(p32, m + 1):
            ok[start : start + len(sq)] = sq[:, m].astype(np.float64) <= r2
    mask = np.zeros(len(pts), dtype=bool)
    mask[finite] = ~ok if negative else ok
    return mask


def _check_k(value: int, name: str) -> int:
    k = int(value)
    if k != value or k < 1:
        raise ParamsError(f"{name}: expected an integer >= 1, got {value}")
    return k
