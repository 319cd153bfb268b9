"""ByteTrack (Zhang et al. 2022): every detection box associated, the low-score ones second.

The rules are those of ``supervision``'s ``ByteTrack`` (0.25.1), reproduced decision for
decision. Per frame, with ``t = track_activation_threshold``:

1. Detections with ``score > t`` are *high*, those with
   ``low_score_threshold < score < t`` *low* (a score equal to ``t`` is neither, as in
   supervision); the others take no part in the tracking.
2. The confirmed tracked tracks and the lost ones (the *pool*) are predicted with the
   ``(x, y, a, h)`` Kalman filter of :mod:`~workbench.track.kalman_xyah` (a lost track's
   height velocity zeroed first) and matched to the high detections on the cost
   ``1 - IoU * score``, pairs above ``minimum_matching_threshold`` left out.
3. The pool's *tracked* tracks left over are matched to the low detections on
   ``1 - IoU`` (at most 0.5); the tracked tracks still unmatched become lost.
4. The unconfirmed tracks (not predicted: supervision matches them on their last
   filtered box) are matched to the high detections left over on ``1 - IoU * score``
   (at most 0.7); the unmatched ones are dropped.
5. A high detection still unmatched with ``score >= t + 0.1`` starts a track; it is
   confirmed, takes part in step 2 and is output once it has been matched
   ``minimum_consecutive_frames`` frames running. A track born on the tracker's first
   frame joins step 2 at once, and is output at once when
   ``minimum_consecutive_frames == 1``, else after that many matches (supervision's rule).
6. A lost track unmatched for more than ``int(frame_rate / 30 * lost_track_buffer)``
   frames is dropped, one frame late as in supervision and ByteTrack's own code (it
   stays matchable that frame); of a tracked and a lost track whose boxes overlap with
   IoU above 0.85 the one tracked for the shorter time (first to last match) is dropped,
   the tracked one on a tie.

Each matching is scipy's ``linear_sum_assignment`` on the cost clipped to
``threshold + 1e-4``, and the unmatched rows and columns are taken in the order
Python's ``set`` difference gives them, as supervision does, so that ties, the lost
tracks' order and the order new ids are handed out are the same.

Output: the confirmed tracks matched this frame (or born on the first), as supervision's
``update_with_detections`` returns them: each one carries the box, score and class of
an input row, and ``det_index`` is that row. By default (``output_rows="supervision"``)
the row is found as supervision finds it: the Hungarian assignment of the input rows to
the tracks' filtered boxes on ``1 - IoU``, pairs above 0.5 left out (almost always
the detection that updated the track; it may be another one, or none, when the
filtered box has moved away from it); ``output_rows="updated"`` gives the detection
that updated the track instead. Rows come in input order. Ids count from 1 per
tracker instance; with ``minimum_consecutive_frames == 1`` a track takes its id when it
is born, so the ids of tracks never confirmed are skipped, as in supervision.

Floating point: as supervision's ``STrack``, the detections' ``x, y, w, h`` are rounded
to float32, and a newly born track's state stays float32 until it is first predicted
or updated; the covariance is kept as its four ``2 x 2`` blocks per coordinate
(deep_sort's filter never couples the coordinates) and evaluated in the order
supervision's 8 x 8 products and Cholesky solve evaluate it, so that the numbers, not
only the decisions, are supervision's (to the bit with this environment's OpenBLAS).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import WorkbenchError
from .kalman_xyah import STD_WEIGHT_POSITION, STD_WEIGHT_VELOCITY
from .sort import COLUMNS, detection_rows

__all__ = ["COLUMNS", "ByteTrack"]

X1, Y1, X2, Y2, TRACK_ID, SCORE, CLASS_ID, DET_INDEX = range(8)
# columns of ByteTrack._meta: external id (-1: none yet), state, confirmed, last frame matched,
# first frame, matches since born or re-found, score, class and row of its detection this frame,
# dropped from the lost list next frame, state still float32 (never predicted nor updated)
_ID, _STATE, _CONF, _FRAME, _START, _LEN, _SCORE, _CLS, _ROW, _EXPIRED, _FRESH = range(11)
_TRACKED, _LOST, _REMOVED = 0.0, 1.0, 2.0
_A, _BU, _BL, _D = range(4)  # covariance blocks: var(pos), cov(pos, vel), cov(vel, pos), var(vel)
_OUTPUT_ROWS = ("supervision", "updated")


def _tlbr(m: np.ndarray) -> np.ndarray:
    """``(N, 4)`` boxes of ``(N, >=4)`` states ``x, y, a, h`` (supervision's ``STrack.tlbr``
    operation order, in the dtype of ``m``)."""
    out = np.empty((len(m), 4), dtype=m.dtype)
    w = m[:, 2] * m[:, 3]
    out[:, 0] = m[:, 0] - w / 2
    out[:, 1] = m[:, 1] - m[:, 3] / 2
    out[:, 2] = w + out[:, 0]
    out[:, 3] = m[:, 3] + out[:, 1]
    return out


def _iou_cost(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` ``1 - IoU`` of boxes ``a`` and ``b`` (supervision's ``box_iou_batch``: the
    areas in each array's dtype, 0 for an empty union)."""
    if not len(a) or not len(b):
        return np.ones((len(a), len(b)))
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    wh = np.minimum(a[:, None, 2:], b[:, 2:]) - np.maximum(a[:, None, :2], b[:, :2])
    np.maximum(wh, 0, out=wh)
    inter = wh[..., 0] * wh[..., 1]
    iou = inter / (area_a[:, None] + area_b - inter)
    if not np.isfinite(iou).all():
        iou = np.nan_to_num(iou)
    return 1 - iou


def _fuse(cost: np.ndarray, score: np.ndarray) -> np.ndarray:
    """ByteTrack's score fusion: ``1 - (1 - cost) * score`` per detection column."""
    return cost if not cost.size else 1 - (1 - cost) * score


def _assign(cost: np.ndarray, thresh: float):
    """Matches of a cost matrix with cost ``<= thresh``; rows and columns left over in
    ``set``-difference order (supervision's ``linear_assignment``)."""
    na, nb = cost.shape
    if not cost.size:
        e = np.zeros(0, dtype=np.int64)
        return e, e, list(range(na)), list(range(nb))
    cost[cost > thresh] = thresh + 1e-4
    r, c = linear_sum_assignment(cost)
    ok = cost[r, c] <= thresh
    r, c = r[ok], c[ok]
    return r, c, list(set(range(na)) - set(r.tolist())), list(set(range(nb)) - set(c.tolist()))


def _number(name: str, v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        raise WorkbenchError(f"ByteTrack: {name} must be a number, got {v!r}") from None


class ByteTrack:
    """ByteTrack (one instance per sequence); supervision's parameters and defaults.

    Parameters
    ----------
    track_activation_threshold : float in [0, 1]
        Detections scoring above it are matched first; a track is born from a detection
        scoring at least this + 0.1.
    lost_track_buffer : int >= 0
        Frames (at 30 frames/s) a lost track is kept for re-finding.
    minimum_matching_threshold : float in [0, 1]
        Largest ``1 - IoU * score`` of a match of a high detection.
    frame_rate : float > 0
        Frames per second: the buffer is ``int(frame_rate / 30 * lost_track_buffer)`` frames.
    minimum_consecutive_frames : int >= 1
        Frames a new track must be matched running before it is confirmed and output.
    low_score_threshold : float in [0, 1]
        Detections scoring above it (and below ``track_activation_threshold``) are matched
        second (ByteTrack's and supervision's 0.1).
    output_rows : {"supervision", "updated"}
        Which input row an output track reports: the one supervision's
        ``update_with_detections`` assigns it (IoU with the filtered box), or the
        detection that updated it (see the module docstring).

    Attributes
    ----------
    det_thresh : float
        ``track_activation_threshold + 0.1``: the lowest score that starts a track.
    max_time_lost : int
        ``int(frame_rate / 30 * lost_track_buffer)``: frames a lost track is kept.
    frame_count : int
        Frames seen.
    skipped_nan : int
        Detections skipped so far for a non-finite box, score or class.
    """

    columns = COLUMNS

    def __init__(self, track_activation_threshold: float = 0.25, lost_track_buffer: int = 30,
                 minimum_matching_threshold: float = 0.8, frame_rate: float = 30,
                 minimum_consecutive_frames: int = 1, *, low_score_threshold: float = 0.1,
                 output_rows: str = "supervision") -> None:  # fmt: skip
        for name, v in (("track_activation_threshold", track_activation_threshold),
                        ("minimum_matching_threshold", minimum_matching_threshold),
                        ("low_score_threshold", low_score_threshold)):  # fmt: skip
            if not 0.0 <= _number(name, v) <= 1.0:
                raise WorkbenchError(f"ByteTrack: {name} must be in [0, 1], got {v!r}")
        for name, v, lo in (("lost_track_buffer", lost_track_buffer, 0),
                            ("minimum_consecutive_frames", minimum_consecutive_frames, 1)):  # fmt: skip
            x = _number(name, v)
            if isinstance(v, bool) or not (np.isfinite(x) and x == int(x) and x >= lo):
                raise WorkbenchError(f"ByteTrack: {name} must be an integer >= {lo}, got {v!r}")
        if not 0.0 < _number("frame_rate", frame_rate) < np.inf:
            raise WorkbenchError(f"ByteTrack: frame_rate must be > 0, got {frame_rate!r}")
        if output_rows not in _OUTPUT_ROWS:
            raise WorkbenchError(f"ByteTrack: output_rows must be one of {_OUTPUT_ROWS}, "
                                 f"got {output_rows!r}")  # fmt: skip
        self.track_activation_threshold = float(track_activation_threshold)
        self.lost_track_buffer = int(lost_track_buffer)
        self.minimum_matching_threshold = float(minimum_matching_threshold)
        self.frame_rate = float(frame_rate)
        self.minimum_consecutive_frames = int(minimum_consecutive_frames)
        self.low_score_threshold = float(low_score_threshold)
        self.output_rows = output_rows
        self.det_thresh = self.track_activation_threshold + 0.1
        self.max_time_lost = int(self.frame_rate / 30.0 * self.lost_track_buffer)
        self.frame_count = 0
        self.skipped_nan = 0
        self._next_id = 1
        # tracks: rows [0, _nt) the tracked list, the rest the lost list, each in supervision's order
        self._nt = 0
        self._mean = np.zeros((0, 8))
        self._P = np.zeros((0, 4, 4))  # blocks _A, _BU, _BL, _D of the 8 x 8 covariance
        self._meta = np.zeros((0, 11))

    def __len__(self) -> int:
        """Number of live tracks (tracked and lost)."""
        return len(self._meta)

    def states(self) -> dict[str, np.ndarray]:
        """The live tracks, in supervision's order (its ``tracked_tracks``, then ``lost_tracks``).

        Returns
        -------
        dict
            ``"track_id"`` (N,) (-1 for a track without an id yet), ``"box"`` (N, 4)
            filtered ``x1, y1, x2, y2``, ``"mean"`` (N, 8) ``x, y, a, h, vx, vy, va, vh``,
            ``"covariance"`` (N, 8, 8), ``"tracked"`` (N,) bool (False: lost) and
            ``"confirmed"`` (N,) bool.
        """
        n, i = len(self._meta), np.arange(4)
        cov = np.zeros((n, 8, 8))
        P = self._P
        cov[:, i, i], cov[:, i, i + 4] = P[:, _A], P[:, _BU]
        cov[:, i + 4, i], cov[:, i + 4, i + 4] = P[:, _BL], P[:, _D]
        return {"track_id": self._meta[:, _ID].astype(np.int64),
                "box": self._boxes(np.arange(n)).astype(np.float64),
                "mean": self._mean.copy(), "covariance": cov,
                "tracked": np.arange(n) < self._nt, "confirmed": self._meta[:, _CONF] > 0}  # fmt: skip

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        """Track one frame.

        Parameters
        ----------
        dets : (N, 4), (N, 5) or (N, 6) array or None
            ``x1, y1, x2, y2[, score[, class_id]]`` per detection (score 1 and class 0
            when absent); ``None`` or ``(0, k)`` for a frame without detections. Rows with
            a non-finite value are skipped and counted in :attr:`skipped_nan`; a score
            outside ``[0, 1]`` raises :class:`~workbench.errors.WorkbenchError`.

        Returns
        -------
        (K, 8) float ndarray
            Columns :data:`COLUMNS`, one row per confirmed track matched this frame, in
            the order of ``dets``: the box, score and class of the row ``det_index``.
        """
        full = detection_rows(dets, "ByteTrack.update")
        rows = np.arange(len(full))
        finite = np.isfinite(full).all(axis=1)
        n_bad = len(full) - int(finite.sum())
        if n_bad:
            full, rows = full[finite], rows[finite]
        outside = (full[:, 4] < 0.0) | (full[:, 4] > 1.0)
        if outside.any():
            i = int(outside.argmax())
            raise WorkbenchError(f"ByteTrack.update: row {rows[i]} has score {float(full[i, 4])!r}, "
                                 "expected a score in [0, 1]")  # fmt: skip
        self.skipped_nan += n_bad
        self.frame_count += 1
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._step(full, rows)

    # -- the Kalman filter on the rows of the track arrays --------------------------------

    def _boxes(self, idx: np.ndarray) -> np.ndarray:
        """Boxes of tracks ``idx`` (a float32 array when every state is still float32)."""
        m = self._mean[idx, :4]
        fresh = self._meta[idx, _FRESH] > 0
        if len(idx) and fresh.all():
            return _tlbr(m.astype(np.float32))
        out = _tlbr(m)
        if fresh.any():
            out[fresh] = _tlbr(m[fresh].astype(np.float32))
        return out

    def _predict(self, idx: np.ndarray) -> None:
        if not len(idx):
            return
        meta = self._meta
        m, P = self._mean[idx], self._P[idx]
        m[meta[idx, _STATE] != _TRACKED, 7] = 0.0
        h = m[:, 3]
        if (meta[idx, _FRESH] > 0).all():
            h = h.astype(np.float32)  # supervision stacks float32 states into a float32 array
        qp, qv = np.empty((len(h), 4), dtype=h.dtype), np.empty((len(h), 4), dtype=h.dtype)
        qp[:, 0] = qp[:, 1] = qp[:, 3] = STD_WEIGHT_POSITION * h
        qv[:, 0] = qv[:, 1] = qv[:, 3] = STD_WEIGHT_VELOCITY * h
        qp[:, 2], qv[:, 2] = 1e-2, 1e-5
        np.square(qp, out=qp)
        np.square(qv, out=qv)
        m[:, :4] += m[:, 4:]
        A, Bu, Bl, D = P[:, _A], P[:, _BU], P[:, _BL], P[:, _D]
        bu_d, bl_d = Bu + D, Bl + D
        P[:, _A] = ((A + Bl) + bu_d) + qp
        P[:, _BU] = bu_d
        P[:, _BL] = bl_d
        P[:, _D] = D + qv
        self._mean[idx], self._P[idx] = m, P
        meta[idx, _FRESH] = 0.0

    def _correct(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Kalman update of tracks ``idx`` with measurements ``z`` ``(x, y, a, h)``."""
        if not len(idx):
            return
        m, P = self._mean[idx], self._P[idx]
        fresh = self._meta[idx, _FRESH] > 0
        R = np.empty((len(m), 4))
        R[:, 0] = STD_WEIGHT_POSITION * m[:, 3]
        if fresh.any():
            R[fresh, 0] = STD_WEIGHT_POSITION * m[fresh, 3].astype(np.float32)
        R[:, 1] = R[:, 3] = R[:, 0]
        R[:, 2] = 1e-1
        np.square(R, out=R)
        A, Bu, Bl, D = P[:, _A], P[:, _BU], P[:, _BL], P[:, _D]
        S = A + R  # the projected covariance is diagonal
        inv = 1.0 / np.sqrt(S)  # LAPACK's Cholesky solve of a diagonal system
        Ka, Kb = A * inv * inv, Bl * inv * inv
        y = z - m[:, :4]
        m[:, :4] += y * Ka
        m[:, 4:] += y * Kb
        SKa, SKb = S * Ka, S * Kb
        P[:, _A] = A - Ka * SKa
        P[:, _BU] = Bu - Ka * SKb
        P[:, _BL] = Bl - Kb * SKa
        P[:, _D] = D - Kb * SKb
        self._mean[idx], self._P[idx] = m, P
        self._meta[idx, _FRESH] = 0.0

    # -- one frame -------------------------------------------------------------------------

    def _matched(self, t: np.ndarray, d: np.ndarray, full: np.ndarray, now: int) -> None:
        """Bookkeeping of supervision's ``STrack.update`` for tracks ``t`` matched to rows ``d``
        (ids handed out in this order)."""
        if not len(t):
            return
        meta = self._meta
        meta[t, _FRAME] = now
        meta[t, _LEN] += 1
        meta[t, _STATE] = _TRACKED
        reach = meta[t, _LEN] == self.minimum_consecutive_frames
        meta[t[reach], _CONF] = 1.0
        new = t[reach & (meta[t, _ID] < 0)]
        meta[new, _ID] = np.arange(self._next_id, self._next_id + len(new))
        self._next_id += len(new)
        meta[t, _SCORE], meta[t, _CLS], meta[t, _ROW] = full[d, 4], full[d, 5], d

    def _step(self, full: np.ndarray, rows: np.ndarray) -> np.ndarray:
        now = self.frame_count
        meta = self._meta
        n, nt = len(meta), self._nt
        score = full[:, 4]
        # the detections as supervision's STrack holds them: x, y, w, h in float32
        tlwh = full[:, :4].copy()
        tlwh[:, 2:] -= tlwh[:, :2]
        tlwh = tlwh.astype(np.float32)
        tlbr = tlwh.copy()
        tlbr[:, 2:] += tlbr[:, :2]
        z = tlwh.copy()
        z[:, :2] += z[:, 2:] / 2
        z[:, 2] /= z[:, 3]
        t = self.track_activation_threshold
        hi = np.flatnonzero(score > t)
        lo = np.flatnonzero((score > self.low_score_threshold) & (score < t))

        # 1. high detections against the confirmed tracked tracks and the lost ones
        conf = meta[:nt, _CONF] > 0
        unconf = np.flatnonzero(~conf)
        pool = np.concatenate([np.flatnonzero(conf), np.arange(nt, n)])
        self._predict(pool)
        pbox = self._boxes(pool)
        r, c, u_pool, u_hi = _assign(_fuse(_iou_cost(pbox, tlbr[hi]), score[hi]),
                                     self.minimum_matching_threshold)  # fmt: skip
        t1, d1 = pool[r], hi[c]
        was = meta[t1, _STATE] == _TRACKED
        self._matched(t1[was], d1[was], full, now)
        refound = t1[~was]  # supervision's re_activate
        meta[refound, _FRAME] = now
        meta[refound, _LEN] = 0
        meta[refound, _STATE] = _TRACKED
        d = d1[~was]
        meta[refound, _SCORE], meta[refound, _CLS], meta[refound, _ROW] = full[d, 4], full[d, 5], d

        # 2. low detections against the tracked tracks left over
        u = np.asarray(u_pool, dtype=np.int64)
        u = u[meta[pool[u], _STATE] == _TRACKED]
        rest = pool[u]
        r, c, u_rest, _ = _assign(_iou_cost(pbox[u], tlbr[lo]), 0.5)
        t2, d2 = rest[r], lo[c]
        self._matched(t2, d2, full, now)
        newly_lost = rest[u_rest]
        meta[newly_lost, _STATE] = _LOST

        # 3. unconfirmed tracks against the high detections left over
        left = hi[u_hi]
        r, c, u_unc, u_left = _assign(
            _fuse(_iou_cost(self._boxes(unconf), tlbr[left]), score[left]), 0.7)
        t3, d3 = unconf[r], left[c]
        self._matched(t3, d3, full, now)
        meta[unconf[u_unc], _STATE] = _REMOVED
        self._correct(np.concatenate([t1, t2, t3]), z[np.concatenate([d1, d2, d3])])

        # 4. new tracks
        cand = left[u_left]
        born = cand[~(score[cand] < self.det_thresh)]
        nb = len(born)
        if nb:
            zb = z[born]
            mean = np.zeros((nb, 8))
            mean[:, :4] = zb
            p = (2 * STD_WEIGHT_POSITION * zb[:, 3]).astype(np.float64)
            v = (10 * STD_WEIGHT_VELOCITY * zb[:, 3]).astype(np.float64)
            P = np.zeros((nb, 4, 4))
            P[:, _A] = np.square(np.stack([p, p, np.full(nb, 1e-2), p], axis=1))
            P[:, _D] = np.square(np.stack([v, v, np.full(nb, 1e-5), v], axis=1))
            new = np.zeros((nb, 11))
            if self.minimum_consecutive_frames == 1:
                new[:, _ID] = np.arange(self._next_id, self._next_id + nb)
                self._next_id += nb
            else:
                new[:, _ID] = -1.0
            new[:, _STATE] = _TRACKED
            new[:, _CONF] = 1.0 if now == 1 else 0.0
            new[:, _FRAME] = new[:, _START] = now
            new[:, _SCORE], new[:, _CLS], new[:, _ROW] = full[born, 4], full[born, 5], born
            new[:, _FRESH] = 1.0
            self._mean = np.concatenate([self._mean, mean])
            self._P = np.concatenate([self._P, P])
            meta = self._meta = np.concatenate([meta, new])

        # 5. lost tracks past the buffer are marked; those marked last frame leave the list
        old_lost = np.arange(nt, n)
        expired = old_lost[now - meta[old_lost, _FRAME] > self.max_time_lost]
        meta[expired, _STATE] = _REMOVED
        tracked = np.concatenate([np.flatnonzero(meta[:nt, _STATE] == _TRACKED),
                                  np.arange(n, n + nb), refound])  # fmt: skip
        lost = np.concatenate([old_lost[meta[old_lost, _STATE] != _TRACKED], newly_lost])
        lost = lost[meta[lost, _EXPIRED] == 0]
        meta[:, _EXPIRED] = 0.0
        meta[expired, _EXPIRED] = 1.0

        # 6. a tracked and a lost track on the same object: the younger goes
        tbox = self._boxes(tracked)
        if len(tracked) and len(lost):
            at = np.empty(len(meta), dtype=np.int64)
            at[pool] = np.arange(len(pool))  # a lost track's box is its prediction
            a, b = np.nonzero(_iou_cost(tbox, pbox[at[lost]]) < 0.15)
            if len(a):
                age = meta[:, _FRAME] - meta[:, _START]
                older = age[tracked[a]] > age[lost[b]]
                tracked, tbox = np.delete(tracked, a[~older]), np.delete(tbox, a[~older], axis=0)
                lost = np.delete(lost, b[older])
        order = np.concatenate([tracked, lost])
        self._mean, self._P, meta = self._mean[order], self._P[order], meta[order]
        self._meta, self._nt = meta, len(tracked)
        shown = np.flatnonzero(meta[: self._nt, _CONF] > 0)
        return self._output(full, rows, shown, tbox[shown])

    def _output(self, full: np.ndarray, rows: np.ndarray, shown: np.ndarray,
                boxes: np.ndarray) -> np.ndarray:  # fmt: skip
        meta = self._meta
        if self.output_rows == "updated":
            ids, det = meta[shown, _ID], meta[shown, _ROW].astype(np.int64)
            order = np.argsort(det, kind="stable")
            ids, det = ids[order], det[order]
        elif len(shown):
            if (meta[shown, _FRESH] > 0).all():
                boxes = boxes.astype(np.float32)  # as _boxes(shown) (exact: computed in float32)
            det, c = _assign(_iou_cost(full[:, :4], boxes), 0.5)[:2]
            ids = meta[shown[c], _ID]
        else:
            ids = det = np.zeros(0, dtype=np.int64)
        keep = ids >= 0  # supervision leaves out a confirmed track without an id yet
        ids, det = ids[keep], det[keep]
        out = np.empty((len(det), 8))
        out[:, :4] = full[det, :4]
        out[:, TRACK_ID] = ids
        out[:, SCORE:CLASS_ID + 1] = full[det, 4:6]
        out[:, DET_INDEX] = rows[det]
        return out
