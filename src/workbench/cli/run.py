"""``workbench run``: the deployed node graph over a recording, KITTI frames or a bag.

Every node's output per message goes to ``DIR/nodes/<node>.jsonl`` (one JSON line per
frame or per published cloud), per-node timings and the metrics against the truth (on a
generated recording) to ``DIR/summary.json``; a table of both is printed. ``--bag-out FILE``
also writes the outputs as a ROS 2 bag with the deployed topics and message types (RViz and
Foxglove open it beside the robot's bag); ``--bag-inputs`` adds the data they were computed
from, so the bag replays through ``workbench fidelity``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..io.atomic import OutputFolder, atomic_write_json, atomic_write_text
from .args import InPath, OutDir, nonneg_int, seed

#: The figure printed per node (key of its metrics).
_HEADLINE = {"clustering_node": "f1", "detectorv5_node": "f1", "detector_node": "f1",
             "detection_matcher_node": "f1", "tracker_2d_node": "mota",
             "tracker_3d_node_clusters": "mota", "tracker_3d_node_matches": "mota"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run the deployed node graph over recorded data, every node's output kept",
        description="Build the node graph of a params file (one namespace) and run it over a "
        "recording (--data), KITTI object frames (--kitti) or a ROS 2 bag (--bag). Writes "
        "nodes/<node>.jsonl (each node's output per message) and summary.json (timings, "
        "metrics against the truth of a generated recording).")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", type=InPath, help="a recording folder (e.g. data/sample)")
    src.add_argument("--kitti", type=InPath, help="a KITTI object training/ folder")
    src.add_argument("--bag", type=InPath, help="a ROS 2 bag (folder or .mcap/.db3)")
    p.add_argument("--params", type=InPath, default=None,
                   help="params file in the deployed layout (default: the sample rig's)")
    p.add_argument("--namespace", default=None, help="robot namespace (default: the file's)")
    p.add_argument("--session", type=InPath, default=None,
                   help="a tuning session: its values in force and its calibration")
    p.add_argument("--mode", choices=["deployed", "improved"], default="deployed",
                   help="deployed: the nodes as they are, defects included; improved: the "
                        "corrected behaviours (Hungarian matcher, true AABB size, ...)")
    p.add_argument("--chain", choices=["deployed", "single_frame"], default="deployed",
                   help="single_frame: every cloud alone in the sensor frame (no map crop, no "
                        "aggregation)")
    p.add_argument("--detector", default="simulated",
                   help="simulated (a generated recording's truth through a noise model), hsv, "
                        "or the path of an ONNX model")
    p.add_argument("--seed", type=seed, default=0, help="seed of the simulated detector")
    p.add_argument("--frames", type=nonneg_int, nargs="+", default=None,
                   help="frame indices (KITTI: frame ids), default all")
    p.add_argument("--out", type=OutDir, required=True,
                   help="output folder: a new one, or one an earlier run wrote (with "
                        "--overwrite)")
    p.add_argument("--lenient", action="store_true",
                   help="read nodes with unknown keys (warned) instead of refusing them")
    p.add_argument("--bag-out", type=Path, default=None, metavar="FILE",
                   help="also write the outputs as a ROS 2 bag folder (deployed topics and "
                   "types: PointCloud2, vision_msgs Detection3DArray / Detection2DArray)")
    p.add_argument("--bag-inputs", action="store_true",
                   help="with --bag-out: also the clouds, images, camera info, TF, map and "
                   "the nodes' parameters (/parameter_events) the run read")
    p.add_argument("--bag-storage", choices=["sqlite3", "mcap"], default="mcap",
                   help="storage of --bag-out (default mcap)")
    p.add_argument("--json", action="store_true", help="print summary.json instead of a table")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.graph import Graph
    from ..sample import sample_params_path

    session = None
    if args.session is not None:
        from ..session import Session

        session = Session.open(args.session)
    params = args.params or (session.params_path if session is not None and
                             getattr(session, "params_path", None) else sample_params_path())
    graph = Graph.from_params(params, args.namespace, session=session, mode=args.mode,
                              chain=args.chain, detector=args.detector, seed=args.seed,
                              lenient=args.lenient)
    if args.bag_out is not None:
        from ..io.atomic import OutputError

        bag_out = args.bag_out.resolve()
        for given in (args.data, args.kitti, args.bag, params, args.out):
            if given is not None and Path(given).resolve() == bag_out:
                raise OutputError(f"--bag-out: {args.bag_out} is one of the command's inputs "
                                  "or its --out folder")
        if bag_out.exists() and not args.overwrite:
            raise OutputError(f"--bag-out: {args.bag_out} exists (give --overwrite to "
                              "replace it)")
        if not bag_out.parent.is_dir():
            raise OutputError(f"--bag-out: the folder {bag_out.parent} does not exist")
    bag = args.bag
    if bag is not None:
        from ..pipeline.sources import open_deployed_bag

        bag = open_deployed_bag(graph, bag)
    result = graph.run(args.data, kitti=args.kitti, bag=bag, frames=args.frames,
                       progress=not args.no_progress)
    summary = result.summary()
    summary["params"] = str(params)
    folder = OutputFolder(args.out, "run", overwrite=args.overwrite)
    with folder:
        nodes = folder.staging / "nodes"
        nodes.mkdir()
        for name in result.outputs:
            lines = [json.dumps(r, separators=(",", ":")) for r in result.records(name)]
            atomic_write_text(nodes / f"{name}.jsonl", "\n".join(lines) + ("\n" if lines else ""))
        atomic_write_json(folder.staging / "summary.json", summary)
    if args.bag_out is not None:
        from ..pipeline.publish import write_bag

        write_bag(result, args.bag_out, storage=args.bag_storage, inputs=args.bag_inputs,
                  overwrite=args.overwrite)
        if not args.json:
            print(f"wrote {args.bag_out} ({args.bag_storage}"
                  f"{', with the inputs' if args.bag_inputs else ''})")
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print(summary, Path(args.out))
    return 0


def _print(summary: dict, out: Path) -> None:
    rows = [["node", "messages", "total ms", "median ms", "metric"]]
    metrics = summary.get("metrics", {})
    for name, t in summary["timings"].items():
        m = metrics.get(name) or {}
        key = _HEADLINE.get(name)
        fig = f"{key} {m[key]:.3f}" if key and isinstance(m.get(key), (int, float)) else ""
        rows.append([name, str(t["messages"]), f"{t['total_ms']:.1f}", f"{t['median_ms']:.2f}",
                     fig])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    src = summary["source"]
    print(f"\n{src['kind']} {src['path']}: {src['frames']} frames, {summary['published']} clouds "
          f"published to the clustering node; mode {summary['mode']}, chain {summary['chain']}")
    for k, v in summary["calibration"].items():
        print(f"{k}: {v}")
    for n in summary["notes"]:
        print(f"note: {n}")
    print(f"wrote {out}/summary.json, nodes/ ({len(summary['timings'])} files)")
