"""SORT (Bewley et al. 2016): Kalman box tracks, IoU cost and Hungarian assignment.

The update order is ``abewley/sort``'s: predict every track (a track with a
non-finite prediction is dropped), associate by IoU (one-to-one shortcut when
the thresholded IoU matrix is a permutation, else the Hungarian assignment of
``-IoU``; pairs below ``iou_threshold`` unmatched), update the matched tracks,
start a track per unmatched detection, output the tracks updated this frame
whose hit streak reaches ``min_hits`` (or every such track while
``frame_count <= min_hits``), then delete tracks unseen for more than
``max_age`` frames. Output rows are SORT's (tracks in reverse creation order).

Unlike ``abewley/sort``, ids count per tracker instance (from 1), each track
keeps the class, score and row index of the detection that updated it, and
:meth:`Sort.update` always returns one ``(K, 8)`` array with the columns of
:data:`COLUMNS` (``(0, 8)`` for an empty frame).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import ShapeError, WorkbenchError
from .kalman import BoxKalmanBank, _x_to_xyxy

__all__ = ["COLUMNS", "Sort", "associate", "iou_matrix"]

COLUMNS = ("x1", "y1", "x2", "y2", "track_id", "score", "class_id", "det_index")
"""Names of the columns of :meth:`Sort.update`'s output (``det_index`` -1 for a coasting track)."""
X1, Y1, X2, Y2, TRACK_ID, SCORE, CLASS_ID, DET_INDEX = range(8)
_ID, _TSU, _STREAK, _SCORE, _CLS, _SHOWN = range(6)  # columns of Sort._meta


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` IoU of boxes ``a`` ``(N, 4)`` and ``b`` ``(M, 4)``, ``x1, y1, x2, y2`` (0 where
    the union is empty)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = hi - lo
    np.maximum(wh, 0.0, out=wh)
    inter = wh[..., 0] * wh[..., 1]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def detection_rows(dets: np.ndarray | None, who: str) -> np.ndarray:
    """``(N, 6)`` rows ``x1, y1, x2, y2, score, class_id`` of a frame's detections given as
    ``(N, 4|5|6)`` (score 1 and class 0 when absent; ``None`` or an empty array: ``(0, 6)``);
    a :class:`ShapeError` naming ``who`` otherwise."""
    d = np.zeros((0, 6)) if dets is None else np.asarray(dets, dtype=np.float64)
    if d.size == 0:
        d = np.zeros((0, 6))
    if d.ndim != 2 or d.shape[1] not in (4, 5, 6):
        raise ShapeError(f"{who}: dets must have shape (N, 4|5|6) "
                         f"[x1, y1, x2, y2, score, class], got {d.shape}")  # fmt: skip
    full = np.zeros((len(d), 6))
    full[:, 4] = 1.0
    full[:, : d.shape[1]] = d
    return full


def finite_detection_rows(dets: np.ndarray | None, who: str
                          ) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`detection_rows` without the rows holding a non-finite value: ``(rows, their
    indices in dets, how many were left out)``."""
    full = detection_rows(dets, who)
    det_index = np.arange(len(full))
    if np.isfinite(full).all():
        return full, det_index, 0
    finite = np.isfinite(full).all(axis=1)
    return full[finite], det_index[finite], int((~finite).sum())


def associate(dets: np.ndarray, trks: np.ndarray, iou_threshold: float = 0.3):
    """SORT's ``associate_detections_to_trackers``.

    Returns
    -------
    matches : (K, 2) int ndarray
        Pairs ``(detection, track)``.
    unmatched_dets, unmatched_trks : int ndarrays
    """
    matches, unmatched_dets, mt = _associate(dets, trks, iou_threshold)
    return matches, unmatched_dets, (~mt).nonzero()[0]


def _associate(dets: np.ndarray, trks: np.ndarray, iou_threshold: float):
    """:func:`associate` with the matched-track mask in place of the unmatched tracks."""
    nd, nt = len(dets), len(trks)
    if nd == 0 or nt == 0:
        return (np.zeros((0, 2), dtype=np.int64), np.arange(nd), np.zeros(nt, dtype=bool))
    iou = iou_matrix(dets, trks)
    a = iou > iou_threshold
    rows, cols = a.sum(1), a.sum(0)
    if rows.max() == 1 and cols.max() == 1:
        matches = np.argwhere(a)  # every pair above the threshold (row-major, as np.where)
        return matches, (rows == 0).nonzero()[0], cols > 0
    r, c = linear_sum_assignment(-iou)
    matches = np.stack([r, c], axis=1)
    matches = matches[iou[r, c] >= iou_threshold]
    md = np.zeros(nd, dtype=bool)
    md[matches[:, 0]] = True
    mt = np.zeros(nt, dtype=bool)
    mt[matches[:, 1]] = True
    return matches, (~md).nonzero()[0], mt


class Sort:
    """SORT tracker (one instance per sequence).

    Parameters
    ----------
    max_age : int
        Frames a track may go unmatched before it is deleted.
    min_hits : int
        Consecutive matches before a track is output (SORT's rule: every matched
        track is output during the first ``min_hits`` frames).
    iou_threshold : float
        Minimum IoU of a detection-track match.
    return_coasting : bool
        Also output confirmed tracks not matched this frame (predicted box,
        ``det_index`` -1), for up to ``max_age`` frames.

    Attributes
    ----------
    frame_count : int
        Frames seen.
    skipped_nan : int
        Detections skipped so far for a non-finite box or score.
    """

    def __init__(self, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3,
                 return_coasting: bool = False) -> None:  # fmt: skip
        if int(max_age) < 0 or int(min_hits) < 0:
            raise WorkbenchError(f"Sort: max_age and min_hits must be >= 0, got {max_age}, {min_hits}")
        if not 0.0 <= float(iou_threshold) <= 1.0:
            raise WorkbenchError(f"Sort: iou_threshold must be in [0, 1], got {iou_threshold}")
        self.max_age = int(max_age)
        self.min_hits = int(min_hits)
        self.iou_threshold = float(iou_threshold)
        self.return_coasting = bool(return_coasting)
        self.frame_count = 0
        self.skipped_nan = 0
        self._next_id = 1
        self._kf = BoxKalmanBank()
        # per track: id, frames since its last update, hit streak, score, class, output before
        self._meta = np.zeros((0, 6))

    def __len__(self) -> int:
        """Number of live tracks."""
        return len(self._meta)

    def _keep(self, mask: np.ndarray) -> None:
        self._kf.keep(mask)
        self._meta = self._meta[mask]

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        """Track one frame.

        Parameters
        ----------
        dets : (N, 4), (N, 5) or (N, 6) array or None
            ``x1, y1, x2, y2[, score[, class_id]]`` per detection (score 1 and
            class 0 when absent); ``None`` or ``(0, k)`` for a frame without
            detections. Rows with a non-finite value are skipped and counted in
            :attr:`skipped_nan`.

        Returns
        -------
        (K, 8) float ndarray
            Columns :data:`COLUMNS`; ``det_index`` is the row of ``dets``.
        """
        full, det_index, n_bad = finite_detection_rows(dets, "Sort.update")
        self.skipped_nan += n_bad
        self.frame_count += 1
        with np.errstate(divide="ignore", invalid="ignore"):
            return self._step(full, det_index)

    def _step(self, full: np.ndarray, det_index: np.ndarray) -> np.ndarray:

        # predict (SORT: streak reset for a track already unmatched, then time_since_update += 1)
        self._kf.predict()
        meta = self._meta
        meta[meta[:, _TSU] > 0, _STREAK] = 0
        meta[:, _TSU] += 1
        pred = _x_to_xyxy(self._kf.data)
        if not np.isfinite(pred).all():
            ok = np.isfinite(pred).all(axis=1)
            self._keep(ok)
            pred = pred[ok]
            meta = self._meta

        matches, new_dets, _ = _associate(full[:, :4], pred, self.iou_threshold)
        mi_d, mi_t = matches[:, 0], matches[:, 1]
        matched = full[mi_d]
        self._kf.update(mi_t, matched[:, :4])
        meta[mi_t, _TSU] = 0
        meta[mi_t, _STREAK] += 1
        meta[mi_t, _SCORE:_CLS + 1] = matched[:, 4:6]
        n_old, n_new = len(meta), len(new_dets)
        row_of = np.full(n_old + n_new, -1.0)
        row_of[mi_t] = det_index[mi_d]
        row_of[n_old:] = det_index[new_dets]
        if n_new:
            self._kf.add(full[new_dets, :4])
            new = np.zeros((n_new, 6))
            new[:, _ID] = np.arange(self._next_id, self._next_id + n_new)
            new[:, _SCORE:_CLS + 1] = full[new_dets, 4:6]
            self._next_id += n_new
            meta = self._meta = np.concatenate([meta, new])

        tsu = meta[:, _TSU]
        out_mask = tsu < 1
        if self.frame_count > self.min_hits:
            out_mask &= meta[:, _STREAK] >= self.min_hits
        if self.return_coasting:
            out_mask |= (tsu >= 1) & (tsu <= self.max_age) & (meta[:, _SHOWN] > 0)
            meta[out_mask, _SHOWN] = 1.0
        idx = out_mask.nonzero()[0][::-1]
        rows = meta[idx]
        out = np.empty((len(idx), 8))
        out[:, :4] = _x_to_xyxy(self._kf.data[idx])
        out[:, TRACK_ID] = rows[:, _ID]
        out[:, SCORE:CLASS_ID + 1] = rows[:, _SCORE:_CLS + 1]
        out[:, DET_INDEX] = row_of[idx]
        alive = tsu <= self.max_age
        if not alive.all():
            self._keep(alive)
        return out
