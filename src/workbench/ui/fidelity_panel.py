"""The fidelity panel of notebook 10: where the robot and the workbench disagree, frame by frame.

:class:`FidelityPanel` shows a :class:`~workbench.fidelity.FidelityReport` (what
:func:`workbench.fidelity.fidelity` found): the per-node table of ``report.table()``, the params
the bag recorded against the file's and the replay speed; a node dropdown and a frame dropdown
over that node's messages (each labelled with its frame index, time, and whether it differs and
why); the chosen frame drawn by :func:`~workbench.viz.fidelity.plot_fidelity_frame` (the robot's
output solid red, the workbench's dashed blue) and the chosen difference's cause explained
(:data:`~workbench.fidelity.CAUSES` and the difference's own ``why``). The panel writes nothing.
"""

from __future__ import annotations

import html
import warnings

import ipywidgets as w

from ..errors import WorkbenchError
from ..fidelity import CAUSES, Difference, FidelityReport

__all__ = ["FidelityPanel", "frame_label", "table_text"]

_RED = "#d62728"
_GREEN = "#2ca02c"


def frame_label(stamp_ns: int, frame: int | None, diff: Difference | None,
                message: tuple[int, int] | None = None) -> str:
    """The frame dropdown's text for one message: the input frame index (else the message's
    place ``(k, n)`` among the node's), its time, agreement (and the cause)."""
    if frame is not None:
        where = f"frame {frame}"
    elif message is not None:
        where = f"message {message[0] + 1}/{message[1]}"
    else:
        where = "message"
    state = "agrees" if diff is None else f"differs: {diff.cause} ({diff.kind})"
    return f"{where} · {stamp_ns / 1e9:.3f} s · {state}"


def table_text(rows: list[list[str]]) -> str:
    """``report.table()`` as aligned plain text (one line a row, the header first)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(n) for c, n in zip(r, widths, strict=True)).rstrip()
                     for r in rows)


class FidelityPanel:
    """Browse a fidelity report: the summary, one node's frames, the drawn frame, the cause.

    Parameters
    ----------
    report : FidelityReport
        What :func:`workbench.fidelity.fidelity` returned (its ``messages`` are drawn).
    node : str, optional
        The node shown first (default: the first node with a difference, else the first).
    title : str, optional

    Attributes
    ----------
    report : FidelityReport
    node_widget : ipywidgets.Dropdown
        The node (values: node names, as ``report.nodes``).
    frame_widget : ipywidgets.Dropdown
        The chosen node's messages (values: header stamps in ns).
    summary : ipywidgets.HTML
        ``report.table()``, the params in the bag that differ from the file, the replay speed
        and the report's notes.
    view : ipywidgets.Image
        The chosen frame as PNG (robot solid red, workbench dashed blue).
    explanation : ipywidgets.HTML
        The chosen frame's difference: kind, cause, what the cause means, why, the details.
    widget : ipywidgets.VBox
        The panel (display it).
    """

    def __init__(self, report: FidelityReport, *, node: str | None = None,
                 title: str | None = None) -> None:
        if not report.nodes:
            raise WorkbenchError("FidelityPanel: the report compared no node")
        self.report = report
        self._diffs: dict[tuple[str, int], Difference] = {
            (d.node, d.stamp_ns): d for d in report.differences}  # report.difference, indexed
        by = report.by_node()
        if node is None:
            node = next((n for n in report.nodes if n in by), next(iter(report.nodes)))
        self._check_node(node)
        self._busy = False

        self.summary = w.HTML(self._summary_html())
        self.summary.add_class("wb-fidelity-summary")
        self.node_widget = w.Dropdown(
            options=[(f"{n} ({len(by.get(n, []))} differ)", n) for n in report.nodes],
            value=node, description="node", layout=w.Layout(width="420px"))
        self.frame_widget = w.Dropdown(options=self._frame_options(node),
                                       value=self._default_stamp(node), description="frame",
                                       layout=w.Layout(width="520px"))
        self.view = w.Image(format="png", layout=w.Layout(width="560px"))
        self.explanation = w.HTML(layout=w.Layout(width="440px"))
        self.explanation.add_class("wb-fidelity-explanation")
        self.node_widget.observe(self._on_node, names="value")
        self.frame_widget.observe(self._on_frame, names="value")
        head = w.HTML(f"<b>{html.escape(title or self._title())}</b>")
        self.widget = w.VBox([
            head, self.summary, w.HBox([self.node_widget, self.frame_widget]),
            w.HBox([self.view, self.explanation], layout=w.Layout(align_items="flex-start"))])
        self.widget.add_class("wb-fidelity-panel")
        self._show()

    def __repr__(self) -> str:
        return (f"FidelityPanel({len(self.report.nodes)} nodes, "
                f"{len(self.report.differences)} differences, node={self.node!r}, "
                f"stamp_ns={self.stamp_ns})")

    # --- state ----------------------------------------------------------------------------

    @property
    def node(self) -> str:
        """The node shown."""
        return self.node_widget.value

    @property
    def stamp_ns(self) -> int | None:
        """The header stamp of the frame shown (None: the node has no message)."""
        return self.frame_widget.value

    @property
    def difference(self) -> Difference | None:
        """The difference at the frame shown (None: the robot and the workbench agree)."""
        s = self.stamp_ns
        return None if s is None else self._diffs.get((self.node, s))

    def stamps(self, node: str) -> list[int]:
        """``node``'s header stamps in time order: every message either side published."""
        self._check_node(node)
        return sorted(self.report.messages.get(node, {}))

    def select(self, node: str, stamp_ns: int | None = None) -> Difference | None:
        """Show ``node`` at ``stamp_ns`` (default: its worst difference, else its first
        message); returns the difference there (None: it agrees).

        Raises
        ------
        WorkbenchError
            ``node`` is not in the report, or ``stamp_ns`` is none of its stamps.
        """
        self._check_node(node)
        if stamp_ns is not None and stamp_ns not in self.stamps(node):
            raise WorkbenchError(f"FidelityPanel: {node} has no message stamped {stamp_ns} ns")
        self._set(node, stamp_ns)
        return self.difference

    def _check_node(self, node: str) -> None:
        if node not in self.report.nodes:
            raise WorkbenchError(f"FidelityPanel: no node {node!r} in the report "
                                 f"({', '.join(self.report.nodes)})")

    def _frame_of(self, stamp: int) -> int | None:
        """The input frame (the bag's cloud message) of a stamp (None: no cloud has it)."""
        return self.report.frames.get(stamp)

    def _frame_options(self, node: str) -> list[tuple[str, int]]:
        stamps = self.stamps(node)
        return [(frame_label(s, self._frame_of(s), self._diffs.get((node, s)),
                             (k, len(stamps))), s) for k, s in enumerate(stamps)]

    def _default_stamp(self, node: str) -> int | None:
        from ..viz.fidelity import worst_stamp

        s = worst_stamp(self.report, node)
        if s is None:
            stamps = self.stamps(node)
            s = stamps[0] if stamps else None
        return s

    # --- events ---------------------------------------------------------------------------

    def _set(self, node: str, stamp_ns: int | None = None) -> None:
        """Both dropdowns at once (``stamp_ns`` None: the node's default), drawn once."""
        self._busy = True
        try:
            if self.node_widget.value != node:
                self.node_widget.value = node
            if stamp_ns is None:
                stamp_ns = self._default_stamp(node)
            self.frame_widget.options = self._frame_options(node)
            self.frame_widget.value = stamp_ns
        finally:
            self._busy = False
        self._show()

    def _on_node(self, change) -> None:
        if not self._busy:
            self._set(change["new"])

    def _on_frame(self, _change) -> None:
        if not self._busy:
            self._show()

    # --- drawing --------------------------------------------------------------------------

    def _title(self) -> str:
        r = self.report
        state = "every node agrees" if r.agrees else \
            f"{len(r.differences)} message(s) differ in {len(r.by_node())} node(s)"
        return f"fidelity of {r.bag} against {r.params}: {state}"

    def _show(self) -> None:
        self._draw()
        self.explanation.value = self._explanation_html()

    def _draw(self) -> None:
        import matplotlib.pyplot as plt

        from ..viz.detection import figure_png
        from ..viz.fidelity import plot_fidelity_frame

        if self.stamp_ns is None:
            self.view.value = b""
            return
        fig, ax = plt.subplots(figsize=(6.5, 5.2))
        with warnings.catch_warnings():  # a frame where neither side has a box: no legend
            warnings.filterwarnings("ignore", "No artists with labels", UserWarning)
            plot_fidelity_frame(self.report, self.node, self.stamp_ns, ax=ax)
        fig.tight_layout()
        self.view.value = figure_png(fig)

    def _summary_html(self) -> str:
        r = self.report
        rows = r.table()
        head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
        body = ""
        for row in rows[1:]:
            style = f" style='color:{_RED}'" if row[3] != "0" else ""
            body += f"<tr{style}>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
        parts = [f"<table><tr>{head}</tr>{body}</table>"]
        for node, keys in r.params_in_bag.items():
            vals = ", ".join(f"<code>{html.escape(k)}</code> {html.escape(repr(a))} in the file, "
                             f"{html.escape(repr(b))} in the bag" for k, (a, b) in keys.items())
            parts.append(f"<small>params recorded in the bag differ: {html.escape(node)}: "
                         f"{vals}</small>")
        rp = r.replay
        if rp.get("real_time_factor") is not None:
            parts.append(f"<small>replay: {rp['frames']} frames in {rp['seconds']:.2f} s "
                         f"({rp['fps']:.1f} frames/s; the bag runs at {rp['bag_rate_hz']:.1f} Hz: "
                         f"{rp['real_time_factor']:.1f}x real time)</small>")
        parts += [f"<small>note: {html.escape(n)}</small>" for n in r.notes]
        return "<br>".join(parts)

    def _explanation_html(self) -> str:
        node, s, diff = self.node, self.stamp_ns, self.difference
        if s is None:
            return f"<i>{html.escape(node)} published nothing in this bag</i>"
        when = f"{html.escape(node)} at {s / 1e9:.3f} s"
        if diff is None:
            return (f"<b style='color:{_GREEN}'>agrees</b>: {when}, every field within the "
                    "tolerance (<code>workbench.fidelity.Tolerance</code>)")
        details = "".join(f"<li><code>{html.escape(_detail(x))}</code></li>"
                          for x in diff.details[:8])
        more = f"<li>... {len(diff.details) - 8} more</li>" if len(diff.details) > 8 else ""
        return (f"<b style='color:{_RED}'>differs</b>: {when}: "
                f"<code>{html.escape(diff.kind)}</code><br>"
                f"cause <b>{html.escape(diff.cause)}</b>: "
                f"{html.escape(CAUSES.get(diff.cause, ''))}<br>"
                f"why: {html.escape(diff.why or '-')}<ul>{details}{more}</ul>")


def _detail(x: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in x.items())
