"""``workbench fidelity``: replay a bag through the workbench and compare with what the robot published.

    workbench fidelity --bag BAG --params FILE [--namespace NS] [--topics MAP.yaml]
        [--nodes clustering_node,...] [--msg-dir DIR] --out DIR [--json] [--overwrite]

Each deployed node is replayed on the robot's own inputs from the bag, in deployed mode, and
its output compared with the robot's message at the same stamp (:mod:`workbench.fidelity`).
``DIR`` gets ``report.json`` (per node counts, every difference with its cause, the params
recorded in the bag against the file, the replay speed), ``differences.jsonl`` and
``worst_<node>.png`` (the worst frames drawn: the robot's boxes and the workbench's). Exit 0
when every node agrees, 1 when a difference is found, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..io.atomic import OutputFolder, atomic_write_json, atomic_write_text
from .args import InPath, OutDir


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fidelity", help="replay a bag and compare every node with what the robot published "
                         "(exit 1 when they differ)",
        description="Replay a ROS 2 bag's inputs through the deployed-mode node graph of a "
        "params file, each node on the robot's own inputs, and compare its output with the "
        "message the robot published at the same stamp. Reports per node and frame: counts, "
        "points in one cloud only, boxes whose centre, size or yaw differ beyond the "
        "tolerance, labels and scores, track-id switches; each with its likely cause (params "
        "recorded in the bag, a deployed defect, a dropped or reordered message, the "
        "matcher's skip, RANSAC).")
    p.add_argument("--bag", type=InPath, required=True,
                   help="a bag with the sensor inputs and the nodes' outputs")
    p.add_argument("--params", type=InPath, required=True, help="the params file the robot ran")
    p.add_argument("--namespace", default=None, help="robot namespace (default: the file's)")
    p.add_argument("--topics", type=InPath, default=None, metavar="MAP.yaml",
                   help="node name or deployed topic -> the topic it was recorded under")
    p.add_argument("--nodes", default=None,
                   help="nodes to compare, comma-separated (default: every node in the bag)")
    p.add_argument("--msg-dir", type=InPath, action="append", default=[],
                   help="a folder of <package>/msg/*.msg for the deployment's own message "
                   "types (repeatable)")
    p.add_argument("--out", type=OutDir, default="out/fidelity",
                   help="output folder (default out/fidelity)")
    p.add_argument("--json", action="store_true", help="print report.json")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def _topic_map(path) -> dict[str, str]:
    from ..errors import WorkbenchError
    from ..io.yamlfile import load_yaml

    doc = load_yaml(path, "topic map", WorkbenchError)
    if doc is None:
        return {}
    if not isinstance(doc, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                            for k, v in doc.items()):
        raise WorkbenchError(f"--topics {path}: expected a mapping of node name or topic to "
                             "the recorded topic (strings)")
    return dict(doc)


def run(args: argparse.Namespace) -> int:
    from ..fidelity import fidelity
    from ..io.atomic import check_folder_replaceable

    check_folder_replaceable(args.out, "fidelity", overwrite=args.overwrite)
    topics = _topic_map(args.topics) if args.topics is not None else None
    nodes = None if args.nodes is None else [n.strip() for n in args.nodes.split(",")
                                             if n.strip()]
    report = fidelity(args.bag, args.params, args.namespace, topics=topics, nodes=nodes,
                      msg_dirs=list(args.msg_dir), progress=not args.no_progress)
    doc = report.to_dict()
    with OutputFolder(args.out, "fidelity", overwrite=args.overwrite) as folder:
        atomic_write_json(folder.staging / "report.json", doc)
        lines = [json.dumps(d, separators=(",", ":")) for d in doc["differences"]]
        atomic_write_text(folder.staging / "differences.jsonl",
                          "\n".join(lines) + ("\n" if lines else ""))
        from ..viz.fidelity import save_worst_frames

        drawn = save_worst_frames(report, folder.staging)
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    else:
        _print(report, Path(args.out), drawn)
    if report.differences:
        print(f"workbench fidelity: {len(report.differences)} message(s) differ in "
              f"{len(report.by_node())} node(s): "
              + "; ".join(f"{n} ({len(v)})" for n, v in report.by_node().items()),
              file=sys.stderr)
        return 1
    return 0


def _print(report, out: Path, drawn: list[str]) -> None:
    rows = report.table()
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    for d in report.differences[:20]:
        print(f"  {d.node} frame {d.frame} ({d.stamp_ns / 1e9:.3f} s): {d.kind}: {d.cause}"
              f"{': ' + d.why if d.why else ''}")
    if len(report.differences) > 20:
        print(f"  ... {len(report.differences) - 20} more in differences.jsonl")
    for k, v in report.params_in_bag.items():
        print(f"params in the bag differ from the file: {k}: "
              + ", ".join(f"{key} {a!r} -> {b!r}" for key, (a, b) in v.items()))
    for n in report.notes:
        print(f"note: {n}")
    r = report.replay
    if r.get("real_time_factor") is not None:
        print(f"replay: {r['frames']} frames in {r['seconds']:.2f} s ({r['fps']:.1f} frames/s; "
              f"the bag runs at {r['bag_rate_hz']:.1f} Hz: {r['real_time_factor']:.1f}x real "
              "time)")
    print(f"wrote {out}/report.json, differences.jsonl"
          + (f", {', '.join(drawn)}" if drawn else ""))
