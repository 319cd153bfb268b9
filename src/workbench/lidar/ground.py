"""Floor removal: a RANSAC plane with ``pcl::SACSegmentation`` semantics.

The deployed ``detectFloor`` stage runs ``SACSegmentation`` with
``SACMODEL_PLANE`` and ``SAC_RANSAC``, a distance threshold of 0.1 m fixed in
code and PCL's defaults for everything else:

* ``max_iterations = 50`` (``SACSegmentation``'s default; the
  ``pcl_sac_segmentation_plane`` tool uses 1000),
* ``probability = 0.99``: RANSAC stops early once
  ``k = log(1 - p) / log(1 - w**3)`` iterations have run, ``w`` being the best
  inlier ratio so far,
* ``optimize_coefficients = True``: the best plane is refitted to its inliers
  by least squares and the inliers are selected again,
* no axis constraint (any plane, not only a horizontal one).

An inlier is a point whose distance to the plane is strictly smaller than the
threshold (PCL: ``std::abs(model_coefficients.dot(p)) < threshold``). PCL
draws its samples with ``rand()``; here they come from a seeded numpy
generator, so the result is deterministic for a seed but not bit-identical
to a PCL run.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParamsError
from ..types import check_points

__all__ = ["remove_floor", "segment_plane"]

#: PCL's SACSegmentation defaults.
PCL_MAX_ITERATIONS = 50
PCL_PROBABILITY = 0.99
_BLOCK = 32


def _plane_from_samples(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Planes (K, 4) through three points each and a mask of the valid (non-collinear) ones."""
    normal = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(normal, axis=1)
    valid = norm > 1e-12 * np.maximum(
        1.0, np.abs(p1 - p0).max(axis=1) * np.abs(p2 - p0).max(axis=1)
    )
    normal = normal / np.where(valid, norm, 1.0)[:, None]
    d = -np.einsum("ij,ij->i", normal, p0)
    return np.column_stack([normal, d]), valid


def _refit(points: np.ndarray, inliers: np.ndarray) -> np.ndarray | None:
    """Least-squares plane (4,) through the inlier points (PCL's optimizeModelCoefficients)."""
    sel = points[inliers]
    if len(sel) < 4:
        return None
    centroid = sel.mean(axis=0)
    cov = np.cov((sel - centroid).T, bias=True)
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, 0]
    return np.append(normal, -normal @ centroid)


def segment_plane(
    points: np.ndarray,
    distance_threshold: float = 0.1,
    max_iterations: int = PCL_MAX_ITERATIONS,
    *,
    probability: float = PCL_PROBABILITY,
    optimize: bool = True,
    seed: int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Find the dominant plane with RANSAC (PCL ``SACMODEL_PLANE`` + ``SAC_RANSAC``).

    Candidate planes are evaluated in blocks (one matrix product per block);
    PCL's adaptive stopping rule is then applied in sample order, so the
    result is the one the sequential algorithm would give for the same
    samples.

    Parameters
    ----------
    points : (N, 3) array_like
        The cloud; non-finite points are never inliers.
    distance_threshold : float
        Inlier distance in metres; inliers have ``|distance| < threshold``.
    max_iterations : int
        Maximum number of RANSAC iterations (PCL's default 50).
    probability : float
        Desired probability of drawing one outlier-free sample (PCL: 0.99).
    optimize : bool
        Refit the best plane to its inliers and select the inliers again.
    seed : int or None
        Seed of the sample generator (None: not reproducible).

    Returns
    -------
    plane : (4,) ndarray
        ``(a, b, c, d)`` with ``a x + b y + c z + d = 0`` and a unit normal;
        all NaN when no plane can be fitted (fewer than 3 distinct points).
    inliers : (N,) ndarray of bool
        The points within the threshold of ``plane``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> floor = np.column_stack([rng.uniform(-5, 5, (500, 2)), rng.normal(0, 0.01, 500)])
    >>> plane, inliers = segment_plane(floor, 0.1)
    >>> bool(abs(plane[2]) > 0.99), int(inliers.sum())
    (True, 500)
    """
    pts = check_points(points)
    if not distance_threshold > 0:
        raise ParamsError(
            f"distance_threshold: expected a positive distance, got {distance_threshold}"
        )
    if int(max_iterations) < 1:
        raise ParamsError(f"max_iterations: expected a positive integer, got {max_iterations}")
    n_all = len(pts)
    finite = np.isfinite(pts).all(axis=1)
    idx = np.flatnonzero(finite)
    fail = np.full(4, np.nan), np.zeros(n_all, dtype=bool)
    if len(idx) < 3:
        return fail
    p = pts[idx].astype(np.float64)
    n = len(p)
    thr = float(distance_threshold)
    p32t = np.ascontiguousarray(p.T, dtype=np.float32)  # (3, N)
    thr32 = np.float32(thr)
    rng = np.random.default_rng(seed)
    log_p = np.log(1.0 - probability) if probability < 1 else -np.inf
    best_count, best_plane = -1, None
    iterations, k = 0, np.inf
    max_it = int(max_iterations)
    max_skip = 10 * max_it
    skipped = 0
    while iterations < k and iterations <= max_it and skipped < max_skip:
        samples = rng.integers(0, n, size=(_BLOCK, 3))
        # PCL draws three distinct indices; draws with a repeated index are redrawn
        distinct = (
            (samples[:, 0] != samples[:, 1])
            & (samples[:, 0] != samples[:, 2])
            & (samples[:, 1] != samples[:, 2])
        )
        samples = samples[distinct]
        planes, valid = _plane_from_samples(p[samples[:, 0]], p[samples[:, 1]], p[samples[:, 2]])
        counts = np.zeros(len(samples), dtype=np.int64)
        if valid.any():  # |n.p + d| < thr  <=>  -thr - d < n.p < thr - d, in float32 like PCL
            proj = planes[valid, :3].astype(np.float32) @ p32t  # (K, N), rows contiguous
            d = planes[valid, 3].astype(np.float32)[:, None]
            inside = proj > -thr32 - d
            inside &= proj < thr32 - d
            counts[valid] = np.count_nonzero(inside, axis=1)
        for j in range(len(samples)):
            if not valid[j]:
                skipped += 1
                if skipped >= max_skip:
                    break
                continue
            if counts[j] > best_count:
                best_count, best_plane = int(counts[j]), planes[j]
                w = best_count / n
                p_no_outliers = 1.0 - w**3
                p_no_outliers = min(
                    max(p_no_outliers, np.finfo(float).eps), 1.0 - np.finfo(float).eps
                )
                k = log_p / np.log(p_no_outliers)
            iterations += 1
            if iterations > max_it or iterations >= k:
                break
    if best_plane is None:
        return fail

    def within(model: np.ndarray) -> np.ndarray:  # PCL: std::abs(model.dot(p)) < threshold, float32
        dist = model[:3].astype(np.float32) @ p32t + np.float32(model[3])
        return np.abs(dist) < thr32

    plane = best_plane
    inl = within(plane)
    if optimize:
        refined = _refit(p, inl)
        if refined is not None:
            plane = refined
            inl = within(plane)
    mask = np.zeros(n_all, dtype=bool)
    mask[idx[inl]] = True
    return plane, mask


def remove_floor(
    points: np.ndarray,
    distance_threshold: float = 0.1,
    max_iterations: int = PCL_MAX_ITERATIONS,
    *,
    probability: float = PCL_PROBABILITY,
    optimize: bool = True,
    seed: int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Mask of the points to keep after removing the dominant plane (``detectFloor``).

    Runs :func:`segment_plane` and keeps every point that is not one of its
    inliers (non-finite points are dropped). When no plane can be fitted,
    every finite point is kept.

    Parameters
    ----------
    points : (N, 3) array_like
    distance_threshold, max_iterations, probability, optimize, seed
        As in :func:`segment_plane` (the deployed node fixes 0.1 m).

    Returns
    -------
    keep : (N,) ndarray of bool
        True for the points off the plane.
    plane : (4,) ndarray
        The removed plane (NaN when none).
    """
    pts = check_points(points)
    plane, inliers = segment_plane(
        pts,
        distance_threshold,
        max_iterations,
        probability=probability,
        optimize=optimize,
        seed=seed,
    )
    keep = np.isfinite(pts).all(axis=1) & ~inliers
    return keep, plane
