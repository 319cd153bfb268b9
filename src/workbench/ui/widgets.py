"""ipywidgets built from the params schemas (one source: the ParamSpec metadata).

:class:`ParamPanel` is the panel every notebook reuses: one widget per key of a
node schema instance, every change validated by the schema (a rejected value
puts the widget back to the value in force and the error stays visible until the
next valid change), keys the current view does not use shown disabled with the
reason, string keys as text boxes and list keys (e.g. ``K``, ``D``) as text of
comma-separated numbers.
"""

from __future__ import annotations

import dataclasses
import html
import math
import typing
from collections.abc import Callable, Iterable, Mapping

import ipywidgets as w

from ..errors import ParamsError, WorkbenchError
from ..params import NodeParams, ParamSpec, specs
from ..params.schema import suggest_key

__all__ = ["ParamPanel", "param_widgets", "show_export", "widget_for"]

_STYLE = {"description_width": "170px"}
_LAYOUT = w.Layout(width="420px")
_RED = "#d62728"
_AMBER = "#b8860b"
_GREY = "#666"


def show_export(status: w.HTML, export: Callable[[], object],
                read_back: Callable[[object], str] | None = None) -> None:
    """Run a panel's ``export()`` and say in ``status`` what it wrote.

    ``export`` returns a path, a list of paths or a dict of them; ``read_back(out)``, when
    given, reads the written file back and returns the text shown after the paths. A
    :class:`WorkbenchError` or ``OSError`` from either is shown in red instead.
    """
    try:
        out = export()
        note = read_back(out) if read_back is not None else ""
    except (WorkbenchError, OSError) as exc:
        status.value = f"<span style='color:{_RED}'>export failed: {html.escape(str(exc))}</span>"
        return
    paths = (out.values() if isinstance(out, Mapping)
             else out if isinstance(out, (list, tuple)) else [out])
    status.value = ("wrote " + ", ".join(f"<code>{html.escape(str(p))}</code>" for p in paths)
                    + (f": {note}" if note else ""))


def _finite(x: object) -> bool:
    return x is not None and isinstance(x, int | float) and math.isfinite(x)


def _attr(spec: ParamSpec) -> str:
    """The schema object's attribute of a key (``detection_threshold`` for ``detection.threshold``)."""
    return getattr(spec, "field", None) or spec.name


def is_list_spec(spec: ParamSpec) -> bool:
    """True when the parameter's value is a sequence (``list``, ``tuple``, ``list[float]``...)."""
    t = typing.get_origin(spec.type) or spec.type
    return isinstance(t, type) and issubclass(t, list | tuple)


def _element_type(spec: ParamSpec) -> type:
    item = getattr(spec, "item_type", None)
    if item is not None:
        return item
    args = [a for a in typing.get_args(spec.type) if a is not Ellipsis]
    return args[0] if args and isinstance(args[0], type) else float


def format_list(values: Iterable[object]) -> str:
    """The text a list key is shown as: ``"1.0, 0.0, 320.5"`` (shortest round-trip floats).

    A scalar in place of the list (``processed_classes: "all"``) is shown as it is.
    """
    if isinstance(values, str):
        return values
    return ", ".join(repr(v) if isinstance(v, float) else str(v).lower() if isinstance(v, bool)
                     else str(v) for v in values)


_BOOLS = {"true": True, "false": False, "1": True, "0": False}


def parse_list(spec: ParamSpec, text: str, like: object = None) -> list | tuple:
    """Parse the text of a list key: items separated by commas (and spaces for numbers).

    Parameters
    ----------
    spec : ParamSpec
        A list-typed parameter (see :func:`is_list_spec`); its ``item_type`` (float by
        default; int, bool or str) types the items.
    text : str
        E.g. ``"525.0, 0, 319.5, 0, 525.0, 239.5, 0, 0, 1"``; brackets are allowed.
    like : list or tuple, optional
        The value in force: the result has its container type (list by default).

    Returns
    -------
    list or tuple
        The items, not yet validated (the schema checks length and ranges).

    Raises
    ------
    ParamsError
        Naming the key when an item is not of the item type.
    """
    elem = _element_type(spec)
    if text.strip() in (getattr(spec, "scalar_choices", None) or ()):
        return text.strip()  # e.g. processed_classes: "all" instead of a list of classes
    body = text.strip().strip("[]()")
    if elem is str:
        items = [t.strip().strip("'\"") for t in body.split(",") if t.strip()]
    else:
        items = body.replace(",", " ").split()
    out: list = []
    for item in items:
        try:
            if elem is bool:
                out.append(_BOOLS[item.lower()])
            elif elem is int:
                out.append(int(item, 10))
            elif elem is str:
                out.append(item)
            else:
                out.append(float(item))
        except (KeyError, ValueError):
            kind = {int: "integers", bool: "true/false"}.get(elem, "numbers")
            raise ParamsError(
                f"{spec.name}: expected {kind} separated by commas, got {item!r} in {text!r}"
            ) from None
    return tuple(out) if isinstance(like, tuple) else out


def widget_for(spec: ParamSpec, value: object) -> w.Widget:
    """One widget for one parameter.

    A checkbox (bool), a dropdown (choices), a slider (int or float with both bounds), a
    number box (otherwise), a text box of comma-separated numbers (list keys, e.g. a
    camera matrix) or a text box (strings: topics, frames). Sliders and text boxes never
    update while dragging or typing (``continuous_update=False``), which debounces the
    recomputation to one run per release or Enter.
    """
    label = f"{spec.name} ({spec.unit})" if spec.unit else spec.name
    common = {"description": label, "style": _STYLE, "layout": _LAYOUT, "tooltip": spec.help}
    if spec.type is bool:
        return w.Checkbox(value=bool(value), indent=False, **common)
    if getattr(spec, "choices", None):
        return w.Dropdown(options=list(spec.choices), value=value, **common)
    if is_list_spec(spec):
        n = getattr(spec, "length", None) or (len(value) if isinstance(value, list | tuple)
                                               else 0)
        return w.Text(value=format_list(value), continuous_update=False,
                      placeholder=f"{n} values, comma-separated", **common)
    step = getattr(spec, "step", None)
    if spec.type is int:
        if _finite(spec.min) and _finite(spec.max) and spec.max - spec.min <= 100000:
            return w.IntSlider(value=int(value), min=int(spec.min), max=int(spec.max),
                               step=int(step or 1), continuous_update=False, **common)
        kw = {}
        if _finite(spec.min):
            kw["min"] = int(spec.min)
        if _finite(spec.max):
            kw["max"] = int(spec.max)
        cls = w.BoundedIntText if kw else w.IntText
        if kw:
            kw.setdefault("min", -(2**31))
            kw.setdefault("max", 2**31 - 1)
        return cls(value=int(value), **kw, **common)
    if spec.type is float:
        if _finite(spec.min) and _finite(spec.max):
            return w.FloatSlider(value=float(value), min=float(spec.min), max=float(spec.max),
                                 step=float(step or (spec.max - spec.min) / 200),
                                 continuous_update=False, readout_format=".3f", **common)
        kw = {}
        if _finite(spec.min):
            kw["min"] = float(spec.min)
        if _finite(spec.max):
            kw["max"] = float(spec.max)
        if kw:
            kw.setdefault("min", -1e12)
            kw.setdefault("max", 1e12)
            return w.BoundedFloatText(value=float(value), step=float(step or 0.01), **kw, **common)
        return w.FloatText(value=float(value), step=float(step or 0.01), **common)
    return w.Text(value=str(value), continuous_update=False, **common)


def param_widgets(params: object, names: Iterable[str] | None = None) -> dict[str, w.Widget]:
    """Widgets for the fields of a params dataclass instance, keyed by deployed key name.

    Bare widgets, not validated; :class:`ParamPanel` is the validated panel built on them.

    Parameters
    ----------
    params : NodeParams
        Current values.
    names : iterable of str, optional
        Keys to build (default: every bool, int, float and list key; topic names and
        other strings are left out).
    """
    out = {}
    wanted = set(names) if names is not None else None
    for spec in specs(type(params)):
        if wanted is not None and spec.name not in wanted:
            continue
        if wanted is None and spec.type not in (bool, int, float) and not is_list_spec(spec):
            continue
        out[spec.name] = widget_for(spec, getattr(params, _attr(spec)))
    return out


def _small(color: str, text: str) -> str:
    return (f"<div style='color:{color};font-size:85%;line-height:1.3'>"
            f"{html.escape(text)}</div>")


class ParamPanel:
    """A validated widget panel for one node's parameters.

    One widget per key of ``params`` (see :func:`widget_for`). Every change goes through
    the schema (``dataclasses.replace``, hence the per-key ranges and the cross-field
    checks): a valid value becomes :attr:`params` and ``on_change(params)`` is called; a
    rejected value puts the widget back to the value in force, :attr:`problem` and
    :attr:`error` say which key and why, and stay until the next valid change. Keys in
    ``unused`` are shown disabled, their reason in the tooltip and in a visible note
    below the widget, grouped after the keys in use.

    Parameters
    ----------
    params : NodeParams
        A node schema instance (e.g. ``ClusteringParams()``); its values are the start.
    on_change : callable, optional
        Called as ``on_change(new_params)`` after each valid change (the key is in
        :attr:`changed_key`).
    unused : mapping of str to str, optional
        Key -> why the current view does not use it (``{"enableAgg": "one frame"}``).
    names : iterable of str, optional
        Keys to show (default: every key of the schema).
    title : str, optional
        A heading above the widgets.

    Attributes
    ----------
    params : NodeParams
        The values in force (never a rejected value).
    widgets : dict of str to ipywidgets.Widget
        Key -> widget, in schema order.
    notes : dict of str to ipywidgets.HTML
        Key -> the note shown below its widget (why it is disabled, or why its last
        value was rejected).
    problem : str or None
        The message of the last rejection, None once a valid change followed.
    error, warning : ipywidgets.HTML
        The rejection and the schema's warnings (valid values that hit a defect of the
        deployed node), visible at the top of the panel.
    widget : ipywidgets.VBox
        The panel to display.

    Examples
    --------
    >>> from workbench.params import ClusteringParams
    >>> panel = ParamPanel(ClusteringParams(), unused={"debug": "logging only"})
    >>> panel.widgets["min_cluster_size"].value = 6000   # above max_cluster_size 5000
    >>> panel.params.min_cluster_size, panel.widgets["min_cluster_size"].value
    (30, 30)
    >>> "max_cluster_size" in panel.problem
    True
    >>> panel.widgets["step"].value = 10
    >>> panel.params.step, panel.problem
    (10, None)
    >>> panel.widgets["debug"].disabled
    True
    """

    def __init__(
        self,
        params: NodeParams,
        on_change: Callable[[NodeParams], object] | None = None,
        unused: Mapping[str, str] | None = None,
        *,
        names: Iterable[str] | None = None,
        title: str | None = None,
    ) -> None:
        if not isinstance(params, NodeParams):
            raise ParamsError(
                f"ParamPanel: expected a node schema instance (NodeParams), "
                f"got {type(params).__name__}"
            )
        wanted = None if names is None else list(names)
        all_specs = specs(params)
        if wanted is not None:
            self._check_keys(wanted, "names", [s.name for s in all_specs], type(params))
        self._specs = {s.name: s for s in all_specs if wanted is None or s.name in wanted}
        self.params = params
        self.on_change = on_change
        self.changed_key: str | None = None
        self.problem: str | None = None
        self.unused: dict[str, str] = {}
        self._syncing = False
        self.widgets: dict[str, w.Widget] = {}
        self.notes: dict[str, w.HTML] = {}
        self._rows: dict[str, w.VBox] = {}
        for name, spec in self._specs.items():
            wid = widget_for(spec, getattr(params, _attr(spec)))
            wid.observe(lambda change, n=name: self._on_widget(n, change["new"]), names="value")
            note = w.HTML(layout=w.Layout(margin="-2px 0 6px 174px", width="250px",
                                          display="none"))
            self.widgets[name] = wid
            self.notes[name] = note
            self._rows[name] = w.VBox([wid, note])
        self.error = w.HTML(layout=w.Layout(display="none"))
        self.warning = w.HTML()
        head = [w.HTML(f"<b>{html.escape(title)}</b>")] if title else []
        self._unused_head = w.HTML("<small><b>not used in this view</b> (kept as they are "
                                   "in the file; hover for the reason)</small>")
        self._body = w.VBox()
        self.widget = w.VBox([*head, self.error, self.warning, self._body],
                             layout=w.Layout(max_width="460px"))
        self.widget.add_class("wb-param-panel")  # for a browser test and for styling
        self.widget.add_class(f"wb-{type(params).node_name or type(params).__name__}")
        self._order: tuple | None = None
        self.set_unused(unused or {})
        self._show_warnings()

    # --- public ----------------------------------------------------------------------

    def set_unused(self, unused: Mapping[str, str]) -> None:
        """Disable the keys the current view does not use, each with its reason.

        Keys not in ``unused`` are enabled. Unknown keys raise :class:`ParamsError`
        (a misspelt key would otherwise stay enabled silently).
        """
        self._check_keys(list(unused), "unused", list(self._all_names()), type(self.params))
        self.unused = {k: str(v) for k, v in unused.items() if k in self._specs}
        for name, wid in self.widgets.items():
            spec = self._specs[name]
            reason = self.unused.get(name)
            wid.disabled = reason is not None
            if reason is None:
                wid.tooltip = spec.help
                if self.problem is None or not self.problem.startswith(f"{name} "):
                    self._set_note(name, "")
            else:
                wid.tooltip = f"not used in this view: {reason}. ({spec.help})"
                self._set_note(name, _small(_GREY, f"not used in this view: {reason}"))
        order = (tuple(n for n in self._specs if n not in self.unused),
                 tuple(n for n in self._specs if n in self.unused))
        if order != self._order:
            self._order = order
            used, off = order
            rows = [self._rows[n] for n in used]
            if off:
                rows += [self._unused_head, *(self._rows[n] for n in off)]
            self._body.children = rows

    def set_params(self, params: NodeParams, notify: bool = False) -> None:
        """Show new values in force (e.g. loaded from a file) and clear the error.

        ``notify`` calls ``on_change(params)`` as a user change would.
        """
        if type(params) is not type(self.params):
            raise ParamsError(
                f"ParamPanel.set_params: expected {type(self.params).__name__}, "
                f"got {type(params).__name__}"
            )
        self.params = params
        for name in self.widgets:
            self._sync_widget(name)
        self._clear_error()
        self._show_warnings()
        if notify and self.on_change is not None:
            self.changed_key = None
            self.on_change(params)

    @property
    def enabled(self) -> list[str]:
        """The keys whose widgets are enabled (in use in the current view)."""
        return [n for n in self.widgets if n not in self.unused]

    # --- internals -------------------------------------------------------------------

    def _all_names(self) -> Iterable[str]:
        return (s.name for s in specs(self.params))

    @staticmethod
    def _check_keys(keys: list[str], what: str, known: list[str], cls: type) -> None:
        bad = [k for k in keys if k not in known]
        if bad:
            msgs = []
            for k in bad:
                hint = suggest_key(k, known)
                msgs.append(f"{what}: {k!r} is not a key of {cls.node_name or cls.__name__}"
                            + (f"; did you mean {hint!r}?" if hint else ""))
            raise ParamsError(msgs)

    def _widget_value(self, name: str) -> object:
        spec = self._specs[name]
        value = getattr(self.params, _attr(spec))
        if is_list_spec(spec):
            return format_list(value)
        if spec.type is str:
            return str(value)
        return value

    def _sync_widget(self, name: str) -> None:
        """Put the value in force into the widget without running the callback."""
        wid = self.widgets[name]
        value = self._widget_value(name)
        if wid.value != value:
            self._syncing = True
            try:
                wid.value = value
            finally:
                self._syncing = False

    def _set_note(self, name: str, text_html: str) -> None:
        note = self.notes[name]
        note.value = text_html
        note.layout.display = None if text_html else "none"

    def _on_widget(self, name: str, shown: object) -> None:
        if self._syncing:
            return
        spec = self._specs[name]
        try:
            value = parse_list(spec, shown, getattr(self.params, _attr(spec))) \
                if is_list_spec(spec) else shown
            new = dataclasses.replace(self.params, **{_attr(spec): value})
        except WorkbenchError as exc:
            self._reject(name, shown, exc)
            return
        if new == self.params:  # e.g. the same list typed differently: show it normalised
            self._sync_widget(name)
            self._clear_error()
            return
        self.params = new
        self._sync_widget(name)
        self._clear_error()
        self._show_warnings()
        self.changed_key = name
        if self.on_change is not None:
            self.on_change(new)

    def _reject(self, name: str, shown: object, exc: Exception) -> None:
        kept = self._widget_value(name)
        why = "; ".join(getattr(exc, "problems", None) or [str(exc)])
        self.problem = f"{name} = {shown!r} rejected, kept {kept!r}: {why}"
        self.error.value = _small(_RED, f"⚠ {self.problem}")
        self.error.layout.display = None
        for n in self.notes:  # one rejection shown at a time: the latest
            if n not in self.unused:
                self._set_note(n, "")
        self._set_note(name, _small(_RED, f"rejected {shown!r}: {why}"))
        self._sync_widget(name)

    def _clear_error(self) -> None:
        if self.problem is None:
            return
        self.problem = None
        self.error.value = ""
        self.error.layout.display = "none"
        for n in self.notes:
            if n not in self.unused:
                self._set_note(n, "")

    def _show_warnings(self) -> None:
        msgs = self.params.warnings()
        self.warning.value = "".join(_small(_AMBER, f"warning: {m}") for m in msgs)
