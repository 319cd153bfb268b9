"""The LiDAR clustering tuner: widgets for every preprocessing and clustering key.

Every callback is one call into the package (``pipeline.preprocess``,
``pipeline.cluster_and_fit``, ``evaluate.evaluate_frame``,
``evaluate.sweep_clustering``, ``ParamsFile.apply/save``), so the tests of those
functions cover what the notebook does. Only what changed is recomputed: a
clustering key re-runs clustering on the cached preprocessed frame; a
preprocessing key or another frame re-runs preprocessing (results are cached per
frame and parameter set).
"""

from __future__ import annotations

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
from .widgets import param_widgets

__all__ = ["LidarTuner"]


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
        self.pre: PclPreprocessingParams = self.params_file.node_params(
            "pcl_preprocessing_node", namespace)
        self.clu: ClusteringParams = self.params_file.node_params("clustering_node", namespace)
        self.iou_threshold = iou_threshold
        self.min_gt_points = min_gt_points
        self._cloud_cache: dict = {}  # frame index -> raw Cloud (files are read once)
        self._pre_cache: dict = {}  # (frame index, preprocessing params) -> PreprocessResult
        self.last = None  # (PreprocessResult, ClusterResult, FrameEval) of the shown frame
        self.last_sweep = None  # Figure of the last sweep run from the button

        self.frame = w.IntSlider(value=0, min=0, max=max(len(recording) - 1, 0),
                                 description="frame", continuous_update=False)
        self.pre_widgets = param_widgets(self.pre)
        self.clu_widgets = param_widgets(self.clu)
        self.status = w.HTML()
        self.metrics = w.HTML()
        self.view = w.Output(layout=w.Layout(min_height="420px"))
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
        for name, wid in self.pre_widgets.items():
            wid.observe(lambda ch, n=name: self._on_param("pre", n, ch["new"]), names="value")
        for name, wid in self.clu_widgets.items():
            wid.observe(lambda ch, n=name: self._on_param("clu", n, ch["new"]), names="value")
        self.sweep_button.on_click(lambda _: self._on_sweep())
        self.export_button.on_click(lambda _: self._on_export())

        controls = w.Accordion(children=[
            w.VBox(list(self.pre_widgets.values())),
            w.VBox(list(self.clu_widgets.values())),
        ])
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
        pre_res = self._preprocessed(i)
        clu_res = cluster_and_fit(pre_res.cloud, self.clu)
        gt = self.recording.ground_truth(i)
        ev = evaluate_frame(clu_res.boxes, gt, self.iou_threshold, self._ignore(i))
        self.last = (pre_res, clu_res, ev)
        s = summarize([ev])
        stages = " → ".join(f"{k} {v}" for k, v in pre_res.stages.items())
        ms = ", ".join(f"{k} {v:.1f}" for k, v in {**pre_res.ms, **clu_res.ms}.items())
        self.metrics.value = (
            f"<b>frame {i}</b>: {len(clu_res.boxes)} clusters, {len(gt)} objects<br>"
            f"precision {s['precision']:.2f} · recall {s['recall']:.2f} · "
            f"F1 {s['f1']:.2f} · mean IoU {s['mean_iou']:.2f} "
            f"(BEV IoU ≥ {self.iou_threshold})<br>points: {stages}<br>ms: {ms}"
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

    def _on_param(self, which: str, name: str, value) -> None:
        try:
            if which == "pre":
                self.pre = replace(self.pre, **{name: value})
            else:
                self.clu = replace(self.clu, **{name: value})
        except WorkbenchError as exc:  # e.g. min_cluster_size > max_cluster_size
            self.status.value = f"<span style='color:#d62728'>{exc}</span>"
            return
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
