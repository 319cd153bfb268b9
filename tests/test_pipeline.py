"""The composed LiDAR chain: stage order, counts, empty inputs, JSON document."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from workbench.lidar import crop_box, euclidean_clusters, voxel_grid
from workbench.params import ClusteringParams, PclPreprocessingParams
from workbench.pipeline import cluster_and_fit, preprocess, run_lidar_chain
from workbench.types import Cloud

ALL_OFF = dict(crop=False, detectFloor=False, downSample=False, mapCrop=False, enableAgg=False)


def scene(seed: int = 0) -> Cloud:
    """A floor at z = -0.5 and two crates, plus NaN points, with an intensity field."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack(
        [rng.uniform(0, 10, (3000, 1)), rng.uniform(-5, 5, (3000, 1)), np.full(3000, -0.5)]
    )
    crate1 = rng.uniform([3, -1, -0.35], [4, 0, 0.5], (800, 3))
    crate2 = rng.uniform([6, 2, -0.35], [6.5, 2.5, 0.2], (300, 3))
    nan = np.full((7, 3), np.nan)
    pts = np.vstack([floor, crate1, crate2, nan]).astype(np.float32)
    return Cloud(pts, {"intensity": rng.uniform(0, 1, len(pts)).astype(np.float32)})


def test_preprocess_stages_in_order_with_counts():
    cloud = scene()
    pre = PclPreprocessingParams(
        crop=True, detectFloor=True, downSample=True, mapCrop=True, enableAgg=True,
        filter_x_min=0.0, filter_x_max=8.0, filter_y_min=-5.0, filter_y_max=5.0,
        filter_z_min=-1.0, filter_z_max=2.0,
        voxel_grid_x_res=0.05, voxel_grid_y_res=0.05, voxel_grid_z_res=0.05,
    )  # fmt: skip
    res = preprocess(cloud, pre)
    assert list(res.stages) == ["input", "crop", "floor", "voxel"]
    assert list(res.ms) == ["crop", "floor", "voxel"]
    assert res.stages["input"] == len(cloud) and res.n_nan == 7
    finite = cloud.points[:-7]
    in_box = crop_box(finite, (0, -5, -1), (8, 5, 2))
    assert res.stages["crop"] == int(in_box.sum())
    assert res.stages["floor"] == 1100  # the crates only
    expected, _ = voxel_grid(finite[in_box][-1100:], 0.05)
    assert res.stages["voxel"] == len(expected) == len(res.cloud)
    assert np.allclose(res.cloud.points, expected)
    assert "intensity" in res.cloud.fields
    assert abs(res.floor_plane[2]) > 0.99
    assert any("mapCrop skipped" in n for n in res.notes)
    assert any("enableAgg" in n for n in res.notes)
    assert any("NaN" in n for n in res.notes)
    assert set(res.clouds) == {"input", "crop", "floor", "voxel"}


def test_only_enabled_stages_run_and_input_untouched():
    cloud = scene()
    before = cloud.points.copy()
    res = preprocess(cloud, PclPreprocessingParams(**ALL_OFF))
    assert list(res.stages) == ["input"] and res.ms == {}
    assert len(res.cloud) == len(cloud) - 7 and res.notes == [
        "7 points with a NaN or infinite coordinate removed at the input"
    ]
    assert np.array_equal(cloud.points, before, equal_nan=True)


def test_cluster_and_fit_matches_the_stages():
    cloud = preprocess(scene(), PclPreprocessingParams(**{**ALL_OFF, "detectFloor": True})).cloud
    clu = ClusteringParams(
        cluster_tolerance=0.3, min_cluster_size=50, max_cluster_size=5000, OBB=False
    )
    res = cluster_and_fit(cloud, clu)
    expected = euclidean_clusters(cloud.points, 0.3, 50, 5000)
    assert [c.tolist() for c in res.clusters] == [c.tolist() for c in expected]
    assert [len(c) for c in res.clusters] == [800, 300]
    box = res.boxes[0]
    assert box.label == "Unknown" and box.frame == cloud.frame and box.yaw == 0.0
    assert np.allclose(box.center, [3.5, -0.5, 0.075], atol=0.05)
    assert np.allclose(box.size, [1.0, 1.0, 0.85], atol=0.05)
    assert list(res.ms) == ["cluster", "boxes"]
    defect = cluster_and_fit(cloud, clu, deployed_size=True)
    assert np.allclose(defect.boxes[0].size, cloud.points[res.clusters[0]].max(axis=0))


def test_cluster_and_fit_indices_refer_to_the_given_cloud_with_nan():
    pts = np.array([[np.nan, 0, 0], [0, 0, 0], [0.1, 0, 0]], np.float32)
    res = cluster_and_fit(Cloud(pts), ClusteringParams(min_cluster_size=1))
    assert [c.tolist() for c in res.clusters] == [[1, 2]]


@pytest.mark.parametrize(
    "cloud",
    [
        Cloud(np.zeros((0, 3), np.float32)),
        Cloud(np.full((5, 3), np.nan, np.float32)),
        Cloud(np.full((5, 3), 100.0)),
    ],
    ids=["empty", "all-nan", "all-cropped"],
)
def test_empty_results_do_not_crash(cloud):
    pre = PclPreprocessingParams(detectFloor=True)
    res = run_lidar_chain(cloud, pre, ClusteringParams())
    doc = res.to_json()
    assert doc["clusters"] == [] and res.pre.cloud.points.shape == (0, 3)
    assert doc["stages"]["input"] == len(cloud)
    assert doc["stages"]["crop"] == doc["stages"]["floor"] == doc["stages"]["voxel"] == 0


def test_to_json_shape_and_values():
    pre = PclPreprocessingParams(**{**ALL_OFF, "detectFloor": True, "downSample": True})
    clu = ClusteringParams(cluster_tolerance=0.3, min_cluster_size=50, OBB=True, step=30)
    res = run_lidar_chain(scene(), pre, clu)
    doc = json.loads(json.dumps(res.to_json()))
    assert set(doc) == {"stages", "clusters", "ms"}
    assert list(doc["stages"]) == ["input", "floor", "voxel"]
    assert set(doc["ms"]) == {"floor", "voxel", "cluster", "boxes"}
    assert len(doc["clusters"]) == 2
    sizes = [c["n_points"] for c in doc["clusters"]]
    assert sizes == sorted(sizes, reverse=True)
    for c, box in zip(doc["clusters"], res.clusters.boxes, strict=True):
        assert set(c) == {"n_points", "center", "size", "yaw"}
        assert c["center"] == box.center.tolist() and c["yaw"] == box.yaw


def test_changing_a_clustering_param_reuses_the_preprocessed_cloud():
    res = preprocess(scene(), PclPreprocessingParams(**{**ALL_OFF, "detectFloor": True}))
    clu = ClusteringParams(cluster_tolerance=0.3, min_cluster_size=50)
    a = cluster_and_fit(res.cloud, clu)
    b = cluster_and_fit(res.cloud, replace(clu, min_cluster_size=500))
    assert len(a.clusters) == 2 and len(b.clusters) == 1
