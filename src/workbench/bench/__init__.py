"""Benchmarks against the references, one module per ``workbench bench`` target.

* :mod:`~workbench.bench.lidar`: the LiDAR stages against PCL itself (Debian's ``pcl-tools``)
  on simulated frames and the real KITTI frames (:func:`run_lidar_bench`);
* :mod:`~workbench.bench.scaling`: Euclidean clustering of 10k..1M raw KITTI points, ours and
  PCL's, time and peak memory (:func:`run_cluster_scaling`);
* :mod:`~workbench.bench.calibrate`: intrinsic calibration against bare OpenCV
  (:func:`run_calibrate_bench`);
* :mod:`~workbench.bench.detect`: the ONNX detector against bare ``session.run``
  (:func:`run_detect_bench`);
* :mod:`~workbench.bench.fusion`: projection + matching against a per-pair Python loop
  (:func:`run_fusion_bench`);
* :mod:`~workbench.bench.track`: SORT against a straightforward SORT with one filterpy filter
  per track (:func:`run_track_bench`);
* :mod:`~workbench.bench.tabletop`: the tabletop recognition beside Open3D's own calls
  (:func:`run_tabletop_bench`);
* :mod:`~workbench.bench.tune`: tuning's trials per minute at 1 and 2 workers, a
  matcher-only trial against a full-graph trial, a sweep's peak memory against its frames
  (:func:`run_tune_bench`);
* :mod:`~workbench.bench.fidelity`: a fidelity replay of the sample's bag against the bag's
  own rate (:func:`run_fidelity_bench`).

Each reports medians of repeated runs (:mod:`~workbench.bench._timing`) and the ratio to the
reference measured in the same run.
"""

from .calibrate import format_calibrate_table, run_calibrate_bench
from .detect import format_detect_table, run_detect_bench
from .fidelity import format_fidelity_table, run_fidelity_bench
from .fusion import format_fusion_table, run_fusion_bench
from .lidar import BENCH_PARAMS, KITTI_BENCH_PARAMS, format_table, parse_pcl_ms, run_lidar_bench
from .scaling import SCALING_SIZES, format_scaling_table, run_cluster_scaling, scaling_cloud
from .tabletop import format_tabletop_table, run_tabletop_bench
from .track import ReferenceSort, format_track_table, mot_det_frames, run_track_bench
from .tune import TUNE_WORKERS, format_tune_table, run_tune_bench

__all__ = [
    "BENCH_PARAMS",
    "KITTI_BENCH_PARAMS",
    "SCALING_SIZES",
    "TUNE_WORKERS",
    "ReferenceSort",
    "format_calibrate_table",
    "format_detect_table",
    "format_fidelity_table",
    "format_fusion_table",
    "format_scaling_table",
    "format_table",
    "format_tabletop_table",
    "format_track_table",
    "format_tune_table",
    "mot_det_frames",
    "parse_pcl_ms",
    "run_calibrate_bench",
    "run_cluster_scaling",
    "run_detect_bench",
    "run_fidelity_bench",
    "run_fusion_bench",
    "run_lidar_bench",
    "run_tabletop_bench",
    "run_track_bench",
    "run_tune_bench",
    "scaling_cloud",
]
