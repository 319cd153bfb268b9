"""``workbench calibrate extrinsics``: LiDAR-camera extrinsics by target, points or refine.

    workbench calibrate extrinsics --method target RECORDING --board SPEC --square M
    workbench calibrate extrinsics --method points --pairs pairs.csv (RECORDING | --camera cam.yaml)
    workbench calibrate extrinsics --method refine (RECORDING --init "12 numbers" | --kitti TRAINING --frames 000001,000002)

``workbench calibrate pairs RECORDING --board SPEC --square M --out pairs.csv`` writes the
pairs file of the points method from the board views of a recording.

On KITTI the camera is image_2's (P2 with R0_rect) and ``T_cam_lidar`` is reported, and
``--init`` read, in the frame of ``Tr_velo_to_cam`` (the unrectified reference camera 0; the
start is KITTI's own calibration without ``--init``); the fixed ``R0_rect`` and P2 baseline are
applied to project into image_2. The refine adds the reflectance term (``--nid-weight``
"auto": 10 when every frame's cloud has an intensity field, else 0).

Exit 0 with a calibration; 1 when the data cannot give one, or when its uncertainty names an
axis poorly constrained (printed with what data would fix it; nothing is exported unless
``--force``); 2 on bad arguments or files. Progress bars go to stderr (``--quiet``: none), so
that stdout holds only the result (``--json``: JSON).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError
from .args import InPath, OutFolder, nonneg_float, nonneg_int, positive_float, seed

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "extrinsics", help="LiDAR-camera extrinsics (target, points or targetless refine)",
        description=__doc__.split("\n\n")[0])
    p.add_argument("recording", nargs="?", type=InPath, metavar="RECORDING", help="recording folder (pcl/ + image/)")
    p.add_argument("--method", required=True, choices=["target", "points", "refine"])
    p.add_argument("--kitti", type=InPath, metavar="TRAINING_DIR", help="KITTI object training folder")
    p.add_argument("--frames", help="comma-separated frames (KITTI ids, or recording pair "
                                    "indices; default all pairs)")
    p.add_argument("--camera", type=InPath, metavar="FILE.yaml",
                   help="camera_info YAML (default: the recording's camera_info.yaml)")
    p.add_argument("--init", metavar='"12 numbers"',
                   help="starting T_cam_lidar, row-major 3x4 (KITTI: default Tr_velo_to_cam)")
    p.add_argument("--board", help="board spec, e.g. chessboard:7x5 or charuco:5x7:DICT_6X6_250")
    p.add_argument("--square", type=positive_float, help="board square size, metres")
    p.add_argument("--marker", type=positive_float, help="ChArUco marker size, metres")
    p.add_argument("--margin", type=nonneg_float, help="white border around the pattern, metres "
                                                "(default one square)")
    p.add_argument("--pairs", type=InPath, metavar="FILE", help="points method: CSV (u,v,x,y,z) or JSON pairs")
    p.add_argument("--bootstrap", type=nonneg_int, default=20, help="refine: bootstrap repetitions")
    p.add_argument("--colour-edges", action="store_true",
                   help="refine: image edges of the strongest colour channel (rendered scenes "
                        "whose objects differ in colour more than in brightness)")
    p.add_argument("--across-weight", type=float, default=0.0, metavar="W",
                   help="refine: weight of the depth edges between scan lines (tops and bottoms "
                        "of objects; 0: not used)")
    p.add_argument("--intensity-factor", type=float, default=None, metavar="F",
                   help="refine: an intensity edge is a step of F noise sigmas (default 4; 6 "
                        "for a scan whose intensity has no texture)")
    p.add_argument("--nid-weight", default="auto", metavar="W|auto",
                   help="refine: weight of the reflectance term, the NID of LiDAR intensity "
                        "against image grey (default auto: 10 when every frame's cloud has "
                        "an intensity field, as KITTI's, whose translation edges alone do not "
                        "fix; else 0; 0: edges only, faster; generated scenes, whose "
                        "intensity has no texture: 0)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the refine's bootstrap")
    p.add_argument("--out", type=OutFolder, default=OutFolder("calibration"),
                   help="folder of the exported files (default calibration/; files there are "
                        "replaced only with --overwrite)")
    p.add_argument("--no-export", action="store_true", help="write no files")
    p.add_argument("--force", action="store_true",
                   help="export (and exit 0) even when an axis is poorly constrained")
    p.add_argument("--json", action="store_true", help="print JSON (stdout holds only it)")
    p.add_argument("--quiet", action="store_true", help="no progress bars (on stderr)")
    p.set_defaults(func=run)


def _nid_weight(text: str) -> float | None:
    """``--nid-weight``: ``auto`` (None) or a number >= 0."""
    if text.strip().lower() == "auto":
        return None
    try:
        w = float(text)
    except ValueError as exc:
        raise WorkbenchError(f"--nid-weight: expected a number >= 0 or auto, got {text!r}"
                             ) from exc
    if not (np.isfinite(w) and w >= 0):
        raise WorkbenchError(f"--nid-weight must be >= 0, got {text}")
    return w


#: ``--nid-weight auto`` on clouds that all have an intensity field.
AUTO_NID_WEIGHT = 10.0


def auto_nid_weight(frames) -> float:
    """The reflectance weight ``--nid-weight auto`` gives: 10 when every frame's cloud has an
    intensity field, else 0."""
    from ..types import Cloud

    has = [isinstance(c, Cloud) and "intensity" in c.fields for _, c in frames]
    return AUTO_NID_WEIGHT if has and all(has) else 0.0


def _parse_init(text: str) -> np.ndarray:
    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError as exc:
        raise WorkbenchError(f"--init: expected 12 numbers, got {text!r}") from exc
    if len(vals) != 12:
        raise WorkbenchError(f"--init: expected 12 numbers (row-major 3x4), got {len(vals)}")
    from ..geometry import check_transform

    return check_transform(np.vstack([np.reshape(vals, (3, 4)), [0, 0, 0, 1]]), "--init")


def _load(args):
    """(camera, frames [(image, cloud)], names, T_init, T_report_cam) from the arguments."""
    from ..geometry import invert_transform

    if args.kitti:
        from ..io.kitti import read_kitti_frame

        ids = [f.strip() for f in (args.frames or "").split(",") if f.strip()]
        if not ids:
            raise WorkbenchError("--kitti needs --frames, e.g. --frames 000001,000002")
        kf = [read_kitti_frame(args.kitti, i) for i in ids]
        Tr = np.vstack([kf[0].calib.Tr_velo_to_cam, [0, 0, 0, 1]])
        for f, i in zip(kf[1:], ids[1:], strict=False):
            if not np.allclose(f.calib.Tr_velo_to_cam, kf[0].calib.Tr_velo_to_cam) or \
                    not np.allclose(f.T_cam_lidar, kf[0].T_cam_lidar):
                raise WorkbenchError(f"--frames: frame {i} has another calibration than "
                                     f"{ids[0]}; calibrate frames of one calibration together")
        T_cam2_ref = kf[0].T_cam_lidar @ invert_transform(Tr)
        T_init_ref = _parse_init(args.init) if args.init else Tr
        camera = kf[0].camera
        if args.camera:
            from ..io.calibration import read_camera_info

            camera = read_camera_info(args.camera)
        return (camera, [(f.image, f.cloud) for f in kf], ids, T_cam2_ref @ T_init_ref,
                invert_transform(T_cam2_ref), "Tr_velo_to_cam (KITTI camera 0, unrectified)")
    from ..io.calibration import read_camera_info

    rec = None
    if args.recording:
        from ..io.recording import Recording

        rec = Recording.open(args.recording)
    cam_path = args.camera or (rec.camera_path if rec is not None else None)
    if cam_path is None:
        raise WorkbenchError("--camera FILE.yaml is needed (the recording has no "
                             "camera_info.yaml)" if rec is not None else
                             "--camera FILE.yaml is needed")
    camera = read_camera_info(cam_path)
    frames, names = [], []
    if rec is not None:
        pairing = rec.pair_frames()
        pairs = pairing.pairs
        if args.frames:
            try:
                pick = [int(v) for v in args.frames.split(",") if v.strip()]
            except ValueError as exc:
                raise WorkbenchError(f"--frames: expected pair indices, got {args.frames!r}"
                                     ) from exc
            bad = [k for k in pick if not 0 <= k < len(pairs)]
            if bad:
                raise WorkbenchError(f"--frames: {bad} out of range 0..{len(pairs) - 1}")
            pairs = [pairs[k] for k in pick]
        for ci, ii, _dt in pairs:
            frames.append((rec.image(ii), rec.cloud(ci)))
            names.append(rec.image_path(ii).name)
    T_init = _parse_init(args.init) if args.init else None
    return camera, frames, names, T_init, np.eye(4), "camera optical frame of --camera"


def run(args: argparse.Namespace) -> int:
    from ..camera.extrinsics import ExtrinsicsError, calibrate_extrinsics_points

    if not args.no_export:  # refused before the work, not after a long refine
        from ..io.extrinsics import check_export

        check_export(args.out, overwrite=args.overwrite, inputs=getattr(args, "_inputs", ()))
    camera, frames, names, T_init, T_report_cam, frame_desc = _load(args)
    try:
        if args.method == "points":
            if not args.pairs:
                raise WorkbenchError("--method points needs --pairs FILE (CSV u,v,x,y,z or JSON)")
            from ..io.extrinsics import read_correspondences

            uv, xyz = read_correspondences(args.pairs)
            T0 = None if T_init is None else T_init
            res = calibrate_extrinsics_points(uv, xyz, camera, T_init=T0,
                                              frame=Path(args.pairs).name)
        elif args.method == "target":
            if not args.board or not args.square:
                raise WorkbenchError("--method target needs --board SPEC and --square M")
            from ..camera.boards import Board
            from ..camera.extrinsics_target import calibrate_extrinsics_target

            board = Board.parse(args.board, square=args.square, marker=args.marker)
            res = calibrate_extrinsics_target(frames, board, camera, margin=args.margin,
                                              frame_names=names, progress=not args.quiet)
        else:
            if T_init is None:
                raise WorkbenchError("--method refine needs a starting guess: --init "
                                     "\"12 numbers\" (row-major 3x4 T_cam_lidar)")
            if not args.across_weight >= 0 or (args.intensity_factor is not None
                                              and not args.intensity_factor > 0):
                raise WorkbenchError("--across-weight must be >= 0 and --intensity-factor > 0, "
                                     f"got {args.across_weight} and {args.intensity_factor}")
            nid = _nid_weight(str(args.nid_weight))
            nid = auto_nid_weight(frames) if nid is None else nid
            from ..camera.extrinsics_refine import refine_extrinsics

            res = refine_extrinsics(frames, camera, T_init, frame_names=names,
                                    n_bootstrap=args.bootstrap, seed=args.seed,
                                    colour=args.colour_edges,
                                    across_weight=args.across_weight,
                                    nid_weight=nid, progress=not args.quiet,
                                    edge_kwargs=None if args.intensity_factor is None else
                                    {"intensity_factor": args.intensity_factor})
    except ExtrinsicsError as exc:
        print(f"workbench calibrate extrinsics: cannot calibrate: {exc}", file=sys.stderr)
        return 1
    res = res.in_frame(T_report_cam)
    from ..camera.extrinsics import constraint_advice

    advice = constraint_advice(res)
    accept = not advice or args.force
    out = res.to_dict()
    out["T_cam_lidar_frame"] = frame_desc
    if args.method == "refine":
        out["nid_weight"] = nid
    if "ms_per_frame" in res.details:
        out["ms_per_frame"] = res.details["ms_per_frame"]
    if advice:
        out["advice"] = advice
    if accept and not args.no_export:
        from ..io.extrinsics import export_extrinsics

        out["files"] = {k: str(v) for k, v in export_extrinsics(res, args.out, overwrite=args.overwrite,
                                                    inputs=getattr(args, "_inputs", ())).items()}
    out["exported"] = "files" in out
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(res.summary())
        print("T_cam_lidar (" + frame_desc + "):")
        print(np.array2string(res.T_cam_lidar, precision=6, suppress_small=True))
        for k, v in out.get("files", {}).items():
            print(f"wrote {k}: {v}")
    if advice:
        head = ("poorly constrained (exported anyway: --force)" if args.force else
                "poorly constrained: nothing exported (--force exports anyway)")
        print(f"workbench calibrate extrinsics: {head}; what would fix it:\n  "
              + "\n  ".join(advice), file=sys.stderr)
    return 0 if accept else 1
