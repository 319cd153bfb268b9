"""``workbench mot-eval``: score a tracker's MOT txt output against MOT ground truth.

    workbench mot-eval --gt gt.txt --res res.txt [--iou 0.5] [--json]

CLEAR MOT (MOTA, MOTP as 1 - IoU, FP, FN, ID switches, fragmentations), IDF1 / IDP /
IDR and MT / PT / ML as py-motmetrics defines them, HOTA / DetA / AssA / LocA as
TrackEval does (:mod:`workbench.track.metrics`; HOTA does not use ``--iou``);
ground-truth rows with conf 0 are ignored. Exit 2 with one line on a bad file, including an id
written twice in one frame of either file (a result with two boxes per id would score better
than the tracker's real output); rows with id -1 (detections) are warned about on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["register", "run"]

KEYS = ("mota", "motp", "idf1", "idp", "idr", "hota", "deta", "assa", "loca", "fp", "fn", "idsw", "frag", "mt", "pt", "ml",
        "gt", "frames")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``mot-eval`` sub-command."""
    p = sub.add_parser(
        "mot-eval",
        help="score a MOT txt tracker output against ground truth (MOTA, IDF1, ...)",
        description="CLEAR MOT, IDF1 and MT/PT/ML of a tracker output (MOT challenge txt) "
        "against ground truth, as py-motmetrics defines them; gt rows with conf 0 ignored.",
    )
    p.add_argument("--gt", type=Path, required=True, help="ground truth, MOT txt")
    p.add_argument("--res", type=Path, required=True, help="tracker output, MOT txt")
    p.add_argument("--iou", type=float, default=0.5, help="minimum IoU of a match (default 0.5)")
    p.add_argument("--json", action="store_true", help="print the scores as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Read both files, score, print."""
    import numpy as np

    from ..errors import WorkbenchError
    from ..io.mot import read_mot
    from ..track.metrics import hota, mot_metrics

    if not 0.0 < args.iou <= 1.0:
        raise WorkbenchError(f"--iou: expected a value in (0, 1], got {args.iou}")
    gt, res = read_mot(args.gt, unique_ids=True), read_mot(args.res, unique_ids=True)
    for path, table, what in ((args.gt, gt, "ground truth"), (args.res, res, "result")):
        n = int(np.count_nonzero(table.ids == -1))
        if n:
            print(f"warning: {path}: {n} of {len(table)} rows have id -1 (a detection, not a "
                  f"track); a {what} file should give every box its track id", file=sys.stderr)
    scores = mot_metrics(gt, res, args.iou).as_dict()
    h = hota(gt, res)
    scores.update(hota=h.hota, deta=h.deta, assa=h.assa, loca=h.loca)
    out = {k: scores[k] for k in KEYS}
    if args.json:
        print(json.dumps(out))
    else:
        for k in KEYS:
            v = out[k]
            print(f"{k:>6}  {v:.6f}" if isinstance(v, float) else f"{k:>6}  {v}")
    return 0
