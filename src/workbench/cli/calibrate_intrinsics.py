"""``workbench calibrate intrinsics``: a camera's K and D from images of a board.

    workbench calibrate intrinsics --images 'calib/*.jpg' --board chessboard:9x6 --square 0.025
        [--marker M] [--model plumb_bob|rational_polynomial|equidistant] [--fix-aspect]
        [--zero-tangent] [--out ost.yaml] [--opencv camera.yml]
        [--params FILE --params-out FILE] [--json]

Board sizes count inner corners for a chessboard (``9x6`` for OpenCV's ``left*.jpg``) and
squares for ChArUco (``charuco:5x7:DICT_6X6_250`` with ``--square 0.04 --marker 0.02``).
``--out`` writes ROS ``camera_info`` YAML, ``--opencv`` OpenCV FileStorage YAML, and
``--params FILE --params-out OUT`` copies FILE with the ``K`` and ``D`` of ``projection_node``
replaced (every other byte kept). Exit 1 with one line when the images cannot give a
calibration; 2 on bad arguments or files.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

from ..camera import Board, CalibrationError, IntrinsicsResult, calibrate_intrinsics
from ..camera.intrinsics import CalibrationInputError
from .args import InGlob, InPath, OutFile, positive_float

__all__ = ["register", "run"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``intrinsics`` action to the ``calibrate`` group."""
    p = subparsers.add_parser(
        "intrinsics",
        help="camera intrinsics (K, D) from images of a chessboard or ChArUco board",
        description="Detect the board (subpixel corners) in every image, calibrate, reject "
        "outlier views, report per-view errors and camera_calibration's coverage, and write "
        "camera_info / OpenCV YAML / projection_node params.",
    )
    p.add_argument("--images", required=True, type=InGlob, metavar="GLOB",
                   help="image files (a glob such as 'calib/*.jpg', or a folder)")
    p.add_argument("--board", required=True, metavar="SPEC",
                   help="chessboard:COLSxROWS (inner corners) or charuco:COLSxROWS:DICT (squares)")
    p.add_argument("--square", required=True, type=positive_float, metavar="M", help="square side in metres")
    p.add_argument("--marker", type=positive_float, default=None, metavar="M",
                   help="ArUco marker side in metres (ChArUco)")
    p.add_argument("--model", default="plumb_bob",
                   choices=["plumb_bob", "rational_polynomial", "equidistant"],
                   help="distortion model (default plumb_bob)")
    p.add_argument("--fix-aspect", action="store_true", help="fx = fy (CALIB_FIX_ASPECT_RATIO)")
    p.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0 (CALIB_ZERO_TANGENT_DIST)")
    p.add_argument("--name", default="camera", help="camera_name written to the files")
    p.add_argument("--out", type=OutFile, default=None, metavar="FILE.yaml",
                   help="write ROS camera_info YAML")
    p.add_argument("--opencv", type=OutFile, default=None, metavar="FILE.yml",
                   help="write OpenCV FileStorage YAML")
    p.add_argument("--params", type=InPath, default=None, metavar="FILE",
                   help="ROS 2 params file with a projection_node (needs --params-out)")
    p.add_argument("--params-out", type=OutFile, default=None, metavar="FILE",
                   help="where to write FILE with projection_node's K and D replaced")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--lenient", action="store_true",
                   help="ignore unknown keys of the params file with a warning, as the deployed "
                        "nodes do (default: an unknown key is an error, as in params check)")
    p.set_defaults(func=run, _parser=p)


def image_files(pattern: str) -> list[Path]:
    """The files of ``--images``: a glob (sorted) or every image of a folder."""
    path = Path(pattern)
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    else:
        files = sorted(Path(f) for f in glob.glob(pattern, recursive=True) if Path(f).is_file())
    if not files:
        raise CalibrationInputError(f"--images {pattern!r}: no image files match")
    return files


def _report(res: IntrinsicsResult) -> str:
    cam = res.camera
    lines = [
        f"{res.board.spec} ({res.board.square:g} m), model {res.model}, image {cam.width}x{cam.height}, "
        f"{len(res.per_view)} views used",
        f"RMS reprojection error {res.rms:.4f} px; worst view {res.worst_view} ({res.per_view[res.worst_view]:.3f} px)",
        f"fx {cam.fx:.3f}  fy {cam.fy:.3f}  cx {cam.cx:.3f}  cy {cam.cy:.3f}"
        + ("" if res.std is None else "   (1 sigma: " + ", ".join(f"{k} {v:.2f}" for k, v in res.std.items()) + ")"),
        "D " + " ".join(f"{d:.6g}" for d in cam.D),
        "",
        "per view (px):",
    ]
    width = max(len(n) for n in res.per_view)
    for n, e in res.per_view.items():
        lines.append(f"  {n:<{width}} {e:7.3f} " + "#" * min(40, int(round(e * 20))))
    if res.rejected:
        lines.append("rejected:")
        lines.extend(f"  {n}: {why}" for n, why in res.rejected.items())
    cov = res.coverage
    lines.append(f"coverage ({cov.n_samples} samples):")
    for k, v in cov.as_dict().items():
        lines.append(f"  {k:<5} {v:5.2f} [{'#' * int(round(v * 20)):<20}]")
    lines.append("good enough" if cov.good_enough else
                 "not good enough yet: move the board to the edges, closer/farther and tilted")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench calibrate intrinsics``; returns the exit code."""
    if (args.params is None) != (args.params_out is None):
        args._parser.error("--params and --params-out go together")
    board = Board.parse(args.board, square=args.square, marker=args.marker)  # BoardError: exit 2
    files = image_files(args.images)
    params_file = None
    if args.params is not None:  # read it before the work: a bad file is exit 2 up front
        from ..params import ParamsFile

        if args.model != "plumb_bob":
            raise CalibrationInputError(
                f"--params: projection_node only takes 5 plumb_bob coefficients; "
                f"--model {args.model} cannot be written there"
            )
        params_file = ParamsFile.load(args.params)
        if not params_file.namespaces_with("projection_node"):
            raise CalibrationInputError(f"{args.params}: no projection_node in the file")
    try:
        res = calibrate_intrinsics(
            files, board, model=args.model, fix_aspect=args.fix_aspect,
            zero_tangent=args.zero_tangent, camera_name=args.name, progress=not args.quiet,
        )  # fmt: skip
    except CalibrationError as exc:
        print(f"workbench calibrate intrinsics: cannot calibrate: {exc}", file=sys.stderr)
        return 1
    written = write_outputs(res, args, params_file)
    if args.json:
        doc = res.to_json()
        doc["written"] = [str(p) for p in written]
        print(json.dumps(doc, indent=2))
    else:
        print(_report(res))
        for p in written:
            print(f"wrote {p}")
    return 0


def write_outputs(res: IntrinsicsResult, args: argparse.Namespace, params_file=None) -> list[Path]:
    """Write the files asked for; every file atomically. Returns the paths written."""

    new_params = None
    if params_file is not None:  # build everything before writing anything
        from ..params import ProjectionParams, projection_params_from_camera

        new_params = params_file
        for ns in params_file.namespaces_with("projection_node"):  # K and D only, per namespace
            base = params_file.node_params(ProjectionParams, ns, lenient=args.lenient)
            new_params = new_params.apply(projection_params_from_camera(res.camera, base=base), ns)
    from ..io.atomic import FileSet
    from ..io.calibration import camera_info_text, opencv_yaml_text

    files: list[tuple[Path, str]] = []
    if args.out is not None:
        files.append((Path(args.out), camera_info_text(res.camera)))
    if args.opencv is not None:
        extra = {
            "nframes": len(res.per_view),
            "board": res.board.spec,
            "square_size": res.board.square,
            "avg_reprojection_error": res.rms,
            "per_view_reprojection_errors": [res.per_view[n] for n in res.per_view],
        }
        if res.board.marker is not None:
            extra["marker_size"] = res.board.marker
        files.append((Path(args.opencv), opencv_yaml_text(res.camera, extra=extra)))
    if new_params is not None:
        files.append((Path(args.params_out), new_params.text))
    with FileSet() as fs:  # all the files or none; a replaced params file is backed up
        for path, text in files:
            fs.add(path, text, backup=new_params is not None and path == Path(args.params_out))
    return [p for p, _ in files]
