"""``workbench track``: run a tracker over a MOT challenge detection file.

    workbench track --det det.txt --tracker sort [--max-age 1] [--min-hits 3]
        [--iou-threshold 0.3] [--min-score S] --out res.txt [--json]
    workbench track --det det.txt --tracker deepsort [--max-age 30] [--n-init 3]
        [--max-iou-distance 0.9] [--matching-threshold 0.2] [--budget 10]
        [--metric euclidean|cosine] [--motion-weight 0] [--output-box state|detection]
        [--images DIR [--encoder model.onnx]] --out res.txt [--json]
    workbench track --det det.txt --tracker bytetrack|ocsort [--param KEY=VALUE ...]
        --out res.txt [--json]

Reads the detections (``workbench.io.mot``), runs the tracker over every frame from 1 to
the last frame of the file (frames without detections included), and writes the tracks
as a MOT results file (``frame, id, x, y, w, h, -1, -1, -1, -1``). DeepSORT's defaults
are the deployed ``tracker_2d_node``'s values. With ``--images`` (a MOT ``img1/``
folder, frames ``NNNNNN.jpg``) DeepSORT uses appearance: the HSV colour histogram of
each crop, or the ONNX re-identification model of ``--encoder``; a frame whose image
is missing is tracked by motion only and counted. ``--json`` prints ``{"frames",
"tracks", "rows", "ms", "skipped_nan", ...}`` with ``ms`` the tracking compute time
(file reading and writing excluded; with ``--images`` image decoding excluded, the
encoder included). ByteTrack's and OC-SORT's keys (``--param``) are their schemas'
(:mod:`workbench.params.trackers`: names, ranges, a did-you-mean for a misspelt key); both
read the confidences as scores in [0, 1] and refuse a file with one outside, naming its frame.
Exit 2 with one line on a bad file or argument.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError
from .args import InPath, OutFile, count, finite, nonneg_float, nonneg_int, probability

__all__ = ["DEEPSORT_DEFAULTS", "SORT_DEFAULTS", "make_tracker", "register", "run", "track_table",
           "tracker_params"]

SORT_DEFAULTS = {"max_age": 1, "min_hits": 3, "iou_threshold": 0.3}
"""SORT's published settings."""
DEEPSORT_DEFAULTS = {"max_age": 30, "n_init": 3, "max_iou_distance": 0.9, "matching_threshold": 0.2,
                     "budget": 10, "metric": "euclidean", "motion_weight": 0.0,
                     "output_box": "state"}  # fmt: skip
"""The deployed ``tracker_2d_node``'s values (../shared/reference/ai4di/launch_params.yaml), and
deep_sort's cascade cost (``motion_weight`` 0) and output box (the filtered state)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``track`` sub-command."""
    p = sub.add_parser(
        "track",
        help="track the detections of a MOT txt file (SORT, DeepSORT, ByteTrack, OC-SORT)",
        description="Run SORT, DeepSORT, ByteTrack or OC-SORT over a MOT challenge det.txt and "
        "write the tracks as MOT txt.",
    )
    p.add_argument("--det", type=InPath, required=True, help="MOT detections (det.txt)")
    p.add_argument("--tracker", choices=("sort", "deepsort", "bytetrack", "ocsort"),
                   default="sort", help="tracker (default sort)")  # fmt: skip
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="bytetrack, ocsort: a key of the tracker's schema (repeatable), e.g. "
                   "track_activation_threshold=0.6, det_thresh=0.6, use_byte=true")
    p.add_argument("--max-age", type=nonneg_int, default=None,
                   help="frames a track may go unmatched (sort 1, deepsort 30)")  # fmt: skip
    p.add_argument("--min-hits", type=nonneg_int, default=None, help="sort: matches before a track is output (3)")
    p.add_argument("--iou-threshold", type=probability, default=None, help="sort: minimum match IoU (0.3)")
    p.add_argument("--n-init", type=count, default=None, help="deepsort: hits to confirm a track (3)")
    p.add_argument("--max-iou-distance", type=probability, default=None,
                   help="deepsort: largest 1 - IoU of a match (0.9)")  # fmt: skip
    p.add_argument("--matching-threshold", type=nonneg_float, default=None,
                   help="deepsort: largest appearance distance of a match (0.2)")  # fmt: skip
    p.add_argument("--budget", type=count, default=None,
                   help="deepsort: appearance samples kept per track (10)")  # fmt: skip
    p.add_argument("--metric", choices=("euclidean", "cosine"), default=None,
                   help="deepsort: appearance distance (euclidean)")  # fmt: skip
    p.add_argument("--motion-weight", type=probability, default=None,
                   help="deepsort: the paper's lambda, weight of the Mahalanobis distance in the "
                        "cascade cost (0: deep_sort's, appearance only)")  # fmt: skip
    p.add_argument("--output-box", choices=("state", "detection"), default=None,
                   help="deepsort: box of a matched track: filtered state (default) or detection")  # fmt: skip
    p.add_argument("--images", type=InPath, default=None,
                   help="deepsort: folder of the frames NNNNNN.jpg (MOT img1/) for appearance")  # fmt: skip
    p.add_argument("--encoder", type=InPath, default=None,
                   help="deepsort: ONNX re-identification model (default: HSV colour histograms)")  # fmt: skip
    p.add_argument("--min-score", type=finite, default=None,
                   help="drop detections with conf below this (default: keep all)")
    p.add_argument("--out", type=OutFile, required=True, help="MOT results file to write")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def make_tracker(tracker: str = "sort", encoder=None, **options):
    """A :class:`~workbench.track.Sort` or :class:`~workbench.track.deepsort2d.DeepSort`.

    ``options`` are the tracker's keywords (missing ones take :data:`SORT_DEFAULTS` /
    :data:`DEEPSORT_DEFAULTS`); a keyword of the other tracker raises WorkbenchError.
    """
    from ..track.deepsort2d import DeepSort
    from ..track.sort import Sort

    if tracker in ("bytetrack", "ocsort"):
        from ..track import runs

        given = sorted(k for k, v in options.items() if v is not None and k != "params")
        if given:
            flags = ", ".join("--" + k.replace("_", "-") for k in given)
            raise WorkbenchError(f"{flags}: not an option of --tracker {tracker} (give its "
                                 "keys with --param KEY=VALUE)")
        if encoder is not None:
            raise WorkbenchError("--images / --encoder: appearance is used by --tracker "
                                 "deepsort only")
        return runs.tracker_2d(tracker, tracker_params(tracker, options.get("params") or {}))
    options.pop("params", None)
    if tracker not in ("sort", "deepsort"):
        raise WorkbenchError(f"tracker must be one of sort, deepsort, bytetrack, ocsort, got "
                             f"{tracker!r}")
    defaults = SORT_DEFAULTS if tracker == "sort" else DEEPSORT_DEFAULTS
    given = {k: v for k, v in options.items() if v is not None}
    wrong = sorted(set(given) - set(defaults))
    if wrong:
        flags = ", ".join("--" + k.replace("_", "-") for k in wrong)
        raise WorkbenchError(f"{flags}: not an option of --tracker {tracker} "
                             f"(its options: {', '.join(defaults)})")  # fmt: skip
    opts = {**defaults, **given}
    if opts["max_age"] < 0:
        raise WorkbenchError(f"--max-age must be >= 0, got {opts['max_age']}")
    if tracker == "sort":
        if opts["min_hits"] < 0:
            raise WorkbenchError(f"--min-hits must be >= 0, got {opts['min_hits']}")
        if not 0.0 <= opts["iou_threshold"] <= 1.0:
            raise WorkbenchError(f"--iou-threshold must be in [0, 1], got {opts['iou_threshold']}")
        if encoder is not None:
            raise WorkbenchError("--images / --encoder: appearance is used by --tracker deepsort only")
        return Sort(**opts)
    if opts["n_init"] < 1:
        raise WorkbenchError(f"--n-init must be >= 1 (hits to confirm a track), got "
                             f"{opts['n_init']}")
    if not 0.0 <= opts["max_iou_distance"] <= 1.0:
        raise WorkbenchError(f"--max-iou-distance must be in [0, 1], got {opts['max_iou_distance']}")
    if not opts["matching_threshold"] >= 0.0:
        raise WorkbenchError(f"--matching-threshold must be >= 0, got {opts['matching_threshold']}")
    if opts["budget"] is not None and opts["budget"] < 1:
        raise WorkbenchError(f"--budget must be >= 1, got {opts['budget']}")
    if not 0.0 <= opts["motion_weight"] <= 1.0:
        raise WorkbenchError(f"--motion-weight must be in [0, 1], got {opts['motion_weight']}")
    return DeepSort(encoder=encoder, **opts)


def tracker_params(tracker: str, values: dict):
    """The schema of ``tracker`` (bytetrack, ocsort) with ``values`` (text values read as
    the key's type); a ParamsError names a key or value the schema refuses."""
    from ..params.trackers import TRACKER_SCHEMAS

    schema = TRACKER_SCHEMAS[tracker]
    return schema.from_dict({k: _typed(schema, k, v) for k, v in values.items()})


def _typed(schema, key: str, text):
    """``text`` as the type of ``key`` (left as it is for an unknown key: the schema names it)."""
    from ..params.schema import specs

    if not isinstance(text, str):
        return text
    spec = next((x for x in specs(schema) if key in (x.name, x.field)), None)
    if spec is None:
        return text
    try:
        if spec.type is bool:
            low = text.strip().lower()
            if low not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            return low in ("true", "1", "yes")
        if spec.type is int:
            return int(text)
        if spec.type is float:
            return float(text)
    except ValueError:
        raise WorkbenchError(f"--param {key}={text}: expected a {spec.type.__name__}") from None
    return text


def _key_values(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise WorkbenchError(f"--param {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def track_table(table, *, tracker: str = "sort", images: Path | None = None, encoder=None,
                **options):  # fmt: skip
    """Run a tracker over every frame of a detection :class:`~workbench.io.mot.MotTable`.

    Parameters
    ----------
    tracker : {"sort", "deepsort"}
    images : Path, optional
        Folder of the frames ``NNNNNN.jpg`` (DeepSORT appearance, with ``encoder``).
    encoder : callable, optional
        ``encoder(image, boxes) -> (N, d)``; default with ``images`` the HSV colour histogram.
    **options
        The tracker's keywords (``max_age``, ``min_hits``, ``iou_threshold`` for SORT;
        ``max_age``, ``n_init``, ``max_iou_distance``, ``matching_threshold``, ``budget``,
        ``metric``, ``motion_weight``, ``output_box`` for DeepSORT).

    Returns
    -------
    (results, summary)
        ``results`` a MotTable of the tracks (conf -1, xyz -1); ``summary`` a dict with
        ``frames``, ``tracks``, ``rows``, ``ms`` (compute time), ``skipped_nan`` and for
        DeepSORT ``skipped_degenerate`` (boxes of width or height <= 0) and, with
        images, ``missing_images``.
    """
    from ..io.mot import MotTable
    from ..track.sort import COLUMNS

    if images is not None and encoder is None:
        from ..track.appearance import ColorHistogramEncoder

        encoder = ColorHistogramEncoder()
    if images is not None and not Path(images).is_dir():
        raise WorkbenchError(f"{images}: images folder not found")
    trk = make_tracker(tracker, encoder=encoder if images is not None else None, **options)
    tid = COLUMNS.index("track_id")
    n_frames = int(table.frames.max()) if len(table) else 0
    order = np.argsort(table.frames, kind="stable")
    dets = np.concatenate([table.xyxy, table.conf[:, None]], axis=1)[order]
    bounds = np.searchsorted(table.frames[order], np.arange(1, n_frames + 2))
    out, ms, missing = [], 0.0, 0
    if images is None:
        t0 = time.perf_counter()
        for k in range(n_frames):
            try:
                out.append(trk.update(dets[bounds[k]:bounds[k + 1]]))
            except WorkbenchError as exc:  # a score outside [0, 1]: name the frame
                raise WorkbenchError(f"frame {k + 1}: {exc}") from None
        ms = (time.perf_counter() - t0) * 1e3
    else:
        from tqdm.auto import tqdm

        from ..detect.onnx_runner import read_image

        for k in tqdm(range(n_frames), desc="track", unit="frame", leave=False):
            path = Path(images) / f"{k + 1:06d}.jpg"
            img = read_image(path) if path.is_file() else None
            missing += img is None
            t0 = time.perf_counter()
            out.append(trk.update(dets[bounds[k]:bounds[k + 1]], image=img))
            ms += (time.perf_counter() - t0) * 1e3
        if n_frames and missing == n_frames:
            raise WorkbenchError(f"{images}: holds none of the frames 000001.jpg .. "
                                 f"{n_frames:06d}.jpg of the detections; expected a MOT img1/ "
                                 f"folder (appearance would never be used)")
    frames = np.concatenate([np.full(len(o), k + 1) for k, o in enumerate(out)] or [np.zeros(0)])
    rows = np.concatenate(out) if out else np.zeros((0, 8))
    res = MotTable(frames=frames.astype(np.int64), ids=rows[:, tid].astype(np.int64),
                   tlwh=np.concatenate([rows[:, :2], rows[:, 2:4] - rows[:, :2]], axis=1),
                   conf=np.full(len(rows), -1.0), xyz=np.full((len(rows), 3), -1.0))  # fmt: skip
    summary = {"tracker": tracker, "frames": n_frames, "tracks": int(len(np.unique(res.ids))),
               "rows": int(len(res)), "ms": ms, "skipped_nan": trk.skipped_nan}  # fmt: skip
    if tracker == "deepsort":
        summary["skipped_degenerate"] = trk.skipped_degenerate
    if images is not None:
        summary["missing_images"] = int(missing)
    return res, summary


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench track``; returns the exit code."""
    from ..io.mot import read_mot, write_mot

    params = _key_values(args.param)
    if params and args.tracker not in ("bytetrack", "ocsort"):
        raise WorkbenchError(f"--param: for --tracker bytetrack or ocsort (--tracker "
                             f"{args.tracker} has its own flags)")
    options = {"max_age": args.max_age, "min_hits": args.min_hits, "iou_threshold": args.iou_threshold,
               "n_init": args.n_init, "max_iou_distance": args.max_iou_distance,
               "matching_threshold": args.matching_threshold, "budget": args.budget,
               "metric": args.metric, "motion_weight": args.motion_weight,
               "output_box": args.output_box, "params": params}  # fmt: skip
    encoder = None
    if args.encoder is not None:
        if args.images is None:
            raise WorkbenchError("--encoder needs --images (the frames to encode)")
        from ..track.appearance import OnnxEncoder

        encoder = OnnxEncoder(args.encoder)
    if args.images is not None and args.tracker != "deepsort":
        raise WorkbenchError("--images / --encoder: appearance is used by --tracker deepsort only")
    make_tracker(args.tracker, **options)  # checks the options before reading the file
    table = read_mot(args.det)
    if args.min_score is not None:
        table = table.select(table.conf >= args.min_score)
    res, summary = track_table(table, tracker=args.tracker, images=args.images, encoder=encoder,
                               **options)  # fmt: skip
    write_mot(args.out, res)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['frames']} frames, {summary['tracks']} tracks, {summary['rows']} rows, "
              f"{summary['ms']:.1f} ms -> {args.out}")  # fmt: skip
    return 0
