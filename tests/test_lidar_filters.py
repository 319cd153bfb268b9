"""Crop box, pass-through, voxel grid and floor RANSAC: known answers and PCL's published figures."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from workbench.errors import ParamsError, ShapeError
from workbench.io.pcd import read_pcd
from workbench.lidar import (
    VoxelGridOverflowWarning,
    crop_box,
    passthrough,
    remove_floor,
    segment_plane,
    voxel_grid,
    voxel_indices,
)
from workbench.types import Cloud

# ---------------------------------------------------------------- crop box


def test_crop_bounds_are_inclusive():
    lo, hi = (0.1, -10.0, -0.2), (25.0, 10.0, 2.0)
    pts = np.array(
        [
            [0.1, 0.0, 0.0],  # on x min
            [25.0, 10.0, 2.0],  # on the max corner
            [0.1, -10.0, -0.2],  # on the min corner
            [0.0999, 0.0, 0.0],  # just outside
            [1.0, 10.0001, 0.0],  # just outside
            [1.0, 0.0, 1.0],  # inside
        ],
        dtype=np.float32,
    )
    assert crop_box(pts, lo, hi).tolist() == [True, True, True, False, False, True]
    assert crop_box(pts, lo, hi, negative=True).tolist() == [False, False, False, True, True, False]


def test_crop_compares_float32_like_pcl():
    # float32(0.1) = 0.10000000149 > 0.1 as a double; CropBox's bounds are float32, so it is kept
    pts = np.array([[0.1, 0, 0]], np.float32)
    assert crop_box(pts, (0.0, -1, -1), (0.1, 1, 1)).tolist() == [True]


def test_crop_nan_never_kept_and_empty():
    pts = np.array([[np.nan, 0, 0], [0, np.inf, 0], [0.5, 0.5, 0.5]])
    assert crop_box(pts, (0, 0, 0), (1, 1, 1)).tolist() == [False, False, True]
    assert crop_box(pts, (0, 0, 0), (1, 1, 1), negative=True).tolist() == [False, False, False]
    assert crop_box(np.zeros((0, 3)), (0, 0, 0), (1, 1, 1)).shape == (0,)


def test_crop_does_not_mutate_and_checks_shape():
    pts = np.array([[0.5, 0.5, 0.5]])
    before = pts.copy()
    crop_box(pts, (0, 0, 0), (1, 1, 1))
    assert np.array_equal(pts, before)
    with pytest.raises(ShapeError):
        crop_box(np.zeros((3, 2)), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ShapeError):
        crop_box(pts, (0, 0), (1, 1, 1))


# ------------------------------------------------------------ pass-through


def test_passthrough_bun0_published_figures(shared_file):
    cloud = read_pcd(shared_file("pcl/bun0.pcd"))
    assert len(cloud) == 397
    kept = passthrough(cloud, "z", 0.05, 0.1)
    assert int(kept.sum()) == 42
    assert int(passthrough(cloud, "z", 0.05, 0.1, negative=True).sum()) == 355
    # the same on a points array and on the values
    assert np.array_equal(passthrough(cloud.points, "z", 0.05, 0.1), kept)
    assert np.array_equal(passthrough(cloud.points[:, 2], lo=0.05, hi=0.1), kept)


def test_passthrough_bounds_and_negative_variants():
    z = np.array([0.05, 0.07, 0.1, 0.2, np.nan], np.float32)
    assert passthrough(z, lo=0.05, hi=0.1).tolist() == [True, True, True, False, False]
    assert passthrough(z, lo=0.05, hi=0.1, negative=True).tolist() == [
        False,
        False,
        False,
        True,
        False,
    ]
    pcl2 = passthrough(z, lo=0.05, hi=0.1, negative=True, keep_bounds_when_negative=True)
    assert pcl2.tolist() == [True, False, True, True, False]


def test_passthrough_on_a_cloud_field_and_errors():
    cloud = Cloud(np.zeros((3, 3)), {"intensity": np.array([1.0, 5.0, 9.0])})
    assert passthrough(cloud, "intensity", 2, 9).tolist() == [False, True, True]
    with pytest.raises(ShapeError):
        passthrough(cloud, "rgb", 0, 1)
    with pytest.raises(ShapeError):
        passthrough(np.zeros((3, 3)), "intensity", 0, 1)


# -------------------------------------------------------------- voxel grid


def test_voxel_bun0_published_count(shared_file):
    cloud = read_pcd(shared_file("pcl/bun0.pcd"))
    centroids, extra = voxel_grid(cloud.points, 0.02, cloud.fields)
    assert len(centroids) == 103
    assert set(extra) == set(cloud.fields)
    assert all(len(v) == 103 for v in extra.values())


def test_voxel_tutorial_output_is_its_own_voxel_grid(shared_file):
    # PCL's tutorial produced this file with VoxelGrid leaf 0.01 from table_scene_lms400.pcd.
    # Each of its points is a centroid alone in its voxel of the origin-anchored grid, so
    # the same filter leaves it unchanged (a grid anchored at the cloud's minimum would not).
    cloud = read_pcd(shared_file("pcl/table_scene_lms400_downsampled.pcd"))
    assert len(cloud) == 41049
    centroids, _ = voxel_grid(cloud.points, 0.01)
    assert len(centroids) == 41049
    ours = centroids[np.lexsort(centroids.T)]
    theirs = cloud.points[np.lexsort(cloud.points.T)]
    assert np.abs(ours - theirs).max() < 1e-6


def test_voxel_anchored_at_origin_and_known_centroids():
    pts = np.array([[0.01, 0.0, 0.0], [0.09, 0.0, 0.0], [0.11, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    centroids, _ = voxel_grid(pts, 0.1)
    # voxels [-0.1, 0), [0, 0.1), [0.1, 0.2) in increasing index order
    assert np.allclose(centroids[:, 0], [-0.01, 0.05, 0.11])


def test_voxel_output_order_is_pcl_linear_index():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 2, (3000, 3)).astype(np.float32)
    centroids, _ = voxel_grid(pts, (0.3, 0.5, 0.7))
    inv = (np.float32(1) / np.array([0.3, 0.5, 0.7], np.float32)).astype(np.float32)
    ijk = np.floor(centroids * inv).astype(np.int64)
    key = ijk[:, 2] * 10**8 + ijk[:, 1] * 10**4 + ijk[:, 0]  # z slowest, x fastest
    assert np.all(np.diff(key) > 0)


def test_voxel_index_uses_float32_arithmetic():
    # float32(0.7) * float32(1 / 0.1) rounds to exactly 7.0 in float32 (voxel 7), while
    # float64(float32(0.7)) / 0.1 = 6.99999988 (voxel 6): PCL computes in float32
    pts = np.array([[0.0, 0, 0], [0.7, 0, 0]], np.float32)
    index, _, _ = voxel_indices(pts, 0.1)
    assert index.tolist() == [0, 7]
    centroids, _ = voxel_grid(np.array([[0.7, 0, 0], [0.65, 0, 0]], np.float32), 0.1)
    assert len(centroids) == 2  # 0.65 is in voxel 6, 0.7 in voxel 7


def test_voxel_drops_nan_and_handles_empty():
    pts = np.array(
        [[np.nan, 0, 0], [0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0, np.inf, 0]], np.float32
    )
    centroids, extra = voxel_grid(
        pts, 0.1, {"intensity": np.array([9.0, 1.0, 3.0, 9.0], np.float32)}
    )
    assert len(centroids) == 1 and np.allclose(centroids[0], 0.015)
    assert extra["intensity"].tolist() == [2.0]
    assert centroids.dtype == np.float32
    empty, extra = voxel_grid(np.zeros((0, 3)), 0.1, {"i": np.zeros(0)})
    assert empty.shape == (0, 3) and extra["i"].shape == (0,)
    all_nan, _ = voxel_grid(np.full((4, 3), np.nan), 0.1)
    assert all_nan.shape == (0, 3)


def test_voxel_rgb_channels_averaged():
    rgb = np.array([(255 << 16) | (0 << 8) | 10, (155 << 16) | (100 << 8) | 20], dtype=np.uint32)
    _, extra = voxel_grid(np.zeros((2, 3)), 0.1, {"rgb": rgb.view(np.float32)})
    packed = int(extra["rgb"].view(np.uint32)[0])
    assert ((packed >> 16) & 255, (packed >> 8) & 255, packed & 255) == (205, 50, 15)


def test_voxel_overflow_warns_and_returns_input():
    pts = np.array([[0, 0, 0], [100, 100, 100], [np.nan, 0, 0]], np.float32)
    with pytest.warns(VoxelGridOverflowWarning):
        out, _ = voxel_grid(pts, 0.01)
    assert np.array_equal(out, pts, equal_nan=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        voxel_grid(pts[:2], 1.0)


def test_voxel_bad_leaf():
    with pytest.raises(ParamsError):
        voxel_grid(np.zeros((2, 3)), 0.0)
    with pytest.raises(ShapeError):
        voxel_grid(np.zeros((2, 3)), (0.1, 0.1))


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float32, st.tuples(st.integers(1, 200), st.just(3)), elements=st.floats(-5, 5, width=32)
    ),
    st.sampled_from([0.05, 0.1, 0.37, 1.0]),
)
def test_voxel_properties(pts, leaf):
    centroids, _ = voxel_grid(pts, leaf)
    inv = np.float32(1) / np.float32(leaf)
    occupied = {tuple(r) for r in np.floor(pts * inv).astype(np.int64)}
    assert len(centroids) == len(occupied)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert np.all(centroids >= lo - 1e-5) and np.all(centroids <= hi + 1e-5)


# ------------------------------------------------------------------- floor


def _floor_scene(seed=0):
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(-5, 5, (2000, 2)), rng.normal(0.0, 0.01, 2000)])
    boxes = rng.uniform([1, 1, 0.3], [2, 2, 1.5], (500, 3))
    return np.vstack([floor, boxes])


def test_segment_plane_finds_the_floor_deterministically():
    pts = _floor_scene()
    plane, inliers = segment_plane(pts, 0.1, seed=4)
    assert abs(plane[2]) > 0.999 and abs(plane[3]) < 0.01
    assert inliers[:2000].all() and not inliers[2000:].any()
    again, inliers2 = segment_plane(pts, 0.1, seed=4)
    assert np.array_equal(plane, again) and np.array_equal(inliers, inliers2)


def test_segment_plane_threshold_is_strict():
    # floor exactly at z = 0, so every sampled model is z = 0; points at |z| = 0.1 are not inliers
    x, y = np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20))
    floor = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    probe = np.array([[0.5, 0.5, 0.1], [0.5, 0.5, -0.1], [0.5, 0.5, 0.0999]])
    plane, inliers = segment_plane(np.vstack([floor, probe]), 0.1, optimize=False)
    assert np.allclose(np.abs(plane), [0, 0, 1, 0])
    assert inliers[: len(floor)].all()
    assert inliers[len(floor) :].tolist() == [False, False, True]


def test_segment_plane_no_axis_constraint():
    rng = np.random.default_rng(2)
    wall = np.column_stack([np.full(1000, 3.0), rng.uniform(-2, 2, (1000, 2))])
    plane, inliers = segment_plane(wall, 0.05)
    assert abs(plane[0]) > 0.999 and inliers.all()


def test_segment_plane_degenerate_inputs():
    for pts in (np.zeros((0, 3)), np.zeros((2, 3)), np.full((5, 3), np.nan)):
        plane, inliers = segment_plane(pts)
        assert np.isnan(plane).all() and not inliers.any() and len(inliers) == len(pts)
    plane, inliers = segment_plane(np.ones((10, 3)))  # all identical: collinear samples only
    assert np.isnan(plane).all() and not inliers.any()
    with pytest.raises(ParamsError):
        segment_plane(np.zeros((5, 3)), 0.0)


def test_remove_floor_keeps_objects():
    pts = _floor_scene(1)
    keep, plane = remove_floor(pts, 0.1)
    assert not keep[:2000].any() and keep[2000:].all()
    keep_nan, _ = remove_floor(np.vstack([pts, [[np.nan, 0, 0]]]), 0.1)
    assert not keep_nan[-1]
