"""The tracking panel of notebook 07: the tracker nodes' settings live, tracks over the frames
and in the bird's-eye view, MOTA / IDF1 / ID switches against the truth, export.

Two :class:`~workbench.ui.ParamPanel` of the deployed schemas: ``tracker_2d_node``
(:class:`~workbench.params.schema.Tracker2DParams`, DeepSORT on a :class:`Sequence2D`) and a
3D tracker node (:class:`~workbench.params.schema.Tracker3DClustersParams` or
``Tracker3DMatchesParams``: the deployed 3D tracker and the improved one on a
:class:`Sequence3D`). A change re-runs that side's trackers over every frame
(:mod:`workbench.track.runs`) and re-scores them against the truth's track ids; SORT with its
published settings is the fixed reference of the 2D side. The keys a view does not use are
shown disabled with the reason (no appearance features: ``metric``, ``matching_threshold``,
``budget``; the 3D tracker never has features). The export writes the tuned keys into a copy
of the params file (every namespace with the node) and reads them back.
"""

from __future__ import annotations

import html
import time
from dataclasses import replace
from pathlib import Path

import ipywidgets as w
import numpy as np

from ..errors import WorkbenchError
from ..params.rosyaml import ParamsFile
from ..params.schema import Tracker2DParams, schema_for
from ..track import runs
from .session_link import KeepsValues, SessionLink, keep_row
from .widgets import ParamPanel, show_export

__all__ = ["TRACKER_KEYS", "TrackingPanel", "tuned_tracker_params"]

TRACKER_KEYS = ("max_iou_distance", "max_age", "n_init", "metric", "matching_threshold", "budget")
"""The tracker nodes' keys users tune (the panel's widgets and the export)."""
_APPEARANCE = ("metric", "matching_threshold", "budget")
NODES_3D = ("tracker_3d_node_clusters", "tracker_3d_node_matches")


def tuned_tracker_params(pf: ParamsFile, params, namespace: str | None = None,
                         keys=TRACKER_KEYS) -> ParamsFile:  # fmt: skip
    """``pf`` with ``keys`` of ``params`` (a tracker node schema instance) in every namespace
    that has that node (or the one of ``namespace``); nothing else changes."""
    node = type(params).node_name
    spaces = [namespace] if namespace is not None else pf.namespaces_with(node)
    if not spaces:
        raise WorkbenchError(f"{pf.name}: no {node} in the file")
    out = pf
    for ns in spaces:
        base = pf.node_params(type(params), ns)
        out = out.apply(replace(base, **{k: getattr(params, k) for k in keys}), ns)
    return out


def frame_image(seq: runs.Sequence2D, k: int) -> np.ndarray:
    """Frame ``k``'s image of a 2D sequence (BGR), or without one a grey canvas covering every
    box of the sequence."""
    path = seq.images[k] if k < len(seq.images) else None
    if path is not None:
        from ..detect.onnx_runner import read_image

        return read_image(path)
    boxes = [b for b in seq.dets + seq.truth_xyxy if len(b)]
    hi = np.max([b[:, 2:4].max(axis=0) for b in boxes], axis=0) if boxes else (640, 480)
    return np.full((int(hi[1]) + 20, int(hi[0]) + 20, 3), 90, np.uint8)


def _node_params(link, cls):
    if link.params_file.namespaces_with(cls.node_name):
        return link.in_force(cls)
    return cls()


class TrackingPanel(KeepsValues):
    """2D and 3D trackers on sequences with truth, tuned with the tracker nodes' keys.

    Parameters
    ----------
    seq2d : Sequence2D, optional
        2D detections with the truth (DeepSORT against SORT); its ``images`` are drawn
        when given (a blank canvas otherwise, e.g. MOT15 without images).
    seq3d : Sequence3D, optional
        3D boxes with the truth (deployed against improved 3D tracker).
    params : path, optional
        Params file with the tracker nodes (default: the sample rig's; absent nodes take
        their defaults).
    node_3d : str
        The 3D tracker node the 3D panel edits (``tracker_3d_node_clusters`` or
        ``tracker_3d_node_matches``).
    namespace : str, optional
    iou_threshold : float
        2D scoring: IoU of a match.
    max_distance : float
        3D scoring: centre distance of a match (m); also the improved tracker's gate.
    encoder : callable, optional
        Appearance encoder for DeepSORT (``encoder(image, boxes)``, run on ``seq2d.images``);
        without it DeepSORT runs on motion only and the appearance keys are disabled.
    export_path : str

    Attributes
    ----------
    panel_2d, panel_3d : ParamPanel or None
    frame : ipywidgets.IntSlider
    outputs : dict
        Tracker name -> list of per-frame outputs at the values in force.
    scores : dict
        Tracker name -> scores (:func:`~workbench.track.runs.score_tracks_2d` /
        :func:`~workbench.track.runs.evaluate_3d`).
    times : dict
        Milliseconds of the last update.
    """

    def __init__(self, seq2d: runs.Sequence2D | None = None, seq3d: runs.Sequence3D | None = None,
                 *, params: str | Path | None = None, node_3d: str = "tracker_3d_node_clusters",
                 namespace: str | None = None, iou_threshold: float = 0.5,
                 max_distance: float = 1.0, encoder=None,
                 export_path: str = "out/tuned_params.yaml", session=None) -> None:  # fmt: skip
        if seq2d is None and seq3d is None:
            raise WorkbenchError("TrackingPanel: give a 2D or a 3D sequence (or both)")
        n = {len(s) for s in (seq2d, seq3d) if s is not None}
        if 0 in n:
            raise WorkbenchError("TrackingPanel: a sequence has no frames")
        self.seq2d, self.seq3d = seq2d, seq3d
        self.namespace = namespace
        self.iou_threshold, self.max_distance = float(iou_threshold), float(max_distance)
        self.encoder = encoder
        self.link = SessionLink(session, params, namespace)
        self.params_path = self.link.params_path
        self.params_file = self.link.params_file
        self.outputs: dict[str, list] = {}
        self.scores: dict[str, dict] = {}
        self.labels: dict[str, list] = {}
        self.times: dict[str, float] = {}
        self._images: dict[int, np.ndarray] = {}

        self.panel_2d = self.panel_3d = None
        if seq2d is not None:
            unused = {} if encoder is not None else dict.fromkeys(
                _APPEARANCE, "no appearance features (motion only): every appearance distance 0")
            self.panel_2d = ParamPanel(_node_params(self.link, Tracker2DParams),
                                       lambda _: self.update("2d"), unused, names=TRACKER_KEYS,
                                       title="tracker_2d_node (DeepSORT)")  # fmt: skip
        if seq3d is not None:
            if node_3d not in NODES_3D:
                raise WorkbenchError(f"node_3d: {node_3d!r} is not a 3D tracker node {NODES_3D}")
            cls = schema_for(node_3d)
            self.panel_3d = ParamPanel(
                _node_params(self.link, cls), lambda _: self.update("3d"),
                dict.fromkeys(_APPEARANCE, "the 3D tracker has no appearance features"),
                names=TRACKER_KEYS, title=f"{node_3d} (deployed; improved: max_age, n_init)")
        longest = max(n)
        self.frame = w.IntSlider(value=longest // 2, min=0, max=longest - 1, description="frame",
                                 continuous_update=False)  # fmt: skip
        self.image_view = w.Image(format="png", layout=w.Layout(width="720px"))
        self.bev_view = w.Image(format="png", layout=w.Layout(width="720px"))
        self.metrics = w.HTML()
        self.metrics.add_class("wb-tracking-metrics")
        self.export_path = w.Text(value=export_path, description="export to",
                                  layout=w.Layout(width="420px"))  # fmt: skip
        self.export_button = w.Button(description="export params", button_style="success",
                                      icon="save")  # fmt: skip
        self.export_status = w.HTML()
        self.frame.observe(lambda _: self._draw(), names="value")
        self.export_button.on_click(lambda _: self._on_export())
        controls = w.VBox([p.widget for p in (self.panel_2d, self.panel_3d) if p is not None]
                          + [self.metrics], layout=w.Layout(min_width="440px"))  # fmt: skip
        views = [v for v, s in ((self.image_view, seq2d), (self.bev_view, seq3d)) if s is not None]
        self.widget = w.VBox([
            self.frame,
            w.HBox([controls, w.VBox(views)], layout=w.Layout(align_items="flex-start")),
            w.HBox([self.export_path, self.export_button]), self.export_status,
            keep_row(self, "TrackingPanel")])
        self.widget.add_class("wb-tracking-panel")
        if seq2d is not None:
            self._run_2d(reference=True)
        if seq3d is not None:
            self._run_3d()
        self._draw()
        self._remember_metrics()

    # --- state ----------------------------------------------------------------------------

    @property
    def params_2d(self) -> Tracker2DParams | None:
        """``tracker_2d_node``'s values in force."""
        return None if self.panel_2d is None else self.panel_2d.params

    @property
    def params_3d(self):
        """The 3D tracker node's values in force."""
        return None if self.panel_3d is None else self.panel_3d.params

    def _image(self, k: int) -> np.ndarray:
        if k not in self._images:
            self._images[k] = frame_image(self.seq2d, k)
        return self._images[k]

    # --- runs -----------------------------------------------------------------------------

    def _run_2d(self, reference: bool = False) -> None:
        seq = self.seq2d
        if reference:
            out, _ = runs.run_2d(runs.tracker_2d("sort"), seq)
            self.outputs["sort"] = out
            self.scores["sort"] = runs.score_tracks_2d(seq, out, self.iou_threshold)
        trk = runs.tracker_2d("deepsort", self.params_2d, encoder=self.encoder)
        if self.encoder is not None and seq.images:
            from ..detect.onnx_runner import read_image

            out = [trk.update(d, image=read_image(p) if p is not None else None)
                   for d, p in zip(seq.dets, seq.images, strict=False)]  # fmt: skip
        else:
            out, _ = runs.run_2d(trk, seq)
        self.outputs["deepsort"] = out
        self.scores["deepsort"] = runs.score_tracks_2d(seq, out, self.iou_threshold)

    def _run_3d(self) -> None:
        for kind in runs.KINDS_3D:
            trk = runs.tracker_3d(kind, self.params_3d, max_distance=self.max_distance)
            out, _ = runs.run_3d(trk, self.seq3d)
            self.outputs[kind] = out
            self.labels[kind] = trk.labels
            self.scores[kind] = runs.evaluate_3d(self.seq3d, out, trk.labels, self.max_distance)

    def update(self, side: str = "both") -> None:
        """Re-run and re-score the trackers of ``side`` ("2d", "3d", "both") and redraw."""
        t0 = time.perf_counter()
        if side in ("2d", "both") and self.seq2d is not None:
            self._run_2d()
        if side in ("3d", "both") and self.seq3d is not None:
            self._run_3d()
        t1 = time.perf_counter()
        self._draw()
        t2 = time.perf_counter()
        self.times = {"track_score": (t1 - t0) * 1e3, "draw": (t2 - t1) * 1e3,
                      "total": (t2 - t0) * 1e3}  # fmt: skip
        self._metrics()

    # --- drawing --------------------------------------------------------------------------

    def _draw(self) -> None:
        import matplotlib.pyplot as plt

        from ..viz.detection import figure_png
        from ..viz.tracking import plot_tracks_bev, plot_tracks_image

        k = self.frame.value
        if self.seq2d is not None:
            k2 = min(k, len(self.seq2d) - 1)
            fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
            for ax, name in zip(axes, ("sort", "deepsort"), strict=True):
                s = self.scores[name]
                plot_tracks_image(self._image(k2), self.outputs[name], frame=k2,
                                  names=self.seq2d.names, truth_xyxy=self.seq2d.truth_xyxy[k2],
                                  ax=ax, title=f"{'SORT (1, 3, 0.3)' if name == 'sort' else 'DeepSORT'}"
                                  f", frame {k2}: MOTA {_f(s['mota'])} IDF1 {_f(s['idf1'])} "
                                  f"IDSW {s['idsw']}")  # fmt: skip
            fig.tight_layout()
            self.image_view.value = figure_png(fig)
        if self.seq3d is not None:
            k3 = min(k, len(self.seq3d) - 1)
            fig, axes = plt.subplots(1, 2, figsize=(12, 5))
            for ax, name in zip(axes, runs.KINDS_3D, strict=True):
                s = self.scores[name]
                plot_tracks_bev(self.outputs[name], self.seq3d.truth, frame=k3, ax=ax,
                                title=f"{name} 3D tracker, frame {k3}: MOTA {_f(s['mota'])} "
                                      f"IDF1 {_f(s['idf1'])} IDSW {s['idsw']}")  # fmt: skip
            fig.tight_layout()
            self.bev_view.value = figure_png(fig)
        if not self.times:
            self._metrics()

    def _metrics(self) -> None:
        head = ("<tr><th>tracker</th><th>MOTA</th><th>IDF1</th><th>IDSW</th><th>HOTA</th>"
                "<th>FP</th><th>FN</th><th>ids</th><th>class kept</th></tr>")
        body = ""
        for name, s in self.scores.items():
            body += (f"<tr><td>{html.escape(name)}</td><td>{_f(s['mota'])}</td>"
                     f"<td><b>{_f(s['idf1'])}</b></td><td>{s['idsw']}</td><td>{_f(s['hota'])}</td>"
                     f"<td>{s['fp']}</td><td>{s['fn']}</td><td>{s['tracks']}</td>"
                     f"<td>{_f(s['class_kept'])}</td></tr>")  # fmt: skip
        gts = ", ".join(f"{'2D' if n in runs.KINDS_2D else '3D'} truth {s['gt']}"
                        for n, s in self.scores.items() if n in ("sort", "deployed"))  # fmt: skip
        used = []
        for label, p in (("deepsort", self.params_2d), ("3D", self.params_3d)):
            if p is not None:
                used.append(f"{label}: max_age {p.max_age}, n_init {p.n_init}, "
                            f"max_iou_distance {p.max_iou_distance:g}")
        self.metrics.value = (f"<b>against the truth's track ids</b> ({gts} boxes)<br>"
                              f"<small>{html.escape('; '.join(used))}</small>"
                              f"<table>{head}{body}</table>"
                              f"<small>update {self.times.get('total', 0):.0f} ms</small>")

    # --- export ---------------------------------------------------------------------------

    def _kept_params(self):
        return [p for p in (self.params_2d, self.params_3d) if p is not None]

    def _kept_metric(self, node):
        s = self.scores.get("deepsort" if node == "tracker_2d_node" else "deployed")
        return None if s is None else ("MOTA", s.get("mota"))

    def export(self, path: str | Path | None = None) -> Path:
        """Write the params file with the tuned tracker keys (every node the panel edits);
        returns the path."""
        out = Path(path if path is not None else self.export_path.value)
        pf = self.params_file
        for p in (self.params_2d, self.params_3d):
            if p is not None and pf.namespaces_with(type(p).node_name):
                pf = tuned_tracker_params(pf, p, self.namespace)
        out.parent.mkdir(parents=True, exist_ok=True)
        pf.save(out)
        return out

    def _on_export(self) -> None:
        def read_back(out) -> str:
            back = ParamsFile.load(out)
            text = []
            for p in (self.params_2d, self.params_3d):
                if p is not None and back.namespaces_with(type(p).node_name):
                    b = back.node_params(type(p), self.namespace)
                    text.append(f"{type(p).node_name}: max_age {b.max_age}, n_init {b.n_init}, "
                                f"max_iou_distance {b.max_iou_distance:g}")  # fmt: skip
            return "read back " + "; ".join(text)

        show_export(self.export_status, self.export, read_back)


def _f(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}"
