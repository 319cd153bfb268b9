"""``workbench bench track``: SORT against a straightforward SORT with one filterpy filter
per track."""

from __future__ import annotations

import statistics
import time

from tqdm.auto import tqdm

from ..errors import WorkbenchError
from ._timing import _paired_median_ms

__all__ = ["ReferenceSort", "format_track_table", "mot_det_frames", "run_track_bench"]


class _ReferenceBoxTrack:
    """One track of the straightforward SORT: its own filterpy KalmanFilter (SORT's settings)."""

    def __init__(self, xyxy, track_id: int) -> None:
        import numpy as np
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=7, dim_z=4)
        kf.F = np.array([[1, 0, 0, 0, 1, 0, 0], [0, 1, 0, 0, 0, 1, 0], [0, 0, 1, 0, 0, 0, 1],
                         [0, 0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 1, 0],
                         [0, 0, 0, 0, 0, 0, 1]], dtype=float)  # fmt: skip
        kf.H = np.array([[1, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0, 0],
                         [0, 0, 0, 1, 0, 0, 0]], dtype=float)  # fmt: skip
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4] = self._z(xyxy)
        self.kf, self.id, self.tsu, self.streak = kf, track_id, 0, 0

    @staticmethod
    def _z(b):
        import numpy as np

        w, h = b[2] - b[0], b[3] - b[1]
        return np.array([b[0] + w / 2.0, b[1] + h / 2.0, w * h, w / float(h)]).reshape(4, 1)

    def box(self):
        import numpy as np

        x = self.kf.x[:, 0]
        w = np.sqrt(x[2] * x[3])
        h = x[2] / w
        return np.array([x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0])

    def predict(self):
        if self.kf.x[6, 0] + self.kf.x[2, 0] <= 0:
            self.kf.x[6] *= 0.0
        self.kf.predict()
        if self.tsu > 0:
            self.streak = 0
        self.tsu += 1
        return self.box()

    def update(self, xyxy) -> None:
        self.tsu = 0
        self.streak += 1
        self.kf.update(self._z(xyxy))


class ReferenceSort:
    """A straightforward SORT written for the benchmark (abewley/sort's algorithm and order).

    One filterpy ``KalmanFilter`` per track in a Python list, SORT's numpy ``iou_batch``,
    its one-to-one shortcut, else scipy's ``linear_sum_assignment``. :meth:`update` takes
    ``(N, 4+)`` boxes and returns ``(K, 5)`` rows ``x1, y1, x2, y2, id`` in SORT's order.
    """

    def __init__(self, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3) -> None:
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.trackers: list[_ReferenceBoxTrack] = []
        self.frame_count = 0
        self.next_id = 1

    def update(self, dets):
        import numpy as np
        from scipy.optimize import linear_sum_assignment

        self.frame_count += 1
        preds, kept = [], []
        for t in self.trackers:
            p = t.predict()
            if np.all(np.isfinite(p)):
                preds.append(p)
                kept.append(t)
        self.trackers = kept
        trks = np.array(preds).reshape(-1, 4)
        dets = np.asarray(dets, dtype=float).reshape(-1, dets.shape[1] if len(dets) else 4)
        matched, unmatched = [], list(range(len(dets)))
        if len(dets) and len(trks):
            a, b = dets[:, None, :4], trks[None, :, :]
            w = np.maximum(0.0, np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]))
            h = np.maximum(0.0, np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]))
            wh = w * h
            iou = wh / ((a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
                        + (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1]) - wh)  # fmt: skip
            above = (iou > self.iou_threshold).astype(int)
            if above.sum(1).max() == 1 and above.sum(0).max() == 1:
                rows, cols = np.where(above)
            else:
                rows, cols = linear_sum_assignment(-iou)
            matched = [(i, j) for i, j in zip(rows, cols, strict=True) if iou[i, j] >= self.iou_threshold]
            done = {i for i, _ in matched}
            unmatched = [i for i in range(len(dets)) if i not in done]
        for i, j in matched:
            self.trackers[j].update(dets[i, :4])
        for i in unmatched:
            self.trackers.append(_ReferenceBoxTrack(dets[i, :4], self.next_id))
            self.next_id += 1
        out = []
        for t in reversed(self.trackers):
            if t.tsu < 1 and (t.streak >= self.min_hits or self.frame_count <= self.min_hits):
                out.append(np.append(t.box(), t.id))
        self.trackers = [t for t in self.trackers if t.tsu <= self.max_age]
        return np.array(out).reshape(-1, 5)


def mot_det_frames(path) -> list:
    """The frames 1..last of a MOT det.txt as ``(N, 5)`` arrays ``x1, y1, x2, y2, conf``."""
    import numpy as np

    from ..io.mot import read_mot

    tab = read_mot(path)
    n = int(tab.frames.max()) if len(tab) else 0
    order = np.argsort(tab.frames, kind="stable")
    dets = np.concatenate([tab.xyxy, tab.conf[:, None]], axis=1)[order]
    bounds = np.searchsorted(tab.frames[order], np.arange(1, n + 2))
    return [dets[bounds[k]:bounds[k + 1]] for k in range(n)]


def run_track_bench(repeat: int = 5, *, max_age: int = 1, min_hits: int = 3,
                    iou_threshold: float = 0.3, progress: bool = True) -> dict:  # fmt: skip
    """Time :class:`~workbench.track.Sort` over the 11 MOT15 detection files against
    :class:`ReferenceSort` (the same algorithm, one filterpy filter per track).

    Both run over every frame of ``../shared/data/mot/det/*/det.txt`` (read once before
    timing), alternately ``repeat`` times after one untimed run; medians of the total
    time are reported as frames per second, and the outputs compared frame by frame
    (same track ids in the same order, boxes within 1e-6 px).

    Returns
    -------
    dict
        ``{"repeat", "sequences", "frames", "tracks", "rows", "ours_fps", "reference_fps",
        "speedup", "same_tracks", "max_box_diff"}``.
    """
    import numpy as np

    from ..io.shared import shared_path
    from ..track import runs
    from ..track.sort import Sort

    repeat = int(repeat)
    if repeat < 1:
        raise WorkbenchError(f"bench: --repeat must be >= 1, got {repeat}")
    root = shared_path("mot/det")
    files = sorted(root.glob("*/det.txt"))
    if not files:
        raise WorkbenchError(f"bench track: no */det.txt under {root}")
    seqs = [mot_det_frames(f) for f in files]
    n_frames = sum(len(s) for s in seqs)
    cfg = {"max_age": max_age, "min_hits": min_hits, "iou_threshold": iou_threshold}

    def ours():
        out = []
        for frames in seqs:
            t = Sort(**cfg)
            out.append([t.update(d) for d in frames])
        return out

    def reference():
        out = []
        for frames in seqs:
            t = ReferenceSort(**cfg)
            out.append([t.update(d) for d in frames])
        return out

    with tqdm(total=2 * repeat, desc="bench track", unit="run", disable=not progress) as bar:
        (ours_ms, a), (ref_ms, b) = _paired_median_ms(ours, reference, repeat, bar)
    same, diff, tracks, rows = True, 0.0, 0, 0
    for sa, sb in zip(a, b, strict=True):
        ids = set()
        for fa, fb in zip(sa, sb, strict=True):
            rows += len(fa)
            ids.update(fa[:, 4].tolist())
            if len(fa) != len(fb) or not np.array_equal(fa[:, 4], fb[:, 4]):
                same = False
            elif len(fa):
                diff = max(diff, float(np.abs(fa[:, :4] - fb[:, :4]).max()))
        tracks += len(ids)
    others = {}
    with tqdm(total=len(OTHER_TRACKERS) * repeat, desc="bench track (others)", unit="run",
              disable=not progress) as bar:
        for kind in OTHER_TRACKERS:
            times = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                for frames in seqs:
                    t = runs.tracker_2d(kind)
                    for d in frames:
                        t.update(d)
                times.append((time.perf_counter() - t0) * 1e3)
                bar.update()
            ms = statistics.median(times)
            others[kind] = {"fps": round(n_frames / (ms / 1e3), 1),
                            "vs_reference": round(ref_ms / ms, 3)}
    return {
        "repeat": repeat, "sequences": len(files), "frames": n_frames, "tracks": tracks,
        "rows": rows, "ours_fps": round(n_frames / (ours_ms / 1e3), 1),
        "reference_fps": round(n_frames / (ref_ms / 1e3), 1),
        "speedup": round(ref_ms / ours_ms, 3), "same_tracks": bool(same and diff <= 1e-6),
        "max_box_diff": diff, "others": others,
    }  # fmt: skip


def format_track_table(result: dict) -> str:
    """A text table of :func:`run_track_bench`'s result."""
    return "\n".join([
        f"SORT over {result['sequences']} MOT15 detection files, {result['frames']} frames, "
        f"medians of {result['repeat']} runs",
        f"workbench Sort (batched Kalman)         {result['ours_fps']:10.1f} frames/s",
        f"straightforward SORT (filterpy / track) {result['reference_fps']:10.1f} frames/s"
        f"  ({result['speedup']:.2f}x)",
        f"{result['tracks']} tracks, {result['rows']} rows; same tracks: {result['same_tracks']} "
        f"(max box difference {result['max_box_diff']:.2e} px)",
        *[f"{_NAMES[k]:<40}{v['fps']:10.1f} frames/s  ({v['vs_reference']:.2f}x the "
          "straightforward SORT)" for k, v in result.get("others", {}).items()],
    ])  # fmt: skip


#: The trackers timed beside SORT (their defaults; DeepSORT motion only).
OTHER_TRACKERS = ("deepsort", "bytetrack", "ocsort")
_NAMES = {"deepsort": "DeepSORT (motion only, deployed keys)", "bytetrack": "ByteTrack",
          "ocsort": "OC-SORT"}
