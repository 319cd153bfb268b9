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

import os
from concurrent.futures import ThreadPoolExecutor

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

    Large clouds (16 384 finite points or more, ``mean_k`` 15 to 127) are done by
    blocks with numpy, each point's result proven exact or else taken from
    pykdtree: the same values, bit for bit, as pykdtree's k-NN alone (see the
    comment above ``_BLOCKS_MIN_POINTS``).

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
    if n >= _BLOCKS_MIN_POINTS and _BLOCKS_K[0] <= k_eff + 1 <= _BLOCKS_K[1]:
        out[finite] = _mean_distances_blocks(p32, k_eff)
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


# --------------------------------------------------------------------------------------------
# Exact k-NN distances by blocks: the fast path of mean_neighbour_distances
# --------------------------------------------------------------------------------------------
#
# The statistical filter only needs the *values* of the k + 1 smallest squared distances of
# each point, not the neighbours' indices. They are computed block by block with numpy:
#
# 1. A BVH over the points: Morton codes on a 2**21 grid, one sort, binary radix splits
#    (LBVH) down to leaves of at most 16 points; tight boxes of every node. The blocks (query
#    side) are the largest nodes of at most 16 points.
# 2. A radius R per block: 1.3 x the distance from the box centre of its smallest ancestor
#    with >= 24 points to that centre's (k+1)-th nearest point (pykdtree, ~5 k queries on
#    KITTI). The block's region E is its tight box grown by R (float32, rounded outward).
# 3. A dual-tree traversal lists, for each block, the reference nodes (<= 32 points) whose
#    tight boxes meet E: every point inside E is a candidate of the block.
# 4. Blocks with the same number of queries are batched; the (block, query, candidate)
#    squared distances are FLANN's float32 ``(dx*dx + dy*dy) + dz*dz`` (bit for bit
#    pykdtree's sqr_dists), np.partition keeps the k + 1 smallest, which are sorted and summed
#    as PCL does (sqrt in double, j = 1..k in order).
# 5. Exactness, per query: every non-candidate point lies outside E, hence at a distance
#    greater than ``margin`` = the query's distance to the outside of E; when the (k+1)-th
#    candidate distance is <= margin**2 (1 - 1e-6) (the slack covers float32 rounding) no
#    other point can be among the k + 1 nearest, and the values are pykdtree's. The queries
#    failing the test (6 % on KITTI) are answered by pykdtree itself, in one call at the end.
#
# Steps 3-4 run on min(os.sched_getaffinity, OMP_NUM_THREADS, 4) threads, each on its own
# subtrees (numpy releases the GIL); pykdtree's build overlaps step 1, its queries are OpenMP.
#
# Measured on KITTI 000000-000002 (115-123 k points, mean_k 50) on the 2-core development
# machine, medians of 9 runs interleaved with Open3D 0.20's remove_statistical_outlier(50, 1.0)
# in the same process. The machine was shared with other jobs (load 1-5): absolute times
# drifted by 2x, so the ratios are given as ranges over repeated runs.
#
# * plain pykdtree path: query k=51 ~420 ms, tree 11 ms, sqrt-sum 40 ms; 1.4-1.6x Open3D.
#   pykdtree runs 2 OpenMP threads (OMP_NUM_THREADS=1: ~1.5x slower). Leaf sizes 8-64,
#   Morton-ordered queries, Open3D's tensor knn_search (~405 ms, same bits), scipy cKDTree
#   workers=2 (~630 ms) and Open3D's hybrid_search (0.3 m: 420 ms, 0.5 m: 1 s) gave nothing.
# * this block path: 0.69-0.88x Open3D (most runs 0.75-0.85x; e.g. 241 vs 319 ms); it uses
#   ~0.75x Open3D's CPU time (~390 vs ~520 ms of CPU) but 2 threads scale ~1.4x, not 2x.
#   CPU time on one thread (~300 ms): distances + partition + sums ~165 ms (45 M distances,
#   13 % padding; subtractions 0.23 ns, squares/adds 0.06-0.09 ns, int32-view partition
#   0.7 ns per distance), pykdtree 75 ms (5.5 k centres + 6.8 k failures, ~6 us each), join
#   24 ms, BVH 12 ms, pykdtree build 6 ms.
# * what did not pay: a second exact pass for the failing queries with their first K-th
#   distance as radius (the merged regions are large: 5 M distances, slower than pykdtree),
#   filtering candidates to E point by point (the test and compaction cost what they save),
#   blocks of 8-12 points or reference nodes of 8-16 (fewer distances, more pairs and
#   copies), centre queries per block (12 k) or with k < 51 scaled, radius heuristics from
#   the boxes' point density or the ancestors' own points (1.5-3x the failures), pykdtree
#   queries inside the threads (OpenMP contention), numpy temporaries in the inner loop (page
#   faults: 4x slower distances), strided coordinates in the subtractions (2x slower),
#   summation via np.cumsum / add.reduce along rows (slower, and reduce is pairwise).
#   A naive numba prototype of steps 4-5 (same blocks; insertion into a sorted K-array, or
#   np.partition per query) was slower than numpy here (kernel 330-380 ms, not a dependency).

_BLOCKS_MIN_POINTS = 16384  # below this the plain pykdtree path is as fast
_BLOCKS_K = (16, 128)  # k + 1 range the block sizes below are tuned for (mean_k 50 -> 51)
_LEAF = 16  # points per BVH leaf
_BLOCK = 16  # points per block (query side): the largest nodes of at most this many
_REF_LEAF = 32  # points per reference node (candidate side)
_ANCESTOR = 24  # radius estimated at the box centre of the smallest ancestor of >= this size
_R_FACTOR = 1.3
_BUDGET = 1 << 18  # distances per batch (two float32 buffers of this size per thread)
_MORTON_BITS = 21
_S32 = np.int64(32)
_LO32 = np.int64(0xFFFFFFFF)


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


def _bit_length(x: np.ndarray) -> np.ndarray:
    hi = (x >> np.uint64(32)).astype(np.float64)  # both halves exact in float64
    lo = (x & np.uint64(0xFFFFFFFF)).astype(np.float64)
    return np.where(hi > 0, 32 + np.frexp(hi)[1], np.frexp(lo)[1])


def _pack(six: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    """(6, nn) float32 -> two (nn,) complex128 arrays of 4 floats each (lanes 6, 7 = pad).

    One 16-byte gather fetches four bounds; the box test below reads them back as float32.
    """
    nn = six.shape[1]
    p8 = np.empty((nn, 8), np.float32)
    p8[:, :6] = six.T
    p8[:, 6:] = pad
    return (
        np.ascontiguousarray(p8[:, :4]).view(np.complex128).ravel(),
        np.ascontiguousarray(p8[:, 4:]).view(np.complex128).ravel(),
    )


class _BVH:
    """Linear BVH over float32 points: nodes in creation order, children ``c0``, ``c0 + 1``."""

    def __init__(self, X: np.ndarray, leaf: int, block: int, ref_leaf: int):
        n = X.shape[1]
        code = _morton(X)
        self.perm = np.argsort(code)
        cs = code[self.perm]
        self.n = n
        XP = np.empty((3, n + 1), np.float32)  # sorted points and a point at infinity (padding)
        for axis in range(3):
            np.take(X[axis], self.perm, out=XP[axis, :n])
        XP[:, n] = np.inf
        self.XP = XP
        p4 = np.zeros((n + 1, 4), np.float32)  # x, y, z, 0 rows: one 16-byte gather per point
        p4[:, :3] = XP.T
        self.P4 = p4.view(np.complex128).ravel()
        # top-down: split [s, e) at its highest differing Morton bit while it has > leaf points
        s = np.array([0], np.intp)
        e = np.array([n], np.intp)
        starts, ends, firsts = [], [], []
        nn = 1
        while len(s):
            x = cs[s] ^ cs[e - 1]
            split = ((e - s) > leaf) & (x != 0)  # equal codes (duplicates) cannot split
            ns = int(np.count_nonzero(split))
            c0 = np.full(len(s), -1, np.intp)
            c0[split] = nn + 2 * np.arange(ns)
            nn += 2 * ns
            starts.append(s)
            ends.append(e)
            firsts.append(c0)
            if not ns:
                break
            s = s[split]
            e = e[split]
            t = (_bit_length(x[split]) - 1).astype(np.uint64)
            mid = np.searchsorted(cs, (cs[e - 1] >> t) << t)
            s, e = np.column_stack([s, mid]).ravel(), np.column_stack([mid, e]).ravel()
        self.nn = nn
        self.start = np.concatenate(starts)
        self.cnt = np.concatenate(ends) - self.start
        self.c0 = np.concatenate(firsts)
        self.isleaf = self.c0 < 0
        bounds = np.cumsum([0] + [len(a) for a in starts])
        self.internal_levels = [
            np.arange(a, b)[~self.isleaf[a:b]] for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]
        leaves = np.flatnonzero(self.isleaf)
        self.leaves = leaves[np.argsort(self.start[leaves])]
        # blocks (query side): the largest nodes of <= block points, in point order
        parent_cnt = np.full(nn, np.iinfo(np.intp).max, np.intp)  # the root has no parent
        internal = np.flatnonzero(~self.isleaf)
        parent_cnt[self.c0[internal]] = self.cnt[internal]
        parent_cnt[self.c0[internal] + 1] = self.cnt[internal]
        blocks = np.flatnonzero(((self.cnt <= block) | self.isleaf) & (parent_cnt > block))
        self.blocks = blocks[np.argsort(self.start[blocks])]
        if int(self.cnt[self.blocks].sum()) != n:  # every point is a query of exactly one block
            raise RuntimeError("internal error: the BVH blocks do not partition the points")
        self.bid = np.full(nn, -1, np.intp)
        self.bid[self.blocks] = np.arange(len(self.blocks))
        # internal nodes above the blocks, by level (for the union of the blocks' regions)
        self.above_levels = [ids[self.cnt[ids] > block] for ids in self.internal_levels]
        self.above_levels = [ids[self.bid[ids] < 0] for ids in self.above_levels]
        lo = np.empty((3, nn), np.float32)
        hi = np.empty((3, nn), np.float32)
        first = self.start[self.leaves]
        for axis in range(3):
            lo[axis, self.leaves] = np.minimum.reduceat(XP[axis, :n], first)
            hi[axis, self.leaves] = np.maximum.reduceat(XP[axis, :n], first)
        self.union_up(lo, hi)
        self.lo, self.hi = lo, hi
        self.G = _pack(np.concatenate([lo, -hi]), 0.0)
        self.wq = np.where(self.bid >= 0, -1, self.cnt)  # query side: stop at the blocks
        self.wr = np.where(self.isleaf | (self.cnt <= ref_leaf), -1, self.cnt)  # reference side
        c0 = np.where(self.isleaf, 0, self.c0).astype(np.int64)
        self.c0l, self.c1l = c0, c0 + 1
        self.c0s, self.c1s = c0 << _S32, (c0 + 1) << _S32

    def union_up(self, lo: np.ndarray, hi: np.ndarray, levels=None) -> None:
        """Fill the internal nodes of (3, nn) lo / hi with the union of their children's, in place."""
        for ids in (self.internal_levels if levels is None else levels)[::-1]:
            a = self.c0[ids]
            for axis in range(3):
                lo[axis, ids] = np.minimum(lo[axis, a], lo[axis, a + 1])
                hi[axis, ids] = np.maximum(hi[axis, a], hi[axis, a + 1])


def _to_f32(x: np.ndarray, down: bool) -> np.ndarray:
    """float64 -> float32 rounded toward -inf (down) or +inf."""
    y = x.astype(np.float32)
    if down:
        return np.where(y > x, np.nextafter(y, np.float32(-np.inf)), y)
    return np.where(y < x, np.nextafter(y, np.float32(np.inf)), y)


def _join(bvh: _BVH, F: tuple[np.ndarray, np.ndarray], root: int) -> tuple[np.ndarray, np.ndarray]:
    """Dual-tree traversal: (block node, reference node) pairs whose regions meet.

    A pair (a, b) is kept when box_b meets E_a (F packs -Ehi, Elo; G packs lo, -hi, so the six
    sums are <= 0); the larger internal side is split until a is a leaf and b a reference
    leaf. Pairs are int64 keys ``a << 32 | b``.
    """
    FA, FB = F
    GA, GB = bvh.G
    wq, wr = bvh.wq, bvh.wr
    p = np.array([root << 32], np.int64)
    out = []
    while len(p):
        a = p >> _S32
        b = p & _LO32
        x = FA[a].view(np.float32)
        x += GA[b].view(np.float32)
        y = FB[a].view(np.float32)
        y += GB[b].view(np.float32)
        ok = ((x <= 0).view(np.uint32) == 0x01010101) & ((y <= 0).view(np.uint32) == 0x01010101)
        wa = wq[a]
        wb = wr[b]
        sa = (wa >= 0) & (wa >= wb)
        sb = (wb >= 0) & ~sa
        done = ok & ~(sa | sb)
        sa &= ok
        sb &= ok
        out.append(p[done])
        p1 = p[sa]
        p2 = p[sb]
        a1, b1 = p1 >> _S32, p1 & _LO32
        a2, b2 = p2 & ~_LO32, p2 & _LO32
        p = np.concatenate([bvh.c0s[a1] | b1, bvh.c1s[a1] | b1, a2 | bvh.c0l[b2], a2 | bvh.c1l[b2]])
    keys = np.concatenate(out)
    return keys >> _S32, keys & _LO32


def _join_sorted(bvh: _BVH, F: tuple[np.ndarray, np.ndarray], root: int) -> tuple:
    """:func:`_join` from one subtree, the pairs sorted by block: (block of each pair, ref node)."""
    pa, pb = _join(bvh, F, root)
    ba = bvh.bid[pa]
    if len(ba):
        ba -= ba.min()
        order = np.argsort(ba.astype(np.uint16) if ba.max() < 65536 else ba, kind="stable")
        pa, pb = pa[order], pb[order]
    return bvh.bid[pa], pb


def _plan(bvh: _BVH, ba: np.ndarray, pb: np.ndarray, K: int) -> dict:
    """Blocks sorted by (queries, candidates) and their batches; ``ba`` sorted (by block)."""
    nl = len(bvh.blocks)
    if len(ba) > 1 and not (ba[1:] >= ba[:-1]).all():  # the candidate lists rely on this order
        order = np.argsort(ba, kind="stable")
        ba, pb = ba[order], pb[order]
    npairs = np.bincount(ba, minlength=nl)
    pfirst = np.zeros(nl + 1, np.intp)  # pairs of block l: pfirst[l]:pfirst[l + 1]
    np.cumsum(npairs, out=pfirst[1:])
    pcnt = bvh.cnt[pb]
    csum = np.zeros(len(pb) + 1, np.intp)
    np.cumsum(pcnt, out=csum[1:])
    ccnt = csum[pfirst[1:]] - csum[pfirst[:-1]]  # candidates per block
    lcnt = bvh.cnt[bvh.blocks]
    # a block needs K candidates; a block of many duplicates is left to pykdtree
    blocks = np.flatnonzero((ccnt >= K) & (lcnt * ccnt <= _BUDGET))
    keys = blocks[np.lexsort((ccnt[blocks], lcnt[blocks]))]
    mk = lcnt[keys]
    ck = ccnt[keys]
    nkeys = len(keys)
    batches = []  # (first key, end key, queries per block, padded candidates per block)
    i = 0
    while i < nkeys:
        m = int(mk[i])
        j = int(np.searchsorted(mk, m, side="right"))
        while i < j:
            fit = np.arange(1, j - i + 1) <= _BUDGET // (m * ck[i:j])
            e = i + (j - i if fit.all() else max(1, int(np.argmin(fit))))
            batches.append((i, e, m, int(ck[e - 1])))
            i = e
    return {
        "keys": keys,
        "ck": ck,
        "batches": batches,
        "pfirst": pfirst,
        "pstart": bvh.start[pb],
        "pcnt": pcnt,
        "kstart": bvh.start[bvh.blocks][keys],
    }


def _flush(stage: np.ndarray, spos: np.ndarray, fill: int, mean: np.ndarray, k: int) -> None:
    if fill:
        x = np.sqrt(stage[:fill], dtype=np.float64)
        total = x[:, 1].copy()
        for j in range(2, k + 1):  # PCL's order; np.add.reduce would sum pairwise
            total += x[:, j]
        total /= k
        mean[spos[:fill]] = total


def _blocks_chunk(bvh, plan, batches, K, mean, dK, Elo, Ehi) -> np.ndarray:  # noqa: N803
    """Distances, selection and sums for consecutive batches; returns the unproven queries."""
    n = bvh.n
    ck, kstart = plan["ck"], plan["kstart"]
    i0, i1 = batches[0][0], batches[-1][1]
    # the pairs of these blocks, block (key) after block
    blk = plan["keys"][i0:i1]
    pf = plan["pfirst"]
    np_ = pf[blk + 1] - pf[blk]
    off = np.cumsum(np_) - np_
    pidx = np.repeat(pf[blk] - off, np_) + np.arange(int(np_.sum()))
    pcnt = plan["pcnt"][pidx]
    pstart = plan["pstart"][pidx]
    # candidate positions of a padded row = cumsum of steps: +1 inside a range, a jump at the
    # first slot of each range (the row's first slot holds its first position itself)
    pkey = np.repeat(np.arange(i1 - i0), np_)  # key (relative) of each pair
    within = np.cumsum(pcnt) - pcnt
    within -= within[off][pkey]  # slot of the pair's first candidate in its row
    jump = pstart.copy()
    jump[1:] -= pstart[:-1] + pcnt[:-1] - 1
    jump[off] = pstart[off]
    pko = np.append(off, len(pidx))  # pairs of relative key r: pko[r]:pko[r + 1]
    P4 = bvh.P4
    Q4 = bvh.XP
    buf_d = np.empty(_BUDGET, np.float32)  # reused: fresh temporaries cost page faults
    buf_e = np.empty(_BUDGET, np.float32)
    cmax_all = max(c for *_, c in batches)
    steps = np.empty(max(_BUDGET, cmax_all), np.intp)
    cbuf = np.empty((3, max(_BUDGET, cmax_all)), np.float32)
    cap = 8192
    stage = np.empty((cap, K), np.float32)
    spos = np.empty(cap, np.intp)
    fill = 0
    for i, e, m, cmax in batches:
        B = e - i
        qpos = (kstart[i:e][:, None] + np.arange(m)).ravel()
        ar = np.arange(cmax)
        a0, a1 = pko[i - i0], pko[e - i0]
        st = steps[: B * cmax].reshape(B, cmax)
        st.fill(1)
        st.ravel()[(pkey[a0:a1] - (i - i0)) * cmax + within[a0:a1]] = jump[a0:a1]
        ci = np.cumsum(st, axis=1, out=st)
        ci[ar >= ck[i:e][:, None]] = n  # padding: the point at infinity
        C4 = P4[ci].view(np.float32).reshape(B, 1, cmax, 4)  # x, y, z of each slot at once
        C = cbuf[:, : B * cmax].reshape(3, B, 1, cmax)
        for axis in range(3):  # contiguous: a strided operand doubles the subtractions' cost
            np.copyto(C[axis], C4[..., axis])
        sz = B * m * cmax
        D = buf_d[:sz].reshape(B, m, cmax)
        E = buf_e[:sz].reshape(B, m, cmax)
        # FLANN's L2_Simple in float32: (dx*dx + dy*dy) + dz*dz (pykdtree's sqr_dists)
        np.subtract(Q4[0][qpos].reshape(B, m, 1), C[0], out=D)
        np.multiply(D, D, out=D)
        np.subtract(Q4[1][qpos].reshape(B, m, 1), C[1], out=E)
        np.multiply(E, E, out=E)
        np.add(D, E, out=D)
        np.subtract(Q4[2][qpos].reshape(B, m, 1), C[2], out=E)
        np.multiply(E, E, out=E)
        np.add(D, E, out=D)
        D.view(np.int32).partition(K - 1, axis=2)  # non-negative floats order as their bits
        R = D[:, :, :K].reshape(B * m, K)
        R.sort(axis=1)
        dK[qpos] = R[:, K - 1]
        rows = B * m
        if fill + rows > cap:
            _flush(stage, spos, fill, mean, K - 1)
            fill = 0
            if rows > cap:
                cap = rows
                stage = np.empty((cap, K), np.float32)
                spos = np.empty(cap, np.intp)
        stage[fill : fill + rows] = R
        spos[fill : fill + rows] = qpos
        fill += rows
    _flush(stage, spos, fill, mean, K - 1)
    return _unproven(bvh, plan["keys"][i0:i1], dK, Elo, Ehi)


def _unproven(bvh, lv, dK, Elo, Ehi) -> np.ndarray:  # noqa: N803
    """Positions of the queries of blocks ``lv`` whose block result is not proven exact.

    Proven: the K-th distance is at most the squared distance from the query to the outside of
    E, less a 1e-6 relative slack for float32 rounding (and E is not degenerate).
    """
    cnts = bvh.cnt[bvh.blocks[lv]]
    off = np.cumsum(cnts) - cnts
    pos = np.repeat(bvh.start[bvh.blocks[lv]] - off, cnts) + np.arange(int(cnts.sum()))
    lf = np.repeat(lv, cnts)
    margin = np.full(len(pos), np.inf)
    for axis in range(3):
        p = bvh.XP[axis][pos].astype(np.float64)
        np.minimum(margin, p - Elo[axis][lf], out=margin)
        np.minimum(margin, Ehi[axis][lf] - p, out=margin)
    margin *= margin
    exact = (dK[pos].astype(np.float64) <= margin * (1 - 1e-6)) & (margin > 1e-30)
    return pos[~exact]


def _blocks_group(roots, bvh, F, K, mean, dK, Elo, Ehi):  # noqa: N803
    """All the work of the blocks under some subtrees (one thread): candidates, plan, distances.

    Returns the positions left unproven and the planned blocks.
    """
    roots = sorted(roots, key=lambda r: bvh.start[r])  # the pairs come out sorted by block
    pairs = [_join_sorted(bvh, F, r) for r in roots]
    plan = _plan(
        bvh, np.concatenate([a for a, _ in pairs]), np.concatenate([b for _, b in pairs]), K
    )
    if not plan["batches"]:
        return np.zeros(0, np.intp), plan["keys"]
    # chunks of at most ~2 M distances: the candidate lists of a chunk are built at once
    chunks, cur, acc = [], [], 0
    for bt in plan["batches"]:
        cur.append(bt)
        acc += (bt[1] - bt[0]) * bt[2] * bt[3]
        if acc >= 1 << 21:
            chunks.append(cur)
            cur, acc = [], 0
    if cur:
        chunks.append(cur)
    lost = [_blocks_chunk(bvh, plan, c, K, mean, dK, Elo, Ehi) for c in chunks]
    return np.concatenate(lost), plan["keys"]


def _threads() -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    omp = os.environ.get("OMP_NUM_THREADS", "")
    if omp.isdigit() and int(omp) > 0:
        cpus = min(cpus, int(omp))
    return max(1, min(cpus, 4))


def _mean_distances_blocks(p32: np.ndarray, k: int) -> np.ndarray:
    """Same result as :func:`_mean_distances_plain`, bit for bit, by blocks (see above)."""
    from pykdtree.kdtree import KDTree

    n = len(p32)
    K = k + 1
    nthreads = _threads()
    with ThreadPoolExecutor(nthreads) as pool:
        # pykdtree's tree builds without the GIL, beside the BVH
        tree_job = pool.submit(KDTree, p32, leafsize=16) if nthreads > 1 else None
        bvh = _BVH(np.ascontiguousarray(p32.T), _LEAF, _BLOCK, _REF_LEAF)
        # radius of each block: f x (K-th distance at the centre of its ancestor of >= 24 points)
        parent = np.full(bvh.nn, -1, np.intp)
        internal = np.flatnonzero(~bvh.isleaf)
        parent[bvh.c0[internal]] = internal
        parent[bvh.c0[internal] + 1] = internal
        anc = bvh.blocks.copy()
        while True:
            small = (bvh.cnt[anc] < _ANCESTOR) & (parent[anc] >= 0)
            if not small.any():
                break
            anc[small] = parent[anc[small]]
        uniq, inv = np.unique(anc, return_inverse=True)
        centre = ((bvh.lo[:, uniq].astype(np.float64) + bvh.hi[:, uniq]) * 0.5).T
        kdtree = tree_job.result() if tree_job else KDTree(p32, leafsize=16)
        sq, _ = kdtree.query(np.ascontiguousarray(centre, dtype=np.float32), k=K, sqr_dists=True)
        radius = _R_FACTOR * np.sqrt(sq.reshape(-1, K)[:, K - 1].astype(np.float64))[inv]
        # E of the blocks (float32, outward) and of the nodes (union of their children's)
        Elo = _to_f32(bvh.lo[:, bvh.blocks] - radius, down=True)
        Ehi = _to_f32(bvh.hi[:, bvh.blocks] + radius, down=False)
        node_lo = np.full((3, bvh.nn), np.inf, np.float32)  # nodes below the blocks: empty
        node_hi = np.full((3, bvh.nn), -np.inf, np.float32)
        node_lo[:, bvh.blocks] = Elo
        node_hi[:, bvh.blocks] = Ehi
        bvh.union_up(node_lo, node_hi, bvh.above_levels)
        F = _pack(np.concatenate([-node_hi, node_lo]), -1.0)
        # the work: subtrees of the query side, dealt out to the threads by point count
        roots = [0]
        while len(roots) < 4 * nthreads:
            big = max(roots, key=lambda r: bvh.cnt[r])
            if bvh.bid[big] >= 0:  # a block: the query side stops there
                break
            roots.remove(big)
            roots += [int(bvh.c0[big]), int(bvh.c0[big]) + 1]
        groups = [[] for _ in range(nthreads)]
        load = [0] * nthreads
        for r in sorted(roots, key=lambda r: -bvh.cnt[r]):
            g = load.index(min(load))
            groups[g].append(r)
            load[g] += int(bvh.cnt[r])
        mean = np.empty(n, np.float64)
        dK = np.full(n, np.inf, np.float32)
        args = (bvh, F, K, mean, dK, Elo, Ehi)
        if nthreads > 1:
            jobs = [pool.submit(_blocks_group, g, *args) for g in groups if g]
            done = [job.result() for job in jobs]
        else:
            done = [_blocks_group(roots, *args)]
        # blocks left out of the plans (too few candidates, duplicates): all unproven
        planned = np.zeros(len(bvh.blocks), bool)
        for _, keys in done:
            planned[keys] = True
        lost = np.concatenate(
            [*(lo for lo, _ in done), _unproven(bvh, np.flatnonzero(~planned), dK, Elo, Ehi)]
        )
        if len(lost):  # pykdtree for them, in one (OpenMP) call
            sq, _ = kdtree.query(np.ascontiguousarray(bvh.XP[:, lost].T), k=K, sqr_dists=True)
            mean[lost] = _sum_sqrt(sq.reshape(-1, K), K - 1)
    out = np.empty(n, np.float32)
    out[bvh.perm] = mean
    return out
