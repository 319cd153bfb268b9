"""Figures of a fidelity report: one frame of one node, the robot's output and the workbench's.

:func:`plot_fidelity_frame` draws what the robot published (solid red) and what the workbench
replayed from the same input (dashed blue): boxes from above for the 3D nodes, rectangles in
image pixels for the 2D ones, and the points only one cloud holds for the preprocessing node.
:func:`save_worst_frames` writes the frame with the most differences of each node that has any.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Rectangle

from ..types import Box3D
from .bev import _draw_box, _finish_bev

__all__ = ["plot_fidelity_frame", "save_worst_frames", "worst_stamp"]

ROBOT, WORKBENCH = "#d62728", "#1f77b4"


def _boxes(b) -> list[Box3D]:
    if b is None:
        return []
    return [Box3D(b.center[i], b.size[i], float(b.yaw[i]), label=b.label[i] or "Unknown")
            for i in range(len(b))]


def worst_stamp(report, node: str) -> int | None:
    """The stamp of ``node``'s difference with the most details (None: it agrees)."""
    diffs = [d for d in report.differences if d.node == node]
    if not diffs:
        return None
    return max(diffs, key=lambda d: (len(d.details), -d.stamp_ns)).stamp_ns


def plot_fidelity_frame(report, node: str, stamp_ns: int | None = None, *,
                        ax: Axes | None = None) -> Axes:
    """The robot's and the workbench's output of ``node`` at ``stamp_ns`` (default: its
    worst frame, else its first message)."""
    import matplotlib.pyplot as plt

    from ..errors import WorkbenchError

    if node not in report.nodes:
        raise WorkbenchError(f"{node}: not a node of the report ({', '.join(report.nodes)})")
    nr = report.nodes[node]
    msgs = report.messages.get(node, {})
    if stamp_ns is None:
        stamp_ns = worst_stamp(report, node)
    if stamp_ns is None and msgs:
        stamp_ns = next(iter(msgs))
    if stamp_ns is not None and stamp_ns not in msgs:
        raise WorkbenchError(f"{node} has no message stamped {stamp_ns} ns")
    d, w = msgs.get(stamp_ns, (None, None))
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 5))
    diff = None if stamp_ns is None else report.difference(node, stamp_ns)
    title = f"{node} at {0 if stamp_ns is None else stamp_ns / 1e9:.3f} s: " + (
        "agrees" if diff is None else f"{diff.kind} ({diff.cause})")
    if nr.role == "preprocess":
        from ..fidelity.compare import compare_clouds

        a = np.zeros((0, 3)) if d is None else d
        b = np.zeros((0, 3)) if w is None else w
        c = compare_clouds(a, b, report.tolerance)
        both = a[:: max(1, len(a) // 20000)]
        if len(both):
            ax.scatter(both[:, 0], both[:, 1], s=0.5, c="#bbbbbb", label="cloud (robot)")
        for pts, col, lab in ((c["only_deployed"], ROBOT, "only the robot's"),
                              (c["only_workbench"], WORKBENCH, "only the workbench's")):
            if len(pts):
                ax.scatter(pts[:, 0], pts[:, 1], s=4, c=col, label=f"{lab} ({len(pts)})")
        _finish_bev(ax, None, False, title, 9)
        _legend(ax)
        return ax
    if nr.role in ("projection", "tracker_2d"):
        for b, col, dashed, lab in ((d, ROBOT, False, "robot"), (w, WORKBENCH, True,
                                                                  "workbench")):
            if b is None:
                continue
            for i, (x1, y1, x2, y2) in enumerate(b.xyxy):
                ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, edgecolor=col,
                                       linestyle="--" if dashed else "-",
                                       label=lab if i == 0 else None))
        width, height = report.image_size or (640, 480)
        _labels(ax, d, w, diff, two_d=True)
        ax.set_xlim(0, width)
        ax.set_ylim(height, 0)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        _legend(ax)
        ax.set_title(title, fontsize=9)
        return ax
    for b, col, dashed, lab in ((d, ROBOT, False, "robot"), (w, WORKBENCH, True,
                                                              "workbench")):
        for i, box in enumerate(_boxes(b)):
            _draw_box(ax, box, col, dashed, lab if i == 0 else None)
    _labels(ax, d, w, diff, two_d=False)
    pts = [x.center[:, :2] for x in (d, w) if x is not None and len(x)]
    if pts:
        p = np.vstack(pts)
        lo, hi = p.min(0) - 1.5, p.max(0) + 1.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    _finish_bev(ax, None, False, title, 9)
    _legend(ax)
    return ax


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)


def _labels(ax: Axes, d, w, diff, *, two_d: bool) -> None:
    """The class and score of the boxes a label or score difference names, both sides."""
    if diff is None:
        return
    for x in diff.details:
        if x["kind"] not in ("label", "score"):
            continue
        i, j = x.get("deployed"), x.get("workbench")
        for b, k, col, dy in ((d, i, ROBOT, 1), (w, j, WORKBENCH, -1)):
            if b is None or k is None or k >= len(b):
                continue
            c = b.center[k]
            off = (0, -12 * dy) if two_d else (0, 0.35 * dy)
            ax.annotate(f"{b.label[k] or '-'} {b.score[k]:.2f}", (c[0], c[1]),
                        xytext=(c[0] + off[0], c[1] + off[1]), color=col, fontsize=8,
                        ha="center")


def save_worst_frames(report, folder: str | Path) -> list[str]:
    """``worst_<node>.png`` in ``folder`` for each node with differences; the file names."""
    import matplotlib.pyplot as plt

    out = []
    for node in report.by_node():
        if node not in report.nodes:
            continue
        fig, ax = plt.subplots(figsize=(6, 5))
        plot_fidelity_frame(report, node, ax=ax)
        name = f"worst_{node}.png"
        fig.tight_layout()
        fig.savefig(Path(folder) / name, dpi=90)
        plt.close(fig)
        out.append(name)
    return out
