"""Tracking runs for the demo and notebook 07: sequences, trackers from the node params, scores.

A :class:`Sequence2D` holds per frame the detections ``x1, y1, x2, y2, score, class_id``
(an ``(N, 6)`` array) and the truth (track ids, boxes, class ids): built from a MOT
challenge det/gt pair (:func:`sequence_from_mot`) or from a generated recording's 2D
detections and true 2D boxes (:func:`sequence_from_recording`). A :class:`Sequence3D`
holds per frame the boxes to track (LiDAR clusters, labelled clusters) and the truth
boxes (``track_id`` = identity).

:func:`tracker_2d` / :func:`tracker_3d` build the trackers from the deployed node
schemas (:class:`~workbench.params.schema.Tracker2DParams`,
:class:`~workbench.params.schema.Tracker3DClustersParams`): ``"sort"`` is SORT with its
published settings, ``"deepsort"`` deep_sort's tracker with the node's keys (no
appearance unless an encoder is given: every appearance distance 0), ``"deployed"`` the
deployed 3D tracker with its defects, ``"improved"`` :class:`~workbench.track.Tracker3D`
with the node's ``max_age`` / ``n_init``. :func:`score_tracks_2d` scores 2D tracks as
py-motmetrics (IoU distance) and TrackEval's HOTA; 3D tracks are scored by
:func:`~workbench.track.evaluate_tracks_3d`. :func:`sweep_max_age_n_init` runs a grid of
``max_age`` x ``n_init`` for the heat map.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..assign import gated_assignment
from ..errors import ShapeError, WorkbenchError
from ..geometry import iou_xyxy
from ..types import Box3D
from .deepsort2d import DeepSort
from .evaluate3d import evaluate_tracks_3d
from .metrics import MotFrame, hota_from_similarity, iou_distances, score_frames
from .sort import COLUMNS as COLUMNS_2D
from .sort import Sort
from .tracker3d import DeployedTracker3D, Tracker3D

__all__ = ["KINDS_2D", "KINDS_3D", "SORT_PUBLISHED", "Sequence2D", "Sequence3D",
           "compare_trackers_2d", "evaluate_3d", "run_2d", "run_3d", "score_tracks_2d",
           "sequence_from_mot",
           "sequence_from_recording", "sweep_max_age_n_init", "tracker_2d", "tracker_3d",
           "truth_3d_frames"]  # fmt: skip

KINDS_2D = ("sort", "deepsort", "bytetrack", "ocsort")
KINDS_3D = ("deployed", "improved")
SORT_PUBLISHED = {"max_age": 1, "min_hits": 3, "iou_threshold": 0.3}
"""SORT's published settings (Bewley et al. 2016)."""
_ID, _CLS = COLUMNS_2D.index("track_id"), COLUMNS_2D.index("class_id")


@dataclass
class Sequence2D:
    """Per frame: detections ``(N, 6)`` ``x1 y1 x2 y2 score class_id`` and the truth.

    Attributes
    ----------
    dets : list of (N, 6) float ndarray
    truth_ids : list of (M,) int ndarray
    truth_xyxy : list of (M, 4) float ndarray
    truth_classes : list of (M,) int ndarray
        Class ids (index into ``names``; -1 unknown).
    names : tuple of str
        Class names of the ids.
    images : list of Path or None
        Each frame's image (for drawing), when known.
    name : str
    """

    dets: list[np.ndarray]
    truth_ids: list[np.ndarray]
    truth_xyxy: list[np.ndarray]
    truth_classes: list[np.ndarray]
    names: tuple[str, ...] = ()
    images: list[Path | None] = field(default_factory=list)
    name: str = ""

    def __post_init__(self) -> None:
        n = len(self.dets)
        for key in ("truth_ids", "truth_xyxy", "truth_classes"):
            if len(getattr(self, key)) != n:
                raise ShapeError(f"Sequence2D {self.name}: {len(getattr(self, key))} frames of "
                                 f"{key} but {n} of dets")  # fmt: skip

    def __len__(self) -> int:
        return len(self.dets)


@dataclass
class Sequence3D:
    """Per frame: the boxes to track and the truth boxes (``track_id`` = identity)."""

    dets: list[list[Box3D]]
    truth: list[list[Box3D]]
    name: str = ""

    def __post_init__(self) -> None:
        if len(self.dets) != len(self.truth):
            raise ShapeError(f"Sequence3D {self.name}: {len(self.dets)} frames of boxes but "
                             f"{len(self.truth)} truth frames")  # fmt: skip

    def __len__(self) -> int:
        return len(self.dets)


def sequence_from_mot(det: str | Path, gt: str | Path | None = None, *,
                      min_score: float | None = None) -> Sequence2D:  # fmt: skip
    """A MOT challenge sequence: ``det.txt`` (every frame 1..last) and ``gt.txt`` (conf 0 rows
    dropped, as the scoring does). Without ``gt`` the truth frames are empty."""
    from ..io.mot import read_mot

    tab = read_mot(det)
    gtab = read_mot(gt).considered() if gt is not None else None
    n = max(int(tab.frames.max()) if len(tab) else 0,
            int(gtab.frames.max()) if gtab is not None and len(gtab) else 0)  # fmt: skip
    rows = np.column_stack([tab.xyxy, tab.conf, np.zeros(len(tab))])
    if min_score is not None:
        keep = tab.conf >= min_score
        rows, frames = rows[keep], tab.frames[keep]
    else:
        frames = tab.frames
    dets = _split(frames, rows, n)
    if gtab is None:
        empty = [np.zeros(0, np.int64)] * n
        return Sequence2D(dets, empty, [np.zeros((0, 4))] * n, empty, ("person",),
                          name=Path(det).parent.name)  # fmt: skip
    ids = _split(gtab.frames, gtab.ids.astype(np.int64), n)
    xyxy = _split(gtab.frames, gtab.xyxy, n)
    return Sequence2D(dets, ids, xyxy, [np.zeros(len(i), np.int64) for i in ids], ("person",),
                      name=Path(det).parent.name)  # fmt: skip


def _split(frames: np.ndarray, rows: np.ndarray, n: int) -> list[np.ndarray]:
    order = np.argsort(frames, kind="stable")
    bounds = np.searchsorted(frames[order], np.arange(1, n + 2))
    rows = rows[order]
    return [rows[bounds[k]:bounds[k + 1]] for k in range(n)]


def sequence_from_recording(rec, cam_frames, detector: str = "simulated", conf: float = 0.0,
                            min_pixels: int = 0) -> Sequence2D:  # fmt: skip
    """A generated recording's 2D detections (``run_camera_chain`` frames, scores above
    ``conf``) and its true visible 2D boxes (``ground_truth.json`` ``boxes_2d``; boxes with
    fewer than ``min_pixels`` visible pixels left out)."""
    from ..evaluate import truth_from_boxes_2d

    dets, ids, xyxy, cls, images = [], [], [], [], []
    names: tuple[str, ...] = ()
    for f in cam_frames:
        d = f.detections[detector]
        d = d.select(d.scores > conf)
        names = names or tuple(d.names)
        dets.append(np.column_stack([d.xyxy, d.scores, d.class_ids]).reshape(-1, 6))
        entry = [b for b in rec.gt_entry(f.index).get("boxes_2d", []) if b.get("box") is not None]
        truth, n_pixels = truth_from_boxes_2d(entry, list(d.names))
        keep = n_pixels >= min_pixels
        ids.append(np.array([int(b["track_id"]) for b in entry], dtype=np.int64)[keep])
        xyxy.append(truth.xyxy[keep].reshape(-1, 4))
        cls.append(truth.class_ids[keep].astype(np.int64))
        images.append(rec.root / f.image if f.image else None)
    return Sequence2D(dets, ids, xyxy, cls, names, images, name=f"{rec.root.name} ({detector})")


def truth_3d_frames(rec, indices: Sequence[int] | None = None, min_points: int = 10) -> list[list[Box3D]]:
    """A recording's truth boxes per frame, the objects hit by at least ``min_points`` LiDAR
    points (the ones a LiDAR tracker can see; ``ground_truth.json`` ``n_points``)."""
    out = []
    for i in range(len(rec)) if indices is None else indices:
        entry = rec.gt_entry(i).get("boxes", [])
        gt = rec.ground_truth(i)
        if len(entry) != len(gt):
            raise ShapeError(f"{rec.root}: frame {i} has {len(gt)} truth boxes but {len(entry)} "
                             "ground_truth.json entries")  # fmt: skip
        out.append([g for g, e in zip(gt, entry, strict=True)
                    if int(e.get("n_points", min_points)) >= min_points])  # fmt: skip
    return out


def _values(params, keys: Sequence[str]) -> dict:
    return {k: getattr(params, k) for k in keys}


def tracker_2d(kind: str = "deepsort", params=None, *, encoder=None, **overrides):
    """A 2D tracker: ``"sort"`` (SORT's published settings), ``"deepsort"`` (deep_sort's
    tracker with ``tracker_2d_node``'s keys from ``params``, a
    :class:`~workbench.params.schema.Tracker2DParams`; its defaults when None),
    ``"bytetrack"`` or ``"ocsort"`` (``params`` a
    :class:`~workbench.params.trackers.ByteTrackParams` / ``OCSortParams``).

    ``overrides`` replace settings (``max_age``, ``n_init``... for DeepSORT, validated by the
    schema; ``max_age``, ``min_hits``, ``iou_threshold`` for SORT)."""
    if kind == "sort":
        return Sort(**{**SORT_PUBLISHED, **overrides})
    if kind in ("bytetrack", "ocsort"):
        from ..params.trackers import TRACKER_SCHEMAS

        schema = TRACKER_SCHEMAS[kind]
        p = params if params is not None else schema()
        if not isinstance(p, schema):
            raise WorkbenchError(f"tracker_2d {kind}: params must be a {schema.__name__}, got "
                                 f"{type(p).__name__}")
        if overrides:
            p = replace(p, **overrides)  # ParamsError: a value the schema refuses
        if kind == "bytetrack":
            from .bytetrack import ByteTrack

            return ByteTrack(**p.tracker_kwargs())
        from .ocsort import OCSort

        return OCSort(**p.tracker_kwargs())
    if kind != "deepsort":
        raise WorkbenchError(f"tracker_2d: kind must be one of {KINDS_2D}, got {kind!r}")
    from ..params.schema import Tracker2DParams

    p = params if params is not None else Tracker2DParams()
    if overrides:
        p = replace(p, **overrides)
    return DeepSort(**_values(p, ("max_age", "n_init", "max_iou_distance", "metric",
                                  "matching_threshold", "budget")), encoder=encoder)  # fmt: skip


def tracker_3d(kind: str = "deployed", params=None, *, affinity: str = "centre",
               max_distance: float = 1.0, low_confidence: float | None = None,
               **overrides):  # fmt: skip
    """A 3D tracker from a 3D tracker node's params (``Tracker3DClustersParams`` or
    ``Tracker3DMatchesParams``; the clusters node's defaults when None).

    ``"deployed"``: :class:`~workbench.track.DeployedTracker3D` with the node's keys and its
    defects (yaw lost, class from the first hypothesis); ``"improved"``:
    :class:`~workbench.track.Tracker3D` (yaw kept, ``affinity`` / ``max_distance``, class
    voted) with the node's ``max_age`` and ``n_init``, coasting tracks output as the node
    does; ``low_confidence``: ByteTrack's two stages (see :class:`Tracker3D`).
    ``overrides`` replace node keys (validated by the schema)."""
    from ..params.schema import Tracker3DClustersParams

    p = params if params is not None else Tracker3DClustersParams()
    if overrides:
        p = replace(p, **overrides)
    if kind == "deployed":
        return DeployedTracker3D(**_values(p, ("max_iou_distance", "max_age", "n_init", "metric",
                                               "matching_threshold", "budget")))  # fmt: skip
    if kind == "improved":
        return Tracker3D(affinity, max_distance=max_distance, max_age=p.max_age,
                         n_init=max(int(p.n_init), 1), return_coasting=True,
                         low_confidence=low_confidence)  # fmt: skip
    raise WorkbenchError(f"tracker_3d: kind must be one of {KINDS_3D}, got {kind!r}")


def run_2d(tracker, seq: Sequence2D) -> tuple[list[np.ndarray], float]:
    """Every frame of ``seq`` through ``tracker``: the ``(K, 8)`` outputs and the compute ms."""
    t0 = time.perf_counter()
    out = [tracker.update(d) for d in seq.dets]
    return out, (time.perf_counter() - t0) * 1e3


def run_3d(tracker, seq: Sequence3D) -> tuple[list[np.ndarray], float]:
    """Every frame of ``seq`` through a 3D tracker: the ``(K, 11)`` outputs and the compute ms."""
    t0 = time.perf_counter()
    out = [tracker.update(d) for d in seq.dets]
    return out, (time.perf_counter() - t0) * 1e3


def score_tracks_2d(seq: Sequence2D, tracks: Sequence[np.ndarray], iou_threshold: float = 0.5) -> dict:
    """MOT scores of 2D tracks against the sequence's truth.

    Per frame the truth and the track boxes are compared with ``1 - IoU`` (pairs below
    ``iou_threshold`` may not match) and scored by
    :func:`~workbench.track.metrics.score_frames` (py-motmetrics' definitions); HOTA from
    the IoU (:func:`~workbench.track.metrics.hota_from_similarity`). ``class_kept``: the
    fraction of the matched track boxes (per-frame minimum-cost assignment at the same
    threshold) whose ``class_id`` is the truth's (NaN without pairs).

    Returns
    -------
    dict
        ``mota, motp, idf1, idp, idr, fp, fn, idsw, frag, mt, pt, ml, gt, frames, matches,
        idtp, idfp, idfn, hota, deta, assa, loca, class_kept, class_pairs, tracks`` (distinct
        track ids output).
    """
    if len(tracks) != len(seq):
        raise ShapeError(f"score_tracks_2d: {len(tracks)} track frames for a sequence of "
                         f"{len(seq)} frames")  # fmt: skip
    mot, sims = [], []
    kept = pairs = 0
    ids: set[int] = set()
    for gid, gbox, gcls, out in zip(seq.truth_ids, seq.truth_xyxy, seq.truth_classes, tracks,
                                    strict=True):  # fmt: skip
        out = np.asarray(out, dtype=np.float64).reshape(-1, len(COLUMNS_2D))
        hid = out[:, _ID].astype(np.int64)
        ids.update(hid.tolist())
        dist = iou_distances(gbox, out[:, :4], iou_threshold)
        mot.append(MotFrame(gid, hid, dist))
        sims.append(MotFrame(gid, hid, iou_xyxy(gbox, out[:, :4])))
        ok = np.isfinite(dist)
        if ok.any():
            good = np.array(gated_assignment(dist, ok, fill=2.0), dtype=np.int64).reshape(-1, 2)
            pairs += len(good)
            kept += int((gcls[good[:, 0]] == out[good[:, 1], _CLS].astype(np.int64)).sum())
    s = score_frames(mot).as_dict()
    h = hota_from_similarity(sims)
    s.update(hota=h.hota, deta=h.deta, assa=h.assa, loca=h.loca,
             class_kept=kept / pairs if pairs else None, class_pairs=pairs, tracks=len(ids))  # fmt: skip
    return s


def compare_trackers_2d(seq: Sequence2D, kinds: Sequence[str] = KINDS_2D, *,
                        params: dict | None = None, iou_threshold: float = 0.5) -> dict:
    """Every tracker of ``kinds`` over ``seq``, scored the same way (:func:`score_tracks_2d`).

    ``params``: kind -> its params (a schema instance; default each tracker's defaults, for
    ``deepsort`` the deployed ``tracker_2d_node``'s, motion only). Returns kind -> the scores
    plus ``ms`` (the tracking compute time).
    """
    out = {}
    for kind in kinds:
        trk = tracker_2d(kind, (params or {}).get(kind))
        tracks, ms = run_2d(trk, seq)
        out[kind] = {**score_tracks_2d(seq, tracks, iou_threshold), "ms": ms}
    return out


def evaluate_3d(seq: Sequence3D, tracks: Sequence[np.ndarray], labels: Sequence[str],
                max_distance: float = 1.0) -> dict:  # fmt: skip
    """:func:`~workbench.track.evaluate_tracks_3d` (centre distance) plus ``tracks`` (distinct
    ids output); NaN values become None (JSON-ready)."""
    s = evaluate_tracks_3d(seq.truth, tracks, max_distance, labels=labels)
    ids = {int(i) for t in tracks for i in np.asarray(t).reshape(-1, 11)[:, 7]}
    s["tracks"] = len(ids)
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in s.items()}


def sweep_max_age_n_init(make: Callable[[int, int], object], run: Callable, score: Callable,
                         max_ages: Sequence[int], n_inits: Sequence[int],
                         keys: Sequence[str] = ("mota", "idf1", "idsw"),
                         progress: bool = False) -> dict:  # fmt: skip
    """Scores over a grid of ``max_age`` x ``n_init``.

    Parameters
    ----------
    make : callable
        ``make(max_age, n_init) -> tracker``.
    run : callable
        ``run(tracker) -> list of outputs``.
    score : callable
        ``score(outputs) -> dict`` with ``keys``.

    Returns
    -------
    dict
        ``{"max_age": [...], "n_init": [...], key: (len(max_ages), len(n_inits)) ndarray ...}``.
    """
    from tqdm.auto import tqdm

    grid = {k: np.full((len(max_ages), len(n_inits)), np.nan) for k in keys}
    cells = [(i, j) for i in range(len(max_ages)) for j in range(len(n_inits))]
    for i, j in tqdm(cells, desc="sweep", unit="run", leave=False, disable=not progress):
        s = score(run(make(int(max_ages[i]), int(n_inits[j]))))
        for k in keys:
            grid[k][i, j] = np.nan if s[k] is None else s[k]
    return {"max_age": [int(a) for a in max_ages], "n_init": [int(n) for n in n_inits], **grid}
