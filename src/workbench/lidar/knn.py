"""Exact k-nearest-neighbour kernels for whole clouds (numba): PCL's mean distances and normals.

Two stages ask every point of a cloud for its nearest neighbours: the statistical outlier
filter (``mean_k`` 50 on a 120 k-point LiDAR frame) and normal estimation (at most 30
neighbours within a radius). Both are done here by *blocks*, compiled with numba:

* The points are sorted along a Morton curve (a 2**21 grid over their bounding cube); the
  leaves are the largest octree cells of that grid holding at most ``_LEAF`` (32) points
  (equal codes cut every 32), each with its tight box, and boxes of ``_FAN`` consecutive
  nodes make each level above, up to at most ``_FAN`` roots.
* A leaf is also a *block* of queries. The block guesses a squared radius ``g``: 1.25**2
  times the largest k-th squared distance of the previous block (Morton neighbours have
  about the same density). One traversal lists the leaves whose boxes lie within ``g`` of
  the block's box; each query then *scans* that list with the bound ``t1`` (1.1**2 times
  the previous query's k-th), then, if it found fewer than k, with ``g``, then, if still
  fewer, searches the whole tree (nearest node first, bound infinite or the radius).
* A scan or search keeps the candidate squared distances below its bound (branch-free)
  in a buffer of ``4 k``; when it is full, a quickselect (branch-free partition) keeps the
  k smallest and the bound becomes the k-th. It is exhaustive below its bound, so when it
  finds k candidates their k smallest are the exact k nearest, whatever the guess was.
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
radius search; a scan bounded by the radius itself is the answer whatever it finds) give
the covariance (two passes in double) whose smallest eigenvector is
the normal: the trigonometric eigenvalues of the symmetric 3 x 3 matrix and the largest
cross product of two rows of ``A - lambda I``. Fewer than 3 neighbours, or a zero
covariance, give (0, 0, 1), as Open3D's ``estimate_normals`` does.

Chunks of 64 leaves are dealt out to ``min(affinity, OMP_NUM_THREADS, 4)`` threads (the
kernels release the GIL; the pool is kept), each chunk starting its guesses afresh, so a
result does not depend on the threads or on the other clouds of a call. numba compiles
the kernels once per machine (about 15 s; cached on disk beside this module, about 1 s
to load in a new process).

Measured on the 2-core machine (medians of repeated runs in one process, see
``workbench bench lidar --open3d`` and ``workbench bench tabletop``): KITTI 000000
(115 k points, mean_k 50) ~135 ms against ~320 ms for Open3D 0.20's
``remove_statistical_outlier`` and ~430 ms for pykdtree's k-NN alone; the 307 k points of a
640 x 480 tabletop frame (mean_k 25) ~200 ms against ~450 ms. Octree-cell leaves of at
most 32 points took 25 % less time than runs of 16 consecutive points (whose boxes span
the curve's jumps) on the tabletop, 8 % on KITTI. What did not pay: one
traversal per query from the roots with a bound from the previous query's candidates
(2x slower on the tabletop: the per-query traversals cost more than the distances),
blocks sharing one traversal with a bound per query (their bound needs the block's
diagonal, 3 x the k-th radius on the tabletop), leaves of at most 12, 16, 48 or 64 points,
fan-outs of 4, a branchy Hoare quickselect (the comparisons are unpredictable) and sorting the k
values for PCL's summation order (the certified unsorted sum needs no sort).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["knn_mean_distances", "knn_normals", "knn_normals_many"]

_MORTON_BITS = 21
_CHUNK_LEAVES = 64  # leaves per chunk of work (a thread's unit)
_THREADS_MIN_POINTS = 1024  # smaller clouds run on the calling thread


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
    """Morton-sorted float32 points (SoA), leaves of at most ``_LEAF`` (octree cells), levels
    of ``_FAN`` boxes above them; ``ls`` the leaves' first points (and n)."""

    def __init__(self, points: np.ndarray):
        p32 = np.asarray(points, dtype=np.float32)
        X = np.ascontiguousarray(p32.T)
        code = _morton(X)
        self.perm = np.argsort(code)  # equal codes in any order: results do not depend
        self.X = np.empty_like(X)
        for axis in range(3):
            np.take(X[axis], self.perm, out=self.X[axis])
        n = self.X.shape[1]
        self.n = n
        from . import _knn_kernels as kern  # numba: imported (and compiled) on first use

        starts = kern.leaf_starts(code[self.perm], kern._LEAF)
        self.ls = np.append(starts, n).astype(np.int64)
        los = [np.minimum.reduceat(self.X, starts, axis=1)]
        his = [np.maximum.reduceat(self.X, starts, axis=1)]
        while los[-1].shape[1] > kern._FAN:
            idx = np.arange(0, los[-1].shape[1], kern._FAN)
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


def _run(jobs: list) -> None:
    """Run ``kernel(b0, b1, X, box, off, ls, *args)`` for each (tree, kernel, args) of ``jobs``.

    Every tree's leaves are cut into chunks of ``_CHUNK_LEAVES``, dealt out to the threads
    largest first, so that several small clouds share the threads as one large cloud does.
    A chunk starts its guesses afresh: a cloud's result depends neither on the threads nor
    on the other clouds of the call (bit for bit).
    """
    work = []
    for tree, kernel, args in jobs:
        common = (tree.X, tree.box, tree.off, tree.ls, *args)
        work += [(kernel, a, min(a + _CHUNK_LEAVES, tree.nleaf), common)
                 for a in range(0, tree.nleaf, _CHUNK_LEAVES)]
    total = sum(tree.n for tree, _, _ in jobs)
    nthreads = _threads() if total >= _THREADS_MIN_POINTS else 1
    if nthreads == 1 or len(work) == 1:
        for kernel, a, b, common in work:
            kernel(a, b, *common)
        return
    pool = _pool(nthreads)
    work.sort(key=lambda w: w[1] - w[2])  # the largest chunks first
    for job in [pool.submit(kernel, a, b, *common) for kernel, a, b, common in work]:
        job.result()


_POOL: dict = {}
_POOL_LOCK = threading.Lock()


def _pool(nthreads: int) -> ThreadPoolExecutor:
    """A thread pool kept for the process (starting one costs as much as a small cloud's
    normals); a new one after a fork, whose child has none of the parent's threads."""
    key = (os.getpid(), nthreads)
    with _POOL_LOCK:
        if _POOL.get("key") != key:
            _POOL["key"] = key
            _POOL["pool"] = ThreadPoolExecutor(nthreads, thread_name_prefix="workbench-knn")
        return _POOL["pool"]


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
    _run([(tree, kern.mean_distances, (k + 1, mean))])
    out = np.empty(n, np.float32)
    out[tree.perm] = mean
    return out


def knn_normals(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """Unoriented unit normals (float64) from the at most ``max_nn`` nearest within ``radius``.

    The point itself is one of the neighbours; fewer than 3 neighbours or a zero covariance
    give (0, 0, 1).
    """
    return knn_normals_many([points], radius, max_nn)[0]


def knn_normals_many(clouds: list, radius: float, max_nn: int) -> list:
    """:func:`knn_normals` of each (N_i, 3) cloud, the clouds sharing the threads."""
    from . import _knn_kernels as kern

    r2 = np.float32(np.float64(radius) ** 2)
    outs, jobs, done = [], [], []
    for points in clouds:
        pts = np.asarray(points, dtype=np.float64)
        if len(pts) == 0:
            outs.append(np.empty((0, 3), np.float64))
            continue
        tree = _Tree(pts)
        P = np.ascontiguousarray(pts[tree.perm].T)
        nrm = np.empty((len(pts), 3), np.float64)
        jobs.append((tree, kern.normals, (int(max_nn), r2, P, nrm)))
        done.append((len(outs), tree.perm, nrm))
        outs.append(None)
    if jobs:
        _run(jobs)
    for i, perm, nrm in done:
        out = np.empty_like(nrm)
        out[perm] = nrm
        outs[i] = out
    return outs
