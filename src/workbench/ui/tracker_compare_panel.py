"""Notebook 07's tracker comparison: SORT, DeepSORT, ByteTrack and OC-SORT on one sequence.

A toggle chooses the tracker; its keys are a :class:`~workbench.ui.ParamPanel` of its schema
(``tracker_2d_node``'s :class:`~workbench.params.schema.Tracker2DParams` for DeepSORT, motion
only; :class:`~workbench.params.trackers.ByteTrackParams` and ``OCSortParams``; SORT keeps its
published settings). A change re-runs that tracker over every frame and re-scores it; the
table shows MOTA, IDF1, HOTA, ID switches, FP and FN of all four, the tracks view the chosen
one's tracks over the frame, and a note says what the tracker fixes and where it still fails.
"""

from __future__ import annotations

import html

import ipywidgets as w
import numpy as np

from ..errors import WorkbenchError
from ..params.schema import Tracker2DParams
from ..params.trackers import ByteTrackParams, OCSortParams
from ..track import runs
from .tracking_panel import frame_image
from .widgets import ParamPanel

__all__ = ["TRACKER_NOTES", "TrackerComparePanel"]

_TITLES = {"sort": "SORT", "deepsort": "DeepSORT", "bytetrack": "ByteTrack", "ocsort": "OC-SORT"}
#: What each tracker fixes and where it still fails (shown under the table).
TRACKER_NOTES = {
    "sort": "SORT (Bewley et al. 2016): a Kalman filter per box, IoU between the predicted "
            "boxes and the detections, one Hungarian assignment. Published settings max_age 1, "
            "min_hits 3, IoU 0.3. Fails when a box is missed for more than a frame (the track "
            "dies) and when the filter's velocity drifts during an occlusion.",
    "deepsort": "DeepSORT (Wojke et al. 2017), as tracker_2d_node runs it: a matching cascade "
                "by track age, gated by the Mahalanobis distance, then IoU; n_init hits "
                "confirm a track and it survives max_age frames. Without appearance features "
                "(as deployed) the cascade has nothing to match on; its filtered boxes lag "
                "behind the detections, which costs false positives against SORT on MOT15.",
    "bytetrack": "ByteTrack (Zhang et al. 2022): every detection is associated, the "
                 "low-score ones in a second stage against the tracks still unmatched, so an "
                 "occluded or blurred object keeps its track; only high-score detections start "
                 "tracks. Fails where IoU fails: fast or far objects whose boxes do not overlap, "
                 "crossings (no appearance).",
    "ocsort": "OC-SORT (Cao et al. 2023): after a gap the filter is re-updated along a virtual "
              "path from the last observation (no drifting velocity); the cost adds how well a "
              "detection continues the track's direction (inertia); the detections left are "
              "matched to the unmatched tracks' last observations. Fails on long occlusions "
              "and on objects that meet and part (no appearance).",
}


def _f(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}"


class TrackerComparePanel:
    """The four 2D trackers on one sequence, one of them tuned live.

    Parameters
    ----------
    seq : Sequence2D
        Detections with the truth (:func:`workbench.track.runs.sequence_from_mot`,
        ``sequence_from_recording``).
    tracker : str
        The tracker chosen first.
    deepsort_params : Tracker2DParams, optional
        DeepSORT's keys (default: the deployed ``tracker_2d_node``'s).
    iou_threshold : float
        Smallest IoU of a track box to a true box for the scores.

    Attributes
    ----------
    choice : ipywidgets.ToggleButtons
    panels : dict of str to ParamPanel
        The tuned keys of DeepSORT, ByteTrack and OC-SORT.
    scores : dict of str to dict
        Tracker -> its scores (:func:`workbench.track.runs.score_tracks_2d`) and ``ms``.
    outputs : dict of str to list
        Tracker -> its ``(K, 8)`` output per frame.
    """

    def __init__(self, seq: runs.Sequence2D, *, tracker: str = "bytetrack",
                 deepsort_params: Tracker2DParams | None = None,
                 iou_threshold: float = 0.5) -> None:
        if not len(seq):
            raise WorkbenchError("TrackerComparePanel: the sequence has no frames")
        if tracker not in runs.KINDS_2D:
            raise WorkbenchError(f"TrackerComparePanel: tracker must be one of "
                                 f"{runs.KINDS_2D}, got {tracker!r}")
        self.seq = seq
        self.iou_threshold = float(iou_threshold)
        self.scores: dict[str, dict] = {}
        self.outputs: dict[str, list] = {}
        self._images: dict[int, np.ndarray] = {}
        self.panels = {
            "deepsort": ParamPanel(deepsort_params or Tracker2DParams(),
                                   lambda _: self._rerun("deepsort"),
                                   names=("max_age", "n_init", "max_iou_distance"),
                                   title="DeepSORT (tracker_2d_node, motion only)"),
            "bytetrack": ParamPanel(ByteTrackParams(), lambda _: self._rerun("bytetrack"),
                                    title="ByteTrack"),
            "ocsort": ParamPanel(OCSortParams(), lambda _: self._rerun("ocsort"),
                                 title="OC-SORT"),
        }
        self.choice = w.ToggleButtons(options=[(_TITLES[k], k) for k in runs.KINDS_2D],
                                      value=tracker, description="tracker")
        self.frame = w.IntSlider(value=len(seq) // 2, min=0, max=len(seq) - 1,
                                 description="frame", continuous_update=False)
        self.table = w.HTML()
        self.table.add_class("wb-tracker-table")
        self.note = w.HTML()
        self.view = w.Image(format="png", layout=w.Layout(width="640px"))
        self.params_box = w.VBox()
        self.choice.observe(lambda _: self._show(), names="value")
        self.frame.observe(lambda _: self._draw(), names="value")
        self.widget = w.VBox([self.choice, w.HBox([
            w.VBox([self.params_box, self.table, self.note], layout=w.Layout(width="460px")),
            w.VBox([self.frame, self.view])], layout=w.Layout(align_items="flex-start"))])
        self.widget.add_class("wb-tracker-compare")
        for kind in runs.KINDS_2D:
            self._run(kind)
        self._show()

    @property
    def tracker(self) -> str:
        """The tracker chosen."""
        return self.choice.value

    def params(self, kind: str):
        """The values in force of ``kind`` (None for SORT: its published settings)."""
        return self.panels[kind].params if kind in self.panels else None

    def choose(self, kind: str) -> None:
        """Show ``kind`` (its keys, its tracks, its note)."""
        if kind not in runs.KINDS_2D:
            raise WorkbenchError(f"TrackerComparePanel: no tracker {kind!r} ({runs.KINDS_2D})")
        self.choice.value = kind

    # --- runs -----------------------------------------------------------------------------

    def _run(self, kind: str) -> None:
        trk = runs.tracker_2d(kind, self.params(kind))
        out, ms = runs.run_2d(trk, self.seq)
        self.outputs[kind] = out
        self.scores[kind] = {**runs.score_tracks_2d(self.seq, out, self.iou_threshold),
                             "ms": ms}

    def _rerun(self, kind: str) -> None:
        self._run(kind)
        self._table()
        if kind == self.tracker:
            self._draw()

    # --- views ----------------------------------------------------------------------------

    def _show(self) -> None:
        kind = self.tracker
        self.params_box.children = [self.panels[kind].widget] if kind in self.panels else \
            [w.HTML("<b>SORT</b>: the published settings (max_age 1, min_hits 3, IoU 0.3)")]
        self.note.value = f"<p>{html.escape(TRACKER_NOTES[kind])}</p>"
        self._table()
        self._draw()

    def _table(self) -> None:
        head = ("<tr><th>tracker</th><th>MOTA</th><th>IDF1</th><th>HOTA</th><th>IDSW</th>"
                "<th>FP</th><th>FN</th><th>ms</th></tr>")
        rows = []
        for k in runs.KINDS_2D:
            s = self.scores[k]
            style = " style='font-weight:bold'" if k == self.tracker else ""
            rows.append(f"<tr{style}><td>{_TITLES[k]}</td><td>{_f(s['mota'])}</td>"
                        f"<td>{_f(s['idf1'])}</td><td>{_f(s['hota'])}</td><td>{s['idsw']}</td>"
                        f"<td>{s['fp']}</td><td>{s['fn']}</td><td>{s['ms']:.0f}</td></tr>")
        self.table.value = (f"<p>{html.escape(self.seq.name)}: {len(self.seq)} frames, IoU >= "
                            f"{self.iou_threshold:g} to the truth</p><table>{head}"
                            + "".join(rows) + "</table>")

    def _image(self, k: int) -> np.ndarray:
        if k not in self._images:
            self._images[k] = frame_image(self.seq, k)
        return self._images[k]

    def _draw(self) -> None:
        import matplotlib.pyplot as plt

        from ..viz.detection import figure_png
        from ..viz.tracking import plot_tracks_image

        k, kind = self.frame.value, self.tracker
        s = self.scores[kind]
        fig, ax = plt.subplots(figsize=(7, 5))
        plot_tracks_image(self._image(k), self.outputs[kind], frame=k, names=self.seq.names,
                          truth_xyxy=self.seq.truth_xyxy[k], ax=ax,
                          title=f"{_TITLES[kind]}, frame {k}: MOTA {_f(s['mota'])} IDF1 "
                          f"{_f(s['idf1'])} IDSW {s['idsw']}")
        fig.tight_layout()
        self.view.value = figure_png(fig)
