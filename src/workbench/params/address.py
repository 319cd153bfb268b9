"""Entry addressing: which ``ros__parameters`` entry of a params file applies to which node.

Layout: ``<namespace>: <node>: ros__parameters: {...}`` where the namespace may
be nested or empty and names may hold slashes (``/loki_1/clustering_node``). A
node is addressed by its namespace (``"loki_1"``,
``"loki_1/pcl_preprocessing_costmap"``, ``""`` for a top-level node) and its
name. Wildcard entries (``/**``, ``/**/clustering_node``, ``loki_1/*``) apply to
every node they match, in file order, later entries overriding earlier ones, as
rclcpp applies them: ``*`` stands for one name token, ``**`` for any number of
them (none included). A parameter's name is its dotted path below
``ros__parameters`` (``inflation_layer.inflation_radius``), as ROS names it.

A node is *in* a namespace when an entry written for its name applies there: its
own entry or a wildcard one that names it (``/**/clustering_node``). Entries whose
node token is a wildcard (``/**``, ``loki_1/*``) add their values to every node they
match but never make a node present, so a misspelt node is not read as its
defaults. A read without a namespace never crosses into another robot's namespace:
:func:`resolve` takes the namespace :func:`default_namespace` chooses (the caller
says which node names count, see :meth:`ParamsFile.default_namespace
<workbench.params.rosyaml.ParamsFile.default_namespace>`) or one nested below it
(``loki_1/pcl_preprocessing_costmap``), and a node missing there is an error naming
the namespaces that have it and a close name that is there.

Examples
--------
>>> from .spans import compose
>>> text = "/**:\\n  ros__parameters:\\n    use_sim_time: true\\nloki_1:\\n  clustering_node:\\n    ros__parameters:\\n      step: 30\\n"
>>> entries = read_entries(compose(text, "p.yaml"), "p.yaml")
>>> written_nodes(entries)
[('', '**'), ('loki_1', 'clustering_node')]
>>> merged_values(entries, "loki_1", "clustering_node")
{'use_sim_time': True, 'step': 30}
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from typing import Any

from ..errors import ParamsError
from .rcl import PY_TYPES, ros_scalar
from .spans import Map, Scalar, Seq

__all__ = [
    "PARAMS_KEY",
    "Entry",
    "Param",
    "close_names",
    "default_namespace",
    "entries_for",
    "has_node",
    "fqn",
    "key_path",
    "merged_values",
    "namespaces_with",
    "read_entries",
    "resolve",
    "wildcard_regex",
    "written_nodes",
]

PARAMS_KEY = "ros__parameters"


@dataclass
class Param:
    """One parameter of an entry: its dotted name, YAML node (with spans), typed value, line."""

    key: str
    node: Scalar | Seq
    value: Any
    line: int


@dataclass
class Entry:
    """One ``ros__parameters`` mapping and the node name (literal or wildcard) it is under."""

    fqn: str
    namespace: str
    node: str
    map: Map
    line: int
    params: dict
    pattern: re.Pattern | None
    node_line: int = 0  # the line of the node's own key (the last name above ros__parameters)

    def is_literal(self, namespace: str, node: str) -> bool:
        """True when the entry is written for exactly this node."""
        return self.namespace == namespace and self.node == node

    def matches(self, namespace: str, node: str) -> bool:
        """True when the entry applies to the node (literally or by its wildcard)."""
        if self.is_literal(namespace, node):
            return True
        if self.pattern is None or "*" in namespace or "*" in node:
            return False
        return self.pattern.fullmatch(fqn(namespace, node)) is not None


def fqn(namespace: str, node: str) -> str:
    """The fully qualified node name ``/namespace/node``."""
    return "/" + "/".join(p for p in (namespace, node) if p)


def wildcard_regex(name: str) -> re.Pattern | None:
    """The regex a wildcard node name matches fully qualified names with; None without ``*``."""
    tokens = [t for t in name.split("/") if t]
    if not any("*" in t for t in tokens):
        return None
    parts = []
    for t in tokens:
        if t == "**":
            parts.append(r"(?:/[^/]+)*")
        elif t == "*":
            parts.append(r"/[^/]+")
        else:
            parts.append("/" + re.escape(t))
    return re.compile("".join(parts))


def key_path(namespace: str, node: str, key: str = "") -> str:
    """``namespace.node.key`` as messages name a parameter."""
    return ".".join(p for p in (namespace, node, key) if p)


# ---------------------------------------------------------------------------- reading entries


def read_entries(docs: list, name: str) -> list[Entry]:
    """The ``ros__parameters`` entries of composed documents, in file order.

    Parameters
    ----------
    docs : list of Scalar, Seq or Map
        :func:`~workbench.params.spans.compose`'s documents.
    name : str
        File name used in messages.

    Raises
    ------
    ParamsError
        When the layout is not a params file (a value outside ``ros__parameters``, no
        entry at all), a list mixes types or holds non-scalars, or a value is empty;
        naming the file, line and parameter.
    """
    entries: list[Entry] = []
    for doc in docs:
        if isinstance(doc, Map):
            _walk(doc, [], [], name, entries)
        elif not (isinstance(doc, Scalar) and doc.raw == "" and doc.style is None):
            raise ParamsError(f"{name}:{doc.line}: not a ROS 2 params file (expected a "
                              "mapping of node names to ros__parameters)")
    if not entries:
        raise ParamsError(f"{name}:1: not a ROS 2 params file (no {PARAMS_KEY} anywhere)")
    _refuse_duplicate_nodes(entries, name)
    return entries


def _refuse_duplicate_nodes(entries: list[Entry], name: str) -> None:
    """One node written by two entries (``loki_1: n:`` and ``/loki_1/n:``): an error, both lines."""
    first: dict[str, Entry] = {}
    errors = []
    for e in entries:
        seen = first.setdefault(e.fqn, e)
        if seen is not e:
            errors.append(f"{name}:{e.node_line}: duplicate node '/{e.fqn}' (first at line "
                          f"{seen.node_line})")
    if errors:
        raise ParamsError(errors)


def _walk(node: Map, parts: list[str], lines: list[int], name: str,
          entries: list[Entry]) -> None:
    for key, value in node.pairs:
        if key.raw == PARAMS_KEY:
            if not parts:
                raise ParamsError(f"{name}:{key.line}: {PARAMS_KEY} without a node name")
            entries.append(_entry(parts, key, value, name))
            entries[-1].node_line = lines[-1]
        elif isinstance(value, Map):
            _walk(value, [*parts, key.raw], [*lines, key.line], name, entries)
        else:
            where = "/".join([*parts, key.raw])
            raise ParamsError(f"{name}:{key.line}: {where}: a value outside "
                              f"{PARAMS_KEY} (ROS 2 refuses the file)")


def _entry(parts: list[str], key: Scalar, value: Any, name: str) -> Entry:
    full = "/".join(p.strip("/") for p in parts if p.strip("/"))
    if not isinstance(value, Map):
        raise ParamsError(f"{name}:{key.line}: {full}: {PARAMS_KEY} must be a mapping "
                          "of parameters")
    tokens = full.split("/")
    entry = Entry(full, "/".join(tokens[:-1]), tokens[-1], value, key.line, {},
                  wildcard_regex("/" + full))
    _flatten(entry, value, "", name)
    return entry


def _flatten(entry: Entry, node: Map, prefix: str, name: str) -> None:
    for key, value in node.pairs:
        dotted = prefix + key.raw
        if isinstance(value, Map):
            _flatten(entry, value, dotted + ".", name)
            continue
        where = f"{name}:{key.line}: {key_path(entry.namespace, entry.node, dotted)}"
        if isinstance(value, Seq):
            typed = []
            for item in value.items:
                if not isinstance(item, Scalar):
                    raise ParamsError(f"{where}: a list may hold scalars only")
                typed.append(_scalar_value(item, where))
            kinds = {type(v) for v in typed}
            if len(kinds) > 1:
                names = " and ".join(sorted(PY_TYPES[k] for k in kinds))
                raise ParamsError(f"{where}: ROS 2 rejects a list that mixes {names}")
        else:
            typed = _scalar_value(value, where)
        entry.params[dotted] = Param(dotted, value, typed, key.line)


def _scalar_value(node: Scalar, where: str) -> Any:
    if node.style is None and node.raw == "" and node.tag is None:
        raise ParamsError(f"{where}: no value (ROS 2 refuses an empty value; quote '' "
                          "for an empty string)")
    return ros_scalar(node.raw, node.style, node.tag)


# ---------------------------------------------------------------------------- looking up


def written_nodes(entries: list[Entry]) -> list[tuple[str, str]]:
    """Every ``(namespace, node)`` written, in file order (wildcards as written)."""
    out: list[tuple[str, str]] = []
    for e in entries:
        if (e.namespace, e.node) not in out:
            out.append((e.namespace, e.node))
    return out


def namespaces_with(entries: list[Entry], node: str) -> list[str]:
    """Namespaces that hold an entry written for ``node``, in file order."""
    out: list[str] = []
    for ns, n in written_nodes(entries):
        if n == node and ns not in out:
            out.append(ns)
    return out


def entries_for(entries: list[Entry], namespace: str, node: str) -> list[Entry]:
    """The entries that apply to the node (its own and wildcard ones), in file order."""
    return [e for e in entries if e.matches(namespace, node)]


def has_node(entries: list[Entry], namespace: str, node: str) -> bool:
    """True when an entry written for ``node``'s name applies in ``namespace``.

    Its own entry or a wildcard one that names it (``/**/clustering_node``); an entry
    whose node token is a wildcard (``/**``) alone does not make the node present.
    """
    return any(e.node == node and e.matches(namespace, node) for e in entries)


def close_names(name: str, known: Iterable[str], cutoff: float = 0.85) -> list[str]:
    """Names of ``known`` that look like a misspelling of ``name`` (or it of them), closest first.

    The same name in other letter case, or a :func:`difflib.get_close_matches` ratio of at
    least ``cutoff`` (``clustring_node`` and ``clustering_node``: 0.97; the deployed
    ``pcl_preprocessing_costmap`` and ``pcl_preprocessing_node``: 0.81, not close).
    """
    known = [k for k in dict.fromkeys(known) if k != name]
    same_case = [k for k in known if k.lower() == name.lower()]
    return same_case + [k for k in difflib.get_close_matches(name, known, n=3, cutoff=cutoff)
                        if k not in same_case]


def default_namespace(entries: list[Entry], preferred: Collection[str] = ()) -> str:
    """The namespace a read without one takes.

    The first namespace, in file order, with a literal entry for a node of
    ``preferred`` (the nodes that have a schema); else the first with any literal
    entry; else ``""`` (a file of wildcard entries only).
    """
    literal = [(e.namespace, e.node) for e in entries if e.pattern is None]
    for ns, node in literal:
        if node in preferred:
            return ns
    return literal[0][0] if literal else ""


def resolve(entries: list[Entry], name: str, node: str, namespace: str | None,
            default: str | None = None) -> str:
    """The namespace to read ``node`` in: ``namespace``, or the chosen one; never another.

    Parameters
    ----------
    entries : list of Entry
    name : str
        File name used in messages.
    node : str
        The node's name.
    namespace : str, optional
        The namespace asked for (``"loki_1"``, ``""`` for top level). None: ``default``
        (:func:`default_namespace` when None), or the first namespace nested below it
        that has the node (``loki_1/pcl_preprocessing_costmap``).
    default : str, optional
        The chosen namespace for ``namespace=None``.

    Raises
    ------
    ParamsError
        When the node is not there (:func:`has_node`), naming the namespace, the
        namespaces that have the node and a misspelt node that is there.
    """
    if namespace is not None:
        ns = namespace.strip("/")
        if has_node(entries, ns, node):
            return ns
        raise ParamsError(_missing(entries, name, node, ns, chosen=False))
    ns = default_namespace(entries) if default is None else default
    if has_node(entries, ns, node):
        return ns
    if ns:
        nested = [n for n in namespaces_with(entries, node) if n.startswith(ns + "/")]
        if nested:
            return nested[0]
    raise ParamsError(_missing(entries, name, node, ns, chosen=True))


def _missing(entries: list[Entry], name: str, node: str, ns: str, chosen: bool) -> str:
    others = [n for n in namespaces_with(entries, node) if n != ns]
    notes = ["chosen as no namespace was given"] if chosen else []
    if others:
        notes.append(f"namespaces with it: {', '.join(map(repr, others))}")
    msg = f"{name}: no node {node!r} in namespace {ns!r}"
    if notes:
        msg += f" ({'; '.join(notes)})"
    here = {e.node: e for e in entries if e.namespace == ns and e.pattern is None}
    near = close_names(node, here)
    if near:
        e = here[near[0]]
        msg += (f"; {key_path(ns, e.node)} (line {e.node_line}): unknown node; did you mean "
                f"{node}?")
    return msg


def merged_values(entries: list[Entry], namespace: str, node: str) -> dict[str, Any]:
    """``dotted.name -> value`` of the entries that apply, later ones overriding."""
    out: dict[str, Any] = {}
    for e in entries_for(entries, namespace, node):
        for key, p in e.params.items():
            out[key] = p.value
    return out
