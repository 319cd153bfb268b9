"""Figures of the fusion: projections over the image with the 2D detections and their matches,
the labelled bird's-eye view, label-transfer precision-recall over ``tresh``, extrinsic errors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from ..types import Box3D, Detections2D
from .bev import _draw_box, _finish_bev

__all__ = ["LABEL_STATUS_COLORS", "label_colors", "plot_extrinsic_error", "plot_fusion",
           "plot_labelled_bev", "plot_tresh_curve"]

#: Colours of a cluster's label-transfer status (:attr:`LabelFrameEval.status`).
LABEL_STATUS_COLORS = {"tp": "tab:green", "fp": "tab:red", "fn": "tab:orange",
                       "fragment": "tab:olive", "ignored": "tab:gray", "none": "0.6"}

_PALETTE = ["tab:blue", "tab:purple", "tab:cyan", "tab:pink", "tab:brown", "gold"]


def label_colors(labels: Sequence[str]) -> dict[str, str]:
    """One colour per label (sorted), ``"Unknown"`` grey."""
    names = sorted({str(x) for x in labels} - {"Unknown"})
    out = {n: _PALETTE[i % len(_PALETTE)] for i, n in enumerate(names)}
    out["Unknown"] = "0.55"
    return out


def plot_fusion(image: np.ndarray, proj, dets: Detections2D, matches=None, *,
                labels: Sequence[str] | None = None, status: Sequence[str] | None = None,
                ax: Axes | None = None, title: str | None = None) -> Axes:
    """An image with the projected 3D boxes, the 2D detections and the matches between them.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        BGR.
    proj : Projections2D
        Projected clusters: solid rectangles (green when matched, grey when not), the
        projected 3D centre as a dot.
    dets : Detections2D
        Dashed blue rectangles with ``class score``.
    matches : Matches, optional
        A line from each matched projection's rectangle centre to its detection's, with the IoU.
    labels : sequence of str, optional
        Per projection: the transferred label, written above its rectangle.
    status : sequence of str, optional
        Per projection: label-transfer status (:data:`LABEL_STATUS_COLORS`) instead of
        matched / unmatched colours.
    """
    from matplotlib.patches import Rectangle

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5.2))
    ax.imshow(np.asarray(image)[..., ::-1])
    h, w = np.asarray(image).shape[:2]
    for b, lab, s in zip(dets.xyxy, dets.labels, dets.scores, strict=True):
        ax.add_patch(Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False, ls="--",
                               lw=1.2, ec="tab:blue"))
        ax.text(b[0], b[3] + 9, f"{lab} {s:.2f}", color="tab:blue", fontsize=7)
    matched = matches.matched if matches is not None else np.zeros(len(proj), bool)
    for k in range(len(proj)):
        if not proj.valid[k]:
            continue
        b = proj.xyxy[k]
        if status is not None:
            col = LABEL_STATUS_COLORS.get(status[k], "0.6")
        else:
            col = "tab:green" if matched[k] else "0.7"
        ax.add_patch(Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False, lw=1.4,
                               ec=col))
        ax.plot(*proj.centre[k], marker=".", color=col, ms=4)
        if labels is not None and labels[k] != "Unknown":
            ax.text(b[0], b[1] - 3, labels[k], color=col, fontsize=7, weight="bold")
        if matches is not None and matched[k]:
            d = dets.xyxy[matches.det_index[k]]
            p0, p1 = (b[:2] + b[2:]) / 2, (d[:2] + d[2:]) / 2
            ax.plot([p0[0], p1[0]], [p0[1], p1[1]], color=col, lw=0.8)
            ax.text(*p0, f"{matches.iou[k]:.2f}", color=col, fontsize=6)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def plot_labelled_bev(points: np.ndarray, boxes: Sequence[Box3D], gt: Sequence[Box3D] = (), *,
                      status: Sequence[str] | None = None, ax: Axes | None = None,
                      title: str | None = None, max_points: int = 40000,
                      extent: tuple[float, float, float, float] | None = None) -> Axes:
    """Bird's-eye view of the labelled clusters (colour by label; text label), truth dashed.

    ``status`` (per cluster, :attr:`LabelFrameEval.status`) is written beside each label.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 6))
    pts = np.asarray(points)
    if len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], c="0.75", s=0.3, rasterized=True)
    cols = label_colors([b.label for b in boxes] + [g.label for g in gt])
    seen: set[str] = set()
    for g in gt:
        lab = f"truth {g.label}"
        _draw_box(ax, g, cols.get(g.label, "k"), True, None if lab in seen else lab)
        seen.add(lab)
    for k, b in enumerate(boxes):
        lab = b.label
        _draw_box(ax, b, cols.get(lab, "k"), False, None if lab in seen else lab)
        seen.add(lab)
        text = lab if status is None else f"{lab} ({status[k]})"
        if lab != "Unknown" or status is not None:
            ax.text(b.center[0], b.center[1] + 0.3, text, fontsize=6, color=cols.get(lab, "k"))
    return _finish_bev(ax, extent, bool(seen), title, title_size=9)


def plot_tresh_curve(sweep: Mapping[str, Mapping[str, Sequence[float]]], chosen: float | None = None,
                     *, axes: Sequence[Axes] | None = None, title: str | None = None):
    """Label-transfer precision-recall over ``tresh`` (left) and F1 against ``tresh`` (right).

    Parameters
    ----------
    sweep : dict
        :func:`~workbench.fusion.evaluate.sweep_tresh` output (one curve per matcher).
    chosen : float, optional
        The operating ``tresh``: marked on every curve (the nearest swept value).
    axes : two Axes, optional

    Returns
    -------
    tuple of Axes
    """
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax_pr, ax_f1 = axes
    for (name, c), col in zip(sweep.items(), ("tab:blue", "tab:red", "tab:green"), strict=False):
        t = np.asarray(c["tresh"])
        ax_pr.plot(c["recall"], c["precision"], marker=".", ms=3, color=col, label=name)
        ax_f1.plot(t, c["f1"], color=col, label=f"{name} F1")
        k_best = int(np.argmax(c["f1"]))
        ax_f1.plot(t[k_best], c["f1"][k_best], "v", color=col, ms=6)
        if chosen is not None and len(t):
            k = int(np.argmin(np.abs(t - chosen)))
            ax_pr.plot(c["recall"][k], c["precision"][k], "o", mfc="none", mec=col, ms=10, mew=2)
            ax_pr.annotate(f"tresh {t[k]:.2f}", (c["recall"][k], c["precision"][k]), fontsize=7,
                           xytext=(6, -10), textcoords="offset points", color=col)
            ax_f1.plot(t[k], c["f1"][k], "o", mfc="none", mec=col, ms=10, mew=2)
    if chosen is not None:
        ax_f1.axvline(chosen, color="k", ls=":", lw=1)
    ax_pr.set_xlabel("label-transfer recall")
    ax_pr.set_ylabel("label-transfer precision")
    ax_pr.set_xlim(0, 1.02)
    ax_pr.set_ylim(0, 1.02)
    ax_f1.set_xlabel("tresh (IoU)")
    ax_f1.set_ylabel("F1 (v: best)")
    ax_f1.set_ylim(0, 1.02)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    if title:
        ax_pr.set_title(title, fontsize=9)
    return ax_pr, ax_f1


def plot_extrinsic_error(curve: Mapping[str, Sequence[float]], current: float | None = None, *,
                         axis: str = "y", ax: Axes | None = None) -> Axes:
    """Label-transfer F1 against the extrinsic rotation (:func:`extrinsic_error_sweep`)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    a = curve["angle"]
    for name, col in (("deployed", "tab:blue"), ("hungarian", "tab:red")):
        if name in curve:
            ax.plot(a, curve[name], marker=".", color=col, label=f"{name} F1")
    if current is not None:
        ax.axvline(current, color="k", ls=":", lw=1)
    ax.set_xlabel(f"extrinsic rotation about the camera {axis} axis (deg)")
    ax.set_ylabel("label-transfer F1")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax
