"""Label transfer scored against ground truth: precision, recall, F1, the confusion matrix.

The matcher gives each 3D cluster the class of a 2D detection (or leaves it ``"Unknown"``).
Whether that class is right is decided against the truth 3D boxes of the frame:

**The truth of a cluster.** Clusters and truth boxes are matched one-to-one by BEV IoU
(:func:`workbench.evaluate.match_boxes`, ``iou_threshold``, 0.3 by default): a matched
cluster is the *object cluster* of that truth object. An unmatched cluster whose centre lies
in the footprint of a truth box grown by ``margin`` (0.25 m) on every side is a *fragment*
of that object (the LiDAR chain split it, or saw only part of it); any other cluster is
*background*. A cluster's truth class is its object's class, ``"background"`` otherwise.

**Counts.** A cluster is *labelled* when its label is not ``"Unknown"``; its label is
compared with the truth class after ``label_map`` (detector name -> truth name, e.g. COCO
``car`` -> KITTI ``Car``; unmapped names compare as they are).

* TP: an object cluster whose label is its object's class.
* FP: a labelled cluster (object cluster, fragment or background) whose label is not its
  truth class.
* FN: an object cluster of a *visible* truth object (seen in the image) that is not a TP
  (left ``"Unknown"`` or labelled with another class).
* A labelled fragment with the right class is neither a TP nor an FP (it is counted in
  ``fragments_correct``); clusters of *ignored* truth objects (too few points, classes not
  scored) count nowhere.

``precision = TP / (TP + FP)``, ``recall = TP / (TP + FN)``: recall is over the truth
objects that the LiDAR chain found *and* the camera sees, i.e. it measures the label
transfer, not the clustering. ``end_to_end_recall = TP / visible objects`` also counts the
visible objects the LiDAR chain missed. A wrong label on an object cluster is both an FP
and an FN (micro-averaged multi-class scoring).

**Confusion matrix.** Over every cluster not ignored: rows the truth class (the truth
classes and ``"background"``), columns the transferred label after ``label_map`` (the
labels seen and ``"Unknown"``). Clusters outside the camera's view land in ``"Unknown"``.

:func:`sweep_tresh` re-runs only the matcher over cached projections and detections
(:class:`FusionCase`), for the deployed and the Hungarian matcher;
:func:`extrinsic_error_sweep` re-projects with a rotated extrinsic
(:func:`rotate_extrinsic`) and scores again.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ShapeError, WorkbenchError
from ..types import Box3D, Detections2D

__all__ = [
    "FusionCase",
    "LabelFrameEval",
    "best_tresh",
    "cluster_truth",
    "extrinsic_error_sweep",
    "label_frame",
    "rotate_extrinsic",
    "score_labels",
    "summarize_labels",
    "sweep_tresh",
]

UNKNOWN = "Unknown"
BACKGROUND = "background"


def cluster_truth(
    boxes: Sequence[Box3D], gt: Sequence[Box3D], iou_threshold: float = 0.3,
    margin: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """The truth object of each cluster and how it was found (see the module doc).

    Parameters
    ----------
    boxes : list of Box3D
        The clusters.
    gt : list of Box3D
        The truth boxes, same frame.
    iou_threshold : float
        BEV IoU of a one-to-one match.
    margin : float
        Metres the truth footprints grow by for a fragment's centre.

    Returns
    -------
    truth : (N,) int64 ndarray
        Index into ``gt``, -1 for background.
    kind : (N,) ndarray of str
        ``"object"``, ``"fragment"`` or ``"background"``.

    Examples
    --------
    >>> gt = [Box3D([5, 0, 0], [1, 1, 1], label="box")]
    >>> t, k = cluster_truth([Box3D([5, 0, 0], [1, 1, 1]), Box3D([5.6, 0, 0], [0.2, 0.2, 0.2]),
    ...                       Box3D([9, 0, 0], [1, 1, 1])], gt)
    >>> t.tolist(), k.tolist()
    ([0, 0, -1], ['object', 'fragment', 'background'])
    """
    from ..evaluate import match_boxes

    boxes, gt = list(boxes), list(gt)
    n = len(boxes)
    truth = np.full(n, -1, np.int64)
    kind = np.array([BACKGROUND] * n, dtype=object)
    for p, g, _ in match_boxes(boxes, gt, iou_threshold):
        truth[p], kind[p] = g, "object"
    rest = np.flatnonzero(truth < 0)
    if len(rest) and gt:
        c = np.array([boxes[i].center[:2] for i in rest], dtype=np.float64).reshape(-1, 2)
        gc = np.array([g.center[:2] for g in gt], dtype=np.float64)
        yaw = np.array([g.yaw for g in gt], dtype=np.float64)
        half = np.array([g.size[:2] for g in gt], dtype=np.float64) / 2.0 + margin
        d = c[:, None, :] - gc[None]
        cs, sn = np.cos(yaw)[None], np.sin(yaw)[None]
        lx = cs * d[..., 0] + sn * d[..., 1]
        ly = -sn * d[..., 0] + cs * d[..., 1]
        inside = (np.abs(lx) <= half[None, :, 0]) & (np.abs(ly) <= half[None, :, 1])
        dist = np.where(inside, np.hypot(d[..., 0], d[..., 1]), np.inf)
        hit = inside.any(axis=1)
        truth[rest[hit]] = dist[hit].argmin(axis=1)
        kind[rest[hit]] = "fragment"
    return truth, kind.astype(str)


@dataclass(frozen=True)
class LabelFrameEval:
    """Label transfer of one frame scored against its truth (see the module doc).

    Attributes
    ----------
    labels : list of str
        Transferred label per cluster after ``label_map`` (``"Unknown"`` when none).
    truth_class : list of str
        Truth class per cluster (``"background"`` for background).
    kind : list of str
        ``"object"``, ``"fragment"`` or ``"background"`` per cluster.
    truth_index : list of int
        Truth object per cluster (-1: background).
    status : list of str
        Per cluster: ``"tp"``, ``"fp"``, ``"fn"`` (an unlabelled or mislabelled object
        cluster of a visible object; a mislabelled one is ``"fp"`` here and counted in
        both), ``"fragment"`` (labelled right), ``"ignored"`` or ``"none"`` (unlabelled
        and not counted).
    tp, fp, fn : int
    fragments_correct : int
    n_visible : int
        Visible truth objects not ignored (the end-to-end recall's denominator).
    """

    labels: list[str]
    truth_class: list[str]
    kind: list[str]
    truth_index: list[int]
    status: list[str]
    tp: int
    fp: int
    fn: int
    fragments_correct: int
    n_visible: int
    ignored: list[bool] = field(default_factory=list)

    def confusion(self) -> Counter:
        """``Counter`` of ``(truth class, label)`` over the clusters not ignored."""
        return Counter((t, lab) for t, lab, ig in zip(self.truth_class, self.labels,
                                                      self.ignored, strict=True) if not ig)


def score_labels(
    labels: Sequence[str], truth_index: Sequence[int], kind: Sequence[str],
    gt_classes: Sequence[str], *, visible: Sequence[bool] | None = None,
    ignore_gt: Sequence[bool] | None = None, label_map: Mapping[str, str] | None = None,
) -> LabelFrameEval:
    """Score transferred labels given each cluster's truth (the counting rules of the module doc).

    Parameters
    ----------
    labels : list of str
        Label per cluster (``"Unknown"`` for none).
    truth_index, kind : sequences
        From :func:`cluster_truth`.
    gt_classes : list of str
        Class per truth object.
    visible : sequence of bool, optional
        Per truth object: seen by the camera (default all).
    ignore_gt : sequence of bool, optional
        Per truth object: left out of every count.
    label_map : mapping of str to str, optional
        Detector label -> truth class name.

    Returns
    -------
    LabelFrameEval

    Examples
    --------
    >>> e = score_labels(["car", "Unknown", "car"], [0, 1, -1],
    ...                  ["object", "object", "background"], ["car", "person"])
    >>> e.tp, e.fp, e.fn, e.status
    (1, 1, 1, ['tp', 'fn', 'fp'])
    """
    n_gt = len(gt_classes)
    vis = np.ones(n_gt, bool) if visible is None else np.asarray(visible, bool)
    ign = np.zeros(n_gt, bool) if ignore_gt is None else np.asarray(ignore_gt, bool)
    if vis.shape != (n_gt,) or ign.shape != (n_gt,):
        raise ShapeError(f"visible / ignore_gt: expected {n_gt} flags (one per truth object), "
                         f"got {vis.shape} and {ign.shape}")
    n = len(labels)
    if len(truth_index) != n or len(kind) != n:
        raise ShapeError(f"labels, truth_index, kind: expected equal lengths, got {n}, "
                         f"{len(truth_index)}, {len(kind)}")
    lmap = dict(label_map or {})
    out_labels, truth_cls, status, ignored = [], [], [], []
    tp = fp = fn = frag = 0
    for lab, g, k in zip(labels, truth_index, kind, strict=True):
        lab = lmap.get(lab, lab) if lab != UNKNOWN else UNKNOWN
        g = int(g)
        t = gt_classes[g] if g >= 0 else BACKGROUND
        out_labels.append(lab)
        truth_cls.append(t)
        if g >= 0 and ign[g]:
            status.append("ignored")
            ignored.append(True)
            continue
        ignored.append(False)
        labelled = lab != UNKNOWN
        right = labelled and lab == t
        if k == "object":
            if right:
                tp += 1
                status.append("tp")
                continue
            if labelled:
                fp += 1
            if vis[g]:
                fn += 1
            status.append("fp" if labelled else ("fn" if vis[g] else "none"))
        elif right:
            frag += 1
            status.append("fragment")
        elif labelled:
            fp += 1
            status.append("fp")
        else:
            status.append("none")
    n_visible = int((vis & ~ign).sum())
    return LabelFrameEval(out_labels, truth_cls, [str(k) for k in kind],
                          [int(g) for g in truth_index], status, tp, fp, fn, frag, n_visible,
                          ignored)


def label_frame(
    labelled: Sequence[Box3D], gt: Sequence[Box3D], *, visible: Sequence[bool] | None = None,
    ignore_gt: Sequence[bool] | None = None, label_map: Mapping[str, str] | None = None,
    iou_threshold: float = 0.3, margin: float = 0.25,
) -> LabelFrameEval:
    """Score one frame's labelled clusters (all of them, in cluster order) against its truth.

    Parameters
    ----------
    labelled : list of Box3D
        The matcher's output with ``only_match=False`` (one box per cluster).
    gt : list of Box3D
        Truth boxes (``label`` = class).
    visible, ignore_gt, label_map
        See :func:`score_labels`.
    iou_threshold, margin
        See :func:`cluster_truth`.

    Returns
    -------
    LabelFrameEval
    """
    labelled, gt = list(labelled), list(gt)
    truth, kind = cluster_truth(labelled, gt, iou_threshold, margin)
    return score_labels([b.label for b in labelled], truth, kind, [g.label for g in gt],
                        visible=visible, ignore_gt=ignore_gt, label_map=label_map)


def _ratio(a: float, b: float) -> float:
    return float(a) / b if b else 0.0


def summarize_labels(frames: Sequence[LabelFrameEval]) -> dict:
    """Micro-averaged label-transfer figures over frames.

    Returns
    -------
    dict
        ``tp``, ``fp``, ``fn``, ``precision``, ``recall``, ``f1``, ``fragments_correct``,
        ``n_visible``, ``end_to_end_recall``, ``labelled`` (labelled clusters not ignored),
        ``counts`` (labelled clusters per label) and ``confusion`` ``{"rows", "cols",
        "counts"}`` (truth class x label, ``"Unknown"`` last).
    """
    tp = sum(f.tp for f in frames)
    fp = sum(f.fp for f in frames)
    fn = sum(f.fn for f in frames)
    p, r = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
    conf: Counter = Counter()
    for f in frames:
        conf.update(f.confusion())
    rows = sorted({t for t, _ in conf} - {BACKGROUND}) + (
        [BACKGROUND] if any(t == BACKGROUND for t, _ in conf) else [])
    cols = sorted({lab for _, lab in conf} - {UNKNOWN}) + [UNKNOWN]
    counts = Counter(lab for f in frames for lab, ig in zip(f.labels, f.ignored, strict=True)
                     if not ig and lab != UNKNOWN)
    n_visible = sum(f.n_visible for f in frames)
    return {
        "tp": tp, "fp": fp, "fn": fn, "precision": p, "recall": r,
        "f1": _ratio(2 * p * r, p + r),
        "fragments_correct": sum(f.fragments_correct for f in frames),
        "n_visible": n_visible, "end_to_end_recall": _ratio(tp, n_visible),
        "labelled": int(sum(counts.values())), "counts": dict(sorted(counts.items())),
        "confusion": {"rows": rows, "cols": cols,
                      "counts": [[int(conf[(r_, c_)]) for c_ in cols] for r_ in rows]},
    }


# --- sweeps over cached frames ------------------------------------------------------------


@dataclass
class FusionCase:
    """One frame cached for sweeps: clusters, their projection, detections and truth.

    Attributes
    ----------
    boxes : list of Box3D
        The clusters (LiDAR frame).
    dets : Detections2D
        The 2D detections (already confidence-filtered).
    gt : list of Box3D
        Truth boxes.
    camera : CameraModel
    T_cam_lidar : (4, 4) ndarray
    visible, ignore_gt : list of bool or None
        Per truth object (see :func:`score_labels`).
    proj : Projections2D or None
        The deployed projection (computed when None).
    truth, kind : ndarray or None
        :func:`cluster_truth` of the clusters (computed when None).
    index : int
        Frame index.
    """

    boxes: list[Box3D]
    dets: Detections2D
    gt: list[Box3D]
    camera: object
    T_cam_lidar: np.ndarray
    visible: list[bool] | None = None
    ignore_gt: list[bool] | None = None
    proj: object = None
    truth: np.ndarray | None = None
    kind: np.ndarray | None = None
    index: int = 0
    iou_threshold: float = 0.3
    margin: float = 0.25

    def __post_init__(self) -> None:
        from .projection import project_boxes_deployed

        if self.proj is None:
            self.proj = project_boxes_deployed(self.boxes, self.camera, self.T_cam_lidar,
                                               on_nan="flag")
        if self.truth is None or self.kind is None:
            self.truth, self.kind = cluster_truth(self.boxes, self.gt, self.iou_threshold,
                                                  self.margin)

    def score(self, tresh: float | Mapping[str, float], matcher: str = "deployed", *,
              iou: str = "iou", label_map: Mapping[str, str] | None = None,
              proj=None, classes=None) -> LabelFrameEval:
        """Match at ``tresh`` (re-using the cached projection unless ``proj`` is given)."""
        from .matching import match_deployed, match_hungarian, transfer_labels

        if matcher not in ("deployed", "hungarian"):
            raise WorkbenchError(f"matcher: expected 'deployed' or 'hungarian', got {matcher!r}")
        proj = self.proj if proj is None else proj
        fn = match_deployed if matcher == "deployed" else match_hungarian
        m = fn(proj, self.dets, tresh, iou, classes=classes)
        lab = transfer_labels(self.boxes, proj, self.dets, m)
        return score_labels([b.label for b in lab], self.truth, self.kind,
                            [g.label for g in self.gt], visible=self.visible,
                            ignore_gt=self.ignore_gt, label_map=label_map)


def sweep_tresh(
    cases: Sequence[FusionCase], treshs: Sequence[float] | None = None,
    matchers: Sequence[str] = ("deployed", "hungarian"), *, iou: str = "iou",
    label_map: Mapping[str, str] | None = None, classes=None,
) -> dict[str, dict[str, list[float]]]:
    """Label-transfer precision / recall / F1 at every ``tresh``, per matcher.

    Parameters
    ----------
    cases : list of FusionCase
    treshs : sequence of float, optional
        Thresholds (default ``0, 0.01, ..., 0.9``).
    matchers : sequence of {"deployed", "hungarian"}

    Returns
    -------
    dict
        ``{matcher: {"tresh": [...], "precision": [...], "recall": [...], "f1": [...],
        "tp": [...], "fp": [...], "fn": [...]}}``.
    """
    treshs = np.round(np.arange(0.0, 0.905, 0.01), 2).tolist() if treshs is None else \
        [float(t) for t in treshs]
    out = {}
    for matcher in matchers:
        cur: dict[str, list[float]] = {k: [] for k in ("tresh", "precision", "recall", "f1",
                                                       "tp", "fp", "fn")}
        for t in treshs:
            s = summarize_labels([c.score(t, matcher, iou=iou, label_map=label_map,
                                          classes=classes) for c in cases])
            cur["tresh"].append(t)
            for k in ("precision", "recall", "f1", "tp", "fp", "fn"):
                cur[k].append(s[k])
        out[matcher] = cur
    return out


def best_tresh(curve: Mapping[str, Sequence[float]]) -> tuple[float, float]:
    """``(tresh, f1)`` of the largest F1 of one matcher's sweep (the smallest such tresh)."""
    f1 = np.asarray(curve["f1"], dtype=np.float64)
    if not len(f1):
        raise WorkbenchError("best_tresh: empty sweep")
    k = int(np.argmax(f1))
    return float(curve["tresh"][k]), float(f1[k])


def rotate_extrinsic(T_cam_lidar: np.ndarray, angle_deg: float, axis: str = "y") -> np.ndarray:
    """The extrinsic with the camera rotated by ``angle_deg`` about one of its optical axes.

    ``T' = R @ T_cam_lidar`` with ``R`` the rotation about the camera's ``x`` (right: a
    pitch error), ``y`` (down: a yaw / pan error) or ``z`` (forward: a roll error) axis.

    Examples
    --------
    >>> import numpy as np
    >>> T = rotate_extrinsic(np.eye(4), 90, "y")
    >>> np.round(T[:3, :3] @ [0, 0, 1], 6).tolist()
    [1.0, 0.0, 0.0]
    """
    from ..geometry import check_transform

    T = check_transform(T_cam_lidar, "T_cam_lidar")
    a = np.deg2rad(float(angle_deg))
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    elif axis == "y":
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    elif axis == "z":
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    else:
        raise WorkbenchError(f"axis: expected 'x', 'y' or 'z' (camera optical axes), got {axis!r}")
    out = T.copy()
    out[:3, :] = R @ T[:3, :]
    return out


def extrinsic_error_sweep(
    cases: Sequence[FusionCase], angles_deg: Sequence[float], tresh: float, *,
    axis: str = "y", matchers: Sequence[str] = ("deployed", "hungarian"),
    label_map: Mapping[str, str] | None = None,
) -> dict[str, list[float]]:
    """Label-transfer F1 with the extrinsic rotated by each angle (re-projected, same detections).

    Returns
    -------
    dict
        ``{"angle": [...], <matcher>: [F1, ...], <matcher>_precision, <matcher>_recall}``.
    """
    from .projection import project_boxes_deployed

    out: dict[str, list[float]] = {"angle": [float(a) for a in angles_deg]}
    for m in matchers:
        out[m], out[f"{m}_precision"], out[f"{m}_recall"] = [], [], []
    for a in angles_deg:
        projs = [project_boxes_deployed(c.boxes, c.camera, rotate_extrinsic(c.T_cam_lidar, a, axis),
                                        on_nan="flag") for c in cases]
        for m in matchers:
            s = summarize_labels([c.score(tresh, m, label_map=label_map, proj=p)
                                  for c, p in zip(cases, projs, strict=True)])
            out[m].append(s["f1"])
            out[f"{m}_precision"].append(s["precision"])
            out[f"{m}_recall"].append(s["recall"])
    return out
