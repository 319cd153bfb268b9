"""``workbench tune``: auto-tune nodes of the deployed graph, scored on held-out frames.

    workbench tune (--session S | --params FILE) [--data DIR | --kitti DIR | --bag BAG]
        --node NODE[,NODE] [--keys K[=LOW:HIGH|A|B],...] --metric f1|label_f1|mota|idf1|hota
        --trials N [--timeout S] [--storage sqlite:///FILE] [--workers N | --dask ADDRESS]
        [--held-out 0.3 | --held-out-data DIR] [--objective time] [--frames 0-39]
        [--no-record] [--json]

Optuna's TPE (NSGA-II with ``--objective time``, the metric against the compute time per
frame) searches the keys of the nodes over the ranges their schemas allow (narrowed with
``--keys``) on the first frames; the winner and the values in force are both scored on the
held-out block after them, or with ``--held-out-data`` on another recording (a split by
recording: another drive or room, not the next seconds of the same one). A winner that beats the values in force there is recorded in the
session (``--session``) with its provenance; otherwise the command says so and records nothing.
Bad input is one stderr line and exit 2, before any trial.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import WorkbenchError
from .args import InPath, count, finite, nonneg_int, seed

__all__ = ["register", "run"]


def _held_out(text: str) -> float:
    """The held-out share of the frames, in [0, 0.9]."""
    v = finite(text)
    if not 0 <= v <= 0.9:
        raise argparse.ArgumentTypeError(f"expected a share in [0, 0.9], got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune", help="auto-tune nodes of the deployed graph (Optuna), scored on held-out frames",
        description="Search the keys of one or more nodes of the deployed graph with Optuna "
        "(TPE; NSGA-II against the time per frame with --objective time) on the first frames, "
        "score the winner and the values in force on the held-out frames after them, and keep "
        "the winner in the session when it is better there.")
    p.add_argument("--session", type=InPath, default=None,
                   help="the tuning session: its params with the values in force, its "
                        "calibration and dataset; the result is recorded there")
    p.add_argument("--params", type=InPath, default=None,
                   help="a params file instead of a session (nothing is recorded)")
    p.add_argument("--namespace", default=None, help="robot namespace")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--data", type=InPath, help="a recording folder (default: the session's "
                     "dataset)")
    src.add_argument("--kitti", type=InPath, help="a KITTI object training/ folder")
    src.add_argument("--bag", type=InPath, help="a ROS 2 bag")
    p.add_argument("--node", required=True, help="node(s) to tune, comma-separated")
    p.add_argument("--keys", default=None,
                   help="keys to search, comma-separated, each KEY, NODE.KEY, KEY=LOW:HIGH or "
                        "KEY=A|B|C (default: each node's main keys)")
    p.add_argument("--metric", required=True,
                   choices=["f1", "label_f1", "det_f1", "mota", "idf1", "hota"],
                   help="f1: clustering; label_f1: the matcher's label transfer; mota / idf1 / "
                        "hota: the tracker among --node (else tracker_3d_node_matches)")
    p.add_argument("--trials", type=count, default=30,
                   help="total trials of the study (a resumed study adds the missing ones)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per worker at most")
    p.add_argument("--storage", default=None,
                   help="Optuna storage, e.g. sqlite:///tune.db (resume; needed for workers)")
    p.add_argument("--study", default=None, help="study name (default: metric and nodes)")
    par = p.add_mutually_exclusive_group()
    par.add_argument("--workers", type=count, default=1, help="local worker processes")
    par.add_argument("--dask", default=None, metavar="ADDRESS",
                     help="a Dask scheduler (tcp://host:8786): its workers share the study")
    p.add_argument("--held-out", type=_held_out, default=0.3,
                   help="share of the frames, at the end, kept for the final score")
    p.add_argument("--held-out-data", type=InPath, default=None, metavar="DIR",
                   help="split by recording: tune on every frame of the data, score the winner "
                   "and the values in force on this other recording (--held-out is then not "
                   "used)")
    p.add_argument("--objective", choices=["metric", "time"], default="metric",
                   help="time: NSGA-II on the metric and the compute time per frame")
    p.add_argument("--frames", default=None, help="frames, e.g. 0-39 (default: all)")
    p.add_argument("--block", type=nonneg_int, default=0,
                   help="score f1 / label_f1 / det_f1 in blocks of this many frames, one after "
                        "the other, keeping only the last block's outputs: memory does not grow "
                        "with the recording (aggregates do not span blocks); 0: all at once")
    p.add_argument("--mode", choices=["deployed", "improved"], default="deployed")
    p.add_argument("--chain", choices=["deployed", "single_frame"], default="deployed")
    p.add_argument("--detector", default="simulated")
    p.add_argument("--seed", type=seed, default=0, help="sampler seed (one worker: repeatable)")
    p.add_argument("--no-record", action="store_true", help="do not record in the session")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _dask_client(address: str, timeout: float = 10.0):
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a declared dependency
        raise WorkbenchError("--dask needs dask.distributed") from None
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise WorkbenchError(f"--dask: no scheduler answers at {address} within {timeout:g} s "
                             f"({type(exc).__name__})") from None


def run(args: argparse.Namespace) -> int:
    from ..session import Session
    from ..tune import GraphSpec, check_storage, space_for, tune, worker_graph
    from .fuse import parse_frames

    if args.session is None and args.params is None:
        raise WorkbenchError("give --session (the result is recorded there) or --params")
    if args.session is not None and args.params is not None:
        raise WorkbenchError("--params: the session names its params file; give one of them")
    session = Session.open(args.session) if args.session is not None else None
    data = args.data
    if data is None and args.kitti is None and args.bag is None:
        if session is None or session.dataset is None:
            raise WorkbenchError("no data: give --data, --kitti or --bag (or a session with a "
                                 "dataset)")
        data = session.dataset
    nodes = [n.strip() for n in args.node.split(",") if n.strip()]
    keys = None if args.keys is None else [k.strip() for k in args.keys.split(",") if k.strip()]
    check_storage(args.storage)
    spec = GraphSpec(params=None if args.params is None else str(args.params),
                     namespace=args.namespace,
                     session=None if session is None else str(session.path),
                     data=None if data is None else str(data),
                     kitti=None if args.kitti is None else str(args.kitti),
                     bag=None if args.bag is None else str(args.bag), mode=args.mode,
                     chain=args.chain, detector=args.detector, chunk=args.block or None)
    graph, (kind, opened), base = worker_graph(spec)
    unknown = [n for n in nodes if n not in base]
    if unknown:
        raise WorkbenchError(f"--node: {unknown[0]!r} is not a node of the graph (nodes: "
                             f"{', '.join(base)})")
    dims = space_for(nodes, keys, in_force=base)
    if kind == "kitti":
        from ..pipeline.sources import open_source

        n = len(open_source(kitti=opened))
    else:  # a recording or a bag
        n = len(opened)
    frames = parse_frames(args.frames) if args.frames else list(range(n))
    bad = [f for f in frames if f >= n] if kind != "kitti" else []
    if bad:
        raise WorkbenchError(f"--frames: {bad[0]} is past the data's {n} frames")
    held_spec = None
    if args.held_out_data is not None:
        import dataclasses

        if data is not None and Path(args.held_out_data).resolve() == Path(data).resolve():
            raise WorkbenchError("--held-out-data: the held-out recording is the tuning one; "
                                 "name another recording (or use --held-out for a block in "
                                 "time)")
        held_spec = dataclasses.replace(spec, data=str(args.held_out_data), kitti=None,
                                        bag=None)
        try:  # opens it: a bad recording fails before any trial
            worker_graph(held_spec)
        except WorkbenchError as exc:
            raise type(exc)(f"--held-out-data: {exc}") from None
    executor = _dask_client(args.dask) if args.dask else None
    try:
        result = tune(spec, dims, frames, args.metric, trials=args.trials,
                      held_out=args.held_out, storage=args.storage, study_name=args.study,
                      workers=args.workers if executor is None else 2, executor=executor,
                      time_objective=args.objective == "time", timeout=args.timeout,
                      seed=args.seed, progress=not args.quiet and not args.json,
                      held_out_spec=held_spec)
    finally:
        if executor is not None:
            executor.close()
    out = result.to_dict()
    recorded = {}
    where = "held-out" if held_spec is None else \
        f"held-out recording {Path(result.held_out_data).name}"
    if session is not None and not args.no_record and result.improved:
        for node, vals in result.changed().items():
            if not vals:
                continue
            session.record(node, vals, source="workbench tune", metric=f"{args.metric} "
                           f"({result.node}, {where})", before=result.in_force["held_out"],
                           after=result.best["held_out"], frames=result.held_out_frames,
                           mode=args.mode)
            recorded[node] = vals
    out["recorded"] = recorded
    if args.json:
        print(json.dumps(out, indent=2, default=str))
        return 0
    f = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    held_text = f"{result.held_out_frames[0]}-{result.held_out_frames[-1]}"
    if held_spec is not None:
        held_text = f"frames {held_text} of {result.held_out_data}"
    print(f"{args.metric} of {result.node}, {result.trials} trials on frames "
          f"{result.tuning_frames[0]}-{result.tuning_frames[-1]}, held out {held_text}:")
    print(f"  in force  tuning {f(result.in_force['train'])}  held-out "
          f"{f(result.in_force['held_out'])}  {result.in_force['values']}")
    print(f"  best      tuning {f(result.best['train'])}  held-out "
          f"{f(result.best['held_out'])}  {result.best['params']}")
    print(f"  ms per frame: in force {result.ms_per_frame['in_force']:.2f}, best "
          f"{result.ms_per_frame['best']:.2f}")
    for p in result.pareto[:8]:
        print(f"  pareto: {args.metric} {p['score']:.3f} at {p['ms_per_frame']:.2f} ms/frame "
              f"{p['params']}")
    if not result.improved:
        print("the best values do not beat the values in force on the held-out frames: "
              "nothing recorded", file=sys.stderr)
    elif recorded:
        print(f"recorded in {session.path}: {recorded}", file=sys.stderr)
    elif session is None:
        print("no session given: nothing recorded (export with workbench params set)",
              file=sys.stderr)
    return 0
