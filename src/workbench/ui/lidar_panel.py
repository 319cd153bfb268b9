"""The LiDAR clustering tuner: a ParamPanel for each of the two nodes, the view, sweep, export.

Every callback is one call into the package (``pipeline.preprocess``,
``pipeline.cluster_and_fit``, ``evaluate.evaluate_frame``,
``evaluate.sweep_clustering``, ``ParamsFile.apply/save``), so the tests of those
functions cover what the notebook does. Only what changed is recomputed: a
clustering key re-runs clustering on the cached preprocessed frame; a
preprocessing key or another frame re-runs preprocessing (results are cached per
frame and parameter set). A value the schema rejects never reaches the view or
the export (the panel reverts it and says why); keys a single frame does not use
(map crop, aggregation, topics) are shown disabled with the reason.
"""

from __future__ import annotations

import html
import time
from dataclasses import replace
from pathlib import Path

import ipywidgets as w
import matplotlib.pyplot as plt
from IPython.display import display

from ..errors import WorkbenchError
from ..evaluate import evaluate_frame, ignore_mask, summarize, sweep_clustering
from ..params import ClusteringParams, PclPreprocessingParams
from ..params.rosyaml import ParamsFile
from ..pipeline import cluster_and_fit, preprocess
from ..sample import sample_params_path
from ..viz import plot_bev, plot_sweep
from .widgets import ParamPanel

__all__ = ["LidarTuner", "unused_clustering", "unused_preprocessing"]

_TOPIC = "a topic name: wiring of the deployed graph, no effect on a recorded frame"
_DEBUG = "logging of the deployed node only"
_MAP = "the map crop needs the robot pose and the costmap, which a recording does not carry"
_AGG = "aggregation concatenates frames over agg_window; this view shows one frame"

#: pcl_preprocessing_node keys the single-frame view never uses, with the reason.
PREPROCESSING_UNUSED = {
    "mapCrop": _MAP,
    "mapTreshold": _MAP,
    "map_frame": _MAP,
    "costmap_node_name": _MAP,
    "local_costmap_namespace": _MAP,
    "enableAgg": _AGG,
    "agg_window": _AGG,
    "createLocalMap": "the local occupancy grid is not computed here (defective in the deployed "
                      "node)",
    "input_topic": _TOPIC,
    "output_cloud_topic": _TOPIC,
    "output_map_topic": _TOPIC,
    "debug": _DEBUG,
}

#: clustering_node keys the single-frame view never uses, with the reason.
CLUSTERING_UNUSED = {"input_topic": _TOPIC, "output_topic": _TOPIC, "debug": _DEBUG}


def unused_preprocessing(pre: PclPreprocessingParams) -> dict[str, str]:
    """The ``pcl_preprocessing_node`` keys the single-frame view does not use, with why.

    The fixed ones (map crop, aggregation, topics) plus the crop box bounds when
    ``crop`` is off and the voxel sizes when ``downSample`` is off.
    """
    out = dict(PREPROCESSING_UNUSED)
    if not pre.crop:
        out.update({f"filter_{a}_{m}": "crop is off" for m in ("min", "max") for a in "xyz"})
    if not pre.downSample:
        out.update({f"voxel_grid_{a}_res": "downSample is off" for a in "xyz"})
    return out


def unused_clustering(clu: ClusteringParams) -> dict[str, str]:
    """The ``clustering_node`` keys the single-frame view does not use (``step`` when OBB is off)."""
    out = dict(CLUSTERING_UNUSED)
    if not clu.OBB:
        out["step"] = "OBB is off: axis-aligned boxes search no rotation"
    return out


class LidarTuner:
    """An ipywidgets panel that tunes ``pcl_preprocessing_node`` and ``clustering_node``.

    Parameters
    ----------
    recording : workbench.io.recording.Recording
        Frames with ground truth.
    params : str or Path, optional
        Params file in the deployed layout (default: the sample rig's); its values are
        the starting point and the export keeps everything else in it.
    namespace : str, optional
        Robot namespace whose values are read (default: the first with the nodes);
        export writes the tuned values into every namespace that has the node unless
        one is given.
    iou_threshold : float
        BEV IoU for a cluster box to match a ground-truth object.
    min_gt_points : int
        Ground-truth objects with fewer raw points are ignored.

    Attributes
    ----------
    pre_panel, clu_panel : ParamPanel
        The validated panels of the two nodes; ``pre_widgets`` / ``clu_widgets`` are
        their widgets by key, ``pre`` / ``clu`` their values in force.
    last : tuple
        ``(PreprocessResult, ClusterResult, FrameEval)`` of the shown frame.
    shown : tuple
        ``(frame index, pre, clu)`` the view was last computed from.

    Examples
    --------
    In a notebook cell::

        tuner = LidarTuner(Recording.open("data/sample"))
        tuner.widget
    """

    def __init__(
        self,
        recording,
        params: str | Path | None = None,
        namespace: str | None = None,
        iou_threshold: float = 0.3,
        min_gt_points: int = 10,
    ) -> None:
        self.recording = recording
        self.params_path = Path(params) if params is not None else sample_params_path()
        self.params_file = ParamsFile.load(self.params_path)
        self.namespace = namespace
        pre = self.params_file.node_params("pcl_preprocessing_node", namespace)
        clu = self.params_file.node_params("clustering_node", namespace)
        self.iou_threshold = iou_threshold
        self.min_gt_points = min_gt_points
        self._cloud_cache: dict = {}  # frame index -> raw Cloud (files are read once)
        self._pre_cache: dict = {}  # (frame index, preprocessing params) -> PreprocessResult
        self.last = None  # (PreprocessResult, ClusterResult, FrameEval) of the shown frame
        self.shown = None  # (frame index, pre, clu) the view was computed from
        self.last_sweep = None  # Figure of the last sweep run from the button

        self.frame = w.IntSlider(value=0, min=0, max=max(len(recording) - 1, 0),
                                 description="frame", continuous_update=False)
        self.file_pre, self.file_clu = pre, clu  # the values of the file, for "changed"
        self.pre_panel = ParamPanel(pre, self._on_pre, unused=unused_preprocessing(pre))
        self.clu_panel = ParamPanel(clu, self._on_clu, unused=unused_clustering(clu))
        self.pre_widgets = self.pre_panel.widgets
        self.clu_widgets = self.clu_panel.widgets
        self.status = w.HTML()
        self.metrics = w.HTML()
        self.view = w.Output(layout=w.Layout(min_height="420px"))
        self.metrics.add_class("wb-lidar-metrics")
        self.view.add_class("wb-lidar-view")
        self.sweep_steps = w.Text(value="1, 2, 5, 10, 15, 20, 30, 45, 60, 90",
                                  description="step values")
        self.sweep_button = w.Button(description="sweep step", icon="line-chart")
        self.sweep_view = w.Output()
        self.export_path = w.Text(value="out/tuned_params.yaml", description="export to",
                                  layout=w.Layout(width="420px"))
        self.export_button = w.Button(description="export params", button_style="success",
                                      icon="save")
        self.export_status = w.HTML()

        self.frame.observe(self._on_frame, names="value")
        self.sweep_button.on_click(lambda _: self._on_sweep())
        self.export_button.on_click(lambda _: self._on_export())

        controls = w.Accordion(children=[self.pre_panel.widget, self.clu_panel.widget])
        controls.set_title(0, "pcl_preprocessing_node")
        controls.set_title(1, "clustering_node")
        controls.selected_index = 1
        self.widget = w.VBox([
            self.frame,
            w.HBox([w.VBox([controls, self.metrics, self.status]), self.view]),
            w.HBox([self.sweep_steps, self.sweep_button]),
            self.sweep_view,
            w.HBox([self.export_path, self.export_button]),
            self.export_status,
        ])
        self.update()

    # --- the values in force (the panels hold them) ---------------------------------------

    @property
    def pre(self) -> PclPreprocessingParams:
        """The ``pcl_preprocessing_node`` values in force."""
        return self.pre_panel.params

    @pre.setter
    def pre(self, value: PclPreprocessingParams) -> None:
        self.pre_panel.set_params(value)
        self.pre_panel.set_unused(unused_preprocessing(value))
        self.update()

    @property
    def clu(self) -> ClusteringParams:
        """The ``clustering_node`` values in force."""
        return self.clu_panel.params

    @clu.setter
    def clu(self, value: ClusteringParams) -> None:
        self.clu_panel.set_params(value)
        self.clu_panel.set_unused(unused_clustering(value))
        self.update()

    def _on_pre(self, pre: PclPreprocessingParams) -> None:
        self.pre_panel.set_unused(unused_preprocessing(pre))
        self.update()

    def _on_clu(self, clu: ClusteringParams) -> None:
        self.clu_panel.set_unused(unused_clustering(clu))
        self.update()

    def changed(self) -> list[str]:
        """The values that differ from the params file (``"step 30 → 10"``): what export writes."""
        out = []
        for file_p, now in ((self.file_pre, self.pre), (self.file_clu, self.clu)):
            a, b = file_p.to_dict(), now.to_dict()
            out += [f"{k} {a[k]!r} → {b[k]!r}" for k in a if a[k] != b[k]]
        return out

    # --- computation (one call each into the package) -----------------------------------

    def _cloud(self, index: int):
        if index not in self._cloud_cache:
            if len(self._cloud_cache) >= 32:
                self._cloud_cache.pop(next(iter(self._cloud_cache)))  # oldest first
            self._cloud_cache[index] = self.recording.cloud(index)
        return self._cloud_cache[index]

    def _preprocessed(self, index: int):
        key = (index, self.pre)
        if key not in self._pre_cache:
            if len(self._pre_cache) >= 64:
                self._pre_cache.pop(next(iter(self._pre_cache)))
            self._pre_cache[key] = preprocess(self._cloud(index), self.pre)
        return self._pre_cache[key]

    def _ignore(self, index: int):
        return ignore_mask(self.recording.gt_points(index), self.min_gt_points)

    def update(self) -> None:
        """Recompute the shown frame (preprocessing from cache when unchanged) and redraw."""
        t0 = time.perf_counter()
        i = self.frame.value
        pre, clu = self.pre, self.clu
        pre_res = self._preprocessed(i)
        clu_res = cluster_and_fit(pre_res.cloud, self.clu)
        gt = self.recording.ground_truth(i)
        ev = evaluate_frame(clu_res.boxes, gt, self.iou_threshold, self._ignore(i))
        self.last = (pre_res, clu_res, ev)
        self.shown = (i, pre, clu)
        s = summarize([ev])
        stages = " → ".join(f"{k} {v}" for k, v in pre_res.stages.items())
        ms = ", ".join(f"{k} {v:.1f}" for k, v in {**pre_res.ms, **clu_res.ms}.items())
        self.metrics.value = (
            f"<b>frame {i}</b>: {len(clu_res.boxes)} clusters, {len(gt)} objects<br>"
            f"precision {s['precision']:.2f} · recall {s['recall']:.2f} · "
            f"F1 {s['f1']:.2f} · mean IoU {s['mean_iou']:.2f} "
            f"(BEV IoU ≥ {self.iou_threshold})<br>points: {stages}<br>ms: {ms}<br>"
            f"changed from the file: {html.escape(', '.join(self.changed()) or 'nothing')}"
        )
        with self.view:
            self.view.clear_output(wait=True)
            fig, ax = plt.subplots(figsize=(7, 5))
            plot_bev(pre_res.cloud.points, clu_res.boxes, gt, ev.pred_status(), ev.gt_status(),
                     ax=ax, title=f"frame {i}")
            display(fig)
            plt.close(fig)
        self.status.value = f"<small>updated in {1000 * (time.perf_counter() - t0):.0f} ms</small>"

    def _on_frame(self, _change) -> None:
        self.update()

    # --- sweep and export ---------------------------------------------------------------

    def sweep_step(self, steps=None, frames=None, repeat: int = 3) -> dict[str, list[float]]:
        """F1, mean IoU and box time against the OBB ``step`` on preprocessed frames."""
        if steps is None:
            steps = [int(v) for v in self.sweep_steps.value.replace(",", " ").split()]
        idx = list(range(len(self.recording))) if frames is None else list(frames)
        clouds = [self._preprocessed(i).cloud for i in idx]
        gts = [self.recording.ground_truth(i) for i in idx]
        ign = [self._ignore(i) for i in idx]
        res = sweep_clustering(clouds, gts, replace(self.clu, OBB=True), "step", steps,
                               self.iou_threshold, ign, repeat=repeat, progress=True)
        res["frames"] = idx
        return res

    def sweep_figure(self, steps=None, frames=None, repeat: int = 3):
        """Run :meth:`sweep_step` and return its plot (a matplotlib Figure)."""
        res = self.sweep_step(steps, frames, repeat)
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_sweep(res["value"], {"F1": res["f1"], "mean IoU": res["mean_iou"],
                                  "box fitting (ms/frame)": res["boxes_ms"]},
                   "OBB step (degrees)", time_key="box fitting (ms/frame)", ax=ax)
        ax.set_title(f"OBB step sweep on {len(res['frames'])} frames")
        plt.close(fig)
        return fig

    def _on_sweep(self) -> None:
        with self.sweep_view:
            self.sweep_view.clear_output(wait=True)
            self.last_sweep = self.sweep_figure()
            display(self.last_sweep)

    def export(self, path: str | Path) -> Path:
        """Write the params file with the tuned values (everything else kept byte for byte)."""
        pf = self.params_file.apply(self.pre, self.namespace).apply(self.clu, self.namespace)
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        pf.save(out)
        return out

    def _on_export(self) -> None:
        try:
            out = self.export(self.export_path.value)
        except (WorkbenchError, OSError) as exc:
            self.export_status.value = f"<span style='color:#d62728'>export failed: {exc}</span>"
            return
        self.export_status.value = f"wrote <code>{out}</code>"
