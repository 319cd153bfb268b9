"""Euclidean cluster extraction with PCL's exact semantics, fast.

``pcl::EuclideanClusterExtraction`` grows a cluster from a seed point by
repeated radius searches: the clusters are the connected components of the
graph that links two points when they are neighbours. PCL 1.13 searches with
``KdTreeFLANN`` (FLANN's ``KDTreeSingleIndex``), whose ``RadiusResultSet``
accepts a point when ``dist < radius`` with both sides squared and float32:
``dist`` is FLANN's ``L2_Simple`` sum ``(dx*dx + dy*dy) + dz*dz`` of float32
differences and ``radius = float(double(float(tolerance)) ** 2)``. So two
points are neighbours when their squared distance is **strictly smaller**
than the squared tolerance; a pair exactly ``tolerance`` apart is not linked.
Clusters with ``min_size <= n <= max_size`` points are kept, the others are
dropped (never split), and the kept ones are sorted largest first.

The components are found without listing every pair of neighbours (dense
clouds have millions): points are binned into cubic cells of side a little
under ``tolerance / sqrt(3)``, so that all points of one cell are neighbours
of each other; a cell then only needs one linking pair to each nearby cell.
Cell pairs are decided by bounds on their points' boxes (always linked,
never linked) or by one representative pair, the connected components of the
cell graph are taken, and only the few undecided pairs of cells still in
different components are checked point by point with PCL's float32 test.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import ParamsError
from ..types import check_points

__all__ = ["euclidean_cluster_labels", "euclidean_clusters", "neighbour_threshold"]

_MARGIN = 1e-5  # relative margin on squared distances for the bound tests
_MAX_DENSE_CELLS = 1 << 23  # largest cell lookup grid (int32: 32 MB)
_MAX_CELLS_PER_AXIS = 1 << 20
_CHUNK = 1 << 22  # point pairs checked at once


def neighbour_threshold(tolerance: float) -> np.float32:
    """PCL's squared radius: ``float32(float64(float32(tolerance)) ** 2)``.

    Parameters
    ----------
    tolerance : float
        ``cluster_tolerance`` in metres.

    Returns
    -------
    numpy.float32
        Two points are neighbours when their float32 squared distance is
        strictly smaller than this value.
    """
    return np.float32(np.float64(np.float32(tolerance)) ** 2)


def _sqdist32(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """FLANN's L2_Simple squared distance in float32, (K,) for (K, 3) float32 inputs."""
    d = a - b
    return (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]


def _graph_components(m: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Component label of each of ``m`` nodes of the undirected graph with edges (a, b)."""
    if len(a) == 0:
        return np.arange(m)
    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(m, m)).tocsr()
    return connected_components(g, directed=False)[1]


def _components_kdtree(p: np.ndarray, thr: np.float32) -> np.ndarray:
    """Components from every neighbour pair (fallback for huge grids)."""
    radius = float(np.sqrt(np.float64(thr))) * (1.0 + _MARGIN)
    pairs = cKDTree(p).query_pairs(radius, output_type="ndarray")
    keep = _sqdist32(p[pairs[:, 0]], p[pairs[:, 1]]) < thr
    return _graph_components(len(p), pairs[keep, 0], pairs[keep, 1])


def _half_offsets(reach: int) -> np.ndarray:
    r = np.arange(-reach, reach + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    positive = (off[:, 2] > 0) | (
        (off[:, 2] == 0) & ((off[:, 1] > 0) | ((off[:, 1] == 0) & (off[:, 0] > 0)))
    )
    return off[positive]


def _candidate_cell_pairs(
    keys: np.ndarray, strides: np.ndarray, n_grid: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (A, B) of occupied cells at most 2 cells apart on every axis.

    ``keys`` are the sorted linear indices of the occupied cells in a grid
    padded by 2 cells on each side (so an offset never wraps to another row);
    ``strides`` turn a cell offset into a key offset.
    """
    m = len(keys)
    offsets = _half_offsets(2) @ strides
    ids = np.arange(m)
    As, Bs = [], []
    if n_grid <= _MAX_DENSE_CELLS:  # a dense lookup table of cell ids
        grid = np.full(n_grid, -1, dtype=np.int32)
        grid[keys] = ids
        for off in offsets:
            nb = grid[keys + off]
            hit = nb >= 0
            As.append(ids[hit])
            Bs.append(nb[hit])
    else:  # binary search in the sorted keys (fast for sorted queries)
        for off in offsets:
            q = keys + off
            pos = np.searchsorted(keys, q)
            np.minimum(pos, m - 1, out=pos)
            hit = keys[pos] == q
            As.append(ids[hit])
            Bs.append(pos[hit])
    return np.concatenate(As), np.concatenate(Bs).astype(np.int64)


def _any_pair_linked(
    ps: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    thr: np.float32,
) -> np.ndarray:
    """For each cell pair, whether some point pair across it is within the tolerance."""
    linked = np.zeros(len(A), dtype=bool)
    work = count[A] * count[B]
    big = work > _CHUNK
    radius = float(np.sqrt(np.float64(thr))) * (1.0 + _MARGIN)
    for j in np.flatnonzero(big):  # very dense cell pairs: a KD-tree on one side
        pa = ps[start[A[j]] : start[A[j]] + count[A[j]]]
        pb = ps[start[B[j]] : start[B[j]] + count[B[j]]]
        near = cKDTree(pb).query_ball_point(pa, radius, return_sorted=False)
        for i, cand in enumerate(near):
            if cand and (_sqdist32(np.repeat(pa[i : i + 1], len(cand), 0), pb[cand]) < thr).any():
                linked[j] = True
                break
    small = np.flatnonzero(~big)
    total = np.cumsum(work[small])
    lo = 0
    while lo < len(small):
        done = int(total[lo - 1]) if lo else 0
        hi = max(int(np.searchsorted(total, done + _CHUNK, side="right")), lo + 1)
        sel = small[lo:hi]
        nb, w = count[B[sel]], work[sel]
        pair = np.repeat(np.arange(len(sel)), w)
        k = np.arange(int(w.sum())) - np.repeat(np.cumsum(w) - w, w)
        ia = start[A[sel]][pair] + k // nb[pair]
        ib = start[B[sel]][pair] + k % nb[pair]
        hit = _sqdist32(ps[ia], ps[ib]) < thr
        linked[sel[np.unique(pair[hit])]] = True
        lo = hi
    return linked


def _components_grid(p: np.ndarray, thr: np.float32) -> np.ndarray | None:
    """Components by the cell method; None when the grid would be too fine."""
    n = len(p)
    side = float(np.sqrt(np.float64(thr))) / np.sqrt(3.0) * (1.0 - _MARGIN)
    p64 = p.astype(np.float64)
    mn = np.array([p64[:, k].min() for k in range(3)])
    mx = np.array([p64[:, k].max() for k in range(3)])
    if ((mx - mn) / side > _MAX_CELLS_PER_AXIS).any():
        return None
    cell = np.floor((p64 - mn) / side).astype(np.int64)
    cell += 2  # padding: offsets of -2..2 stay inside the grid
    dims = np.floor((mx - mn) / side).astype(np.int64) + 5
    strides = np.array([1, dims[0], dims[0] * dims[1]], dtype=np.int64)
    key = cell @ strides
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.empty(n, dtype=bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    start = np.flatnonzero(new)
    m = len(start)
    count = np.diff(np.append(start, n))
    cell_of_sorted = np.cumsum(new) - 1
    ps = p[order]

    A, B = _candidate_cell_pairs(ks[start], strides, int(np.prod(dims)))
    # linked by their first points (an exact PCL test on one pair)
    linked = _sqdist32(ps[start[A]], ps[start[B]]) < thr
    label = _graph_components(m, A[linked], B[linked])
    todo = np.flatnonzero(~linked)
    todo = todo[label[A[todo]] != label[B[todo]]]
    if len(todo):
        ta, tb = A[todo], B[todo]
        lo = np.minimum.reduceat(ps, start, axis=0)
        hi = np.maximum.reduceat(ps, start, axis=0)
        # never linked: the gap between the two cells' boxes is at least the tolerance
        gap = np.maximum(np.maximum(lo[ta] - hi[tb], lo[tb] - hi[ta]), np.float32(0))
        near = np.einsum("ij,ij->i", gap, gap, dtype=np.float64) < float(thr) * (1.0 + _MARGIN)
        todo, ta, tb = todo[near], ta[near], tb[near]
        # always linked: every pair of points of the two cells is within the tolerance
        span = np.maximum(hi[ta], hi[tb]) - np.minimum(lo[ta], lo[tb])
        sure = np.einsum("ij,ij->i", span, span, dtype=np.float64) < float(thr) * (1.0 - _MARGIN)
        check = ~sure
        found = np.zeros(len(todo), dtype=bool)
        found[check] = _any_pair_linked(ps, start, count, ta[check], tb[check], thr)
        extra = todo[sure | found]
        if len(extra):
            edges = np.concatenate([np.flatnonzero(linked), extra])
            label = _graph_components(m, A[edges], B[edges])
    out = np.empty(n, dtype=np.int64)
    out[order] = label[cell_of_sorted]
    return out


def euclidean_cluster_labels(points: np.ndarray, tolerance: float) -> tuple[int, np.ndarray]:
    """Connected components of PCL's neighbour graph (no size filter).

    Parameters
    ----------
    points : (N, 3) array_like
        The cloud (compared in float32, as PCL stores it).
    tolerance : float
        ``cluster_tolerance`` in metres; neighbours are strictly closer.

    Returns
    -------
    n_components : int
        Number of components among the finite points.
    labels : (N,) ndarray of int64
        Component of each point, numbered 0.. in order of each component's
        smallest point index; -1 for points with a non-finite coordinate.
    """
    pts = check_points(points)
    if not np.isfinite(tolerance) or tolerance < 0:
        raise ParamsError(f"cluster_tolerance: expected a distance >= 0 in metres, got {tolerance}")
    labels = np.full(len(pts), -1, dtype=np.int64)
    finite = np.flatnonzero(
        np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])
    )
    if len(finite) == 0:
        return 0, labels
    p = np.ascontiguousarray(pts[finite], dtype=np.float32)
    thr = neighbour_threshold(tolerance)
    if not thr > 0:
        raw = np.arange(len(p))
    else:
        raw = _components_grid(p, thr)
        if raw is None:
            raw = _components_kdtree(p, thr)
    # renumber by first appearance (= smallest point index of each component)
    uniq, first, inverse = np.unique(raw, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
    labels[finite] = rank[inverse]
    return len(uniq), labels


def euclidean_clusters(
    points: np.ndarray,
    tolerance: float,
    min_size: int = 1,
    max_size: int = np.iinfo(np.int32).max,
) -> list[np.ndarray]:
    """Euclidean clusters as ``pcl::EuclideanClusterExtraction`` returns them.

    Parameters
    ----------
    points : (N, 3) array_like
        The cloud. Points with a non-finite coordinate belong to no cluster
        (PCL's KD-tree skips them; PCL itself would return each as a
        one-point cluster when ``min_size <= 1``).
    tolerance : float
        ``cluster_tolerance`` in metres: two points are linked when their
        distance is strictly smaller (PCL/FLANN radius search, float32).
    min_size, max_size : int
        ``min_cluster_size`` and ``max_cluster_size``: clusters with
        ``min_size <= n <= max_size`` points are kept, others dropped whole.

    Returns
    -------
    list of (n_i,) ndarray of int64
        Point indices of each kept cluster, ascending within a cluster;
        clusters sorted largest first, ties by their smallest point index
        (PCL leaves the order of equal-sized clusters unspecified).

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [0.1, 0, 0], [5, 0, 0], [5.1, 0, 0], [5.2, 0, 0]], np.float32)
    >>> [c.tolist() for c in euclidean_clusters(pts, 0.15)]
    [[2, 3, 4], [0, 1]]
    >>> [c.tolist() for c in euclidean_clusters(pts, 0.15, min_size=1, max_size=2)]
    [[0, 1]]
    """
    if int(min_size) < 0 or int(max_size) < 0:
        raise ParamsError(f"cluster sizes must be >= 0, got min {min_size}, max {max_size}")
    n_comp, labels = euclidean_cluster_labels(points, tolerance)
    if n_comp == 0:
        return []
    valid = labels >= 0
    sizes = np.bincount(labels[valid], minlength=n_comp)
    keep = np.flatnonzero((sizes >= int(min_size)) & (sizes <= int(max_size)))
    if len(keep) == 0:
        return []
    # labels are numbered by smallest point index, so a stable sort by size gives the tie rule
    keep = keep[np.argsort(-sizes[keep], kind="stable")]
    idx = np.flatnonzero(valid)
    lab = labels[idx]
    order = np.argsort(lab, kind="stable")
    sorted_idx = idx[order]
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    return [sorted_idx[bounds[c] : bounds[c + 1]].copy() for c in keep]
