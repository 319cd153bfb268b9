"""``workbench lidar``: run the deployed LiDAR chain on one PCD file.

    workbench lidar --cloud FRAME.pcd --params launch_params.yaml [--namespace loki_1] [--json]

The values of ``pcl_preprocessing_node`` and ``clustering_node`` come from
the params file; the output is a short table, or with ``--json`` the
document of :meth:`workbench.pipeline.LidarResult.to_json` (stage point
counts, clusters largest first, compute times without file reading).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import DataMissingError, WorkbenchError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``lidar`` sub-command."""
    p = subparsers.add_parser(
        "lidar",
        help="run crop, floor, voxel grid, clustering and boxes on one PCD file",
        description="Run the deployed LiDAR chain (pcl_preprocessing_node + clustering_node) "
        "on one cloud with the values of a ROS 2 params file.",
    )
    p.add_argument("--cloud", required=True, help="input .pcd file (sensor frame)")
    p.add_argument("--params", required=True, help="ROS 2 params YAML with both nodes")
    p.add_argument("--namespace", default=None, help="robot namespace (default: the first one)")
    p.add_argument("--floor-seed", type=int, default=0, help="seed of the floor RANSAC (default 0)")
    p.add_argument("--json", action="store_true", help="print a JSON document instead of a table")
    p.set_defaults(func=run)


def _existing(path: str, what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise DataMissingError(f"{what} not found: {p}")
    if not p.is_file():
        raise DataMissingError(f"{what} is not a file: {p}")
    return p


def _load(args: argparse.Namespace):
    from ..io.pcd import read_pcd
    from ..params.rosyaml import load_node_params

    cloud_path = _existing(args.cloud, "cloud file")
    params_path = _existing(args.params, "params file")
    try:
        pre, clu = load_node_params(params_path, args.namespace)
        cloud = read_pcd(cloud_path)
    except WorkbenchError:
        raise
    except (OSError, ValueError, TypeError, KeyError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"cannot read input: {type(exc).__name__}: {exc}") from exc
    return cloud, pre, clu


def _table(doc: dict) -> str:
    lines = ["stage     points      ms"]
    for stage, n in doc["stages"].items():
        ms = doc["ms"].get(stage)
        lines.append(f"{stage:<8} {n:>7} {'' if ms is None else f'{ms:8.2f}'}")
    for stage in ("cluster", "boxes"):
        lines.append(f"{stage:<8} {'':>7} {doc['ms'][stage]:8.2f}")
    lines.append(f"{len(doc['clusters'])} clusters (largest first)")
    if doc["clusters"]:
        lines.append("   #  points       x       y       z      dx      dy      dz   yaw[deg]")
        for i, c in enumerate(doc["clusters"]):
            x, y, z = c["center"]
            dx, dy, dz = c["size"]
            yaw = c["yaw"] * 180.0 / 3.141592653589793
            lines.append(
                f"{i:>4} {c['n_points']:>7} {x:7.2f} {y:7.2f} {z:7.2f} "
                f"{dx:7.2f} {dy:7.2f} {dz:7.2f} {yaw:10.1f}"
            )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench lidar``; returns the exit code."""
    from ..pipeline import run_lidar_chain

    cloud, pre, clu = _load(args)
    result = run_lidar_chain(cloud, pre, clu, floor_seed=args.floor_seed)
    doc = result.to_json()
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(_table(doc))
        for note in result.pre.notes:
            print(f"note: {note}")
    return 0
