"""The checks of a params file against the node schemas (:mod:`workbench.params.schema`).

The generic file model (:class:`~workbench.params.rosyaml.ParamsFile`) knows
ROS typing, addressing and span edits but no node; everything a schema decides
is here, over the file's entries (:mod:`workbench.params.address`):

- :func:`check_entries`: every problem of the nodes that have a schema
  (:meth:`ParamsFile.check <workbench.params.rosyaml.ParamsFile.check>`),
- :func:`node_params_from`: a node's schema object, refused with every error,
- :func:`edit_spec` / :func:`coerce_to_spec`: an edited key is known and its value
  valid and written with the schema's type; :func:`edit_errors`: the cross-field
  errors an edit creates,
- :func:`changed_values`: the fields of a tuned schema object that differ from the file.

A node without a schema (``NODE_SCHEMAS``) is not checked (its values keep the
types the file has, :func:`~workbench.params.edits.coerce_like_file`) unless its name
is close to a node that has one (``clustring_node``): that is an unknown node, an
error with a did-you-mean, since the node that runs would get none of the values.
The deployed file's other nodes (costmap, cameras, viz, lifecycle managers) are not
close to any.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ParamsError
from .address import (
    Entry,
    Param,
    close_names,
    entries_for,
    key_path,
    merged_values,
    written_nodes,
)
from .rcl import normalise, same_value
from .schema import (
    NODE_SCHEMAS,
    NodeParams,
    ParamSpec,
    check_value,
    is_standard_key,
    specs,
    suggest_key,
)

__all__ = [
    "Problem",
    "UnknownKeyWarning",
    "changed_values",
    "check_entries",
    "coerce_to_spec",
    "edit_errors",
    "edit_spec",
    "node_params_from",
    "node_problems",
]


@dataclass(frozen=True)
class Problem:
    """One problem found by :meth:`ParamsFile.check <workbench.params.rosyaml.ParamsFile.check>`.

    Parameters
    ----------
    path : str
        ``namespace.node.key`` (``loki_1.clustering_node.step``).
    message : str
        What is wrong and what was expected.
    severity : str
        ``"error"`` (the node would misbehave or refuse the value) or ``"warning"``.
    line : int, optional
        1-based line in the file.
    """

    path: str
    message: str
    severity: str = "error"
    line: int | None = None

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"

    def to_dict(self) -> dict:
        """JSON-ready ``{path, message, severity, line}``."""
        return {"path": self.path, "message": self.message, "severity": self.severity,
                "line": self.line}


UNKNOWN_KEY = "unknown key"


class UnknownKeyWarning(UserWarning):
    """An unknown key of a node read with ``lenient=True`` (ignored, as the deployed node does)."""


# ---------------------------------------------------------------------------- checking


def check_entries(entries: list[Entry]) -> list[Problem]:
    """Problems of the nodes that have a schema: errors first, then warnings.

    Errors: unknown keys (with a did-you-mean), wrong types (a float key given as
    an int included: rclcpp refuses an integer for a double parameter, so write
    ``1.0``), values out of range, ``min > max`` pairs. Warnings: missing keys (the
    node falls back to its built-in default), values that hit a defect of the
    deployed node (odd ``step``), and ``voxel_grid_x_res != voxel_grid_y_res``.
    Unknown nodes (:func:`unknown_node_problems`) are errors.
    """
    problems: list[Problem] = unknown_node_problems(entries)
    for ns, node in written_nodes(entries):
        cls = NODE_SCHEMAS.get(node)
        if cls is not None:
            for p in node_problems(entries, ns, node, cls):
                if p not in problems:
                    problems.append(p)
    return [p for p in problems if p.severity == "error"] + [
        p for p in problems if p.severity != "error"]


def misspelt_schema_node(node: str) -> str | None:
    """The schema node ``node`` looks like a misspelling of; None when it has a schema or is not close.

    A name that extends a schema node's name (``clustering_node_2``, ``clustering_node2``:
    a second instance) is not a misspelling.
    """
    if node in NODE_SCHEMAS:
        return None
    for known in close_names(node, NODE_SCHEMAS):
        extends = node.startswith(known) and node[len(known)] in "_0123456789"
        if not extends:
            return known
    return None


def unknown_node_problems(entries: list[Entry]) -> list[Problem]:
    """An error for each written node without a schema whose name is close to one with a schema.

    ``loki_1.clustring_node: unknown node; did you mean clustering_node?``
    """
    out: list[Problem] = []
    seen: set[tuple[str, str]] = set()
    for e in entries:
        if (e.namespace, e.node) in seen:
            continue
        seen.add((e.namespace, e.node))
        known = misspelt_schema_node(e.node)
        if known is not None:
            out.append(Problem(key_path(e.namespace, e.node),
                               f"unknown node; did you mean {known}?", "error", e.node_line))
    return out


def _entry_problems(entry: Entry, cls: type[NodeParams]) -> list[Problem]:
    by_name = {s.name: s for s in specs(cls)}
    out = []
    for key, p in entry.params.items():
        path = key_path(entry.namespace, entry.node, key)
        spec = by_name.get(key)
        if spec is None:
            if not is_standard_key(key):
                hint = suggest_key(key, list(by_name))
                msg = UNKNOWN_KEY + (f"; did you mean {hint!r}?" if hint else "")
                out.append(Problem(path, msg, "error", p.line))
            continue
        msg = check_value(spec, p.value, ros_file=True)
        if msg is not None:
            out.append(Problem(path, msg, "error", p.line))
    return out


def node_problems(entries: list[Entry], ns: str, node: str,
                  cls: type[NodeParams]) -> list[Problem]:
    """Problems of the node as it runs in ``ns`` (its own and wildcard entries)."""
    applying = entries_for(entries, ns, node)
    out = []
    for e in applying:
        if e.node == cls.node_name:
            out.extend(_entry_problems(e, cls))
    out.extend(p for p, _ in _node_issues(applying, ns, node, cls))
    return out


def _node_issues(applying: list[Entry], ns: str, node: str,
                 cls: type[NodeParams]) -> list[tuple[Problem, tuple]]:
    """Missing keys, cross-field problems and warnings over the merged values."""
    merged: dict[str, Param] = {}
    for e in applying:
        merged.update(e.params)
    line = applying[-1].line if applying else None
    out = []
    valid = {}
    for spec in specs(cls):
        p = merged.get(spec.name)
        if p is None and spec.required:
            out.append((Problem(key_path(ns, node, spec.name),
                                "missing key; the node has no default for it and does not "
                                "start", "error", line), (spec.name,)))
        elif p is None and not spec.optional:
            out.append((Problem(key_path(ns, node, spec.name),
                                "missing key; the node falls back to its built-in default",
                                "warning", line), (spec.name,)))
        elif p is not None and check_value(spec, p.value, ros_file=True) is None:
            valid[spec.name] = p.value
    for issue in cls._cross_checks(valid):
        p = merged.get(issue.keys[0])
        out.append((Problem(key_path(ns, node, issue.keys[0]), issue.message, issue.severity,
                            p.line if p else line), issue.keys))
    return out


def node_params_from(entries: list[Entry], ns: str, cls: type[NodeParams], *,
                     lenient: bool = False) -> NodeParams:
    """The schema object of ``cls``'s node in ``ns``; missing keys take the schema defaults.

    Parameters
    ----------
    entries : list of Entry
    ns : str
        The namespace (already resolved).
    cls : type
        The node's schema class.
    lenient : bool
        Unknown keys are ignored, as the deployed node ignores undeclared parameters,
        each with an :class:`UnknownKeyWarning` naming its key path; other errors
        still raise.

    Raises
    ------
    ParamsError
        Listing every error of the node (unknown keys unless ``lenient``, wrong types,
        out of range), as :meth:`ParamsFile.check
        <workbench.params.rosyaml.ParamsFile.check>` reports them.
    """
    node = cls.node_name
    errors = [p for p in node_problems(entries, ns, node, cls) if p.severity == "error"]
    if lenient:
        for p in errors:
            if p.message.startswith(UNKNOWN_KEY):
                warnings.warn(f"{p} (ignored: lenient)", UnknownKeyWarning, stacklevel=3)
        errors = [p for p in errors if not p.message.startswith(UNKNOWN_KEY)]
    if errors:
        raise ParamsError([str(p) for p in errors])
    values = merged_values(entries, ns, node)
    return cls(**{s.field: values[s.name] for s in specs(cls) if s.name in values})


# ---------------------------------------------------------------------------- editing


def edit_spec(path: str, node: str, key: str) -> ParamSpec | None:
    """The spec of the key an edit writes; None for a node without a schema or a standard key.

    Raises
    ------
    ParamsError
        When the node has a schema and the key is not in it (with a did-you-mean).
    """
    cls = NODE_SCHEMAS.get(node)
    if cls is None:
        return None
    by_name = {s.name: s for s in specs(cls)}
    spec = by_name.get(key)
    if spec is None and not is_standard_key(key):
        hint = suggest_key(key, list(by_name))
        raise ParamsError(f"{path}: unknown key" + (f"; did you mean {hint!r}?" if hint else ""))
    return spec


def coerce_to_spec(path: str, value: Any, spec: ParamSpec) -> Any:
    """``value`` checked against ``spec`` and converted to its type (list items to the item type).

    Raises
    ------
    ParamsError
        Naming the key path and what was expected.
    """
    msg = check_value(spec, value)
    if msg is not None:
        raise ParamsError(f"{path}: {msg}")
    if spec.type is list and (isinstance(value, list | tuple)
                              or type(value).__name__ == "ndarray"):
        # a list key is written with its element type: [1.0, 0.0]
        items = value.tolist() if type(value).__name__ == "ndarray" else value
        return [spec.item_type(v) for v in items]
    if spec.type is list:  # a scalar in place of the list ("all")
        return normalise(value, path)
    return spec.type(value)


def edit_errors(entries: list[Entry], touched: Mapping[tuple[str, str], set[str]]) -> list[str]:
    """Cross-field errors of the edited file that involve an edited key.

    Parameters
    ----------
    entries : list of Entry
        The entries of the file after the edit.
    touched : mapping
        ``(namespace, node) -> {edited keys}``.
    """
    out = []
    for (ns, node), keys in touched.items():
        cls = NODE_SCHEMAS.get(node)
        if cls is None:
            continue
        for problem, involved in _node_issues(entries_for(entries, ns, node), ns, node, cls):
            if problem.severity == "error" and keys.intersection(involved):
                out.append(str(problem))
    return out


def changed_values(current: Mapping[str, Any], params: NodeParams) -> list[tuple[str, Any]]:
    """``(key, value)`` of every field of ``params`` that differs from ``current``.

    A key missing from ``current`` counts as holding the schema default.
    """
    out = []
    for spec in specs(type(params)):
        value = getattr(params, spec.field)
        if not same_value(current.get(spec.name, spec.default), value):
            out.append((spec.name, value))
    return out
