"""``workbench bench lidar``: the LiDAR stages against PCL itself (Debian's ``pcl-tools``).

What is measured, per simulated frame (a 64-beam ``hdl64`` revolution of
about 130k points and a ``mid70`` frame, seed 0, frame 0, written as binary
PCD files), with the deployed values (``launch_params.yaml``, ``loki_1``):

* ``crop``: :func:`~workbench.lidar.crop_box` on the whole frame (ours only),
* ``floor``: :func:`~workbench.lidar.remove_floor` on the whole frame (ours only),
* ``voxel``: :func:`~workbench.lidar.voxel_grid` on the whole frame, leaf
  0.025 m, averaging every field like PCL; against ``pcl_voxel_grid`` on the
  same file,
* ``cluster``: :func:`~workbench.lidar.euclidean_clusters` on *our voxelized
  frame* (the cloud the clustering gets), tolerance 0.2 m, sizes 30..5000;
  against ``pcl_cluster_extraction`` on that same cloud written as a PCD,
* ``boxes``: :func:`~workbench.lidar.fit_boxes` (OBB, step 30) on our clusters
  (ours only).

The crop is not applied before the voxel grid and the clustering here, so
that these two stages run on a full frame (the cropped frame has ~10k
points). Our time is the median over ``repeat`` runs of the stage alone
(``time.perf_counter``, no I/O); PCL's is the median of the compute time
each tool prints (``[done, X ms : ...]``) over ``repeat`` runs. The point and
cluster counts of both are reported too: they must agree.

Then, on every real KITTI frame of ``../shared/data/kitti/training/velodyne``
(:data:`KITTI_BENCH_PARAMS`: leaf 0.1 m, tolerance 0.3 m), the stages chained as
the deployed chain runs them, each ours and PCL's on the same input cloud: crop
(PCL: three ``pcl_passthrough_filter`` runs, x then y then z, times summed), floor
(``pcl_sac_segmentation_plane``, 50 iterations, 0.1 m), voxel grid, clusters,
boxes (ours only); the voxel grid of the whole frame and the clusters of that
(as on the simulated frames), statistical outlier removal of the whole frame
(``pcl_outlier_removal``); and ``chain``, the five stages in one call, against
the sum of PCL's four stage times.

With ``open3d=True`` (``workbench bench lidar --open3d``), every KITTI frame also gets an
``open3d`` part (:func:`_kitti_open3d`): each stage Open3D 0.20 also has, ours beside
Open3D's call on the same input, run alternately (:func:`~workbench.bench._timing._paired_median_ms`),
with PCL's tool on that input in the same run, the counts of all three and whether the
outputs agree (:data:`OPEN3D_SEMANTICS` names each difference of semantics).
"""
from __future__ import annotations

import os
import re
import shutil
import statistics
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..errors import WorkbenchError
from ..lidar import (
    crop_box,
    euclidean_clusters,
    fit_boxes,
    remove_floor,
    statistical_outlier_removal,
    voxel_grid,
)
from ..types import Cloud
from ._timing import _median_ms, _paired_median_ms

__all__ = [
    "BENCH_PARAMS",
    "KITTI_BENCH_PARAMS",
    "OPEN3D_PARAMS",
    "OPEN3D_SEMANTICS",
    "format_table",
    "parse_pcl_ms",
    "run_lidar_bench",
]

#: The deployed values (launch_params.yaml, loki_1) the benchmark uses.
BENCH_PARAMS = {
    "crop_min": (0.1, -10.0, -0.2),
    "crop_max": (25.0, 10.0, 2.0),
    "floor_distance": 0.1,
    "leaf": 0.025,
    "cluster_tolerance": 0.2,
    "min_cluster_size": 30,
    "max_cluster_size": 5000,
    "OBB": True,
    "step": 30,
}

_DONE = r"\[done, ([0-9.eE+-]+) ms : (\d+) {what}\]"


def parse_pcl_ms(output: str, what: str) -> tuple[float, int]:
    """Compute time and count a pcl-tools binary printed.

    Parameters
    ----------
    output : str
        The tool's stdout and stderr.
    what : {"points", "clusters", "filtered", "plane", "outliers", "normals"}
        ``points`` for ``pcl_voxel_grid`` (the line after ``Computing``),
        ``clusters`` for ``pcl_cluster_extraction``, ``filtered`` for
        ``pcl_passthrough_filter`` (its ``[done, ...]`` line of its own), ``plane`` for
        ``pcl_sac_segmentation_plane`` (``[done, X ms, plane has : N points]``: the
        count is the plane's inliers), ``outliers`` for ``pcl_outlier_removal``
        (``...[done, X ms : N points, M indices removed]``: the points kept), ``normals``
        for ``pcl_normal_estimation`` (``> Computed normals in X ms for N points.``).

    Returns
    -------
    ms : float
        The compute time the tool reports.
    count : int
        The number of output points or clusters.

    Examples
    --------
    >>> parse_pcl_ms("> Loading a.pcd [done, 3 ms : 9 points]\\n> Computing [done, 0.143 ms : 103 points]", "points")
    (0.143, 103)
    """
    if what == "points":
        m = re.search(r"Computing\s*" + _DONE.format(what="points"), output)
    elif what == "filtered":
        m = re.search(r"^" + _DONE.format(what="points"), output, re.M)
    elif what == "plane":
        m = re.search(r"\[done, ([0-9.eE+-]+) ms, plane has : (\d+) points\]", output)
    elif what == "outliers":
        m = re.search(r"\.\.\.\[done, ([0-9.eE+-]+) ms : (\d+) points, \d+ indices removed\]",
                      output)
    elif what == "normals":
        m = re.search(r"Computed normals in ([0-9.eE+-]+) ms for (\d+) points", output)
    else:
        m = re.search(_DONE.format(what="clusters"), output)
    if m is None:
        raise WorkbenchError(
            f"could not find PCL's compute time ({what}) in its output: {output[-300:]!r}"
        )
    return float(m.group(1)), int(m.group(2))

def _pcl_median(cmd: list[str], what: str, repeat: int, bar: tqdm) -> tuple[float, int]:
    times, count = [], 0
    for _ in range(repeat):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise WorkbenchError(
                f"{cmd[0]} failed ({proc.returncode}): {proc.stderr.strip()[-300:]}"
            )
        ms, count = parse_pcl_ms(proc.stdout + "\n" + proc.stderr, what)
        times.append(ms)
        bar.update(1)
    return statistics.median(times), count


def _frame(lidar: str, seed: int, workdir: Path) -> Cloud:
    from ..io.recording import Recording
    from ..sim import simulate

    rec = Recording.open(simulate(workdir / f"sim_{lidar}", 1, seed, lidar=lidar, progress=False))
    return rec.cloud(0)


def _stage(ours: float, pcl: float | None, points: int, pcl_points: int | None = None) -> dict:
    return {
        "ours_ms": round(ours, 3),
        "pcl_ms": None if pcl is None else round(pcl, 3),
        "ratio": None if pcl is None or pcl <= 0 else round(ours / pcl, 3),
        "count": int(points),
        "pcl_count": None if pcl_points is None else int(pcl_points),
    }


def run_lidar_bench(
    repeat: int = 7,
    *,
    lidars: Sequence[str] = ("hdl64", "mid70"),
    seed: int = 0,
    progress: bool = True,
    use_pcl: bool = True,
    use_kitti: bool = True,
    kitti_dir: str | os.PathLike | None = None,
    open3d: bool = False,
) -> dict:
    """Time our LiDAR stages and PCL's on simulated frames and the real KITTI frames.

    Parameters
    ----------
    repeat : int
        Runs per stage (medians are reported), >= 1.
    lidars : sequence of str
        Simulated sensors, one frame each.
    seed : int
        Simulation seed.
    progress : bool
        Show a tqdm progress bar.
    use_pcl : bool
        Run pcl-tools when installed (False: our times only).
    use_kitti : bool
        Also run the chained stages on every ``velodyne/*.bin`` of ``kitti_dir``
        (:func:`_kitti_frame`, :data:`KITTI_BENCH_PARAMS`).
    kitti_dir : path-like, optional
        A KITTI ``training`` folder; None: ``../shared/data/kitti/training``, skipped
        with a note when it is not there.
    open3d : bool
        Also time, on every KITTI frame, each stage Open3D has beside Open3D's own call
        (:func:`_kitti_open3d`); needs ``use_kitti``.

    Returns
    -------
    dict
        ``{"repeat", "pcl_available", "params", "notes", "frames": [{"lidar",
        "points", "stages": {stage: {"ours_ms", "pcl_ms", "ratio", "count",
        "pcl_count"}}}], "kitti": {"dir", "params", "frames": [{"frame", "points",
        "stages"}]} or None}``; ``count`` is points after the stage, clusters for
        ``cluster`` and boxes for ``boxes`` and ``chain``. With ``open3d``, ``kitti``
        also has ``open3d_params`` and ``open3d_semantics`` (:data:`OPEN3D_SEMANTICS`)
        and each KITTI frame an ``open3d`` part (see :func:`_kitti_open3d`).

    Raises
    ------
    DataMissingError
        When ``kitti_dir`` is given and has no ``velodyne/*.bin``.
    WorkbenchError
        When ``open3d`` is asked without ``use_kitti``, or Open3D is not installed.
    """
    from ..io.pcd import write_pcd

    repeat = int(repeat)
    if repeat < 1:
        raise WorkbenchError(f"bench: --repeat must be >= 1, got {repeat}")
    if open3d and not use_kitti:
        raise WorkbenchError("bench lidar: --open3d times the KITTI frames; drop --no-kitti")
    if open3d:
        try:
            import open3d as _o3d  # noqa: F401  (heavy: only when asked)
        except ImportError as exc:
            raise WorkbenchError(f"bench lidar --open3d: Open3D is not importable ({exc})") from None
    tools = {name: shutil.which(name) for name in _PCL_TOOLS}
    have_pcl = use_pcl and all(tools.values())
    notes = []
    if use_pcl and not have_pcl:
        missing = ", ".join(k for k, v in tools.items() if v is None)
        notes.append(f"pcl-tools not installed ({missing} missing): our times only")
    kitti_files: list[Path] = []
    if use_kitti:
        kitti_root, kitti_files = _kitti_velodyne_files(kitti_dir)
        if not kitti_files:
            notes.append(f"KITTI frames not found ({kitti_root}): simulated frames only"
                         + (", no Open3D part" if open3d else ""))
    P = BENCH_PARAMS
    per_frame = repeat * (5 + (2 if have_pcl else 0))
    per_kitti = repeat * (_KITTI_OURS_RUNS + (_KITTI_PCL_RUNS if have_pcl else 0))
    if open3d:
        normal_tool = shutil.which("pcl_normal_estimation") if have_pcl else None
        tools = dict(tools, pcl_normal_estimation=normal_tool)
        if have_pcl and normal_tool is None:
            notes.append("pcl_normal_estimation not installed: no PCL time for normals")
        per_kitti += repeat * (_OPEN3D_RUNS + (2 + (normal_tool is not None) if have_pcl else 0))
    frames = []
    kitti_frames = []
    with (
        tempfile.TemporaryDirectory(prefix="workbench-bench-") as tmp,
        tqdm(
            total=per_frame * len(lidars) + per_kitti * len(kitti_files), desc="bench lidar",
            unit="run", disable=not progress,
        ) as bar,
    ):
        work = Path(tmp)
        for lidar in lidars:
            bar.set_postfix_str(lidar)
            cloud = _frame(lidar, seed, work)
            pts = cloud.points
            raw = work / f"{lidar}.pcd"
            write_pcd(raw, cloud, encoding="binary")
            stages = {}
            ms, mask = _median_ms(
                lambda p=pts: crop_box(p, P["crop_min"], P["crop_max"]), repeat, bar
            )
            stages["crop"] = _stage(ms, None, int(mask.sum()))
            ms, (keep, _) = _median_ms(
                lambda p=pts: remove_floor(p, P["floor_distance"], seed=0), repeat, bar
            )
            stages["floor"] = _stage(ms, None, int(keep.sum()))
            ms, (centroids, extra) = _median_ms(
                lambda c=cloud: voxel_grid(c.points, P["leaf"], c.fields), repeat, bar
            )
            pcl_ms = pcl_n = None
            if have_pcl:
                cmd = [tools["pcl_voxel_grid"], str(raw), str(work / f"{lidar}_voxel.pcd"),
                       "-leaf", f"{P['leaf']},{P['leaf']},{P['leaf']}"]  # fmt: skip
                pcl_ms, pcl_n = _pcl_median(cmd, "points", repeat, bar)
            stages["voxel"] = _stage(ms, pcl_ms, len(centroids), pcl_n)
            voxelized = Cloud(centroids, extra, frame=cloud.frame)
            vox_file = work / f"{lidar}_voxelized.pcd"
            write_pcd(vox_file, Cloud(centroids), encoding="binary")
            tol, lo, hi = P["cluster_tolerance"], P["min_cluster_size"], P["max_cluster_size"]
            ms, clusters = _median_ms(
                lambda c=voxelized, t=tol, a=lo, b=hi: euclidean_clusters(c.points, t, a, b),
                repeat,
                bar,
            )
            pcl_ms = pcl_n = None
            if have_pcl:
                out_dir = work / f"{lidar}_clusters"
                out_dir.mkdir()
                cmd = [tools["pcl_cluster_extraction"], str(vox_file), str(out_dir / "c.pcd"),
                       "-tolerance", repr(tol), "-min", str(lo), "-max", str(hi)]  # fmt: skip
                pcl_ms, pcl_n = _pcl_median(cmd, "clusters", repeat, bar)
            stages["cluster"] = _stage(ms, pcl_ms, len(clusters), pcl_n)
            ms, boxes = _median_ms(
                lambda c=voxelized, cl=clusters: fit_boxes(c.points, cl, P["OBB"], P["step"]),
                repeat,
                bar,
            )
            stages["boxes"] = _stage(ms, None, len(boxes))
            frames.append({"lidar": lidar, "points": len(cloud), "stages": stages})
        for path in kitti_files:
            bar.set_postfix_str(f"kitti {path.stem}")
            kitti_frames.append(
                _kitti_frame(path, work, tools if have_pcl else None, repeat, bar, open3d=open3d)
            )
    return {
        "repeat": repeat,
        "pcl_available": have_pcl,
        "params": _params_json(P),
        "notes": notes,
        "frames": frames,
        "kitti": None if not kitti_files else {
            "dir": str(kitti_files[0].parent.parent),
            "params": _params_json(KITTI_BENCH_PARAMS),
            "frames": kitti_frames,
            **({"open3d_params": dict(OPEN3D_PARAMS),
                "open3d_semantics": dict(OPEN3D_SEMANTICS)} if open3d else {}),
        },
    }


def _params_json(params: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}


# ---------------------------------------------------------------------------- lidar: KITTI

#: The values of the KITTI frames (Velodyne HDL-64E, about 120k points): leaf 0.1 m and
#: tolerance 0.3 m; the deployed crop's x and y extents, z from 2.0 m below to 1.0 m above
#: the sensor (mounted 1.73 m above the road, so the road stays in the cropped cloud and
#: the floor stage removes it), the deployed floor distance, sizes and OBB step.
KITTI_BENCH_PARAMS = {
    "crop_min": (0.1, -10.0, -2.0),
    "crop_max": (25.0, 10.0, 1.0),
    "floor_distance": 0.1,
    "floor_iterations": 50,
    "leaf": 0.1,
    "cluster_tolerance": 0.3,
    "min_cluster_size": 30,
    "max_cluster_size": 5000,
    "OBB": True,
    "step": 30,
    "sor_mean_k": 50,
    "sor_std_mul": 1.0,
}

_PCL_TOOLS = ("pcl_voxel_grid", "pcl_cluster_extraction", "pcl_passthrough_filter",
              "pcl_sac_segmentation_plane", "pcl_outlier_removal")
# crop, floor, voxel, cluster, boxes, voxel_frame, cluster_frame, sor_frame, chain
_KITTI_OURS_RUNS = 9
# three passthrough runs, plane, voxel, cluster, voxel_frame, cluster_frame, sor_frame
_KITTI_PCL_RUNS = 9


def _kitti_velodyne_files(kitti_dir: str | os.PathLike | None) -> tuple[Path, list[Path]]:
    """The KITTI training folder and its ``velodyne/*.bin`` files, sorted."""
    from ..errors import DataMissingError
    from ..io.shared import shared_data_dir

    if kitti_dir is None:
        root = shared_data_dir() / "kitti" / "training"
        return root, sorted((root / "velodyne").glob("*.bin"))
    root = Path(kitti_dir)
    files = sorted((root / "velodyne").glob("*.bin"))
    if not files:
        raise DataMissingError(f"{root}: no velodyne/*.bin (expected a KITTI training folder)")
    return root, files


def _pcl_crop_median(tool: str, src: Path, work: Path, lo, hi, repeat: int,
                     bar: tqdm) -> tuple[float, int]:
    """PCL's crop box as three ``pcl_passthrough_filter`` runs (x, then y, then z).

    Each run filters the previous run's output; the time is the sum of the three
    compute times the tool reports, the count the points after the third.
    """
    sums, count = [], 0
    for _ in range(repeat):
        total, current = 0.0, src
        for axis, (a, b) in zip("xyz", zip(lo, hi, strict=True), strict=True):
            out = work / f"{src.stem}_pass_{axis}.pcd"
            ms, count = _pcl_median(
                [tool, str(current), str(out), "-field", axis, "-min", repr(float(a)),
                 "-max", repr(float(b)), "-inside", "1", "-keep", "0"],
                "filtered", 1, bar,
            )  # fmt: skip
            total += ms
            current = out
        sums.append(total)
    return statistics.median(sums), count


def _kitti_frame(path: Path, work: Path, tools: dict | None, repeat: int, bar: tqdm,
                 *, open3d: bool = False) -> dict:
    """The chained stages on one KITTI frame, ours and PCL's on the same input clouds.

    ``crop`` (ours: :func:`~workbench.lidar.crop_box`; PCL: three
    ``pcl_passthrough_filter`` runs) on the raw frame; ``floor``
    (:func:`~workbench.lidar.remove_floor`, 50 iterations; PCL:
    ``pcl_sac_segmentation_plane -max_it 50``, whose RANSAC draws other samples, so
    its count differs a little) on our cropped cloud; ``voxel`` (``pcl_voxel_grid``) on
    our floor-free cloud; ``cluster`` (``pcl_cluster_extraction``) on our voxelized
    cloud; ``boxes`` (OBB step search, ours only); as on the simulated frames,
    ``voxel_frame`` on the whole raw frame and ``cluster_frame`` on its voxelized cloud;
    ``sor_frame``: :func:`~workbench.lidar.statistical_outlier_removal` (mean_k 50,
    std_mul 1.0) on the whole raw frame against ``pcl_outlier_removal -method statistical``;
    ``chain``: crop, floor, voxel, cluster and boxes in one call, against the sum of PCL's
    crop, floor, voxel and cluster times (PCL has no box tool).

    With ``open3d``, ``voxel_frame`` and ``sor_frame`` are timed alternately with Open3D's
    ``voxel_down_sample`` and ``remove_statistical_outlier`` (their ours figure is the one
    of the ``open3d`` part too) and the frame gets an ``open3d`` part (:func:`_kitti_open3d`).
    """
    from ..io.kitti import read_kitti_velodyne
    from ..io.pcd import write_pcd

    P = KITTI_BENCH_PARAMS
    name = path.stem
    cloud = read_kitti_velodyne(path)
    pts = cloud.points
    raw = work / f"kitti_{name}.pcd"
    write_pcd(raw, cloud, encoding="binary")
    lo, hi = P["crop_min"], P["crop_max"]
    fd, its, leaf = P["floor_distance"], P["floor_iterations"], P["leaf"]
    tol, a, b = P["cluster_tolerance"], P["min_cluster_size"], P["max_cluster_size"]
    stages: dict[str, dict] = {}
    pcl: dict[str, float | None] = {}

    ms, mask = _median_ms(lambda: crop_box(pts, lo, hi), repeat, bar)
    cropped = cloud.select(mask)
    pcl_ms = pcl_n = None
    if tools:
        pcl_ms, pcl_n = _pcl_crop_median(tools["pcl_passthrough_filter"], raw, work, lo, hi,
                                         repeat, bar)
    stages["crop"] = _stage(ms, pcl_ms, len(cropped), pcl_n)
    pcl["crop"] = pcl_ms

    ms, (keep, _) = _median_ms(lambda: remove_floor(cropped.points, fd, its, seed=0), repeat, bar)
    floor_free = cropped.select(keep)
    crop_file = work / f"kitti_{name}_crop.pcd"
    write_pcd(crop_file, cropped, encoding="binary")
    pcl_ms = pcl_n = None
    if tools:
        cmd = [tools["pcl_sac_segmentation_plane"], str(crop_file),
               str(work / f"kitti_{name}_plane.pcd"), "-thresh", repr(fd), "-max_it", str(its)]
        pcl_ms, n_plane = _pcl_median(cmd, "plane", repeat, bar)
        pcl_n = len(cropped) - n_plane
    stages["floor"] = _stage(ms, pcl_ms, len(floor_free), pcl_n)
    pcl["floor"] = pcl_ms

    ms, (centroids, extra) = _median_ms(
        lambda: voxel_grid(floor_free.points, leaf, floor_free.fields), repeat, bar
    )
    floor_file = work / f"kitti_{name}_floor.pcd"
    write_pcd(floor_file, floor_free, encoding="binary")

    def pcl_voxel(src: Path, tag: str) -> tuple:
        """``pcl_voxel_grid`` on ``src``: (median ms, points), or (None, None) without PCL."""
        if not tools:
            return None, None
        cmd = [tools["pcl_voxel_grid"], str(src), str(work / f"kitti_{name}{tag}_voxel.pcd"),
               "-leaf", f"{leaf},{leaf},{leaf}"]
        return _pcl_median(cmd, "points", repeat, bar)

    def pcl_clusters(centres: np.ndarray, tag: str) -> tuple:
        """``pcl_cluster_extraction`` on ``centres``: (median ms, clusters), or (None, None)."""
        if not tools:
            return None, None
        src = work / f"kitti_{name}{tag}_voxelized.pcd"
        write_pcd(src, Cloud(centres), encoding="binary")
        out_dir = work / f"kitti_{name}{tag}_clusters"
        out_dir.mkdir()
        cmd = [tools["pcl_cluster_extraction"], str(src), str(out_dir / "c.pcd"),
               "-tolerance", repr(tol), "-min", str(a), "-max", str(b)]
        return _pcl_median(cmd, "clusters", repeat, bar)

    pcl_ms, pcl_n = pcl_voxel(floor_file, "")
    stages["voxel"] = _stage(ms, pcl_ms, len(centroids), pcl_n)
    pcl["voxel"] = pcl_ms

    ms, clusters = _median_ms(lambda: euclidean_clusters(centroids, tol, a, b), repeat, bar)
    pcl_ms, pcl_n = pcl_clusters(centroids, "")
    stages["cluster"] = _stage(ms, pcl_ms, len(clusters), pcl_n)
    pcl["cluster"] = pcl_ms

    ms, boxes = _median_ms(lambda: fit_boxes(centroids, clusters, P["OBB"], P["step"]),
                           repeat, bar)
    stages["boxes"] = _stage(ms, None, len(boxes))

    # the whole frame, as on the simulated frames: voxel grid of the raw frame, clusters of it
    paired: dict[str, tuple] = {}  # stage: (ours ms, Open3D ms, Open3D output), with open3d
    if open3d:
        pc_raw = _o3d_cloud(pts)
        (ms, (whole, _)), (o3d_ms, o3d_vox) = _paired_median_ms(
            lambda: voxel_grid(pts, leaf, cloud.fields), lambda: pc_raw.voxel_down_sample(leaf),
            repeat, bar)
        paired["voxel"] = (ms, o3d_ms, len(o3d_vox.points))
    else:
        ms, (whole, _) = _median_ms(lambda: voxel_grid(pts, leaf, cloud.fields), repeat, bar)
    pcl_ms, pcl_n = pcl_voxel(raw, "_frame")
    stages["voxel_frame"] = _stage(ms, pcl_ms, len(whole), pcl_n)
    ms, whole_clusters = _median_ms(lambda: euclidean_clusters(whole, tol, a, b), repeat, bar)
    pcl_ms, pcl_n = pcl_clusters(whole, "_frame")
    stages["cluster_frame"] = _stage(ms, pcl_ms, len(whole_clusters), pcl_n)
    k, mul = P["sor_mean_k"], P["sor_std_mul"]
    if open3d:
        (ms, kept), (o3d_ms, o3d_kept) = _paired_median_ms(
            lambda: statistical_outlier_removal(pts, k, mul),
            lambda: pc_raw.remove_statistical_outlier(k, mul)[1], repeat, bar)
        paired["sor"] = (ms, o3d_ms, np.asarray(o3d_kept, dtype=np.int64))
    else:
        ms, kept = _median_ms(lambda: statistical_outlier_removal(pts, k, mul), repeat, bar)
    pcl_ms = pcl_n = None
    if tools:
        cmd = [tools["pcl_outlier_removal"], str(raw), str(work / f"kitti_{name}_sor.pcd"),
               "-method", "statistical", "-mean_k", str(k), "-std_dev_mul", repr(mul)]
        pcl_ms, pcl_n = _pcl_median(cmd, "outliers", repeat, bar)
    stages["sor_frame"] = _stage(ms, pcl_ms, int(kept.sum()), pcl_n)

    def chain() -> list:
        c = cloud.select(crop_box(cloud.points, lo, hi))
        c = c.select(remove_floor(c.points, fd, its, seed=0)[0])
        v, _ = voxel_grid(c.points, leaf, c.fields)
        return fit_boxes(v, euclidean_clusters(v, tol, a, b), P["OBB"], P["step"])

    ms, chain_boxes = _median_ms(chain, repeat, bar)
    pcl_sum = None if any(v is None for v in pcl.values()) else sum(pcl.values())
    stages["chain"] = _stage(ms, pcl_sum, len(chain_boxes))
    out = {"frame": name, "points": len(cloud), "stages": stages}
    if open3d:
        out["open3d"] = _kitti_open3d(
            name=name, pts=pts, pc_raw=pc_raw, raw=raw, cropped=cropped.points, whole=whole,
            whole_clusters=whole_clusters, kept=kept, stages=stages, paired=paired,
            tools=tools, work=work, repeat=repeat, bar=bar,
        )
    return out


# ---------------------------------------------------------------------------- lidar: Open3D

#: The values of the ``open3d`` part besides :data:`KITTI_BENCH_PARAMS` (leaf, SOR, floor
#: distance and iterations, cluster tolerance and box step as there): radius outlier
#: removal 0.5 m with 5 neighbours, normals from the at most 30 nearest within 0.5 m (ours:
#: ``workbench.recognize.estimate_normals``; Open3D's hybrid search), RANSAC seed 0 (both).
OPEN3D_PARAMS = {
    "radius": 0.5,
    "min_neighbors": 5,
    "normal_k": 30,
    "normal_radius": 0.5,
    "plane_seed": 0,
}

#: The stages of the ``open3d`` part, in order.
OPEN3D_STAGES = ("voxel", "sor", "radius", "plane", "cluster", "normals", "pca_box", "min_obb")

#: What each Open3D 0.20 call does otherwise than ours (and PCL's), one sentence per stage;
#: checked against Open3D's source (``PointCloud.cpp``, ``PointCloudSegmentation.cpp``,
#: ``PointCloudCluster.cpp``, ``KDTreeFlann``) and, where the outputs can agree, by the
#: ``agree`` check of every run.
OPEN3D_SEMANTICS = {
    "voxel": "voxel_down_sample anchors its grid at the cloud's minimum less half a leaf "
             "(float64), PCL and ours at the origin (float32), so the voxels are others and "
             "the counts differ slightly (agree: Open3D's count equals its own grid rule "
             "recomputed with numpy); it averages xyz only here, ours every field.",
    "sor": "remove_statistical_outlier's k neighbours include the point itself (distance 0), "
           "so Open3D's k 50 keeps exactly the points of PCL's (our) mean_k 49 (agree), its "
           "mean distances being 49/50 of those; both take the sample standard deviation "
           "(n - 1), Open3D keeps strictly below the threshold and drops a point whose mean "
           "is 0, PCL keeps up to the threshold.",
    "radius": "remove_radius_outlier counts the point itself and keeps a point whose search "
              "finds more than nb_points, so nb_points 5 keeps exactly PCL's (our) "
              "min_neighbors 5, i.e. at least 5 others (agree; nb_points 6 asks for 6 "
              "others); its search is strict (< r, float64), PCL's and ours <= r in float32.",
    "plane": "segment_plane draws its own samples (Open3D's generator, seeded 0), stops at "
             "probability 0.99999999 (PCL 0.99) and returns the inliers of the best sampled "
             "plane with a least-squares refit of the plane, where PCL (ours) refits and "
             "selects the inliers again: the inlier counts are random and differ.",
    "cluster": "cluster_dbscan with min_points 1 makes every point a core point, so its "
               "clusters are the connected components of the eps-neighbour graph, as "
               "Euclidean clustering's: both link points strictly closer than 0.3 m (Open3D "
               "in float64, PCL and ours in float32), all sizes kept (agree: the same cluster "
               "sizes).",
    "normals": "estimate_normals with a hybrid search (0.5 m, at most 30 neighbours) takes "
               "the at most 30 nearest strictly within 0.5 m (in float64; ours in float32) "
               "and the smallest eigenvector of their covariance (Open3D's FastEigen3x3; ours "
               "the trigonometric eigenvalues and a cross product of A - lambda I), unoriented "
               "(agree: at least 99.9 % within 1 deg, up to sign); PCL's -k 30 takes the 30 "
               "nearest at any distance, so its time is for other neighbourhoods.",
    "pca_box": "get_oriented_bounding_box is a 3D box along the principal axes of the "
               "cluster's convex hull vertices, free to tilt; ours (fit='pca') turns about z "
               "only, along the principal axis of the xy covariance of all points, height = "
               "the z extent.",
    "min_obb": "get_minimal_oriented_bounding_box is an approximate minimum-volume 3D box (the "
               "best box aligned with a hull triangle), free to tilt; ours (fit='min_area') is "
               "the exact minimum-area footprint (rotating calipers on the xy hull) turned "
               "about z only, height = the z extent, so Open3D's volumes are smaller.",
}

# Open3D's side of voxel_frame and sor_frame, both sides of the six other stages
_OPEN3D_RUNS = 14


def _o3d_cloud(points: np.ndarray):
    """An Open3D ``PointCloud`` of the (N, 3) points (float64, Open3D's own type)."""
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))


def _o3d_stage(ours: float, ref: float, pcl: float | None, count: int, ref_count: int,
               pcl_count: int | None, *, src: str, src_points: int, agree: bool | None,
               agreement: str, **extra) -> dict:
    return {
        "input": src,
        "input_points": int(src_points),
        "ours_ms": round(ours, 3),
        "open3d_ms": round(ref, 3),
        "pcl_ms": None if pcl is None else round(pcl, 3),
        "open3d_ratio": round(ours / ref, 3) if ref > 0 else None,
        "pcl_ratio": None if pcl is None or pcl <= 0 else round(ours / pcl, 3),
        "count": int(count),
        "open3d_count": int(ref_count),
        "pcl_count": None if pcl_count is None else int(pcl_count),
        "agree": agree,
        "agreement": agreement,
        **extra,
    }


def _dash(value) -> str:
    return "-" if value is None else str(value)


def _box_comparison(ours: list, theirs: list) -> dict:
    """Median Open3D volume / ours, the share of Open3D's boxes tilted off z by > 1 degree."""
    if not ours:
        return {"volume_ratio_median": None, "open3d_tilted": None}
    v_ours = np.array([float(np.prod(b.size)) for b in ours])
    v_ref = np.array([float(b.volume()) for b in theirs])
    ok = v_ours > 0
    # the angle between z and the box axis nearest to it
    tilt = np.degrees(np.arccos(np.clip([np.abs(np.asarray(b.R)[2]).max() for b in theirs],
                                        -1.0, 1.0)))
    return {
        "volume_ratio_median": round(float(np.median(v_ref[ok] / v_ours[ok])), 3)
        if ok.any() else None,
        "open3d_tilted": round(float(np.mean(tilt > 1.0)), 3),
    }


def _kitti_open3d(*, name: str, pts: np.ndarray, pc_raw, raw: Path, cropped: np.ndarray,
                  whole: np.ndarray, whole_clusters: list, kept: np.ndarray, stages: dict,
                  paired: dict, tools: dict | None, work: Path, repeat: int,
                  bar: tqdm) -> dict:
    """Each stage Open3D 0.20 also has, ours beside Open3D's call on one KITTI frame.

    Ours and Open3D's call run alternately on the same input (Open3D's ``PointCloud`` of it
    built once, untimed, except for the normals, where both build it), after one untimed
    run each; PCL's tool on the same cloud in the same run (the ``voxel_frame``,
    ``sor_frame`` and ``floor`` figures of :func:`_kitti_frame`, and three runs of its own:
    ``pcl_outlier_removal -method radius``, ``pcl_cluster_extraction -min 1`` and
    ``pcl_normal_estimation -k 30`` when installed).

    ==========  ======================  ==============================  =========================
    stage       input                   ours                            Open3D
    ==========  ======================  ==============================  =========================
    voxel       raw frame               ``voxel_grid`` 0.1 (every       ``voxel_down_sample(0.1)``
                                        field)
    sor         raw frame               ``statistical_outlier_removal`` ``remove_statistical_``
                                        50, 1.0                         ``outlier(50, 1.0)``
    radius      raw frame               ``radius_outlier_removal``      ``remove_radius_outlier``
                                        0.5, 5                          ``(5, 0.5)``
    plane       cropped frame (the      ``segment_plane`` 0.1, 50       ``segment_plane(0.1, 3,``
                floor stage's input)    iterations, seed 0              ``50)``, seed 0
    cluster     whole-frame voxels      ``euclidean_clusters`` 0.3,     ``cluster_dbscan(0.3, 1)``
                                        every size
    normals     raw frame               ``recognize.estimate_normals``  ``estimate_normals(KDTree``
                                        0.5 m, 30                       ``SearchParamHybrid(0.5,``
                                                                        ``30))``
    pca_box     the 30..5000 clusters   ``fit_boxes(fit="pca")``        ``get_oriented_bounding_``
                of the whole-frame                                      ``box()`` per cluster
                voxels
    min_obb     the same                ``fit_boxes(fit="min_area")``   ``get_minimal_oriented_``
                                                                        ``bounding_box()``
    ==========  ======================  ==============================  =========================

    Returns
    -------
    dict
        ``{stage: {"input", "input_points", "ours_ms", "open3d_ms", "pcl_ms",
        "open3d_ratio", "pcl_ratio", "count", "open3d_count", "pcl_count", "agree",
        "agreement", ...}}``; ``count`` is voxels, points kept, plane inliers, clusters,
        normals or boxes; ``agree`` is True / False where the outputs can be compared
        exactly (:data:`OPEN3D_SEMANTICS`), None where they cannot (random samples, other
        neighbourhoods, 3D against upright boxes); ``agreement`` says what was compared.
    """
    import open3d as o3d

    from ..lidar import radius_outlier_removal, segment_plane
    from ..recognize import estimate_normals

    P, Q = KITTI_BENCH_PARAMS, OPEN3D_PARAMS
    leaf, tol, step = P["leaf"], P["cluster_tolerance"], P["step"]
    n = len(pts)
    out: dict[str, dict] = {}

    def mask_of(indices) -> np.ndarray:
        m = np.zeros(n, dtype=bool)
        m[np.asarray(indices, dtype=np.int64)] = True
        return m

    # voxel grid: Open3D's count against its own grid rule, recomputed
    ms, ref_ms, ref_n = paired["voxel"]
    st = stages["voxel_frame"]
    p64 = pts.astype(np.float64)
    corner = p64.min(axis=0) - leaf * 0.5  # Open3D: voxel_min_bound = min_bound - leaf / 2
    rule_n = len(np.unique(np.floor((p64 - corner) / leaf).astype(np.int64), axis=0))
    out["voxel"] = _o3d_stage(
        ms, ref_ms, st["pcl_ms"], st["count"], ref_n, st["pcl_count"], src="raw frame",
        src_points=n, agree=rule_n == ref_n, open3d_rule_count=rule_n,
        agreement=f"voxels: ours {st['count']}, PCL {_dash(st['pcl_count'])} (grid at the "
        f"origin), Open3D {ref_n} (grid at min - leaf/2); that rule recomputed: {rule_n}",
    )

    # statistical outliers: Open3D's k counts the point itself, so it is our mean_k - 1
    k, mul = P["sor_mean_k"], P["sor_std_mul"]
    ms, ref_ms, ref_idx = paired["sor"]
    st = stages["sor_frame"]
    ref_mask = mask_of(ref_idx)
    km1 = statistical_outlier_removal(pts, k - 1, mul)  # untimed: the check of the semantics
    same = bool(np.array_equal(km1, ref_mask))
    out["sor"] = _o3d_stage(
        ms, ref_ms, st["pcl_ms"], int(kept.sum()), len(ref_idx), st["pcl_count"],
        src="raw frame", src_points=n, agree=same, ours_k_minus_1_count=int(km1.sum()),
        agreement=f"kept: ours {int(kept.sum())}, PCL {_dash(st['pcl_count'])} (mean_k {k}), "
        f"Open3D {len(ref_idx)} (k {k}); ours with mean_k {k - 1}: {int(km1.sum())}, "
        + ("the same points as Open3D's" if same
           else f"{int((km1 != ref_mask).sum())} points other than Open3D's"),
    )

    # radius outliers: Open3D keeps more than nb_points found, itself included
    r, m = Q["radius"], Q["min_neighbors"]
    (ms, rmask), (ref_ms, ref_idx) = _paired_median_ms(
        lambda: radius_outlier_removal(pts, r, m),
        lambda: pc_raw.remove_radius_outlier(nb_points=m, radius=r)[1], repeat, bar)
    ref_mask = mask_of(ref_idx)
    pcl_ms = pcl_n = None
    if tools:
        cmd = [tools["pcl_outlier_removal"], str(raw), str(work / f"kitti_{name}_ror.pcd"),
               "-method", "radius", "-radius", repr(r), "-min_pts", str(m)]
        pcl_ms, pcl_n = _pcl_median(cmd, "outliers", repeat, bar)
    same = bool(np.array_equal(rmask, ref_mask))
    out["radius"] = _o3d_stage(
        ms, ref_ms, pcl_ms, int(rmask.sum()), len(ref_idx), pcl_n, src="raw frame",
        src_points=n, agree=same,
        agreement=f"kept: ours {int(rmask.sum())}, PCL {_dash(pcl_n)} (min_neighbors {m}), "
        f"Open3D {len(ref_idx)} (nb_points {m}), "
        + ("the same points" if same else f"{int((rmask != ref_mask).sum())} points differ"),
    )

    # RANSAC plane on the floor stage's input
    fd, its, seed = P["floor_distance"], P["floor_iterations"], Q["plane_seed"]
    pc_crop = _o3d_cloud(cropped)

    def o3d_plane():
        o3d.utility.random.seed(seed)
        return pc_crop.segment_plane(fd, 3, its)

    (ms, (plane, inliers)), (ref_ms, (ref_plane, ref_inliers)) = _paired_median_ms(
        lambda: segment_plane(cropped, fd, its, seed=seed), o3d_plane, repeat, bar)
    st = stages["floor"]
    pcl_inliers = None if st["pcl_count"] is None else len(cropped) - st["pcl_count"]
    a, b = np.asarray(plane[:3], np.float64), np.asarray(ref_plane[:3], np.float64)
    cos = abs(float(a @ b)) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-300)
    angle = float(np.degrees(np.arccos(min(cos, 1.0))))
    out["plane"] = _o3d_stage(
        ms, ref_ms, st["pcl_ms"], int(np.count_nonzero(inliers)), len(ref_inliers), pcl_inliers,
        src="cropped frame", src_points=len(cropped), agree=None,
        plane_angle_deg=round(angle, 3),
        agreement=f"inliers: ours {int(np.count_nonzero(inliers))}, PCL {_dash(pcl_inliers)}, "
        f"Open3D {len(ref_inliers)} (random samples); planes {angle:.2f} deg apart",
    )

    # Euclidean clusters against DBSCAN with min_points 1, every size
    pc_whole = _o3d_cloud(whole)
    (ms, clusters), (ref_ms, labels) = _paired_median_ms(
        lambda: euclidean_clusters(whole, tol), lambda: pc_whole.cluster_dbscan(tol, 1),
        repeat, bar)
    labels = np.asarray(labels)
    ref_sizes = np.sort(np.bincount(labels[labels >= 0]))[::-1] if len(labels) else []
    sizes = np.sort([len(c) for c in clusters])[::-1]
    pcl_ms = pcl_n = None
    if tools:
        src = work / f"kitti_{name}_all_voxelized.pcd"
        _write_xyz_pcd(src, whole)
        out_dir = work / f"kitti_{name}_all_clusters"
        out_dir.mkdir(exist_ok=True)
        cmd = [tools["pcl_cluster_extraction"], str(src), str(out_dir / "c.pcd"),
               "-tolerance", repr(tol), "-min", "1", "-max", str(max(len(whole), 1))]
        pcl_ms, pcl_n = _pcl_median(cmd, "clusters", repeat, bar)
    same = len(sizes) == len(ref_sizes) and bool(np.array_equal(sizes, ref_sizes))
    out["cluster"] = _o3d_stage(
        ms, ref_ms, pcl_ms, len(clusters), len(ref_sizes), pcl_n,
        src="whole-frame voxels", src_points=len(whole), agree=same,
        agreement=f"clusters (every size): ours {len(clusters)}, PCL {_dash(pcl_n)}, Open3D "
        f"{len(ref_sizes)} ({int((labels < 0).sum())} noise), "
        + ("the same sizes" if same else "other sizes"),
    )

    # normals: the same hybrid search (radius, at most k); ours turned to the sensor
    nk, nr = Q["normal_k"], Q["normal_radius"]

    def o3d_normals():
        pc = _o3d_cloud(pts)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(nr, nk))
        return np.asarray(pc.normals)

    (ms, normals), (ref_ms, ref_normals) = _paired_median_ms(
        lambda: estimate_normals(pts, nr, max_nn=nk), o3d_normals, repeat, bar)
    pcl_ms = pcl_n = None
    if tools and tools.get("pcl_normal_estimation"):
        cmd = [tools["pcl_normal_estimation"], str(raw), str(work / f"kitti_{name}_normals.pcd"),
               "-k", str(nk)]
        pcl_ms, pcl_n = _pcl_median(cmd, "normals", repeat, bar)
    cos = np.abs(np.einsum("ij,ij->i", normals, ref_normals))
    parallel = float(np.mean(cos > np.cos(np.radians(1.0))))
    out["normals"] = _o3d_stage(
        ms, ref_ms, pcl_ms, len(normals), len(ref_normals), pcl_n, src="raw frame",
        src_points=n, agree=parallel >= 0.999, parallel_share=round(parallel, 5),
        agreement=f"{100 * parallel:.2f} % of ours within 1 deg of Open3D's (both: radius "
        f"{nr} m, at most {nk}), up to sign; worst "
        f"{np.degrees(np.arccos(min(1.0, float(cos.min())))) if len(cos) else 0:.1f} deg",
    )

    # boxes of the 30..5000 clusters of the whole-frame voxels, one Open3D cloud each
    clouds = [_o3d_cloud(whole[c]) for c in whole_clusters]

    def o3d_boxes(method: str) -> list:
        boxes = []
        for c in clouds:
            try:
                boxes.append(getattr(c, method)())
            except RuntimeError:  # a flat cluster: Qhull needs a 3D hull; joggle it
                boxes.append(getattr(c, method)(robust=True))
        return boxes

    for stage, fit, method in (("pca_box", "pca", "get_oriented_bounding_box"),
                               ("min_obb", "min_area", "get_minimal_oriented_bounding_box")):
        (ms, boxes), (ref_ms, ref_boxes) = _paired_median_ms(
            lambda f=fit: fit_boxes(whole, whole_clusters, True, step, fit=f),
            lambda mt=method: o3d_boxes(mt), repeat, bar)
        cmp = _box_comparison(boxes, ref_boxes)
        vr, tilted = cmp["volume_ratio_median"], cmp["open3d_tilted"]
        out[stage] = _o3d_stage(
            ms, ref_ms, None, len(boxes), len(ref_boxes), None,
            src="clusters 30..5000 of the whole-frame voxels", src_points=len(whole),
            agree=None, **cmp,
            agreement=f"boxes: ours {len(boxes)} (upright), Open3D {len(ref_boxes)} (3D); "
            f"Open3D volume / ours: median {_dash(vr)}; "
            f"{'-' if tilted is None else f'{100 * tilted:.0f} %'} of Open3D's tilted > 1 deg",
        )
    return out


def _write_xyz_pcd(path: Path, points: np.ndarray) -> None:
    """The (N, 3) points as a binary PCD file (for PCL's tools)."""
    from ..io.pcd import write_pcd

    write_pcd(path, Cloud(points), encoding="binary")


def format_table(result: dict) -> str:
    """A text table of :func:`run_lidar_bench`'s result.

    Parameters
    ----------
    result : dict
        As returned by :func:`run_lidar_bench`.

    Returns
    -------
    str
        One row per frame and stage: our median ms, PCL's, the ratio and the
        counts (points; clusters for ``cluster``).
    """
    head = f"{'frame':<12} {'stage':<13} {'ours ms':>9} {'PCL ms':>9} {'ratio':>6} {'count':>8} {'PCL count':>10}"
    lines = [head, "-" * len(head)]

    def rows(label: str, stages: dict) -> None:
        for stage, s in stages.items():
            pcl = "" if s["pcl_ms"] is None else f"{s['pcl_ms']:9.2f}"
            ratio = "" if s["ratio"] is None else f"{s['ratio']:6.2f}"
            pc = "" if s["pcl_count"] is None else str(s["pcl_count"])
            lines.append(
                f"{label:<12} {stage:<13} {s['ours_ms']:9.2f} {pcl:>9} {ratio:>6} {s['count']:>8} {pc:>10}"
            )

    for fr in result["frames"]:
        rows(fr["lidar"], fr["stages"])
    lines.append(
        f"medians of {result['repeat']} runs; input points: "
        + ", ".join(f"{fr['lidar']} {fr['points']}" for fr in result["frames"])
        + "; cluster = clusters on our voxelized frame (PCL on the same cloud)"
    )
    kitti = result.get("kitti")
    if kitti:
        lines.append("")
        for fr in kitti["frames"]:
            rows(f"kitti {fr['frame']}", fr["stages"])
        p = kitti["params"]
        lines.append(
            f"KITTI ({kitti['dir']}), input points: "
            + ", ".join(f"{fr['frame']} {fr['points']}" for fr in kitti["frames"])
            + f"; stages chained (each on the previous stage's output, PCL on the same cloud): "
            f"crop {p['crop_min']}..{p['crop_max']} (PCL: 3 pcl_passthrough_filter runs), "
            f"floor {p['floor_distance']} m / {p['floor_iterations']} iterations "
            f"(pcl_sac_segmentation_plane), voxel {p['leaf']} m, cluster {p['cluster_tolerance']} m "
            f"{p['min_cluster_size']}..{p['max_cluster_size']}, OBB step {p['step']}; "
            "voxel_frame / cluster_frame = the whole raw frame and its voxelized cloud; "
            f"sor_frame = statistical outlier removal (mean_k {p['sor_mean_k']}, std_mul "
            f"{p['sor_std_mul']}) of the whole raw frame against pcl_outlier_removal; "
            "chain = crop, floor, voxel, cluster, boxes in one call against the sum of PCL's "
            "crop, floor, voxel and cluster times"
        )
        o3d_frames = [fr for fr in kitti["frames"] if "open3d" in fr]
        if o3d_frames:
            lines.append("")
            lines.extend(_format_open3d(o3d_frames, kitti.get("open3d_semantics", {})))
    lines.extend(f"note: {n}" for n in result["notes"])
    return "\n".join(lines)


def _format_open3d(frames: list[dict], semantics: dict) -> list[str]:
    """The ``open3d`` parts of the KITTI frames: a table, then what each check compared."""

    def num(v, width: int) -> str:
        return f"{'':>{width}}" if v is None else f"{v:{width}.2f}"

    head = (f"{'frame':<12} {'stage':<9} {'ours ms':>9} {'Open3D ms':>10} {'PCL ms':>9} "
            f"{'/Open3D':>8} {'/PCL':>6} {'count':>8} {'Open3D n':>9} {'PCL n':>8} {'agree':>5}")
    lines = [head, "-" * len(head)]
    for fr in frames:
        for stage, s in fr["open3d"].items():
            agree = {True: "yes", False: "NO", None: "-"}[s["agree"]]
            lines.append(
                f"{'kitti ' + fr['frame']:<12} {stage:<9} {s['ours_ms']:9.2f} "
                f"{s['open3d_ms']:10.2f} {num(s['pcl_ms'], 9)} {num(s['open3d_ratio'], 8)} "
                f"{num(s['pcl_ratio'], 6)} {s['count']:>8} {s['open3d_count']:>9} "
                f"{_dash(s['pcl_count']) if s['pcl_count'] is not None else '':>8} {agree:>5}"
            )
    lines.append(
        "beside Open3D 0.20 (ours and Open3D's call alternately on the same input, PCL's tool on "
        "it in the same run; /Open3D, /PCL = ours / theirs); count = voxels, points kept, "
        "plane inliers, clusters, normals, boxes"
    )
    for stage in frames[0]["open3d"]:
        lines.append(f"{stage}: {semantics.get(stage, '')}".rstrip())
        for fr in frames:
            lines.append(f"  {fr['frame']}: {fr['open3d'][stage]['agreement']}")
    return lines
