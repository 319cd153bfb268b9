"""Bird's-eye view of a cloud with predicted and ground-truth boxes."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Polygon

from ..types import Box3D

STATUS_COLORS = {
    "tp": "#2ca02c",  # matched prediction
    "fp": "#d62728",  # prediction with no object
    "fn": "#ff7f0e",  # object with no prediction
    "ignored": "#7f7f7f",  # object too small to count, or a prediction matched to one
    "gt": "#1f77b4",
}


def _draw_box(ax: Axes, box: Box3D, color: str, dashed: bool, label: str | None) -> None:
    poly = Polygon(
        box.corners_bev(),
        closed=True,
        fill=False,
        edgecolor=color,
        linewidth=1.6,
        linestyle="--" if dashed else "-",
        label=label,
    )
    ax.add_patch(poly)
    # heading tick: from the centre to the middle of the +x face
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    tip = box.center[:2] + 0.5 * box.size[0] * np.array([c, s])
    ax.plot([box.center[0], tip[0]], [box.center[1], tip[1]], color=color, linewidth=1.0)


def _finish_bev(ax: Axes, extent, legend: bool, title: str | None,
                title_size: float | None = None) -> Axes:
    """Equal aspect, axis labels of the sensor frame, optional extent, legend and title."""
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    if extent is not None:
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
    if legend:
        ax.legend(loc="upper right", fontsize=7)
    if title:
        ax.set_title(title, **({} if title_size is None else {"fontsize": title_size}))
    return ax


def plot_bev(
    points: np.ndarray,
    pred: Sequence[Box3D] = (),
    gt: Sequence[Box3D] = (),
    pred_status: Sequence[str] | None = None,
    gt_status: Sequence[str] | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    max_points: int = 40000,
    extent: tuple[float, float, float, float] | None = None,
) -> Axes:
    """Draw points seen from above with boxes coloured by their match status.

    Parameters
    ----------
    points : (N, 3) ndarray
        Cloud in the boxes' frame; at most ``max_points`` are drawn (evenly subsampled),
        coloured by height.
    pred, gt : sequence of Box3D
        Predicted boxes (solid) and ground-truth boxes (dashed).
    pred_status, gt_status : sequence of str, optional
        ``"tp"``, ``"fp"``, ``"fn"`` or ``"ignored"`` per box
        (:meth:`workbench.evaluate.FrameEval.pred_status`); colours in ``STATUS_COLORS``.
    extent : (xmin, xmax, ymin, ymax), optional
        Axis limits; by default those of the points.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 6))
    pts = np.asarray(points)
    if len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=0.3, cmap="viridis", rasterized=True)
    seen: set[str] = set()
    for i, b in enumerate(gt):
        st = gt_status[i] if gt_status is not None else "gt"
        name = {"tp": "object (found)", "fn": "object (missed)", "ignored": "object (ignored)"}
        lab = name.get(st, "object")
        _draw_box(ax, b, STATUS_COLORS.get(st, STATUS_COLORS["gt"]), True,
                  None if lab in seen else lab)
        seen.add(lab)
    for i, b in enumerate(pred):
        st = pred_status[i] if pred_status is not None else "tp"
        lab = {"tp": "cluster (match)", "fp": "cluster (false)", "ignored": "cluster (ignored)"}[st]
        _draw_box(ax, b, STATUS_COLORS[st], False, None if lab in seen else lab)
        seen.add(lab)
    return _finish_bev(ax, extent, bool(seen), title)


def plot_sweep(
    values: Sequence[float],
    metrics: dict[str, Sequence[float]],
    xlabel: str,
    time_key: str | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Plot metrics (left axis) and a time series (right axis) against a parameter."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4))
    for key, ys in metrics.items():
        if key == time_key:
            continue
        ax.plot(values, ys, marker="o", label=key)
    ax.set_xlabel(xlabel)
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if time_key is not None:
        ax2 = ax.twinx()
        ax2.plot(values, metrics[time_key], marker="s", color="k", linestyle=":", label=time_key)
        ax2.set_ylabel(time_key)
        ax2.set_ylim(bottom=0)
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    ax.legend(handles, labels, loc="lower right", fontsize=8)
    return ax


def plot_stages(clouds: dict, max_points: int = 20000, extent=None):
    """One bird's-eye panel per preprocessing stage (``PreprocessResult.clouds``).

    All panels share the extent of the first cloud unless ``extent`` is given. Returns the
    matplotlib Figure; each panel's title gives the stage and its point count.
    """
    names = list(clouds)
    if extent is None and names and len(clouds[names[0]].points):
        first = np.asarray(clouds[names[0]].points)
        lo, hi = np.nanmin(first[:, :2], axis=0), np.nanmax(first[:, :2], axis=0)
        extent = (lo[0] - 0.5, hi[0] + 0.5, lo[1] - 0.5, hi[1] + 0.5)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        pts = np.asarray(clouds[name].points)
        plot_bev(pts, ax=ax, title=f"{name}: {len(pts)} points", max_points=max_points,
                 extent=extent)
    fig.tight_layout()
    return fig
