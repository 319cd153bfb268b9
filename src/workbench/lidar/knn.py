"""Exact k-nearest-neighbour kernels for whole clouds (numba): PCL's mean distances and normals.

Two stages ask every point of a cloud for its nearest neighbours: the statistical outlier
filter (``mean_k`` 50 on a 120 k-point LiDAR frame) and normal estimation (at most 30
neighbours within a radius). Both are done here by *blocks*, compiled with numba:

* The points are sorted along a Morton curve (a 2**21 grid over their bounding cube); runs
  of ``_LEAF`` consecutive points are the leaves, each with its tight box, and boxes of
  ``_FAN`` consecutive nodes make each level above, up to at most ``_FAN`` roots.
* A leaf is also a *block* of queries: its points share one depth-first, nearest-first
  traversal of that tree. A node is skipped when its box is farther from the block's box
  than the largest current bound of the block's queries, a leaf's points are skipped for a
  query when the leaf's box is farther than that query's bound.
* Each query keeps its candidate squared distances below its bound in a buffer of
  ``4 k``; when it is full, a quickselect keeps the k smallest and the bound becomes the
  k-th. The search is exhaustive within the bounds, so the k smallest values are exact.
* Distances are FLANN's float32 ``(dx*dx + dy*dy) + dz*dz`` (PCL's, and pykdtree's, bit for
  bit; numba keeps IEEE order and does not fuse). The boxes prune with a 1e-6 relative
  slack, so float32 rounding never drops a point that belongs.

For PCL's mean distance the k + 1 smallest (the point itself first) are summed as
``sqrt`` in double and divided by k, then rounded to float32. PCL sums them in ascending
order; here they are summed unsorted, and the order can change the double sum by at most
``2 (k - 1)`` units in its last place. When every double within that bound of the mean
rounds to the same float32 the result is PCL's; otherwise (about one point in 10**7) the
values are sorted and summed in PCL's order. The result is therefore bit for bit the
sorted k-NN's (pykdtree's, PCL's).

For normals the at most ``max_nn`` nearest within ``radius`` (strictly closer, FLANN's
radius search) give the covariance (two passes in double) whose smallest eigenvector is
the normal: the trigonometric eigenvalues of the symmetric 3 x 3 matrix and the largest
cross product of two rows of ``A - lambda I``. Fewer than 3 neighbours, or a zero
covariance, give (0, 0, 1), as Open3D's ``estimate_normals`` does.

Blocks are dealt out to ``min(affinity, OMP_NUM_THREADS, 4)`` threads in chunks (the
kernels release the GIL). The first call of a process compiles the kernels (cached on disk
by numba, about a second when the cache is cold).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["knn_mean_distances", "knn_normals", "morton_order"]

_LEAF = 16  # points per leaf, and queries per block
_FAN = 8  # children per node above the leaves
_MORTON_BITS = 21
_CHUNKS_PER_THREAD = 8  # blocks are dealt out in this many chunks per thread


def _spread_lut() -> np.ndarray:
    v = np.arange(1 << 11, dtype=np.uint64)
    out = np.zeros_like(v)
    for bit in range(11):
        out |= ((v >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit)
    return out


_MORTON_LUT = [_spread_lut() << np.uint64(axis) for axis in range(3)]


def _morton(X: np.ndarray) -> np.ndarray:
    """63-bit Morton codes of (3, n) float32 points on a 2**21 grid over their bounding cube."""
    lo = [float(np.minimum.reduce(x)) for x in X]
    ext = max(float(np.maximum.reduce(x)) - low for x, low in zip(X, lo, strict=True))
    scale = ((1 << _MORTON_BITS) - 1) / ext if ext > 0 else 0.0
    code = np.zeros(X.shape[1], np.uint64)
    high = np.zeros(X.shape[1], np.uint64)
    for x, low, lut in zip(X, lo, _MORTON_LUT, strict=True):
        q = ((x - low) * scale).astype(np.int32)
        np.clip(q, 0, (1 << _MORTON_BITS) - 1, out=q)
        code |= lut[q & 0x7FF]
        high |= lut[q >> 11]
    high <<= np.uint64(33)
    code |= high
    return code


def morton_order(points: np.ndarray) -> np.ndarray:
    """Indices sorting finite (N, 3) points along a Morton curve (stable for equal codes)."""
    X = np.ascontiguousarray(np.asarray(points, dtype=np.float32).T)
    return np.argsort(_morton(X), kind="stable")


def _threads() -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    omp = os.environ.get("OMP_NUM_THREADS", "")
    if omp.isdigit() and int(omp) > 0:
        cpus = min(cpus, int(omp))
    return max(1, min(cpus, 4))


class _Tree:
    """Morton-sorted float32 points (SoA), leaves of ``_LEAF`` and levels of ``_FAN`` boxes."""

    def __init__(self, points: np.ndarray):
        p32 = np.asarray(points, dtype=np.float32)
        X = np.ascontiguousarray(p32.T)
        self.perm = np.argsort(_morton(X), kind="stable")
        self.X = np.ascontiguousarray(X[:, self.perm])
        n = self.X.shape[1]
        self.n = n
        starts = np.arange(0, n, _LEAF)
        los = [np.minimum.reduceat(self.X, starts, axis=1)]
        his = [np.maximum.reduceat(self.X, starts, axis=1)]
        while los[-1].shape[1] > _FAN:
            idx = np.arange(0, los[-1].shape[1], _FAN)
            los.append(np.minimum.reduceat(los[-1], idx, axis=1))
            his.append(np.maximum.reduceat(his[-1], idx, axis=1))
        sizes = [a.shape[1] for a in los]
        self.off = np.zeros(len(sizes) + 1, np.int64)
        np.cumsum(sizes, out=self.off[1:])
        # one 64-byte row per node: lo x, y, z, hi x, y, z (float32 values, exact in double)
        self.box = np.zeros((self.off[-1], 8), np.float64)
        self.box[:, :3] = np.concatenate(los, axis=1).T
        self.box[:, 3:6] = np.concatenate(his, axis=1).T
        self.nleaf = sizes[0]


def _run(tree: _Tree, kernel, *args) -> None:
    """Run ``kernel(b0, b1, ...)`` over the tree's blocks, in chunks on the threads."""
    nthreads = _threads()
    nb = tree.nleaf
    nchunks = max(1, min(nb, nthreads * _CHUNKS_PER_THREAD))
    edges = np.linspace(0, nb, nchunks + 1).astype(np.int64)
    work = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
    common = (tree.X, tree.box, tree.off)
    if nthreads == 1 or len(work) == 1:
        for a, b in work:
            kernel(a, b, *common, *args)
        return
    with ThreadPoolExecutor(nthreads) as pool:
        for job in [pool.submit(kernel, a, b, *common, *args) for a, b in work]:
            job.result()


def knn_mean_distances(p32: np.ndarray, k: int) -> np.ndarray:
    """PCL's mean distance (float32) of each finite point to its k nearest others, exact.

    ``p32`` is (n, 3) float32 with ``n > k``; the point itself is its own first neighbour
    and is not counted (a duplicate is, at distance 0).
    """
    n = len(p32)
    if not 1 <= k < n:
        raise ValueError(f"k must be in [1, n - 1] = [1, {n - 1}], got {k}")
    from . import _knn_kernels as kern

    tree = _Tree(p32)
    mean = np.empty(n, np.float32)
    _run(tree, kern.mean_distances, k + 1, mean)
    out = np.empty(n, np.float32)
    out[tree.perm] = mean
    return out


def knn_normals(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """Unoriented unit normals (float64) from the at most ``max_nn`` nearest within ``radius``.

    The point itself is one of the neighbours; fewer than 3 neighbours or a zero covariance
    give (0, 0, 1).
    """
    n = len(points)
    out = np.empty((n, 3), np.float64)
    if n == 0:
        return out
    from . import _knn_kernels as kern

    pts = np.asarray(points, dtype=np.float64)
    tree = _Tree(pts)
    P = np.ascontiguousarray(pts[tree.perm].T)
    nrm = np.empty((n, 3), np.float64)
    r2 = np.float32(np.float64(radius) ** 2)
    _run(tree, kern.normals, int(max_nn), r2, P, nrm)
    out[tree.perm] = nrm
    return out
