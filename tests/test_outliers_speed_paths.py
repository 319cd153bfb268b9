"""The compiled k-NN path of the statistical filter equals the plain pykdtree path bit for bit.

``mean_neighbour_distances`` computes the k nearest distances with the numba kernel of
``workbench.lidar.knn`` (its own tree, bounds carried from point to point, an unsorted sum
certified against PCL's sorted one) on large clouds, and with pykdtree alone otherwise.
Both must give the same float32 mean distances and so the same masks: on KITTI frames and
on generated clouds with duplicates, NaNs, tiny, clustered and uniform points (the kernel
is forced on the small ones).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.io.kitti import read_kitti_velodyne
from workbench.lidar import _knn_kernels, knn, outliers
from workbench.lidar.outliers import mean_neighbour_distances, statistical_outlier_removal

KITTI = ["000000", "000001", "000002"]


@pytest.fixture
def force(monkeypatch):
    """``force("blocks")`` / ``force("plain")``: route mean_neighbour_distances to one path."""

    def set_path(path: str) -> None:
        monkeypatch.setattr(outliers, "_KERNEL_MIN_POINTS", 0 if path == "blocks" else 1 << 62)

    return set_path


def _both_paths(force, pts: np.ndarray, mean_k: int, std_mul: float = 1.0):
    out = {}
    for path in ("plain", "blocks"):
        force(path)
        out[path] = (
            mean_neighbour_distances(pts, mean_k),
            statistical_outlier_removal(pts, mean_k, std_mul),
            statistical_outlier_removal(pts, mean_k, std_mul, negative=True),
        )
    return out["plain"], out["blocks"]


def _assert_same(plain, blocks) -> None:
    (d0, keep0, neg0), (d1, keep1, neg1) = plain, blocks
    assert d0.dtype == d1.dtype == np.float32
    assert np.array_equal(d0, d1, equal_nan=True), np.flatnonzero(~((d0 == d1) | np.isnan(d0)))[:10]
    assert np.array_equal(keep0, keep1)
    assert np.array_equal(neg0, neg1)


@pytest.mark.parametrize("frame", KITTI)
def test_kitti_frames_blocks_equal_plain(shared_file, force, frame):
    pts = read_kitti_velodyne(shared_file(f"kitti/training/velodyne/{frame}.bin")).points
    assert len(pts) >= outliers._KERNEL_MIN_POINTS  # the default dispatch takes the kernel
    plain, blocks = _both_paths(force, pts, 50)
    _assert_same(plain, blocks)
    assert 0 < (~blocks[1]).sum() < len(pts) // 4  # it removes something, not everything
    # and the private functions directly, on the finite float32 points, one thread too
    p32 = np.ascontiguousarray(pts[np.isfinite(pts).all(axis=1)], dtype=np.float32)
    assert np.array_equal(
        knn.knn_mean_distances(p32, 50), blocks[0][np.isfinite(pts).all(axis=1)]
    )


def test_kitti_one_thread_and_other_k(shared_file, force, monkeypatch):
    pts = read_kitti_velodyne(shared_file("kitti/training/velodyne/000001.bin")).points
    p32 = np.ascontiguousarray(pts, dtype=np.float32)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert knn._threads() == 1
    assert np.array_equal(
        knn.knn_mean_distances(p32, 50), outliers._mean_distances_plain(p32, 50)
    )
    for k in (15, 100):
        assert np.array_equal(
            knn.knn_mean_distances(p32, k), outliers._mean_distances_plain(p32, k)
        )


def _uniform(rng, n):
    return rng.uniform(-20, 20, (n, 3))


def _clustered(rng, n):
    centres = rng.uniform(-50, 50, (30, 3))
    scales = 10.0 ** rng.uniform(-3, 0.5, 30)
    lab = rng.integers(0, 30, n)
    pts = centres[lab] + rng.normal(0, 1, (n, 3)) * scales[lab, None]
    pts[: n // 50] = rng.uniform(-200, 200, (n // 50, 3))  # sparse outliers
    return pts


def _lidar_like(rng, n):
    # a ground plane with range-dependent density, a wall and a pole, float32 like a scan
    r = 2.0 + 60 * rng.random(n) ** 2
    a = rng.uniform(0, 2 * np.pi, n)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), -1.7 + 0.02 * rng.normal(size=n)])
    wall = rng.random(n) < 0.2
    pts[wall, 0] = 8.0 + 0.01 * rng.normal(size=wall.sum())
    pts[wall, 2] = rng.uniform(-1.7, 1.5, wall.sum())
    pole = rng.random(n) < 0.03
    pts[pole, :2] = [3.0, -2.0]
    pts[pole, :2] += 0.05 * rng.normal(size=(pole.sum(), 2))
    pts[pole, 2] = rng.uniform(-1.7, 3, pole.sum())
    return pts.astype(np.float32)


def _duplicates(rng, n):
    base = _clustered(rng, n // 2)
    pts = np.vstack([base, base[rng.integers(0, len(base), n // 4)]])  # repeated points
    pts = np.vstack([pts, np.repeat(base[:3], [300, 60, 2], axis=0)])  # a point 300 times
    return pts[rng.permutation(len(pts))]


def _with_nans(rng, n):
    pts = _uniform(rng, n)
    bad = rng.random(n) < 0.05
    pts[bad, rng.integers(0, 3, bad.sum())] = np.nan
    pts[:5, 1] = np.inf
    return pts


def _grid(rng, n):
    # exact ties everywhere: an integer lattice with a little of it duplicated
    side = int(round(n ** (1 / 3)))
    g = (
        np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1)
        .reshape(-1, 3)
        .astype(float)
    )
    return np.vstack([g, g[: side * 5]]) * 0.1


CLOUDS = {
    "uniform": _uniform,
    "clustered": _clustered,
    "lidar-like": _lidar_like,
    "duplicates": _duplicates,
    "nans": _with_nans,
    "grid-ties": _grid,
}


@pytest.mark.parametrize("name", sorted(CLOUDS))
@pytest.mark.parametrize("mean_k", [50, 8])
def test_generated_clouds_blocks_equal_plain(force, name, mean_k):
    rng = np.random.default_rng(len(name) * 1000 + mean_k)
    pts = CLOUDS[name](rng, 20000)
    plain, blocks = _both_paths(force, pts, mean_k, 1.0)
    _assert_same(plain, blocks)


@pytest.mark.parametrize("n", [2, 3, 7, 17, 50, 51, 52, 300])
def test_tiny_clouds_blocks_equal_plain(force, n):
    # n <= mean_k: the mean is over the n - 1 other points, on both paths
    rng = np.random.default_rng(n)
    pts = rng.normal(0, 1, (n, 3))
    pts[n // 2 :] *= 5
    plain, blocks = _both_paths(force, pts, 50)
    _assert_same(plain, blocks)


@pytest.mark.parametrize("n", [1, 100, 5000])
def test_identical_points_blocks_equal_plain(force, n):
    pts = np.ones((n, 3)) * 3.25
    pts = np.vstack([pts, [[np.nan, 0, 0]]])
    plain, blocks = _both_paths(force, pts, 50)
    _assert_same(plain, blocks)


def test_mixed_scales_blocks_equal_plain(force):
    # a dense tiny cluster far from a sparse cloud: radii over five orders of magnitude
    rng = np.random.default_rng(7)
    pts = np.vstack([rng.normal(1000.0, 1e-3, (3000, 3)), rng.uniform(-500, 500, (3000, 3))])
    plain, blocks = _both_paths(force, pts, 30)
    _assert_same(plain, blocks)


@pytest.mark.parametrize("chunks", [1, 7, 100000])
def test_any_chunking_equals_plain(shared_file, monkeypatch, chunks):
    # each chunk of leaves starts its guesses afresh: the result cannot depend on the split
    monkeypatch.setattr(knn, "_CHUNK_LEAVES", chunks)
    pts = read_kitti_velodyne(shared_file("kitti/training/velodyne/000002.bin")).points
    p32 = np.ascontiguousarray(pts, dtype=np.float32)
    assert np.array_equal(knn.knn_mean_distances(p32, 50), outliers._mean_distances_plain(p32, 50))
    rng = np.random.default_rng(chunks)
    cloud = _duplicates(rng, 6000).astype(np.float32)
    assert np.array_equal(knn.knn_mean_distances(cloud, 20), outliers._mean_distances_plain(cloud, 20))


def test_kernel_rejects_k_out_of_range():
    with pytest.raises(ValueError, match="k must be in"):
        knn.knn_mean_distances(np.zeros((5, 3), np.float32), 5)


def test_leaves_are_octree_cells_of_at_most_32_points():
    # the leaves partition the sorted points; a leaf of distinct codes is one cell of the
    # Morton grid (its codes share every bit above the cell's level); duplicates are cut
    rng = np.random.default_rng(5)
    pts = _duplicates(rng, 8000).astype(np.float32)
    tree = knn._Tree(pts)
    ls = tree.ls
    assert ls[0] == 0 and ls[-1] == len(pts) and (np.diff(ls) >= 1).all()
    assert np.diff(ls).max() <= _knn_kernels._LEAF
    code = knn._morton(np.ascontiguousarray(pts.T))[tree.perm]
    repeated = 0
    for a, b in zip(ls[:-1], ls[1:], strict=True):
        x = int(code[a] ^ code[b - 1])
        level = x.bit_length()  # the cell: codes equal above this bit
        assert all(int(c) >> level == int(code[a]) >> level for c in code[a:b])
        repeated += x == 0
    assert repeated > 0  # some leaves are runs of one repeated point
