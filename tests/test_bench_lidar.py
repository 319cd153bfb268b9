"""``workbench bench lidar`` on the real KITTI frames: the chained stages beside PCL's tools.

The KITTI frames are read from ../shared/data/kitti/training (linked into a temporary
training folder when one frame is enough). Counts are checked against PCL's own outputs
and against the raw ``.bin`` read with numpy alone, and (``--open3d``) against Open3D's
calls where the semantics are the same; no time is asserted.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import _missing

import workbench.bench as bench
from workbench.bench import KITTI_BENCH_PARAMS, format_table, parse_pcl_ms, run_lidar_bench
from workbench.bench import lidar as bench_lidar
from workbench.bench import scaling as bench_scaling
from workbench.bench.lidar import OPEN3D_PARAMS, OPEN3D_SEMANTICS, OPEN3D_STAGES
from workbench.cli import main
from workbench.errors import DataMissingError, WorkbenchError

STAGES = ["crop", "floor", "voxel", "cluster", "boxes", "voxel_frame", "cluster_frame",
          "sor_frame", "chain"]


@pytest.fixture(scope="module")
def kitti_bin(tmp_path_factory):
    """A training folder with one real KITTI frame (000001) linked into velodyne/."""
    from workbench.io.shared import shared_data_dir

    src = shared_data_dir() / "kitti/training/velodyne/000001.bin"
    if not src.exists():
        _missing(f"shared data file missing: {src}")
    root = tmp_path_factory.mktemp("kitti") / "training"
    (root / "velodyne").mkdir(parents=True)
    (root / "velodyne" / "000001.bin").symlink_to(src)
    return root, src


@pytest.fixture(scope="module")
def with_open3d(kitti_bin):
    """The bench on the linked frame with ``open3d=True`` (and pcl-tools when installed)."""
    root, _ = kitti_bin
    return run_lidar_bench(1, lidars=(), progress=False, kitti_dir=root, open3d=True)


@pytest.fixture(scope="module")
def with_pcl(with_open3d):
    """That run, with pcl-tools (skips, or fails under CI, without them)."""
    for name in bench_lidar._PCL_TOOLS:
        if shutil.which(name) is None:
            _missing(f"pcl-tools binary {name} not installed (apt-get install pcl-tools)")
    return with_open3d


def test_parse_pcl_ms_passthrough_and_plane():
    # the lines pcl_passthrough_filter and pcl_sac_segmentation_plane (PCL 1.13) print
    passthrough = (
        "> Loading k.pcd [done, 6.28406 ms : 115384 points]\n"
        "Available dimensions: x y z intensity\n"
        "[done, 14.682 ms : 62266 points]\n"
        "> Saving out.pcd [done, 21.109 ms : 62266 points]\n"
    )
    assert parse_pcl_ms(passthrough, "filtered") == (14.682, 62266)
    plane = (
        "> Loading k.pcd [done, 2.19942 ms : 115384 points]\n"
        "[done, 369.799 ms, plane has : 16962 points]\n"
        "Model coefficients: [-0.0179989 0.0116734 0.99977 1.45634]\n"
    )
    assert parse_pcl_ms(plane, "plane") == (369.799, 16962)
    sor = (
        "Computing filtered cloud from 115384 points with mean_k 50, std_dev_mul 1.000000, "
        "inliers 0 ...[done, 659.459 ms : 111056 points, 4328 indices removed]\n"
        "> Saving k_sor.pcd [done, 16.1808 ms : 111056 points]\n"
    )
    assert parse_pcl_ms(sor, "outliers") == (659.459, 111056)
    normals = (
        "Estimating normals with a k/radius/smoothing size of: 30 / 0.000000 / 0.000000\n"
        "> Computed normals in 540.106 ms for 120268 points.\n"
    )
    assert parse_pcl_ms(normals, "normals") == (540.106, 120268)
    with pytest.raises(WorkbenchError):
        parse_pcl_ms(plane, "filtered")  # only Loading / Saving lines carry "points" there


@pytest.mark.pcl
def test_kitti_stages_agree_with_pcl(with_pcl, kitti_bin):
    doc = with_pcl
    assert doc["pcl_available"] and doc["frames"] == []
    kitti = doc["kitti"]
    assert kitti["params"]["leaf"] == 0.1 and kitti["params"]["cluster_tolerance"] == 0.3
    (fr,) = kitti["frames"]
    assert fr["frame"] == "000001" and list(fr["stages"]) == STAGES
    st = fr["stages"]
    # the raw frame and the crop box with numpy alone: x y z reflectance float32 rows
    raw = np.fromfile(kitti_bin[1], dtype=np.float32).reshape(-1, 4)[:, :3]
    assert fr["points"] == len(raw)
    lo = np.array(KITTI_BENCH_PARAMS["crop_min"], np.float32)
    hi = np.array(KITTI_BENCH_PARAMS["crop_max"], np.float32)
    assert st["crop"]["count"] == int(np.all((raw >= lo) & (raw <= hi), axis=1).sum())
    # PCL on the same input clouds gives the same points and clusters
    for name in ("crop", "voxel", "cluster", "voxel_frame", "cluster_frame", "sor_frame"):
        assert st[name]["pcl_count"] == st[name]["count"], name
        assert st[name]["ratio"] > 0
    # the floor: RANSAC with other samples, the same plane within 2 % of the cropped points
    assert abs(st["floor"]["count"] - st["floor"]["pcl_count"]) <= 0.02 * st["crop"]["count"]
    assert st["floor"]["count"] < st["crop"]["count"]  # the road is in the crop and removed
    # one box per cluster; the chain's reference is the sum of PCL's four stage times
    assert st["boxes"]["count"] == st["cluster"]["count"] == st["chain"]["count"] > 0
    assert st["boxes"]["pcl_ms"] is None
    pcl_sum = sum(st[n]["pcl_ms"] for n in ("crop", "floor", "voxel", "cluster"))
    assert st["chain"]["pcl_ms"] == pytest.approx(pcl_sum, abs=0.01)
    table = format_table(doc)
    assert "kitti 000001 chain " in table and "pcl_passthrough_filter" in table


def test_kitti_without_pcl_tools_reports_our_times_only(monkeypatch, kitti_bin):
    monkeypatch.setattr(bench_lidar.shutil, "which", lambda name: None)
    doc = run_lidar_bench(1, lidars=(), progress=False, kitti_dir=kitti_bin[0])
    assert doc["pcl_available"] is False
    stages = doc["kitti"]["frames"][0]["stages"]
    assert list(stages) == STAGES
    assert all(s["pcl_ms"] is None and s["ratio"] is None for s in stages.values())
    assert all(s["ours_ms"] >= 0 for s in stages.values())


def test_kitti_missing_is_a_note_or_an_error(monkeypatch, tmp_path):
    monkeypatch.setattr(bench_lidar.shutil, "which", lambda name: None)
    monkeypatch.setenv("WORKBENCH_SHARED_DATA", str(tmp_path / "nothing"))
    doc = run_lidar_bench(1, lidars=(), progress=False)  # default folder absent: a note
    assert doc["kitti"] is None
    assert any("KITTI frames not found" in n for n in doc["notes"])
    assert "KITTI frames not found" in format_table(doc)
    doc = run_lidar_bench(1, lidars=(), progress=False, use_kitti=False)
    assert doc["kitti"] is None and doc["notes"] == ["pcl-tools not installed "
                                                     "(pcl_voxel_grid, pcl_cluster_extraction, "
                                                     "pcl_passthrough_filter, "
                                                     "pcl_sac_segmentation_plane, "
                                                     "pcl_outlier_removal missing): "
                                                     "our times only"]
    with pytest.raises(DataMissingError, match="velodyne"):  # a folder given but empty: an error
        run_lidar_bench(1, lidars=(), progress=False, kitti_dir=tmp_path)


def test_cli_bench_lidar_kitti_arguments(capsys, tmp_path, kitti_bin, monkeypatch):
    monkeypatch.setattr(bench_lidar.shutil, "which", lambda name: None)
    assert main(["bench", "lidar", "--kitti", str(tmp_path / "none"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none" in err[0] and "velodyne" in err[0]
    assert main(["bench", "lidar", "--kitti", str(kitti_bin[0]), "--no-kitti", "--quiet"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    out_file = tmp_path / "b.json"
    code = main(["bench", "lidar", "--repeat", "1", "--kitti", str(kitti_bin[0]), "--json",
                 "--quiet", "--no-pcl", "--out", str(out_file)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == json.loads(out_file.read_text())
    assert [f["frame"] for f in doc["kitti"]["frames"]] == ["000001"]
    assert [f["lidar"] for f in doc["frames"]] == ["hdl64", "mid70"]


# ---------------------------------------------------------------------------- --open3d

O3D_KEYS = {"input", "input_points", "ours_ms", "open3d_ms", "pcl_ms", "open3d_ratio",
            "pcl_ratio", "count", "open3d_count", "pcl_count", "agree", "agreement"}


def test_kitti_open3d_part(with_open3d):
    doc = with_open3d
    kitti = doc["kitti"]
    assert kitti["open3d_params"] == OPEN3D_PARAMS
    assert list(kitti["open3d_semantics"]) == list(OPEN3D_STAGES)
    (fr,) = kitti["frames"]
    o3, st = fr["open3d"], fr["stages"]
    assert list(o3) == list(OPEN3D_STAGES)
    for name, s in o3.items():
        assert O3D_KEYS <= set(s), name
        assert s["open3d_ratio"] > 0 and s["ours_ms"] >= 0 and s["agreement"], name
        assert s["open3d_ratio"] == pytest.approx(s["ours_ms"] / s["open3d_ms"], rel=1e-2, abs=1e-3)
    # the same semantics, the same outputs: radius with nb_points = min_neighbors (Open3D counts
    # the point itself but keeps more than nb_points found), DBSCAN min_points 1 = clusters
    assert o3["radius"]["agree"] is True and o3["radius"]["count"] == o3["radius"]["open3d_count"]
    assert o3["cluster"]["agree"] is True
    assert o3["cluster"]["count"] == o3["cluster"]["open3d_count"] > st["cluster_frame"]["count"]
    # the named differences: Open3D's k includes the point (= our mean_k - 1); its voxel grid
    # starts at the cloud's minimum - leaf / 2 (its own rule gives its count)
    assert o3["sor"]["agree"] is True
    assert o3["sor"]["open3d_count"] == o3["sor"]["ours_k_minus_1_count"]
    assert o3["sor"]["count"] == st["sor_frame"]["count"]
    assert o3["voxel"]["agree"] is True
    assert o3["voxel"]["open3d_count"] == o3["voxel"]["open3d_rule_count"]
    assert o3["voxel"]["count"] == st["voxel_frame"]["count"] != o3["voxel"]["open3d_count"]
    assert o3["voxel"]["ours_ms"] == st["voxel_frame"]["ours_ms"]  # one timing, alternated
    # random samples: both planes found, inlier counts within 2 % of the cropped points
    plane = o3["plane"]
    assert plane["agree"] is None and plane["plane_angle_deg"] < 2.0
    assert abs(plane["count"] - plane["open3d_count"]) <= 0.02 * plane["input_points"]
    assert plane["input_points"] == st["crop"]["count"]
    assert o3["normals"]["count"] == o3["normals"]["open3d_count"] == fr["points"]
    # the same hybrid search as Open3D's: the same normals within 1 deg (up to sign)
    assert o3["normals"]["agree"] is True and o3["normals"]["parallel_share"] >= 0.999
    # one box per cluster of the whole frame; Open3D's 3D boxes are smaller than upright ones
    for name in ("pca_box", "min_obb"):
        assert o3[name]["count"] == o3[name]["open3d_count"] == st["cluster_frame"]["count"]
        assert o3[name]["pcl_ms"] is None and o3[name]["pcl_ratio"] is None
    assert o3["min_obb"]["volume_ratio_median"] < 1.0
    if doc["pcl_available"]:
        for name in ("voxel", "sor", "radius", "plane", "cluster"):
            assert o3[name]["pcl_ratio"] > 0, name
        for name in ("voxel", "sor", "radius", "cluster"):
            assert o3[name]["pcl_count"] == o3[name]["count"], name
    table = format_table(doc)
    assert "Open3D ms" in table and "kitti 000001 min_obb" in table
    assert OPEN3D_SEMANTICS["radius"] in table and o3["sor"]["agreement"] in table


def test_kitti_open3d_without_pcl_tools(monkeypatch, shared_file, tmp_path):
    # the first 20,000 points of a real frame, so that this run is short
    raw = np.fromfile(shared_file("kitti/training/velodyne/000002.bin"), dtype=np.float32)
    (tmp_path / "training" / "velodyne").mkdir(parents=True)
    raw[: 4 * 20_000].tofile(tmp_path / "training" / "velodyne" / "000002.bin")
    monkeypatch.setattr(bench_lidar.shutil, "which", lambda name: None)
    doc = run_lidar_bench(1, lidars=(), progress=False, kitti_dir=tmp_path / "training",
                          open3d=True)
    o3 = doc["kitti"]["frames"][0]["open3d"]
    assert list(o3) == list(OPEN3D_STAGES)
    assert all(s["pcl_ms"] is None and s["pcl_ratio"] is None and s["pcl_count"] is None
               for s in o3.values())
    assert all(s["open3d_ratio"] > 0 for s in o3.values())
    assert o3["radius"]["agree"] and o3["cluster"]["agree"] and o3["sor"]["agree"]
    assert "kitti 000002 radius" in format_table(doc)


def test_open3d_neighbour_counting_semantics():
    # what the bench's checks rest on, on a hand-built cloud: points 0.1 m apart on a line
    import open3d as o3d

    from workbench.lidar import radius_outlier_removal, statistical_outlier_removal

    pts = np.column_stack([np.arange(12) * 0.1, np.zeros(12), np.zeros(12)])
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    ours = radius_outlier_removal(pts, 0.25, 3)  # at least 3 others within 0.25 m
    assert ours.tolist() == [False] + [True] * 10 + [False]

    def o3d_kept(nb):
        return np.isin(np.arange(12), pc.remove_radius_outlier(nb_points=nb, radius=0.25)[1])

    assert o3d_kept(3).tolist() == ours.tolist()  # nb_points = min_neighbors: the same
    assert not o3d_kept(4)[[1, -2]].any()  # nb_points + 1 asks for one more other point
    rng = np.random.default_rng(0)
    cloud = np.vstack([rng.normal(0, 0.05, (300, 3)), rng.uniform(-1, 1, (20, 3))])
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    kept = np.isin(np.arange(len(cloud)), pc.remove_statistical_outlier(10, 1.0)[1])
    assert kept.tolist() == statistical_outlier_removal(cloud, 9, 1.0).tolist()


def test_cli_bench_lidar_open3d_flag(capsys, monkeypatch):
    seen = {}

    def fake(repeat, **kwargs):
        seen.update(kwargs, repeat=repeat)
        return {"repeat": repeat, "pcl_available": False, "params": {}, "notes": [],
                "frames": [], "kitti": None}

    monkeypatch.setattr(bench, "run_lidar_bench", fake)
    assert main(["bench", "lidar", "--open3d", "--repeat", "1", "--quiet", "--json"]) == 0
    assert seen["open3d"] is True and seen["repeat"] == 1
    capsys.readouterr()
    assert main(["bench", "lidar", "--quiet", "--json"]) == 0 and seen["open3d"] is False
    monkeypatch.undo()
    assert main(["bench", "lidar", "--open3d", "--no-kitti", "--quiet"]) == 2
    assert "--open3d" in capsys.readouterr().err


# ---------------------------------------------------------------------------- cluster scaling


def test_scaling_cloud_lays_copies_side_by_side():
    a = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    b = np.array([[0.0, 0.0, 0.0]], np.float32)
    out = bench.scaling_cloud([a, b], 6, spacing=100.0)
    expected = [[1, 2, 3], [4, 5, 6], [100, 0, 0], [201, 2, 3], [204, 5, 6], [300, 0, 0]]
    assert out.dtype == np.float32 and out.tolist() == expected
    assert bench.scaling_cloud([a, b], 1).tolist() == [[1, 2, 3]]
    assert a.tolist() == [[1, 2, 3], [4, 5, 6]]  # inputs untouched
    with pytest.raises(WorkbenchError):
        bench.scaling_cloud([a], 0)


def test_peak_rss_is_the_command_s_own():
    import sys

    # the test process itself holds far more than this: the measure is not floored by it
    assert bench_scaling._peak_rss_mb(["/bin/true"]) < 30
    grab = "b = bytearray(300 * 2**20); b[::4096] = bytes(len(range(0, len(b), 4096)))"
    assert 300 <= bench_scaling._peak_rss_mb([sys.executable, "-c", grab]) < 400
    with pytest.raises(WorkbenchError, match="failed"):
        bench_scaling._peak_rss_mb([sys.executable, "-c", "raise SystemExit(3)"])


@pytest.mark.pcl
def test_cluster_scaling_agrees_with_pcl(kitti_bin, tmp_path):
    if shutil.which("pcl_cluster_extraction") is None:
        _missing("pcl-tools binary pcl_cluster_extraction not installed")
    png = tmp_path / "scaling.png"
    doc = bench.run_cluster_scaling(1, sizes=(5_000, 20_000), kitti_dir=kitti_bin[0],
                                    progress=False, plot=png)
    assert [r["points"] for r in doc["rows"]] == [5_000, 20_000]
    for r in doc["rows"]:
        assert r["clusters"] == r["pcl_clusters"] > 0
        assert r["ours_peak_mb"] > 0 and r["pcl_peak_mb"] > 0
    g = doc["memory_growth_mb"]
    assert g["ours"] == pytest.approx(doc["rows"][1]["ours_peak_mb"] - doc["rows"][0]["ours_peak_mb"],
                                      abs=0.11)
    assert set(doc["time_slope"]) == {"ours", "pcl"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and doc["plot"] == str(png)
    assert "log-log time slope" in bench.format_scaling_table(doc)


def test_cluster_scaling_bad_arguments(capsys, kitti_bin, tmp_path):
    with pytest.raises(WorkbenchError, match="increasing"):
        bench.run_cluster_scaling(1, sizes=(20_000, 5_000), kitti_dir=kitti_bin[0], progress=False)
    with pytest.raises(DataMissingError):
        bench.run_cluster_scaling(1, sizes=(1000,), kitti_dir=tmp_path, progress=False)
    assert main(["bench", "cluster-scaling", "--sizes", "10k", "--quiet"]) == 2
    assert "--sizes" in capsys.readouterr().err
