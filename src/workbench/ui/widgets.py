"""ipywidgets built from the params schemas (one source: the ParamSpec metadata)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import ipywidgets as w

from ..params import ParamSpec, specs

__all__ = ["widget_for", "param_widgets"]

_STYLE = {"description_width": "170px"}
_LAYOUT = w.Layout(width="420px")


def _finite(x: object) -> bool:
    return x is not None and isinstance(x, int | float) and math.isfinite(x)


def widget_for(spec: ParamSpec, value: object) -> w.Widget:
    """One widget for one parameter: checkbox, slider (bounded) or text box (unbounded).

    Sliders never update while dragging (``continuous_update=False``), which debounces
    the recomputation to one run per release.
    """
    label = f"{spec.name} ({spec.unit})" if spec.unit else spec.name
    common = {"description": label, "style": _STYLE, "layout": _LAYOUT, "tooltip": spec.help}
    if spec.type is bool:
        return w.Checkbox(value=bool(value), indent=False, **common)
    if getattr(spec, "choices", None):
        return w.Dropdown(options=list(spec.choices), value=value, **common)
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

    Parameters
    ----------
    params : PclPreprocessingParams or ClusteringParams
        Current values.
    names : iterable of str, optional
        Keys to build (default: every bool, int and float key; topic names and other
        strings are not tuned here).
    """
    out = {}
    wanted = set(names) if names is not None else None
    for spec in specs(type(params)):
        if wanted is not None and spec.name not in wanted:
            continue
        if wanted is None and spec.type not in (bool, int, float):
            continue
        out[spec.name] = widget_for(spec, getattr(params, spec.name))
    return out
