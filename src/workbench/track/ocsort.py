"""OC-SORT (Cao et al. 2023, "Observation-Centric SORT"): SORT with observation-centric
re-update, momentum and recovery.

The motion model is SORT's Kalman box filter (:mod:`workbench.track.kalman`). Each
frame, in the order of the authors' code (``noahcao/OC_SORT``, packaged as ``ocsort``):

1. Detections with ``score > det_thresh`` are the *high* set; those with
   ``BYTE_LOW < score < det_thresh`` the *low* set (used only with ``use_byte``);
   the rest are ignored.
2. Every track is predicted (SORT's predict: ``ds`` zeroed when the area would go
   non-positive); a track whose prediction is not finite is dropped.
3. First association, high detections against predicted boxes, with
   **observation-centric momentum** (OCM): the cost is ``-(IoU + C)`` where
   ``C[d, t] = inertia * score[d] * (pi/2 - angle) / pi`` and ``angle`` is the
   angle between the track's velocity direction (the direction between two of its
   observations, see below) and the direction from the track's observation
   ``delta_t`` frames back (the oldest one within ``delta_t`` frames, else its
   latest) to detection ``d``; ``C`` is 0 for a track without observations. When
   the thresholded IoU matrix (``IoU > iou_threshold``) has at most one entry per
   row and column those pairs are taken as they are, otherwise the Hungarian
   assignment (:func:`scipy.optimize.linear_sum_assignment`) of the cost; pairs with
   ``IoU < iou_threshold`` are dropped.
4. With ``use_byte``, BYTE: low detections against the predicted boxes of the
   tracks left, by ``asso_func`` (when its maximum exceeds ``iou_threshold``: the
   Hungarian assignment of ``-asso_func``, pairs below ``iou_threshold`` dropped).
5. **Observation-centric recovery** (OCR): the high detections left against the
   *last observations* of the tracks left, the same way as BYTE.
6. Matched tracks are updated. A track updated again after frames without an
   observation first gets the **observation-centric re-update** (ORU): its filter is
   reset to the state saved at the first unobserved frame (after that frame's
   predict) and re-run (update,
   predict, ..., update) along a virtual trajectory, linear in centre, width and
   height, from its last observation to the new one; the new observation is then
   applied once more, as in the authors' code. The virtual box of the current frame
   stands for the observation in a later re-update. A track's velocity direction is
   the direction from its observation ``delta_t`` frames back (as in 3.) to the new
   one, renewed at every update after the track's first observation.
7. A track starts for each high detection left. It has no observation yet (its
   birth box only initialises the filter), so it gets neither OCM nor ORU before its
   first update.
8. Output: the tracks updated this frame whose hit streak reaches ``min_hits`` (or
   every updated track while ``frame_count <= min_hits``), in reverse creation order,
   with their last observation as box (the Kalman box when it has none, or when the
   sum of its ``x1, y1, x2, y2, score`` is negative: the authors' placeholder test).
   Tracks unseen for more than ``max_age`` frames are deleted.

Decisions taken from the authors' code rather than the paper: the first association
always uses IoU (``asso_func`` applies to BYTE and OCR); the BYTE low bound 0.1 is
fixed (:data:`BYTE_LOW`); a detection with ``score == det_thresh`` is in neither set;
the z of a box uses ``r = w / (h + 1e-6)``. Unlike the authors' code, ids count per
tracker instance from 1; each output row carries the score, class and row index of
the detection that updated the track this frame (the ``ocsort`` package keeps the
birth score); an IoU with an empty union is 0 (NaN there). The ``ocsort`` 0.0.2
package multiplies the OCM cost by the last column of its detection array, which in
that package is the class id; this module uses the score, as the paper and the
authors' code do.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import WorkbenchError
from .kalman import SORT_P0, SORT_Q, BoxKalmanBank, _x_to_xyxy, update_rows
from .sort import (
    CLASS_ID,
    COLUMNS,
    DET_INDEX,
    SCORE,
    TRACK_ID,
    finite_detection_rows,
    iou_matrix,
)

__all__ = ["ASSO_FUNCS", "BYTE_LOW", "COLUMNS", "OCSort", "ciou_matrix", "ct_dist",
           "diou_matrix", "giou_matrix", "velocity_direction"]  # fmt: skip

BYTE_LOW = 0.1
"""Detections with ``BYTE_LOW < score < det_thresh`` form BYTE's low set."""

_ORU_EPS = 1e-6  # the authors' r = w / (h + 1e-6) of a box's measurement
_NO_OBS = np.full(5, -1.0)  # the authors' placeholder of "no observation"


def _pairwise(a: np.ndarray, b: np.ndarray):
    """Boxes ``a`` (N, 4) and ``b`` (M, 4) as ``(N, 1, 4)`` and ``(1, M, 4)`` float arrays."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)[:, None, :]
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)[None, :, :]
    return a, b


def _enclosing(a: np.ndarray, b: np.ndarray):
    lo = np.minimum(a[..., :2], b[..., :2])
    hi = np.maximum(a[..., 2:], b[..., 2:])
    return hi - lo


def _centre_gap2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ca = (a[..., :2] + a[..., 2:]) / 2.0
    cb = (b[..., :2] + b[..., 2:]) / 2.0
    d = ca - cb
    return d[..., 0] ** 2 + d[..., 1] ** 2


def giou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` generalised IoU of ``a`` (N, 4) and ``b`` (M, 4), as ``(GIoU + 1) / 2``."""
    iou = iou_matrix(a, b)
    a, b = _pairwise(a, b)
    wh = np.maximum(np.minimum(a[..., 2:], b[..., 2:]) - np.maximum(a[..., :2], b[..., :2]), 0.0)
    inter = wh[..., 0] * wh[..., 1]
    enc = _enclosing(a, b)
    area = enc[..., 0] * enc[..., 1]
    return (iou - (area - inter) / area + 1.0) / 2.0


def diou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` distance IoU of ``a`` (N, 4) and ``b`` (M, 4), as ``(DIoU + 1) / 2``."""
    iou = iou_matrix(a, b)
    a, b = _pairwise(a, b)
    enc = _enclosing(a, b)
    outer = enc[..., 0] ** 2 + enc[..., 1] ** 2
    return (iou - _centre_gap2(a, b) / outer + 1) / 2.0


def ciou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` complete IoU of ``a`` (N, 4) and ``b`` (M, 4), as ``(CIoU + 1) / 2``
    (box heights taken one pixel taller in the aspect term, as the authors do)."""
    iou = iou_matrix(a, b)
    a, b = _pairwise(a, b)
    enc = _enclosing(a, b)
    outer = enc[..., 0] ** 2 + enc[..., 1] ** 2
    wa, ha = a[..., 2] - a[..., 0], a[..., 3] - a[..., 1] + 1.0
    wb, hb = b[..., 2] - b[..., 0], b[..., 3] - b[..., 1] + 1.0
    v = (4 / (np.pi**2)) * (np.arctan(wb / hb) - np.arctan(wa / ha)) ** 2
    alpha = v / ((1 - iou) + v)
    return (iou - _centre_gap2(a, b) / outer - alpha * v + 1) / 2.0


def ct_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, M)`` centre-distance similarity of ``a`` (N, 4) and ``b`` (M, 4): ``1 - d / max d``."""
    a, b = _pairwise(a, b)
    d = np.sqrt(_centre_gap2(a, b))
    d = d / d.max()
    return d.max() - d


ASSO_FUNCS = {"iou": iou_matrix, "giou": giou_matrix, "ciou": ciou_matrix,
              "diou": diou_matrix, "ct_dist": ct_dist}  # fmt: skip
"""The similarities ``asso_func`` may name (used by BYTE and OCR)."""


def velocity_direction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N, 2)`` unit directions ``dy, dx`` from the centres of boxes ``a`` to those of ``b``
    (both ``(N, >=4)``; ``1e-6`` added to the norm, as the authors do)."""
    d = (b[:, 2:4] + b[:, :2]) / 2.0 - (a[:, 2:4] + a[:, :2]) / 2.0
    dy, dx = d[:, 1], d[:, 0]
    norm = np.sqrt(dy**2 + dx**2) + 1e-6
    return np.stack([dy / norm, dx / norm], axis=1)


def _box_z(b: np.ndarray) -> np.ndarray:
    """``(N, 4)`` measurements ``u, v, s, r`` of boxes, with the authors' ``r = w / (h + 1e-6)``."""
    w = b[:, 2] - b[:, 0]
    h = b[:, 3] - b[:, 1]
    return np.stack([b[:, 0] + w / 2.0, b[:, 1] + h / 2.0, w * h, w / (h + _ORU_EPS)], axis=1)


_QP = np.diag(SORT_Q)[:4]
_QV = np.append(np.diag(SORT_Q)[4:], 0.0)
_P0 = np.concatenate([np.diag(SORT_P0)[:4], np.zeros(4), np.append(np.diag(SORT_P0)[4:], 0.0)])


class _ObservedBank(BoxKalmanBank):
    """:class:`BoxKalmanBank` fed measurements ``u, v, s, r`` directly, with the unguarded
    predict of a subset that ORU's virtual trajectory runs."""

    def add_z(self, z: np.ndarray) -> None:
        rows = np.zeros((len(z), 20))
        rows[:, :4] = z
        rows[:, 8:] = _P0
        self.data = np.concatenate([self.data, rows])

    @staticmethod
    def predict_rows(D: np.ndarray) -> None:
        """filterpy's predict of the ``(M, 20)`` rows ``D`` in place (no area guard)."""
        D[:, :4] += D[:, 4:8]
        b, d = D[:, 12:16], D[:, 16:20]
        D[:, 8:12] += (b + d) + b + _QP
        b += d
        d += _QV

    update_rows = staticmethod(update_rows)  # the bank's own update, on rows


def _assign(sim: np.ndarray, threshold: float):
    """Hungarian pairs of a similarity matrix kept when ``sim >= threshold``, or none when
    ``sim.max() <= threshold`` (BYTE's and OCR's rule). Returns ``(rows, cols)`` or None."""
    if not sim.max() > threshold:
        return None
    r, c = linear_sum_assignment(-sim)
    ok = sim[r, c] >= threshold
    return r[ok], c[ok]


def _first_association(dets: np.ndarray, pred: np.ndarray, k_obs: np.ndarray,
                       velocity: np.ndarray, iou_threshold: float, inertia: float):  # fmt: skip
    """OCM association of ``(D, 5)`` detections and ``(T, 4)`` predicted boxes.

    Returns ``(det, trk)`` matched pairs, then the unmatched detections and tracks in
    the authors' order (never assigned ascending, then those of dropped pairs).
    """
    nd, nt = len(dets), len(pred)
    if nt == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.arange(nd), e
    iou = iou_matrix(dets[:, :4], pred)
    if nd == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e, np.arange(nt)
    above = iou > iou_threshold
    if above.sum(1).max() == 1 and above.sum(0).max() == 1:
        md, mt = above.nonzero()
    else:
        # (T, D) directions from each track's k-th previous observation to each detection
        cd = (dets[:, 0:2] + dets[:, 2:4]) / 2.0
        co = (k_obs[:, 0:2] + k_obs[:, 2:4]) / 2.0
        dx = cd[None, :, 0] - co[:, None, 0]
        dy = cd[None, :, 1] - co[:, None, 1]
        norm = np.sqrt(dx**2 + dy**2) + 1e-6
        cos = velocity[:, 1:2] * (dx / norm) + velocity[:, 0:1] * (dy / norm)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        diff = (np.pi / 2.0 - np.abs(angle)) / np.pi
        valid = (k_obs[:, 4] >= 0).astype(np.float64)[:, None]
        cost = ((valid * diff) * inertia).T * dets[:, 4:5]
        md, mt = linear_sum_assignment(-(iou + cost))
    keep = iou[md, mt] >= iou_threshold
    free_d = np.ones(nd, dtype=bool)
    free_d[md] = False
    free_t = np.ones(nt, dtype=bool)
    free_t[mt] = False
    um_d = np.concatenate([free_d.nonzero()[0], md[~keep]])
    um_t = np.concatenate([free_t.nonzero()[0], mt[~keep]])
    return md[keep], mt[keep], um_d, um_t


def _integer(name: str, value, low: int) -> int:
    try:
        v = int(value)
        ok = v == value and v >= low
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise WorkbenchError(f"OCSort: {name} must be an integer >= {low}, got {value!r}")
    return v


def _real(name: str, value, low: float, high: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not low <= v <= high:
        raise WorkbenchError(f"OCSort: {name} must be in [{low}, {high}], got {value!r}")
    return v


class OCSort:
    """OC-SORT tracker (one instance per sequence); the rules are the module's.

    Parameters
    ----------
    det_thresh : float, in [0, 1]
        Detections with a higher score start and continue tracks; lower ones (above
        :data:`BYTE_LOW`) only continue tracks, with ``use_byte``. The default, 0.05,
        is the ``ocsort`` package's (the authors' scripts pass 0.6 for MOT17).
    max_age : int, >= 0
        Frames a track may go unmatched before it is deleted.
    min_hits : int, >= 0
        Consecutive matches before a track is output (every matched track is output
        during the first ``min_hits`` frames).
    iou_threshold : float, in [0, 1]
        Minimum similarity of a match, in every stage.
    delta_t : int, >= 1
        Frames between the observations that give a track's velocity direction.
    asso_func : str
        Similarity of BYTE and OCR, a key of :data:`ASSO_FUNCS`.
    inertia : float, finite and >= 0
        Weight of OCM's direction-consistency term.
    use_byte : bool
        Run BYTE's association of low-score detections.

    Attributes
    ----------
    frame_count : int
        Frames seen.
    skipped_nan : int
        Detections skipped so far for a non-finite box, score or class.
    """

    def __init__(self, det_thresh: float = 0.05, max_age: int = 30, min_hits: int = 3,
                 iou_threshold: float = 0.3, delta_t: int = 3, asso_func: str = "iou",
                 inertia: float = 0.2, use_byte: bool = False) -> None:  # fmt: skip
        self.det_thresh = _real("det_thresh", det_thresh, 0.0, 1.0)
        self.max_age = _integer("max_age", max_age, 0)
        self.min_hits = _integer("min_hits", min_hits, 0)
        self.iou_threshold = _real("iou_threshold", iou_threshold, 0.0, 1.0)
        self.delta_t = _integer("delta_t", delta_t, 1)
        if not isinstance(asso_func, str) or asso_func not in ASSO_FUNCS:
            raise WorkbenchError(f"OCSort: asso_func must be one of {sorted(ASSO_FUNCS)}, "
                                 f"got {asso_func!r}")  # fmt: skip
        self.asso_func = asso_func
        self._asso = ASSO_FUNCS[asso_func]
        self.inertia = _real("inertia", inertia, 0.0, math.inf)
        if not math.isfinite(self.inertia):
            raise WorkbenchError(f"OCSort: inertia must be finite, got {inertia!r}")
        if not isinstance(use_byte, bool | np.bool_):
            raise WorkbenchError(f"OCSort: use_byte must be a bool, got {use_byte!r}")
        self.use_byte = bool(use_byte)
        self.frame_count = 0
        self.skipped_nan = 0
        self._next_id = 1
        self._kf = _ObservedBank()
        k = self.delta_t
        # per track (row order = creation order)
        self._t = {
            "id": np.zeros(0, np.int64),
            "birth": np.zeros(0, np.int64),  # frame of birth: age = frame_count - birth
            "tsu": np.zeros(0, np.int64),  # frames since the last update
            "streak": np.zeros(0, np.int64),
            "score": np.zeros(0),
            "cls": np.zeros(0),
            "row": np.zeros(0, np.int64),  # row of dets that updated it this frame
            "last": np.zeros((0, 5)),  # last observation x1 y1 x2 y2 score (-1s: none)
            "vel": np.zeros((0, 2)),  # velocity direction dy, dx (0, 0: none yet)
            "ring_age": np.zeros((0, k), np.int64),  # observations of the last delta_t ages
            "ring": np.zeros((0, k, 5)),
            "observed": np.zeros(0, bool),  # its last filter update had a box (not coasting)
            "frozen": np.zeros((0, 20)),  # filter saved at the first unobserved frame
            "has_frozen": np.zeros(0, bool),
            "anchor": np.zeros((0, 4)),  # measurement the next virtual trajectory starts at
            "anchor_frame": np.zeros(0, np.int64),
        }

    def __len__(self) -> int:
        """Number of live tracks."""
        return len(self._t["id"])

    def _keep(self, mask: np.ndarray) -> None:
        self._kf.keep(mask)
        for k, v in self._t.items():
            self._t[k] = v[mask]

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        """Track one frame.

        Parameters
        ----------
        dets : (N, 4), (N, 5) or (N, 6) array or None
            ``x1, y1, x2, y2[, score[, class_id]]`` per detection (score 1 and class 0
            when absent); ``None`` or ``(0, k)`` for a frame without detections. Rows
            with a non-finite value are skipped and counted in :attr:`skipped_nan`;
            a finite score outside ``[0, 1]`` raises :class:`WorkbenchError`.

        Returns
        -------
        (K, 8) float ndarray
            Columns :data:`COLUMNS`; ``det_index`` is the row of ``dets``.
        """
        full, det_index, n_bad = finite_detection_rows(dets, "OCSort.update")
        self.skipped_nan += n_bad
        bad = (full[:, 4] < 0.0) | (full[:, 4] > 1.0)
        if bad.any():
            i = int(bad.nonzero()[0][0])
            raise WorkbenchError(f"OCSort.update: detection row {int(det_index[i])} has score "
                                 f"{float(full[i, 4])!r}, outside [0, 1]")  # fmt: skip
        self.frame_count += 1
        with np.errstate(divide="ignore", invalid="ignore"):
            return self._step(full, det_index)

    def _k_previous(self, age: np.ndarray) -> np.ndarray:
        """``(T, 5)`` observation of each track ``delta_t`` frames back (the oldest within
        ``delta_t`` frames, else the last one, else the placeholder)."""
        t = self._t
        out = t["last"].copy()
        k = self.delta_t
        if not len(out):
            return out
        want = age[:, None] - np.arange(k, 0, -1)[None, :]  # oldest first
        slot = want % k
        rows = np.arange(len(out))[:, None]
        hit = t["ring_age"][rows, slot] == want
        any_hit = hit.any(axis=1)
        first = hit.argmax(axis=1)
        r = any_hit.nonzero()[0]
        out[r] = t["ring"][r, slot[r, first[r]]]
        return out

    def _step(self, full: np.ndarray, det_index: np.ndarray) -> np.ndarray:
        s = full[:, 4]
        hi = s > self.det_thresh
        high, high_index = full[hi], det_index[hi]
        lo = (s > BYTE_LOW) & (s < self.det_thresh)
        low, low_index = full[lo], det_index[lo]

        t = self._t
        self._kf.predict()
        t["streak"][t["tsu"] > 0] = 0
        t["tsu"] += 1
        pred = _x_to_xyxy(self._kf.data)
        if not np.isfinite(pred).all():
            ok = np.isfinite(pred).all(axis=1)
            self._keep(ok)
            pred = pred[ok]
            t = self._t
        age = self.frame_count - t["birth"]
        k_obs = self._k_previous(age)
        last_boxes = t["last"].copy()

        md, mt, um_d, um_t = _first_association(high[:, :5], pred, k_obs, t["vel"],
                                                self.iou_threshold, self.inertia)  # fmt: skip
        trk = [mt]
        rows = [high[md]]
        index = [high_index[md]]
        if self.use_byte and len(low) and len(um_t):
            got = _assign(self._asso(low[:, :4], pred[um_t]), self.iou_threshold)
            if got is not None:
                r, c = got
                trk.append(um_t[c])
                rows.append(low[r])
                index.append(low_index[r])
                um_t = np.setdiff1d(um_t, um_t[c])
        if len(um_d) and len(um_t):
            got = _assign(self._asso(high[um_d, :4], last_boxes[um_t, :4]), self.iou_threshold)
            if got is not None:
                r, c = got
                trk.append(um_t[c])
                rows.append(high[um_d[r]])
                index.append(high_index[um_d[r]])
                um_d = np.setdiff1d(um_d, um_d[r])
                um_t = np.setdiff1d(um_t, um_t[c])

        # coasting tracks: save the filter at the first unobserved frame (for ORU)
        um_t = um_t.astype(np.int64)
        first_miss = um_t[t["observed"][um_t]]
        t["frozen"][first_miss] = self._kf.data[first_miss]
        t["has_frozen"][first_miss] = True
        t["observed"][um_t] = False

        self._observe(np.concatenate(trk).astype(np.int64), np.concatenate(rows),
                      np.concatenate(index), k_obs, age)  # fmt: skip
        self._birth(high[um_d.astype(np.int64)], high_index[um_d.astype(np.int64)])
        return self._output()

    def _observe(self, idx: np.ndarray, rows: np.ndarray, index: np.ndarray,
                 k_obs: np.ndarray, age: np.ndarray) -> None:  # fmt: skip
        """Update tracks ``idx`` with detection rows ``rows`` (ORU first where due)."""
        if not len(idx):
            return
        t = self._t
        box = rows[:, :5]
        t["score"][idx] = rows[:, 4]
        t["cls"][idx] = rows[:, 5]
        t["row"][idx] = index
        renew = t["last"][idx].sum(axis=1) >= 0
        t["vel"][idx[renew]] = velocity_direction(k_obs[idx[renew]], box[renew])
        t["last"][idx] = box
        a = age[idx]
        slot = a % self.delta_t
        t["ring_age"][idx, slot] = a
        t["ring"][idx, slot] = box
        t["tsu"][idx] = 0
        t["streak"][idx] += 1

        z = _box_z(box[:, :4])
        anchor = z.copy()
        oru = ~t["observed"][idx] & t["has_frozen"][idx]
        if oru.any():
            anchor[oru] = self._re_update(idx[oru], z[oru])
        D = self._kf.data[idx]
        _ObservedBank.update_rows(D, z)
        self._kf.data[idx] = D
        t["observed"][idx] = True
        t["anchor"][idx] = anchor
        t["anchor_frame"][idx] = self.frame_count

    def _re_update(self, idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        """ORU of tracks ``idx`` re-observed as ``z``: restore the saved filter and run it
        along the virtual trajectory from the anchor to ``z``; returns the last virtual
        measurement (``(M, 4)``)."""
        t = self._t
        gap = self.frame_count - t["anchor_frame"][idx]
        order = np.argsort(-gap, kind="stable")  # longest gap first: the active tracks are a prefix
        idx, z, gap = idx[order], z[order], gap[order]
        D = t["frozen"][idx]
        a = t["anchor"][idx]
        # centre, width and height (w = sqrt(s r), h = sqrt(s / r)) at both ends
        start = np.stack([a[:, 0], a[:, 1], np.sqrt(a[:, 2] * a[:, 3]),
                          np.sqrt(a[:, 2] / a[:, 3])], axis=1)  # fmt: skip
        end = np.stack([z[:, 0], z[:, 1], np.sqrt(z[:, 2] * z[:, 3]),
                        np.sqrt(z[:, 2] / z[:, 3])], axis=1)  # fmt: skip
        step = (end - start) / gap[:, None].astype(np.float64)
        active = np.searchsorted(-gap, -np.arange(int(gap[0]) + 2), side="right")  # #(gap >= i)
        v = np.empty((len(idx), 4))
        for i in range(1, int(gap[0]) + 1):
            m = active[i]
            p = start[:m] + i * step[:m]
            v[:m, :2] = p[:, :2]
            v[:m, 2] = p[:, 2] * p[:, 3]
            v[:m, 3] = p[:, 2] / p[:, 3]
            _ObservedBank.update_rows(D[:m], v[:m])
            _ObservedBank.predict_rows(D[: active[i + 1]])
        self._kf.data[idx] = D
        last = np.empty_like(v)
        last[order] = v
        return last

    def _birth(self, rows: np.ndarray, index: np.ndarray) -> None:
        n = len(rows)
        if not n:
            return
        k = self.delta_t
        self._kf.add_z(_box_z(rows[:, :4]))
        new = {
            "id": np.arange(self._next_id, self._next_id + n),
            "birth": np.full(n, self.frame_count),
            "tsu": np.zeros(n, np.int64),
            "streak": np.zeros(n, np.int64),
            "score": rows[:, 4],
            "cls": rows[:, 5],
            "row": index,
            "last": np.tile(_NO_OBS, (n, 1)),
            "vel": np.zeros((n, 2)),
            "ring_age": np.full((n, k), np.iinfo(np.int64).min),
            "ring": np.zeros((n, k, 5)),
            "observed": np.zeros(n, bool),
            "frozen": np.zeros((n, 20)),
            "has_frozen": np.zeros(n, bool),
            "anchor": np.zeros((n, 4)),
            "anchor_frame": np.zeros(n, np.int64),
        }
        self._next_id += n
        for key, v in new.items():
            self._t[key] = np.concatenate([self._t[key], v.astype(self._t[key].dtype)])

    def _output(self) -> np.ndarray:
        t = self._t
        tsu = t["tsu"]
        show = tsu < 1
        if self.frame_count > self.min_hits:
            show &= t["streak"] >= self.min_hits
        idx = show.nonzero()[0][::-1]
        out = np.empty((len(idx), 8))
        last = t["last"][idx]
        has = last.sum(axis=1) >= 0
        out[:, :4] = np.where(has[:, None], last[:, :4], _x_to_xyxy(self._kf.data[idx]))
        out[:, TRACK_ID] = t["id"][idx]
        out[:, SCORE] = t["score"][idx]
        out[:, CLASS_ID] = t["cls"][idx]
        out[:, DET_INDEX] = t["row"][idx]
        alive = tsu <= self.max_age
        if not alive.all():
            self._keep(alive)
        return out
