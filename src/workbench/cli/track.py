"""``workbench track``: run a tracker over a MOT challenge detection file.

    workbench track --det det.txt --tracker sort [--max-age 1] [--min-hits 3]
        [--iou-threshold 0.3] [--min-score S] --out res.txt [--json]

Reads the detections (``workbench.io.mot``), runs the tracker over every frame from 1 to
the last frame of the file (frames without detections included), and writes the tracks
as a MOT results file (``frame, id, x, y, w, h, -1, -1, -1, -1``). ``--json`` prints
``{"frames", "tracks", "rows", "ms", "skipped_nan"}`` with ``ms`` the tracking compute
time (file reading and writing excluded). Exit 2 with one line on a bad file or argument.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError

__all__ = ["register", "run", "track_table"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``track`` sub-command."""
    p = sub.add_parser(
        "track",
        help="track the detections of a MOT txt file (SORT)",
        description="Run SORT over a MOT challenge det.txt and write the tracks as MOT txt.",
    )
    p.add_argument("--det", type=Path, required=True, help="MOT detections (det.txt)")
    p.add_argument("--tracker", choices=("sort",), default="sort", help="tracker (default sort)")
    p.add_argument("--max-age", type=int, default=1, help="frames a track may go unmatched (1)")
    p.add_argument("--min-hits", type=int, default=3, help="matches before a track is output (3)")
    p.add_argument("--iou-threshold", type=float, default=0.3, help="minimum match IoU (0.3)")
    p.add_argument("--min-score", type=float, default=None,
                   help="drop detections with conf below this (default: keep all)")
    p.add_argument("--out", type=Path, required=True, help="MOT results file to write")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def track_table(table, *, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3):
    """SORT over every frame of a detection :class:`~workbench.io.mot.MotTable`.

    Returns
    -------
    (results, summary)
        ``results`` a MotTable of the tracks (conf -1, xyz -1); ``summary`` a dict with
        ``frames``, ``tracks``, ``rows``, ``ms`` (compute time) and ``skipped_nan``.
    """
    from ..io.mot import MotTable
    from ..track.sort import TRACK_ID, Sort

    tracker = Sort(max_age=max_age, min_hits=min_hits, iou_threshold=iou_threshold)
    n_frames = int(table.frames.max()) if len(table) else 0
    order = np.argsort(table.frames, kind="stable")
    dets = np.concatenate([table.xyxy, table.conf[:, None]], axis=1)[order]
    bounds = np.searchsorted(table.frames[order], np.arange(1, n_frames + 2))
    t0 = time.perf_counter()
    out = [tracker.update(dets[bounds[k]:bounds[k + 1]]) for k in range(n_frames)]
    ms = (time.perf_counter() - t0) * 1e3
    frames = np.concatenate([np.full(len(o), k + 1) for k, o in enumerate(out)] or [np.zeros(0)])
    rows = np.concatenate(out) if out else np.zeros((0, 8))
    res = MotTable(frames=frames.astype(np.int64), ids=rows[:, TRACK_ID].astype(np.int64),
                   tlwh=np.concatenate([rows[:, :2], rows[:, 2:4] - rows[:, :2]], axis=1),
                   conf=np.full(len(rows), -1.0), xyz=np.full((len(rows), 3), -1.0))  # fmt: skip
    summary = {"frames": n_frames, "tracks": int(len(np.unique(res.ids))), "rows": int(len(res)),
               "ms": ms, "skipped_nan": tracker.skipped_nan}  # fmt: skip
    return res, summary


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench track``; returns the exit code."""
    from ..io.mot import read_mot, write_mot

    if args.max_age < 0 or args.min_hits < 0:
        raise WorkbenchError(f"--max-age and --min-hits must be >= 0, got {args.max_age}, {args.min_hits}")
    if not 0.0 <= args.iou_threshold <= 1.0:
        raise WorkbenchError(f"--iou-threshold must be in [0, 1], got {args.iou_threshold}")
    table = read_mot(args.det)
    if args.min_score is not None:
        table = table.select(table.conf >= args.min_score)
    res, summary = track_table(table, max_age=args.max_age, min_hits=args.min_hits,
                               iou_threshold=args.iou_threshold)  # fmt: skip
    write_mot(args.out, res)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['frames']} frames, {summary['tracks']} tracks, {summary['rows']} rows, "
              f"{summary['ms']:.1f} ms -> {args.out}")  # fmt: skip
    return 0
