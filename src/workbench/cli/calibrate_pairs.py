"""``workbench calibrate pairs``: the pixel <-> LiDAR-point pairs file of the points method.

    workbench calibrate pairs RECORDING --board SPEC --square M [--frames 0,2,5] --out pairs.csv
    workbench calibrate extrinsics --method points RECORDING --pairs pairs.csv

Per board view of the recording the pixels are the board corners detected in the image and
the LiDAR points the same corners laid into the board's rectangle fitted to its LiDAR plane
(:func:`workbench.camera.extrinsics_target.board_corner_pairs`). The file is CSV ``u,v,x,y,z``
(a ``#`` comment line first), as :func:`workbench.io.extrinsics.read_correspondences` reads
it, written atomically. Exit 1 when no view gives pairs, 2 on bad arguments or files.
"""

from __future__ import annotations

import argparse
import json
import sys

from .args import InPath, OutFile, nonneg_float, positive_float

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "pairs", help="write the board-corner pixel <-> LiDAR point pairs of a recording "
                      "(for --method points)",
        description=__doc__.split("\n\n")[0])
    p.add_argument("recording", type=InPath, metavar="RECORDING", help="recording folder (pcl/ + image/ + camera_info.yaml)")
    p.add_argument("--board", required=True,
                   help="board spec, e.g. chessboard:7x5 or charuco:5x7:DICT_6X6_250")
    p.add_argument("--square", type=positive_float, required=True, help="board square size, metres")
    p.add_argument("--marker", type=positive_float, help="ChArUco marker size, metres")
    p.add_argument("--margin", type=nonneg_float, help="white border around the pattern, metres "
                                                "(default one square)")
    p.add_argument("--frames", help="comma-separated recording pair indices (default all)")
    p.add_argument("--camera", type=InPath, metavar="FILE.yaml",
                   help="camera_info YAML (default: the recording's camera_info.yaml)")
    p.add_argument("--out", type=OutFile, required=True, metavar="pairs.csv", help="the pairs file to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no progress bar (on stderr)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..camera.boards import Board
    from ..camera.extrinsics import ExtrinsicsError
    from ..camera.extrinsics_target import board_corner_pairs
    from ..io.atomic import atomic_write_text
    from .calibrate_extrinsics import _load

    args.kitti, args.init = None, None
    camera, frames, names, _, _, _ = _load(args)
    board = Board.parse(args.board, square=args.square, marker=args.marker)
    try:
        uv, xyz, info = board_corner_pairs(frames, board, camera, margin=args.margin,
                                           frame_names=names, progress=not args.quiet)
    except ExtrinsicsError as exc:
        print(f"workbench calibrate pairs: no pairs: {exc}", file=sys.stderr)
        return 1
    lines = [f"# workbench calibrate pairs: {board.spec} corners ({len(info['views'])} views "
             f"of {args.recording}); pixels as detected, LiDAR points on the board's fitted "
             "LiDAR outline", "u,v,x,y,z"]
    lines += [",".join(f"{v:.6f}" for v in (*a, *b)) for a, b in zip(uv, xyz, strict=True)]
    path = atomic_write_text(args.out, "\n".join(lines) + "\n")
    if args.json:
        print(json.dumps({"out": str(path), "pairs": len(uv), "views": info["views"],
                          "per_view": info["per_view"], "skipped": info["skipped"]}))
    else:
        print(f"wrote {len(uv)} pairs from {len(info['views'])} views to {path}")
        for k, v in info["skipped"].items():
            print(f"skipped {k}: {v}")
    return 0
