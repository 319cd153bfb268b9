"""3D trackers on :class:`~workbench.types.Box3D` frames: the deployed one and an improved one.

Both take one ``list[Box3D]`` per frame (LiDAR clusters or matched detections,
with labels and scores) and return one ``(K, 11)`` array with the columns of
:data:`COLUMNS` (``(0, 11)`` for an empty frame); ``class_id`` indexes the
tracker's :attr:`labels` (labels are added as they are first seen) and
``det_index`` is the box's position in the frame's list (-1 for a coasting
track). :meth:`boxes` turns an output into ``list[Box3D]`` with ``track_id``
set. Boxes with a non-finite centre, size, yaw or score are skipped and counted
in ``skipped_nan``.

:class:`DeployedTracker3D` is the deployed ``tracker_3d_node``
(SEMANTICS.md "tracker nodes"): deep_sort's tracker
(:class:`~workbench.track.deep_sort.DeepSortTracker`) on the deployed box
filter (:class:`~workbench.track.kalman3d.DeployedKalman3D`, state ``x y z w h
l`` = centre and ``size``), no appearance (every appearance distance 0, the
Mahalanobis gate at 9.4877 alone decides the cascade), then ``1 - IoU`` of
axis-aligned 3D boxes (the yaw ignored, ``size`` taken as axis extents) with
``max_iou_distance``. As the node, it outputs every confirmed track each
message, the coasting ones at their predicted box, and a frame without boxes is
no message: nothing moves and nothing is output. Its defects are options:

* ``yaw_lost=True``: the node stores ``acos`` of the input quaternion's ``x``
  as the angle; for a rotation about z that ``x`` is 0, so every output yaw is
  pi/2 (it then writes ``(cos, sin, 0, 0)`` as the quaternion). With False the
  yaw of the last matched box is output.
* ``class_from_first_hypothesis=True``: the class is the box's first
  hypothesis, which after the matcher is ``"Distance"`` for every labelled box
  (``"Unknown"`` stays ``"Unknown"``). With False, the last matched box's label.

:class:`Tracker3D` is the improved tracker: AB3DMOT's filter with yaw
(:class:`~workbench.track.kalman3d.YawKalmanBank`), one Hungarian assignment of
all tracks on an affinity (the distance of the centres in bird's-eye view
``"bev_centre"`` or in 3D ``"centre"``, in metres; ``"bev_iou"`` or ``"iou3d"``
of the oriented boxes) with a threshold, the class of a track the
vote of its hits (a real label beats ``"Unknown"``; ties go to the higher
summed score), deep_sort's life cycle (``n_init`` hits to confirm, a tentative
track missed once is dropped, a confirmed one after more than ``max_age``
misses) and optional coasting rows.

:func:`track_sequence` runs a tracker over a sequence of frames.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..assign import gated_assignment
from ..errors import ShapeError, WorkbenchError
from ..geometry import iou_3d, iou_bev
from ..types import Box3D
from .deep_sort import DeepSortTracker, NearestNeighborDistanceMetric
from .kalman3d import DEPLOYED_GATE, DeployedKalman3D, YawKalman3D, YawKalmanBank, wrap_angle

__all__ = ["AFFINITIES", "COLUMNS", "DeployedTracker3D", "Tracker3D", "aabb_iou_3d",
           "oriented_iou_matrix", "track_sequence"]  # fmt: skip

COLUMNS = ("x", "y", "z", "dx", "dy", "dz", "yaw", "track_id", "score", "class_id", "det_index")
"""Output columns of both 3D trackers (centre, size along the box axes, yaw, ...)."""
X, Y, Z, DX, DY, DZ, YAW, TRACK_ID, SCORE, CLASS_ID, DET_INDEX = range(11)
AFFINITIES = ("centre", "bev_centre", "bev_iou", "iou3d")
"""Affinities of :class:`Tracker3D`."""
UNKNOWN = "Unknown"


def aabb_iou_3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` IoU of axis-aligned 3D boxes given as ``(N, 6)`` and ``(M, 6)`` centre + size rows.

    The deployed tracker's ``iou3d``: each box spans ``centre +- size / 2`` along
    x, y, z; 0 where the union is empty.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 6)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 6)
    lo = np.maximum(a[:, None, :3] - a[:, None, 3:] / 2, b[None, :, :3] - b[None, :, 3:] / 2)
    hi = np.minimum(a[:, None, :3] + a[:, None, 3:] / 2, b[None, :, :3] + b[None, :, 3:] / 2)
    inter = np.prod(np.maximum(hi - lo, 0.0), axis=-1)
    union = np.prod(a[:, 3:], axis=1)[:, None] + np.prod(b[:, 3:], axis=1)[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def oriented_iou_matrix(a: np.ndarray, b: np.ndarray, kind: str = "bev_iou") -> np.ndarray:
    """``(N, M)`` BEV or 3D IoU of z-rotated boxes given as ``(N, 7)`` ``x y z dx dy dz yaw`` rows.

    Only pairs whose footprint circles overlap are computed
    (:func:`workbench.geometry.iou_bev` / :func:`~workbench.geometry.iou_3d`).
    """
    if kind not in ("bev_iou", "iou3d"):
        raise WorkbenchError(f"oriented_iou_matrix: kind must be 'bev_iou' or 'iou3d', got {kind!r}")
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    out = np.zeros((len(a), len(b)))
    if not len(a) or not len(b):
        return out
    ra = np.hypot(a[:, 3], a[:, 4]) / 2
    rb = np.hypot(b[:, 3], b[:, 4]) / 2
    near = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2) < ra[:, None] + rb[None, :]
    fn = iou_bev if kind == "bev_iou" else iou_3d
    for i, j in zip(*np.nonzero(near), strict=True):
        out[i, j] = fn(_Box(a[i]), _Box(b[j]))
    return out


class _Box:
    """The attributes ``iou_bev`` / ``iou_3d`` read, without Box3D's validation."""

    __slots__ = ("center", "size", "yaw")

    def __init__(self, row: np.ndarray) -> None:
        self.center, self.size, self.yaw = row[:3], row[3:6], float(row[6])


class _BoxFrames:
    """Box3D frames in, named-column arrays out: shared by both trackers."""

    def __init__(self) -> None:
        self.labels: list[str] = []
        self.skipped_nan = 0
        self.frame_count = 0
        self.frame = "lidar"

    def _label_id(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            self.labels.append(label)
            return len(self.labels) - 1

    def _parse(self, boxes: Sequence[Box3D] | None):
        """``(N, 7)`` x y z dx dy dz yaw, scores, labels, det indices of the finite boxes."""
        boxes = [] if boxes is None else list(boxes)
        for i, b in enumerate(boxes):
            if not isinstance(b, Box3D):
                raise ShapeError(f"{type(self).__name__}.update: frame item {i} is a "
                                 f"{type(b).__name__}, expected a Box3D")  # fmt: skip
        if boxes:
            self.frame = boxes[0].frame
        rows = np.array([[*b.center, *b.size, b.yaw, b.score] for b in boxes],
                        dtype=np.float64).reshape(-1, 8)  # fmt: skip
        ok = np.isfinite(rows).all(axis=1)
        self.skipped_nan += int((~ok).sum())
        idx = np.flatnonzero(ok)
        labels = [boxes[i].label for i in idx]
        return rows[idx, :7], rows[idx, 7], labels, idx

    def boxes(self, output: np.ndarray) -> list[Box3D]:
        """The rows of an :meth:`update` output as boxes (label from :attr:`labels`, ``track_id`` set)."""
        out = np.asarray(output, dtype=np.float64).reshape(-1, len(COLUMNS))
        return [Box3D(center=r[:3], size=r[3:6], yaw=float(r[YAW]),
                      label=self.labels[int(r[CLASS_ID])] if 0 <= r[CLASS_ID] < len(self.labels)
                      else UNKNOWN, score=float(r[SCORE]), track_id=int(r[TRACK_ID]),
                      frame=self.frame) for r in out]  # fmt: skip


class DeployedTracker3D(_BoxFrames):
    """The deployed ``tracker_3d_node`` on Box3D frames (module docstring).

    Parameters
    ----------
    max_iou_distance : float
        Largest ``1 - IoU`` (axis-aligned 3D) of a match in the IoU stage (deployed 0.9).
    max_age : int
        Misses a confirmed track survives (deployed 3).
    n_init : int
        Hits to confirm, the first detection counted (deployed 3).
    metric, matching_threshold, budget :
        The node's appearance metric (unused without features: every distance is 0,
        below any ``matching_threshold``).
    yaw_lost, class_from_first_hypothesis : bool
        The node's defects (default on: the deployed behaviour).
    return_coasting : bool
        Output confirmed tracks not matched this message at their predicted box (the
        node does: default True).
    step_empty : bool
        Run a prediction on a frame without boxes (the node gets no message then: default False).
    model : DeployedKalman3D, optional
        The motion model (weights 1/20, 1/160; velocity std 1e-5).

    Attributes
    ----------
    labels : list of str
        Class names; ``class_id`` indexes this list.
    core : DeepSortTracker
        The deep_sort core it runs.
    """

    def __init__(self, max_iou_distance: float = 0.9, max_age: int = 3, n_init: int = 3, *,
                 metric: str = "euclidean", matching_threshold: float = 0.2, budget: int = 10,
                 yaw_lost: bool = True, class_from_first_hypothesis: bool = True,
                 return_coasting: bool = True, step_empty: bool = False,
                 model: DeployedKalman3D | None = None) -> None:  # fmt: skip
        super().__init__()
        self.yaw_lost = bool(yaw_lost)
        self.class_from_first_hypothesis = bool(class_from_first_hypothesis)
        self.step_empty = bool(step_empty)
        self.model = model or DeployedKalman3D()
        self.core = DeepSortTracker(
            self.model, aabb_iou_3d, max_iou_distance=max_iou_distance, max_age=max_age,
            n_init=n_init, metric=NearestNeighborDistanceMetric(metric, matching_threshold, budget),
            box_columns=COLUMNS[:6], extra_columns=("yaw", "score", "class_id"),
            extra_defaults=(0.0, 0.0, 0.0), gating_threshold=DEPLOYED_GATE,
            return_coasting=return_coasting)  # fmt: skip
        # the core's columns -> ours
        core_cols = self.core.columns
        self._order = [core_cols.index(c) for c in COLUMNS]

    def __len__(self) -> int:
        """Number of live tracks."""
        return len(self.core)

    def update(self, boxes: Sequence[Box3D] | None) -> np.ndarray:
        """Track one frame (message) of boxes.

        Returns
        -------
        (K, 11) float ndarray
            Columns :data:`COLUMNS`, confirmed tracks in creation order.
        """
        rows, scores, labels, idx = self._parse(boxes)
        self.frame_count += 1
        if not boxes and not self.step_empty:  # no message (a message of NaN boxes still steps)
            return np.zeros((0, len(COLUMNS)))
        if self.class_from_first_hypothesis:
            labels = [UNKNOWN if lab == UNKNOWN else "Distance" for lab in labels]
        cls = np.array([self._label_id(lab) for lab in labels], dtype=np.float64)
        yaw = np.full(len(rows), np.arccos(0.0)) if self.yaw_lost else rows[:, 6]
        extra = np.column_stack([yaw, scores, cls])
        out = self.core.update(rows[:, :6], None, extra)
        out = out[:, self._order]
        ok = out[:, DET_INDEX] >= 0
        out[ok, DET_INDEX] = idx[out[ok, DET_INDEX].astype(np.int64)]
        return out


class Tracker3D(_BoxFrames):
    """The improved 3D tracker: yaw kept, a chosen affinity, the class voted per track.

    Parameters
    ----------
    affinity : {"bev_centre", "centre", "bev_iou", "iou3d"}
        ``bev_centre`` / ``centre``: distance of the box centres in x, y / in 3D
        (matched when at most ``max_distance``); ``bev_iou`` / ``iou3d``: IoU of
        the oriented boxes (matched when at least ``iou_threshold``). The default
        ``bev_centre`` ignores the height of a LiDAR cluster's centre, which moves
        with the part of the object the cluster covers (on the generated MID-70
        sequences: 16 ID switches instead of 25 for ``centre``, MOTA 0.49 instead
        of 0.44; the same figures on matched detections).
    max_distance : float
        Metres (``bev_centre``, ``centre``).
    iou_threshold : float
        Minimum IoU (``bev_iou``, ``iou3d``).
    max_age : int
        Misses a confirmed track survives.
    n_init : int
        Hits to confirm, the first detection counted (deep_sort's rule).
    return_coasting : bool
        Also output confirmed tracks not matched this frame (predicted box, det_index -1).
    model : YawKalman3D, optional
        Filter matrices (AB3DMOT's by default).
    low_confidence : float, optional
        ByteTrack's two stages: a box whose confidence (the ``confidence`` given to
        :meth:`update`, e.g. its cluster's point count; else its score) is below this is a
        low-confidence box. The others are matched first against every track; the low ones
        then against the tracks still unmatched, and never start a track (a cluster of a few
        points, an object half hidden, keeps its track instead of being a new one or a false
        positive). None: one stage, every box alike.

    Attributes
    ----------
    labels : list of str
        Class names; ``class_id`` indexes this list.
    """

    def __init__(self, affinity: str = "bev_centre", *, max_distance: float = 1.0,
                 iou_threshold: float = 0.1, max_age: int = 3, n_init: int = 3,
                 return_coasting: bool = False, model: YawKalman3D | None = None,
                 low_confidence: float | None = None) -> None:  # fmt: skip
        super().__init__()
        if affinity not in AFFINITIES:
            raise WorkbenchError(f"Tracker3D: affinity must be one of {AFFINITIES}, got {affinity!r}")
        if not float(max_distance) > 0:
            raise WorkbenchError(f"Tracker3D: max_distance must be > 0 m, got {max_distance}")
        if not 0.0 < float(iou_threshold) <= 1.0:
            raise WorkbenchError(f"Tracker3D: iou_threshold must be in (0, 1], got {iou_threshold}")
        if int(max_age) < 0 or int(n_init) < 1:
            raise WorkbenchError(f"Tracker3D: max_age must be >= 0 and n_init >= 1, got "
                                 f"{max_age}, {n_init}")  # fmt: skip
        if low_confidence is not None and not np.isfinite(float(low_confidence)):
            raise WorkbenchError(f"Tracker3D: low_confidence must be a finite number or None, "
                                 f"got {low_confidence}")
        self.low_confidence = None if low_confidence is None else float(low_confidence)
        self.affinity = affinity
        self.max_distance = float(max_distance)
        self.iou_threshold = float(iou_threshold)
        self.max_age = int(max_age)
        self.n_init = int(n_init)
        self.return_coasting = bool(return_coasting)
        self._kf = YawKalmanBank(model)
        self._next_id = 1
        # per track: id, hits, time since update, confirmed, score, det index
        self._meta = np.zeros((0, 6))
        self._votes = np.zeros((0, 0))  # (tracks, labels) hit counts
        self._score_sum = np.zeros((0, 0))

    def __len__(self) -> int:
        """Number of live tracks."""
        return len(self._meta)

    def _keep(self, mask: np.ndarray) -> None:
        self._kf.keep(mask)
        self._meta = self._meta[mask]
        self._votes = self._votes[mask]
        self._score_sum = self._score_sum[mask]

    def _cost(self, trk: np.ndarray, det: np.ndarray) -> tuple[np.ndarray, float]:
        if self.affinity in ("centre", "bev_centre"):
            k = 3 if self.affinity == "centre" else 2
            return np.linalg.norm(trk[:, None, :k] - det[None, :, :k], axis=2), self.max_distance
        return 1.0 - oriented_iou_matrix(trk, det, self.affinity), 1.0 - self.iou_threshold

    def _state_rows(self, x: np.ndarray) -> np.ndarray:
        # state x y z theta l w h -> x y z dx dy dz yaw
        return np.column_stack([x[:, :3], x[:, 4:7], x[:, 3]])

    def update(self, boxes: Sequence[Box3D] | None,
               confidence: Sequence[float] | None = None) -> np.ndarray:
        """Track one frame of boxes.

        Parameters
        ----------
        boxes : list of Box3D
        confidence : sequence of float, optional
            One per box (e.g. its cluster's point count), read with ``low_confidence``;
            default the boxes' scores.

        Returns
        -------
        (K, 11) float ndarray
            Columns :data:`COLUMNS`, tracks in creation order.
        """
        rows, scores, labels, idx = self._parse(boxes)
        if confidence is not None:
            conf_all = np.asarray(confidence, dtype=np.float64).reshape(-1)
            n_in = 0 if boxes is None else len(boxes)
            if len(conf_all) != n_in:
                raise ShapeError(f"Tracker3D.update: {len(conf_all)} confidences for {n_in} "
                                 "boxes")
            conf = conf_all[idx]
        else:
            conf = scores
        low = np.zeros(len(rows), bool) if self.low_confidence is None else \
            ~(conf >= self.low_confidence)
        self.frame_count += 1
        cls = np.array([self._label_id(lab) for lab in labels], dtype=np.int64)
        n_lab = len(self.labels)
        if self._votes.shape[1] < n_lab:
            pad = ((0, 0), (0, n_lab - self._votes.shape[1]))
            self._votes = np.pad(self._votes, pad)
            self._score_sum = np.pad(self._score_sum, pad)

        self._kf.predict()
        meta = self._meta
        meta[:, 2] += 1
        meta[:, 5] = -1
        if len(meta) and not np.isfinite(self._kf.x).all():
            self._keep(np.isfinite(self._kf.x).all(axis=1))
            meta = self._meta

        # association: one Hungarian assignment over all tracks (two stages: the
        # high-confidence boxes first, then the low ones against the tracks left)
        matches = np.zeros((0, 2), dtype=np.int64)
        if len(meta) and len(rows):
            cost, limit = self._cost(self._state_rows(self._kf.x), rows)
            high = np.flatnonzero(~low)
            pairs = gated_assignment(cost[:, high], cost[:, high] <= limit, fill=limit + 1.0)
            matches = np.array([(t, high[d]) for t, d in pairs], dtype=np.int64).reshape(-1, 2)
            lows = np.flatnonzero(low)
            if len(lows):
                left = np.setdiff1d(np.arange(len(meta)), matches[:, 0])
                sub = cost[np.ix_(left, lows)]
                more = gated_assignment(sub, sub <= limit, fill=limit + 1.0)
                extra = np.array([(left[t], lows[d]) for t, d in more],
                                 dtype=np.int64).reshape(-1, 2)
                matches = np.concatenate([matches, extra])
        mt, md = matches[:, 0], matches[:, 1]
        z = np.column_stack([rows[:, :3], rows[:, 6], rows[:, 3:6]])  # x y z theta l w h
        self._kf.update(mt, z[md])
        meta[mt, 1] += 1
        meta[mt, 2] = 0
        meta[mt, 4] = scores[md]
        meta[mt, 5] = idx[md]
        meta[mt[meta[mt, 1] >= self.n_init], 3] = 1.0
        np.add.at(self._votes, (mt, cls[md]), 1.0)
        np.add.at(self._score_sum, (mt, cls[md]), scores[md])

        # deep_sort's life cycle: a tentative track missed once, a confirmed one too old
        missed = meta[:, 2] > 0
        dead = missed & ((meta[:, 3] == 0) | (meta[:, 2] > self.max_age))
        new = np.setdiff1d(np.flatnonzero(~low), md)  # a low-confidence box starts nothing
        if dead.any():
            self._keep(~dead)
            meta = self._meta
        if len(new):
            self._kf.add(z[new])
            m = np.zeros((len(new), 6))
            m[:, 0] = np.arange(self._next_id, self._next_id + len(new))
            m[:, 1] = 1
            m[:, 3] = 1.0 if self.n_init <= 1 else 0.0
            m[:, 4] = scores[new]
            m[:, 5] = idx[new]
            self._next_id += len(new)
            v = np.zeros((len(new), n_lab))
            v[np.arange(len(new)), cls[new]] = 1.0
            s = np.zeros((len(new), n_lab))
            s[np.arange(len(new)), cls[new]] = scores[new]
            self._meta = meta = np.concatenate([meta, m])
            self._votes = np.concatenate([self._votes, v])
            self._score_sum = np.concatenate([self._score_sum, s])

        show = meta[:, 3] > 0
        if not self.return_coasting:
            show &= meta[:, 2] == 0
        sel = np.flatnonzero(show)
        out = np.empty((len(sel), len(COLUMNS)))
        out[:, :7] = self._state_rows(self._kf.x[sel])
        out[:, YAW] = wrap_angle(out[:, YAW])
        out[:, TRACK_ID] = meta[sel, 0]
        out[:, SCORE] = meta[sel, 4]
        out[:, CLASS_ID] = self._vote(sel)
        out[:, DET_INDEX] = meta[sel, 5]
        return out

    def _vote(self, sel: np.ndarray) -> np.ndarray:
        """Per track: the label with most hits (real labels before "Unknown"; ties: higher score sum)."""
        if not len(sel):
            return np.zeros(0)
        votes = self._votes[sel].copy()
        if UNKNOWN in self.labels:
            u = self.labels.index(UNKNOWN)
            known = np.delete(votes, u, axis=1).sum(axis=1) > 0
            votes[known, u] = -1.0
        # ties broken by the summed score (scores are <= 1 per hit, so scale below one vote)
        key = votes + self._score_sum[sel] / (1.0 + self._score_sum[sel].sum(axis=1, keepdims=True))
        return np.argmax(key, axis=1).astype(np.float64)


def track_sequence(tracker: DeployedTracker3D | Tracker3D,
                   frames_of_boxes: Sequence[Sequence[Box3D]]) -> list[np.ndarray]:  # fmt: skip
    """Run ``tracker`` over a sequence: one :meth:`update` output ``(K, 11)`` per frame."""
    return [tracker.update(frame) for frame in frames_of_boxes]
