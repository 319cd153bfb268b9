"""The colour-segmentation panel of notebook 05: HSV ranges tuned on a live mask, P / R, export.

One colour of a :class:`~workbench.detect.color.ColorConfig` at a time: six sliders
(``h_min``, ``h_max``, ``s_min``, ``s_max``, ``v_min``, ``v_max``, OpenCV HSV), the frame's
``cv2.inRange`` mask of that colour before and after the erode / dilate, the boxes of every
colour on the image coloured by their status against the truth, and precision / recall over
all frames (:func:`workbench.evaluate.evaluate_2d`; the colour names must be the truth's class
names, as in the sample scenario's config). A range the config refuses (a min above its max)
puts the slider back and says why, as :class:`~workbench.ui.ParamPanel` does. The export writes
the two all_seaing files (:func:`~workbench.detect.color.write_color_config`).
"""

from __future__ import annotations

import html
import time
from pathlib import Path

import ipywidgets as w
import numpy as np

from ..detect.color import (
    RANGE_KEYS,
    ColorConfig,
    ColorSegmenter,
    read_color_config,
    write_color_config,
)
from ..errors import WorkbenchError
from ..evaluate import Eval2D, evaluate_2d
from ..viz.detection import draw_detections, draw_mask
from .detection_panel import Frames2D, png_bytes
from .widgets import show_export

__all__ = ["ColorPanel"]

_RED = "#d62728"
_MAX = {"h_min": 179, "h_max": 179}


class ColorPanel:
    """HSV colour ranges tuned with sliders on a live mask, scored against the truth.

    Parameters
    ----------
    frames : Frames2D
        Images (with truth for P / R).
    config : ColorConfig
        The starting ranges (and label ids, kept as they are by the export).
    erode, dilate, min_area : int
        :class:`~workbench.detect.ColorSegmenter` options (the node: 5, 7, 0).
    iou_threshold : float
        IoU of a true positive.

    Attributes
    ----------
    config : ColorConfig
        The ranges in force (never a refused one).
    color : ipywidgets.Dropdown
        The colour the sliders edit.
    sliders : dict of str to ipywidgets.IntSlider
        ``h_min`` ... ``v_max``.
    problem : str or None
        Why the last change was refused.
    result : Eval2D or None
    times : dict
        Milliseconds of the last update.
    """

    def __init__(self, frames: Frames2D, config: ColorConfig, *, erode: int = 5, dilate: int = 7,
                 min_area: int = 0, iou_threshold: float = 0.5,
                 export_dir: str = "out") -> None:
        if not isinstance(config, ColorConfig):
            config = ColorConfig(config)
        self.frames = frames
        self.config = config
        self.erode, self.dilate = erode, dilate
        self.iou_threshold = float(iou_threshold)
        self.problem: str | None = None
        self.result: Eval2D | None = None
        self.times: dict[str, float] = {}
        self._syncing = False
        names = list(config.ranges)
        self.color = w.Dropdown(options=names, value=names[0], description="colour")
        self.sliders = {
            k: w.IntSlider(value=0, min=0, max=_MAX.get(k, 255), description=k,
                           continuous_update=False, layout=w.Layout(width="380px"))
            for k in RANGE_KEYS}
        self.min_area = w.IntSlider(value=min_area, min=0, max=2000, step=10,
                                    description="min_area", continuous_update=False)
        self.frame = w.IntSlider(value=0, min=0, max=len(frames) - 1, description="frame",
                                 continuous_update=False)
        self.error = w.HTML()
        self.metrics = w.HTML()
        self.status = w.HTML()
        self.mask_view = w.Image(format="png", layout=w.Layout(width="480px"))
        self.boxes_view = w.Image(format="png", layout=w.Layout(width="480px"))
        self.export_dir = w.Text(value=export_dir, description="export to")
        self.export_button = w.Button(description="export colours", button_style="success",
                                      icon="save")
        self.export_status = w.HTML()
        self.metrics.add_class("wb-color-metrics")
        self._sync_sliders()
        for k, s in self.sliders.items():
            s.observe(lambda ch, k=k: self._on_slider(k, ch["new"]), names="value")
        self.color.observe(lambda _: (self._sync_sliders(), self.update(frame_only=True)),
                           names="value")
        self.min_area.observe(lambda _: self.update(), names="value")
        self.frame.observe(lambda _: self.update(frame_only=True), names="value")
        self.export_button.on_click(lambda _: self._on_export())
        controls = w.VBox([self.color, *self.sliders.values(), self.min_area, self.error,
                           self.metrics, self.status], layout=w.Layout(min_width="400px"))
        body = w.HBox([controls, w.VBox([self.mask_view, self.boxes_view])],
                      layout=w.Layout(align_items="flex-start"))
        self.widget = w.VBox([self.frame, body,
                              w.HBox([self.export_dir, self.export_button]), self.export_status])
        self.widget.add_class("wb-color-panel")
        self.update()

    # --- state ----------------------------------------------------------------------------

    def segmenter(self) -> ColorSegmenter:
        """The segmenter of the ranges in force."""
        return ColorSegmenter(self.config, erode=self.erode, dilate=self.dilate,
                              min_area=int(self.min_area.value), masks=False)

    def set_range(self, name: str, values) -> None:
        """Set one colour's six values (validated; raises ``ColorConfigError`` when refused)."""
        self.config = self.config.with_range(name, values)
        if name == self.color.value:
            self._sync_sliders()
        self.update()

    def _sync_sliders(self) -> None:
        vals = self.config.ranges[self.color.value]
        self._syncing = True
        try:
            for k, v in zip(RANGE_KEYS, vals, strict=True):
                self.sliders[k].value = int(v)
        finally:
            self._syncing = False

    def _on_slider(self, key: str, value: int) -> None:
        if self._syncing:
            return
        name = self.color.value
        vals = list(self.config.ranges[name])
        vals[RANGE_KEYS.index(key)] = int(value)
        try:
            new = self.config.with_range(name, vals)
        except WorkbenchError as exc:
            kept = self.config.ranges[name][RANGE_KEYS.index(key)]
            self.problem = f"{name}.{key} = {value} rejected, kept {kept}: {exc}"
            self.error.value = (f"<div style='color:{_RED};font-size:85%'>⚠ "
                                f"{html.escape(self.problem)}</div>")
            self._sync_sliders()
            return
        self.problem = None
        self.error.value = ""
        self.config = new
        self.update()

    # --- computation and drawing ------------------------------------------------------------

    def update(self, *, frame_only: bool = False) -> None:
        """Segment (every frame unless only the view changed), score, redraw."""
        t0 = time.perf_counter()
        seg = self.segmenter()
        if not frame_only or self.result is None:
            dets = [seg.segment(self.frames.image(i)) for i in range(len(self.frames))]
            self._dets = dets
            if self.frames.has_truth:
                fr = self.frames.frames
                self.result = evaluate_2d(dets, [f.truth for f in fr], self.iou_threshold, 0.0,
                                          True, [f.ignore for f in fr], [f.regions for f in fr],
                                          curve=False)
        t1 = time.perf_counter()
        i = self.frame.value
        img = self.frames.image(i)
        hsv = seg.hsv(img)
        shown = "red" if self.color.value == "red2" else self.color.value  # red2 is red's
        raw = seg.raw_mask(hsv, shown) > 0
        kept = seg.morphology(raw.astype(np.uint8) * 255) > 0
        both = np.concatenate([draw_mask(img, raw), draw_mask(img, kept)], axis=1)
        self.mask_view.value = png_bytes(both[::2, ::2])
        fe = self.result.frames[i] if self.result is not None else None
        truth = self.frames[i].truth
        self.boxes_view.value = png_bytes(draw_detections(
            img, self._dets[i], fe.pred_status() if fe else None, truth=truth,
            truth_status=fe.gt_status() if fe else None))
        rows = [f"<b>{html.escape(self.color.value)}</b>: "
                f"{list(self.config.ranges[self.color.value])} · mask left: inRange, right: "
                f"after erode {self.erode}x{self.erode} / dilate {self.dilate}x{self.dilate}"]
        if self.result is not None:
            s = self.result.summary
            rows.append(f"this frame: tp {fe.tp} · fp {fe.fp} · fn {fe.fn}")
            rows.append(f"<b>all {len(self.frames)} frames</b>: precision {s['precision']:.3f} "
                        f"· recall {s['recall']:.3f} · F1 {s['f1']:.3f} "
                        f"(IoU ≥ {self.iou_threshold:g})")
            rows.append(" · ".join(f"{html.escape(n)}: P {c['precision']:.2f} R "
                                   f"{c['recall']:.2f} ({c['tp']}/{c['n_gt']})"
                                   for n, c in self.result.per_class.items()))
        self.metrics.value = "<br>".join(rows)
        t2 = time.perf_counter()
        self.times = {"segment_all": 1e3 * (t1 - t0), "draw": 1e3 * (t2 - t1),
                      "total": 1e3 * (t2 - t0)}
        self.status.value = ("<small>updated in " + ", ".join(f"{k} {v:.0f}" for k, v in
                                                             self.times.items()) + " ms</small>")

    # --- export ---------------------------------------------------------------------------

    def export(self, folder: str | Path | None = None, ranges: str = "color_ranges.yaml",
               labels: str = "color_label_mappings.yaml") -> dict[str, Path]:
        """Write the ranges (and label mappings) files; returns their paths."""
        out = Path(folder if folder is not None else self.export_dir.value)
        out.mkdir(parents=True, exist_ok=True)
        lab = out / labels if self.config.labels else None
        write_color_config(out / ranges, self.config, lab)
        paths = {"ranges": out / ranges}
        if lab is not None:
            paths["labels"] = lab
        return paths

    def read_back(self, paths: dict[str, Path]) -> ColorConfig:
        """The exported files read again (they must equal :attr:`config`)."""
        return read_color_config(paths["ranges"], paths.get("labels"))

    def _on_export(self) -> None:
        show_export(self.export_status, self.export)
