"""``workbench bench lidar``: time the LiDAR stages against PCL's own tools.

    workbench bench lidar [--repeat 7] [--kitti DIR | --no-kitti] [--no-pcl] [--open3d] [--json] [--out FILE]
    workbench bench cluster-scaling [--repeat 3] [--sizes 10000,...] [--plot FILE] [--kitti DIR] [--json]
    workbench bench calibrate [--repeat 7] [--json] [--out FILE]
    workbench bench detect [--repeat 50] [--threads N] [--json] [--out FILE]
    workbench bench fusion [--repeat 100] [--seed 0] [--json] [--out FILE]
    workbench bench track [--repeat 5] [--json] [--out FILE]
    workbench bench tabletop [--repeat 5] [--seed 0] [--json] [--out FILE]
    workbench bench tune [--repeat 5] [--trials 30] [--frames-small 100] [--frames-large 1000]
                         [--no-memory] [--seed 0] [--json] [--out FILE]

Prints, per simulated frame (hdl64, mid70) and stage, our median compute
time, PCL's median reported compute time and their ratio, then the same for the
chained stages on each real KITTI frame (``--kitti``, default
``../shared/data/kitti/training``; skipped with a note when absent) with the whole
chain against the sum of PCL's stage times (see :mod:`workbench.bench.lidar` for exactly
what runs on which cloud). ``cluster-scaling`` clusters 10k to 1M raw KITTI points
(tolerance 0.3 m) with ours and ``pcl_cluster_extraction``: median time, peak memory of a
fresh process each, the log-log time slope and the memory growth, and ``--plot`` a PNG of
both. ``calibrate`` times the
intrinsic calibration of OpenCV's 13 chessboard images, detection included, beside bare
``cv2.findChessboardCorners`` + ``cv2.calibrateCamera`` in the same run. ``detect`` times
YOLOX-Nano on ``dog.jpg`` (preprocess + inference + decode + NMS) beside the bare
``session.run`` on the prepared tensor, and prints the overhead. ``fusion`` times the
deployed projection + matcher on a frame of 50 clusters and 50 detections beside the same
steps as a per-pair Python loop, and the corrected projection + Hungarian matcher. ``track``
runs SORT (max_age 1, min_hits 3, IoU 0.3) over the 11 MOT15 detection files beside a
straightforward SORT (one filterpy filter per track) and prints both frame rates.
``tabletop`` times the tabletop recognition on the scenes of the three pick lists, stage by
stage beside Open3D's own calls (:mod:`workbench.bench.tabletop`). ``tune`` runs
``workbench.tune`` on the sample: trials per minute at 1 and 2 workers, a matcher-only trial
beside a full-graph trial (the cache's saving), and the peak memory of a sweep over a generated
recording of ``--frames-small`` and of ``--frames-large`` frames (:mod:`workbench.bench.tune`).
"""

from __future__ import annotations

import argparse
import json

from .args import InPath, OutFile, count, seed

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` sub-command."""
    p = subparsers.add_parser(
        "bench",
        help="benchmark a group of stages against the reference implementation",
        description="Benchmark the workbench's stages; medians of repeated runs and the "
        "ratio to the reference measured in the same run.",
    )
    p.add_argument("target", choices=["lidar", "cluster-scaling", "calibrate", "detect", "fusion", "track", "tabletop", "tune", "fidelity"], help="what to benchmark")
    p.add_argument("--repeat", type=count, default=None,
                   help="runs per stage (default 7; 3 for cluster-scaling, 50 for detect, 100 "
                   "for fusion, 5 for track and tune)")
    p.add_argument("--threads", type=count, default=None,
                   help="detect: onnxruntime threads (default: all cores)")
    p.add_argument("--seed", type=seed, default=0, help="simulation seed (default 0)")
    p.add_argument("--no-pcl", action="store_true", help="do not run pcl-tools")
    p.add_argument("--kitti", type=InPath, default=None, metavar="DIR",
                   help="lidar, cluster-scaling: KITTI training folder whose velodyne/*.bin "
                   "frames are used (default: ../shared/data/kitti/training; lidar skips "
                   "them when absent)")
    p.add_argument("--no-kitti", action="store_true", help="lidar: simulated frames only")
    p.add_argument("--open3d", action="store_true",
                   help="lidar: also time, on the KITTI frames, every stage Open3D has beside "
                   "Open3D's own call (and PCL's tool), with the ratios and whether the "
                   "outputs agree")
    p.add_argument("--sizes", default=None,
                   help="cluster-scaling: comma-separated point counts, increasing "
                   "(default 10000,30000,100000,300000,1000000)")
    p.add_argument("--plot", type=OutFile, default=None, metavar="PNG",
                   help="cluster-scaling: write the time and memory plot to this file")
    p.add_argument("--trials", type=count, default=30,
                   help="tune: trials of each timed tuning run (default 30)")
    p.add_argument("--frames-small", type=count, default=100, metavar="N",
                   help="tune: frames of the smaller generated recording (default 100)")
    p.add_argument("--frames-large", type=count, default=1000, metavar="N",
                   help="tune: frames of the larger generated recording (default 1000; "
                   "generating it takes about 2 minutes)")
    p.add_argument("--no-memory", action="store_true",
                   help="tune: skip the memory part (no recordings generated)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", type=OutFile, default=None,
                   help="also write the JSON result to this file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench bench``; returns the exit code."""
    from ..bench import (
        SCALING_SIZES,
        format_calibrate_table,
        format_detect_table,
        format_fidelity_table,
        format_fusion_table,
        format_scaling_table,
        format_table,
        format_tabletop_table,
        format_track_table,
        format_tune_table,
        run_calibrate_bench,
        run_cluster_scaling,
        run_detect_bench,
        run_fidelity_bench,
        run_fusion_bench,
        run_lidar_bench,
        run_tabletop_bench,
        run_track_bench,
        run_tune_bench,
    )
    from ..errors import WorkbenchError
    from ..io.atomic import atomic_write_json

    default = {"detect": 50, "fusion": 100, "track": 5, "cluster-scaling": 3,
               "tabletop": 5, "tune": 5}.get(args.target, 7)
    repeat = args.repeat if args.repeat is not None else default
    if args.target == "fidelity":
        result = run_fidelity_bench(repeat, progress=not args.quiet)
        table = format_fidelity_table
    elif args.target == "tune":
        result = run_tune_bench(repeat, trials=args.trials, frames_small=args.frames_small,
                                frames_large=args.frames_large, memory=not args.no_memory,
                                seed=args.seed, progress=not args.quiet)
        table = format_tune_table
    elif args.target == "tabletop":
        result = run_tabletop_bench(repeat, seed=args.seed, progress=not args.quiet)
        table = format_tabletop_table
    elif args.target == "cluster-scaling":
        sizes = SCALING_SIZES
        if args.sizes is not None:
            try:
                sizes = tuple(count(v) for v in args.sizes.split(","))
            except (ValueError, argparse.ArgumentTypeError):
                raise WorkbenchError(f"bench cluster-scaling: --sizes: expected comma-separated "
                                     f"integers from 1 to 10,000,000, got {args.sizes!r}"
                                     ) from None
        result = run_cluster_scaling(repeat, sizes=sizes, kitti_dir=args.kitti,
                                     use_pcl=not args.no_pcl, progress=not args.quiet,
                                     plot=args.plot)
        table = format_scaling_table
    elif args.target == "track":
        result = run_track_bench(repeat, progress=not args.quiet)
        table = format_track_table
    elif args.target == "fusion":
        result = run_fusion_bench(repeat, seed=args.seed, progress=not args.quiet)
        table = format_fusion_table
    elif args.target == "detect":
        result = run_detect_bench(repeat, progress=not args.quiet, threads=args.threads)
        table = format_detect_table
    elif args.target == "calibrate":
        result = run_calibrate_bench(repeat, progress=not args.quiet)
        table = format_calibrate_table
    else:
        if args.kitti is not None and args.no_kitti:
            raise WorkbenchError("bench lidar: --kitti and --no-kitti exclude each other")
        result = run_lidar_bench(
            repeat, seed=args.seed, progress=not args.quiet, use_pcl=not args.no_pcl,
            use_kitti=not args.no_kitti, kitti_dir=args.kitti, open3d=args.open3d,
        )
        table = format_table
    if args.out:
        atomic_write_json(args.out, result)
    print(json.dumps(result, indent=2) if args.json else table(result))
    return 0
