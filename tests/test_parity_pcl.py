"""Parity with PCL itself: Debian's pcl-tools run on the same files as our stages.

Inputs are PCL's own clouds (../shared/data/pcl) and simulated hdl64 / mid70
frames written with ``write_pcd``; PCL's outputs are read back with ``read_pcd``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_PCL_CLOUDS
from scipy.spatial import cKDTree

from workbench.io.pcd import read_pcd, write_pcd
from workbench.lidar import (
    euclidean_clusters,
    passthrough,
    segment_plane,
    voxel_grid,
    voxel_indices,
)
from workbench.types import Cloud

pytestmark = pytest.mark.pcl

PCL_CLOUDS = SHARED_PCL_CLOUDS
LEAVES = [0.02, 0.025, 0.05, (0.02, 0.03, 0.05)]


@pytest.fixture(scope="module")
def sim_frames(tmp_path_factory) -> dict[str, Path]:
    """One simulated frame per sensor, written as a binary PCD with all its fields."""
    from workbench.io.recording import Recording
    from workbench.sim import simulate

    root = tmp_path_factory.mktemp("parity_sim")
    out = {}
    for lidar in ("mid70", "hdl64"):
        rec = Recording.open(simulate(root / lidar, 1, 0, lidar=lidar, progress=False))
        path = root / f"{lidar}.pcd"
        write_pcd(path, rec.cloud(0), encoding="binary")
        out[lidar] = path
    return out


@pytest.fixture(params=[*PCL_CLOUDS, "sim:mid70", "sim:hdl64"])
def cloud_file(request, shared_file, sim_frames) -> Path:
    name = request.param
    if name.startswith("sim:"):
        return sim_frames[name[4:]]
    return shared_file(f"pcl/{name}")


def _leaf_arg(leaf) -> str:
    vals = leaf if isinstance(leaf, tuple) else (leaf, leaf, leaf)
    return ",".join(repr(float(v)) for v in vals)


@pytest.mark.parametrize("leaf", LEAVES, ids=lambda v: _leaf_arg(v))
def test_voxel_grid_matches_pcl(cloud_file, leaf, pcl_tool, tmp_path):
    cloud = read_pcd(cloud_file)
    _, _, overflow = voxel_indices(cloud.points, leaf)
    assert not overflow  # pcl_voxel_grid filters with wrapped indices there; not comparable
    out = tmp_path / "voxel.pcd"
    proc = pcl_tool("pcl_voxel_grid", cloud_file, out, "-leaf", _leaf_arg(leaf))
    ours, extra = voxel_grid(cloud.points, leaf, cloud.fields)
    theirs = read_pcd(out)
    n_reported = int(
        re.search(r"Computing\s*\[done, [0-9.e+-]+ ms : (\d+) points\]", proc.stdout).group(1)
    )
    assert len(ours) == len(theirs) == n_reported
    # same order (increasing PCL voxel index) and centroids within 1e-4 m
    assert np.abs(ours.astype(np.float64) - theirs.points).max(initial=0.0) < 1e-4
    for name in ("intensity", "curvature", "normal_z"):
        if name in cloud.fields and cloud.fields[name].dtype == np.float32:
            assert np.allclose(
                extra[name], theirs.fields[name], rtol=1e-4, atol=1e-4, equal_nan=True
            )


def _bounds(values: np.ndarray) -> tuple[float, float]:
    """Two values taken from the data itself, so that points lie exactly on the bounds."""
    v = np.sort(values[np.isfinite(values)])
    return float(v[len(v) // 4]), float(v[(3 * len(v)) // 4])


@pytest.mark.parametrize("field", ["z", "x"])
def test_passthrough_matches_pcl(cloud_file, field, pcl_tool, tmp_path):
    cloud = read_pcd(cloud_file)
    axis = "xyz".index(field)
    lo, hi = _bounds(cloud.points[:, axis])
    assert np.any(cloud.points[:, axis] == np.float32(lo))  # a point sits on the bound
    for inside in (1, 0):
        out = tmp_path / f"pass{inside}.pcd"
        pcl_tool(
            "pcl_passthrough_filter", cloud_file, out,
            "-field", field, "-min", repr(lo), "-max", repr(hi), "-inside", str(inside), "-keep", "0",
        )  # fmt: skip
        mask = passthrough(
            cloud, field, lo, hi, negative=not inside, keep_bounds_when_negative=True
        )
        theirs = read_pcd(out)
        assert np.array_equal(cloud.points[mask], theirs.points)  # same points, same order
    # the typed PassThrough (our default): negative is the exact complement of the finite points
    finite = np.isfinite(cloud.points).all(axis=1)
    keep = passthrough(cloud, field, lo, hi)
    assert np.array_equal(passthrough(cloud, field, lo, hi, negative=True), finite & ~keep)


def _as_id_sets(cloud_points: np.ndarray, ours: list[np.ndarray], theirs: list[np.ndarray]):
    uniq, inverse = np.unique(cloud_points, axis=0, return_inverse=True)
    tree = cKDTree(uniq)
    theirs_ids = []
    for pts in theirs:
        dist, nearest = tree.query(pts.astype(np.float64))
        assert dist.max(initial=0.0) < 1e-5
        theirs_ids.append(tuple(sorted(nearest.tolist())))
    ours_ids = [tuple(sorted(inverse.reshape(-1)[c].tolist())) for c in ours]
    return sorted(ours_ids), sorted(theirs_ids)


CLUSTER_CASES = [
    ("bun0.pcd", 0.008, 1, 100_000),
    ("bun0.pcd", 0.008, 5, 30),  # clusters dropped for being too big and too small
    ("bunny.pcd", 0.012, 1, 100_000),
    ("car6.pcd", 0.09, 10, 3000),  # the largest (3184 points) is dropped
    ("car6.pcd", 0.14, 1, 100_000),
    ("lamppost.pcd", 0.042, 1, 100_000),
    ("milk.pcd", 0.0029, 20, 10_000),
    ("min_cut_segmentation_tutorial.pcd", 0.087, 10, 2000),
    ("table_scene_lms400_downsampled.pcd", 0.02, 100, 25_000),  # the tutorial's values
    ("table_scene_lms400_downsampled.pcd", 0.012, 1, 100_000),
    ("sim:mid70", 0.2, 30, 5000),
    ("sim:hdl64-voxel", 0.2, 30, 5000),  # the deployed chain: clusters of the voxelized frame
    ("sim:hdl64-voxel", 0.1, 5, 300),
]


@pytest.mark.parametrize(("name", "tol", "lo", "hi"), CLUSTER_CASES)
def test_clusters_match_pcl(name, tol, lo, hi, pcl_tool, shared_file, sim_frames, tmp_path):
    if name.startswith("sim:"):
        lidar = name[4:].split("-")[0]
        cloud = read_pcd(sim_frames[lidar])
        if name.endswith("-voxel"):
            centroids, _ = voxel_grid(cloud.points, 0.025)
            cloud = Cloud(centroids)
        path = tmp_path / "input.pcd"
        write_pcd(path, Cloud(cloud.points), encoding="binary")
    else:
        path = shared_file(f"pcl/{name}")
        cloud = read_pcd(path)
    out_dir = tmp_path / "clusters"
    out_dir.mkdir()
    proc = pcl_tool(
        "pcl_cluster_extraction", path, out_dir / "c.pcd",
        "-tolerance", repr(tol), "-min", str(lo), "-max", str(hi),
    )  # fmt: skip
    n_reported = int(
        re.search(r"\[done, [0-9.e+-]+ ms : (\d+) clusters\]", proc.stdout + proc.stderr).group(1)
    )
    files = sorted(out_dir.glob("c*.pcd"), key=lambda p: int(p.stem[1:]))  # c0.pcd, c1.pcd, ...
    theirs = [read_pcd(f).points for f in files]
    ours = euclidean_clusters(cloud.points, tol, lo, hi)
    assert len(ours) == len(theirs) == n_reported
    assert [len(c) for c in ours] == [len(c) for c in theirs]  # both largest first
    assert all(lo <= len(c) <= hi for c in ours)
    mine, pcl = _as_id_sets(cloud.points, ours, theirs)
    assert mine == pcl


def test_some_cluster_cases_drop_clusters(shared_file):
    """The size filter really drops something in the cases above (else they test nothing)."""
    cloud = read_pcd(shared_file("pcl/bun0.pcd"))
    kept = euclidean_clusters(cloud.points, 0.008, 5, 30)
    everything = euclidean_clusters(cloud.points, 0.008)
    sizes = [len(c) for c in everything]
    assert any(s > 30 for s in sizes) and any(s < 5 for s in sizes)
    assert len(kept) == sum(5 <= s <= 30 for s in sizes)
    car = read_pcd(shared_file("pcl/car6.pcd"))
    assert len(euclidean_clusters(car.points, 0.09)[0]) > 3000


def test_plane_matches_pcl_sac_segmentation(shared_file, pcl_tool, tmp_path):
    path = shared_file("pcl/sac_plane_test.pcd")
    proc = pcl_tool("pcl_sac_segmentation_plane", path, tmp_path / "plane.pcd", "-thresh", "0.05")
    coeffs = np.array(
        [
            float(v)
            for v in re.search(r"Model coefficients: \[([^\]]+)\]", proc.stdout + proc.stderr)
            .group(1)
            .split()
        ]
    )
    n_pcl = len(read_pcd(tmp_path / "plane.pcd"))
    cloud = read_pcd(path)
    plane, inliers = segment_plane(cloud.points, 0.05, 1000, seed=0)  # the tool's 1000 iterations
    cos = abs(float(plane[:3] @ coeffs[:3])) / np.linalg.norm(coeffs[:3])
    assert np.degrees(np.arccos(min(cos, 1.0))) < 2.0
    assert abs(abs(plane[3]) - abs(coeffs[3])) < 0.02
    assert abs(int(inliers.sum()) - n_pcl) <= 0.02 * n_pcl
