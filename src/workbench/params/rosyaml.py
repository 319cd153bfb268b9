"""ROS 2 params YAML: typed reading by rcl's rules and value edits made in place.

A params file is read with ruamel.yaml's event parser, which gives the
structure and the exact source span of every value, but it is never dumped
through ruamel (a round trip would rewrite ``False`` as ``false``, double
spaces and trailing blanks). The output text is the original text with the
changed value spans replaced, so comments, key order, quoting, spacing, blank
lines and line endings stay byte for byte, and a one-value change is a
one-line diff.

Scalars are typed as ``rcl_yaml_param_parser`` types them, not by YAML 1.1 or
1.2: a quoted scalar (or one tagged ``!!str``) is a string; a plain scalar is a
bool when it is one of ``y Y yes Yes YES true True TRUE on On ON`` (or the
false spellings), else an integer when ``strtol(value, 0)`` reads all of it
(so ``0x1f`` is hexadecimal and ``010`` is octal 8), else a double when
``strtod`` reads all of it (``2e8``, ``.inf``, ``nan``), else a string
(``None``, ``null`` and ``~`` are the strings they spell). A list must hold
one type only; anchors and aliases are refused, as rcl refuses them.

Layout: ``<namespace>: <node>: ros__parameters: {...}`` where the namespace
may be nested or empty and names may hold slashes (``/loki_1/clustering_node``).
A node is addressed by its namespace (``"loki_1"``,
``"loki_1/pcl_preprocessing_costmap"``, ``""`` for a top-level node) and its
name. Wildcard entries (``/**``, ``/**/clustering_node``, ``loki_1/*``) apply
to every node they match, in file order, later entries overriding earlier
ones, as rclcpp applies them.

Examples
--------
>>> pf = ParamsFile.from_text("ns:\\n  clustering_node:\\n    ros__parameters:\\n"
...                           "      step: 30  # degrees\\n")
>>> pf.get("clustering_node", "ns")
{'step': 30}
>>> print(pf.set("clustering_node", "step", 10).text, end="")
ns:
  clustering_node:
    ros__parameters:
      step: 10  # degrees
"""

from __future__ import annotations

import math
import numbers
import os
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml import events as ev
from ruamel.yaml.error import YAMLError

from ..errors import DataMissingError, ParamsError
from ..io.atomic import atomic_write_bytes
from .schema import (
    NODE_SCHEMAS,
    ClusteringParams,
    NodeParams,
    PclPreprocessingParams,
    check_value,
    is_standard_key,
    schema_for,
    specs,
    suggest_key,
)

__all__ = [
    "ParamsFile",
    "Problem",
    "format_value",
    "load_node_params",
    "parse_ros_value",
    "read_params_bytes",
    "ros_scalar",
    "show_value",
]

PARAMS_KEY = "ros__parameters"
_STR_TAG = "tag:yaml.org,2002:str"

_TRUE = ("y", "Y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON")
_FALSE = ("n", "N", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF")
_BOOL_SPELLING = dict(zip(_TRUE, _FALSE, strict=True)) | dict(zip(_FALSE, _TRUE, strict=True))
_SPECIAL_FLOATS = {
    ".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan,
    ".inf": math.inf, ".Inf": math.inf, ".INF": math.inf,
    "+.inf": math.inf, "+.Inf": math.inf, "+.INF": math.inf,
    "-.inf": -math.inf, "-.Inf": -math.inf, "-.INF": -math.inf,
}
# strtol(value, &end, 0) consuming the whole text (leading blanks skipped, as strtol does)
_INT_RE = re.compile(r"\s*([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z")
# strtod consuming the whole text: decimal, hexadecimal, inf/infinity, nan(...)
_DEC_FLOAT_RE = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_HEX_FLOAT_RE = re.compile(
    r"\s*[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?\d+)?\Z"
)
_INF_NAN_RE = re.compile(r"\s*([+-]?)(?:(inf(?:inity)?)|nan(?:\([0-9A-Za-z_]*\))?)\Z", re.I)
_EXP_STYLE_RE = re.compile(r"[+-]?\d+(?:\.\d*)?[eE][+-]?\d+")
_PLAIN_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")

_PY_TYPES = {bool: "bool", int: "int", float: "float", str: "str"}


# --------------------------------------------------------------------------------------
# scalar typing (rcl_yaml_param_parser's get_value)


def _strtod(text: str) -> float | None:
    """``strtod`` over the whole text, None when it would not read all of it or set ERANGE."""
    if _DEC_FLOAT_RE.match(text):
        value = float(text.strip())
        mantissa = text.strip().lstrip("+-").split("e")[0].split("E")[0]
        if math.isinf(value):
            return None  # overflow: ERANGE
        if abs(value) < sys.float_info.min and mantissa.strip("0.") != "":
            return None  # underflow: ERANGE
        return value
    if _HEX_FLOAT_RE.match(text):
        body = text.strip()
        try:
            value = float.fromhex(body if "p" in body.lower() else body + "p0")
        except OverflowError:
            return None
        return value
    m = _INF_NAN_RE.match(text)
    if m:
        sign = -1.0 if m.group(1) == "-" else 1.0
        return sign * (math.inf if m.group(2) else math.nan)
    return None


def ros_scalar(raw: str, style: str | None = None, tag: str | None = None) -> bool | int | float | str:
    """Type one YAML scalar the way ROS 2 (``rcl_yaml_param_parser``) types it.

    Parameters
    ----------
    raw : str
        The scalar's text as YAML delivers it (quotes removed, escapes resolved).
    style : str, optional
        ``None`` (or ``""``) for a plain scalar, ``"'"`` or ``'"'`` for quoted ones,
        ``"|"`` / ``">"`` for block scalars.
    tag : str, optional
        An explicit tag; ``!!str`` makes the value a string.

    Returns
    -------
    bool, int, float or str

    Examples
    --------
    >>> ros_scalar("2e8"), ros_scalar("None"), ros_scalar("False"), ros_scalar("30", "'")
    (200000000.0, 'None', False, '30')
    >>> ros_scalar("010"), ros_scalar("08")
    (8, 8.0)
    """
    if tag == _STR_TAG or style in ("'", '"'):
        return raw
    if raw in _TRUE:
        return True
    if raw in _FALSE:
        return False
    m = _INT_RE.match(raw)
    if m:
        sign, body = m.groups()
        if body[:2] in ("0x", "0X"):
            value = int(body, 16)
        elif body[0] == "0" and len(body) > 1:
            value = int(body, 8)
        else:
            value = int(body)
        value = -value if sign == "-" else value
        if -(2**63) <= value < 2**63:
            return value
    if raw in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[raw]
    value = _strtod(raw)
    if value is not None:
        return value
    return raw


def _ros_type(value: object) -> str:
    if isinstance(value, list):
        inner = {_PY_TYPES[type(v)] for v in value}
        return f"list of {inner.pop()}" if len(inner) == 1 else "list"
    return _PY_TYPES.get(type(value), type(value).__name__)


def _same(a: object, b: object) -> bool:
    """Equal values of the same ROS type (NaN equals NaN; 1 and 1.0 differ; a tuple is a list)."""
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        return (
            isinstance(a, list | tuple) and isinstance(b, list | tuple) and len(a) == len(b)
            and all(_same(x, y) for x, y in zip(a, b, strict=True))
        )
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


# --------------------------------------------------------------------------------------
# the event tree


@dataclass
class _Scalar:
    raw: str
    style: str | None
    tag: str | None
    start: int
    end: int
    line: int  # 1-based
    col: int  # 0-based


@dataclass
class _Seq:
    items: list
    flow: bool
    start: int
    end: int
    line: int
    col: int


@dataclass
class _Map:
    pairs: list
    flow: bool
    start: int
    end: int
    line: int
    col: int


def _content_end(node: _Scalar | _Seq | _Map) -> int:
    """Index just after the last character of a node's own text."""
    if isinstance(node, _Scalar) or node.flow:
        return node.end
    if isinstance(node, _Seq):
        return _content_end(node.items[-1]) if node.items else node.start
    if not node.pairs:
        return node.start
    key, value = node.pairs[-1]
    return max(key.end, _content_end(value))


class _Composer:
    """Build the scalar / sequence / mapping tree from ruamel.yaml events, with source spans."""

    def __init__(self, text: str, name: str, offset: int) -> None:
        self.name = name
        self.offset = offset
        parser = YAML(typ="safe", pure=True)
        try:
            self.events = list(parser.parse(text))
        except YAMLError as exc:
            mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ParamsError(f"{name}{line}: not valid YAML: {problem}") from None
        self.pos = 0

    def _next(self) -> Any:
        e = self.events[self.pos]
        self.pos += 1
        return e

    def documents(self) -> list:
        docs = []
        while self.pos < len(self.events):
            e = self._next()
            if isinstance(e, ev.DocumentStartEvent):
                docs.append(self._node(self._next()))
        return docs

    def _node(self, e: Any) -> _Scalar | _Seq | _Map:
        start = e.start_mark.index + self.offset
        line, col = e.start_mark.line + 1, e.start_mark.column
        if isinstance(e, ev.AliasEvent):
            raise ParamsError(
                f"{self.name}:{line}: aliases are not supported (ROS 2 refuses them)"
            )
        if isinstance(e, ev.ScalarEvent):
            return _Scalar(e.value, e.style or None, e.tag, start, e.end_mark.index + self.offset,
                           line, col)
        if isinstance(e, ev.SequenceStartEvent):
            items = []
            while not isinstance(self.events[self.pos], ev.SequenceEndEvent):
                items.append(self._node(self._next()))
            end_event = self._next()
            return _Seq(items, bool(e.flow_style), start,
                        end_event.end_mark.index + self.offset, line, col)
        if isinstance(e, ev.MappingStartEvent):
            pairs = []
            while not isinstance(self.events[self.pos], ev.MappingEndEvent):
                key = self._node(self._next())
                if not isinstance(key, _Scalar):
                    raise ParamsError(f"{self.name}:{key.line}: a key must be a plain name")
                pairs.append((key, self._node(self._next())))
            end_event = self._next()
            return _Map(pairs, bool(e.flow_style), start,
                        end_event.end_mark.index + self.offset, line, col)
        raise ParamsError(f"{self.name}:{line}: unexpected YAML event {type(e).__name__}")


# --------------------------------------------------------------------------------------
# params entries


@dataclass
class _Param:
    key: str
    node: _Scalar | _Seq
    value: Any
    line: int


@dataclass
class _Entry:
    fqn: str
    namespace: str
    node: str
    map: _Map
    line: int
    params: dict
    pattern: re.Pattern | None

    def is_literal(self, namespace: str, node: str) -> bool:
        return self.namespace == namespace and self.node == node

    def matches(self, namespace: str, node: str) -> bool:
        if self.is_literal(namespace, node):
            return True
        if self.pattern is None or "*" in namespace or "*" in node:
            return False
        return self.pattern.fullmatch(_fqn(namespace, node)) is not None


def _fqn(namespace: str, node: str) -> str:
    return "/" + "/".join(p for p in (namespace, node) if p)


def _wildcard_regex(fqn: str) -> re.Pattern | None:
    tokens = [t for t in fqn.split("/") if t]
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


def _path(namespace: str, node: str, key: str = "") -> str:
    return ".".join(p for p in (namespace, node, key) if p)


@dataclass(frozen=True)
class Problem:
    """One problem found by :meth:`ParamsFile.check`.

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


# --------------------------------------------------------------------------------------
# formatting values so that ROS 2 reads them back


def _format_float(x: float, like: str | None = None) -> str:
    """Shortest text that strtod reads back as ``x`` and strtol does not read as an int."""
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(x)
    if like is not None and _EXP_STYLE_RE.fullmatch(like):
        sign, digits, exp = Decimal(text).normalize().as_tuple()
        e10 = exp + len(digits) - 1
        mant = str(digits[0]) + ("." + "".join(map(str, digits[1:])) if len(digits) > 1 else "")
        return ("-" if sign else "") + f"{mant}e{e10}"
    return text


def _double_quoted(s: str) -> str:
    out = []
    for c in s:
        if c == "\\":
            out.append("\\\\")
        elif c == '"':
            out.append('\\"')
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif c == "\r":
            out.append("\\r")
        elif not c.isprintable():
            code = ord(c)
            out.append(f"\\x{code:02x}" if code < 0x100 else
                       f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _plain_ok(s: str, flow: bool) -> bool:
    """True when ``s`` written plain reads back (YAML and ROS) as the same string."""
    if not s or s != s.strip() or not s.isprintable():
        return False
    fragment = f"k: [{s}]\n" if flow else f"k: {s}\n"
    try:
        events = list(YAML(typ="safe", pure=True).parse(fragment))
    except YAMLError:
        return False
    scalars = [e for e in events if isinstance(e, ev.ScalarEvent)]
    if len(scalars) != 2 or any(isinstance(e, ev.AliasEvent) for e in events):
        return False
    value = scalars[1]
    return not value.style and value.tag is None and value.value == s and ros_scalar(s) == s


def _format_scalar(value: object, like: _Scalar | None, flow: bool = False) -> str:
    """YAML text for one value, in the style of the scalar it replaces (``like``)."""
    plain_like = like is not None and like.style is None
    if isinstance(value, bool):
        if plain_like and like.raw in _BOOL_SPELLING:
            same = like.raw in (_TRUE if value else _FALSE)
            return like.raw if same else _BOOL_SPELLING[like.raw]
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _format_float(value, like.raw if plain_like else None)
    if isinstance(value, str):
        quote = like.style if like is not None and like.style in ("'", '"') else None
        if quote is None:
            if plain_like and _plain_ok(value, flow):
                return value
            quote = '"'
        if quote == "'" and value.isprintable():
            return "'" + value.replace("'", "''") + "'"
        return _double_quoted(value)
    raise ParamsError(f"cannot write {value!r} to a params file")


def format_value(value: object) -> str:
    """The YAML text a new value gets (floats always with a point or exponent).

    Examples
    --------
    >>> format_value(1.0), format_value([1, 0.5]), format_value("a b"), format_value(True)
    ('1.0', '[1.0, 0.5]', '"a b"', 'true')
    """
    value = _normalise(value, "value")
    if isinstance(value, list):
        return "[" + ", ".join(_format_scalar(v, None, flow=True) for v in value) + "]"
    return _format_scalar(value, None)


def _normalise(value: object, path: str) -> Any:
    """Plain Python bool/int/float/str or a homogeneous list of them (ints -> floats when mixed)."""
    if isinstance(value, bool) or type(value).__name__ == "bool_":
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, list | tuple) or type(value).__name__ == "ndarray":
        items = [_normalise(v, path) for v in list(value)]
        if any(isinstance(v, list) for v in items):
            raise ParamsError(f"{path}: ROS 2 parameters cannot hold nested lists")
        if not items:
            raise ParamsError(f"{path}: cannot write an empty list (ROS 2 cannot type it)")
        kinds = {type(v) for v in items}
        if kinds == {int, float}:
            items = [float(v) for v in items]
        elif len(kinds) > 1:
            names = " and ".join(sorted(_PY_TYPES[k] for k in kinds))
            raise ParamsError(f"{path}: ROS 2 rejects a list that mixes {names}")
        return items
    raise ParamsError(
        f"{path}: expected bool, int, float, str or a list of them, got {value!r}"
    )


def parse_ros_value(text: str) -> Any:
    """Read a value written as YAML (``30``, ``0.3``, ``true``, ``'x'``, ``[1.0, 2.0]``) by ROS rules.

    Raises
    ------
    ParamsError
        When the text is not one scalar or a flat list, is empty, or mixes types in a list.

    Examples
    --------
    >>> parse_ros_value("2e8"), parse_ros_value("'30.5'"), parse_ros_value("[1, 2]")
    (200000000.0, '30.5', [1, 2])
    """
    try:
        events = list(YAML(typ="safe", pure=True).parse(text))
    except YAMLError as exc:
        raise ParamsError(f"{text!r}: not a YAML value: {getattr(exc, 'problem', exc)}") from None
    body = [e for e in events if not isinstance(
        e, ev.StreamStartEvent | ev.StreamEndEvent | ev.DocumentStartEvent | ev.DocumentEndEvent)]
    if not body:
        raise ParamsError(f"{text!r}: no value (quote an empty string: '')")
    if len(body) == 1 and isinstance(body[0], ev.ScalarEvent):
        e = body[0]
        if not e.style and e.value == "":
            raise ParamsError(f"{text!r}: no value (quote an empty string: '')")
        return ros_scalar(e.value, e.style or None, e.tag)
    if (isinstance(body[0], ev.SequenceStartEvent) and isinstance(body[-1], ev.SequenceEndEvent)
            and all(isinstance(e, ev.ScalarEvent) for e in body[1:-1])):
        values = [ros_scalar(e.value, e.style or None, e.tag) for e in body[1:-1]]
        kinds = {type(v) for v in values}
        if len(kinds) > 1:
            raise ParamsError(f"{text!r}: ROS 2 rejects a list that mixes "
                              + " and ".join(sorted(_PY_TYPES[k] for k in kinds)))
        return values
    raise ParamsError(f"{text!r}: expected one scalar or a flat list")


def show_value(value: object) -> str:
    """A value as YAML text for messages and diffs (None: absent).

    Examples
    --------
    >>> show_value("map"), show_value(0.3), show_value(None)
    ('"map"', '0.3', '(absent)')
    """
    if value is None:
        return "(absent)"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(show_value(v) for v in value) + "]"
    if isinstance(value, str):
        return _double_quoted(value)
    return _format_scalar(value, None)


# --------------------------------------------------------------------------------------
# the file


@dataclass
class _Edit:
    spans: list  # [(start, end, replacement)]
    namespace: str
    node: str
    key: str
    value: Any


def read_params_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of a file, or a :class:`WorkbenchError` naming it (missing or unreadable)."""
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise DataMissingError(f"{p}: no such file") from None
    except OSError as exc:
        raise ParamsError(f"{p}: cannot read: {exc.strerror or exc}") from None


class ParamsFile:
    """A ROS 2 params file: typed values by ROS rules, edits in place, atomic save.

    ``ParamsFile`` objects are immutable: :meth:`set` and :meth:`apply` return a
    new one whose :attr:`text` is the old text with only the changed value spans
    replaced. Loading then saving without a change is byte-identical.

    Parameters
    ----------
    text : str
        The file's text (any line endings; kept as they are).
    name : str
        File name used in messages.

    Raises
    ------
    ParamsError
        When the text is not YAML, or not a params layout (no ``ros__parameters``),
        naming the file and line.
    """

    def __init__(self, text: str, name: str = "<string>") -> None:
        self._text = text
        self.name = name
        self._newline = "\r\n" if "\r\n" in text else "\n"
        offset = 1 if text.startswith("\ufeff") else 0
        docs = _Composer(text[offset:], name, offset).documents()
        self._entries: list[_Entry] = []
        for doc in docs:
            if isinstance(doc, _Map):
                self._walk(doc, [])
            elif not (isinstance(doc, _Scalar) and doc.raw == "" and doc.style is None):
                raise ParamsError(f"{name}:{doc.line}: not a ROS 2 params file (expected a "
                                  "mapping of node names to ros__parameters)")
        if not self._entries:
            raise ParamsError(f"{name}:1: not a ROS 2 params file (no {PARAMS_KEY} anywhere)")

    # ---------------------------------------------------------------- construction
    @classmethod
    def load(cls, path: str | os.PathLike) -> ParamsFile:
        """Read a params file (UTF-8; line endings kept).

        Raises
        ------
        DataMissingError
            When the file does not exist.
        ParamsError
            When it cannot be read, is not YAML or is not a params file.
        """
        return cls.from_bytes(read_params_bytes(path), str(path))

    @classmethod
    def from_text(cls, text: str, name: str = "<string>") -> ParamsFile:
        """Parse params YAML from a string (``name`` is used in messages)."""
        return cls(text, name)

    @classmethod
    def from_bytes(cls, data: bytes, name: str = "<bytes>") -> ParamsFile:
        """Parse params YAML from UTF-8 bytes."""
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = data[: exc.start].count(b"\n") + 1
            raise ParamsError(f"{name}:{line}: not UTF-8 text") from None
        return cls(text, name)

    def _walk(self, node: _Map, parts: list[str]) -> None:
        for key, value in node.pairs:
            if key.raw == PARAMS_KEY:
                if not parts:
                    raise ParamsError(f"{self.name}:{key.line}: {PARAMS_KEY} without a node name")
                self._add_entry(parts, key, value)
            elif isinstance(value, _Map):
                self._walk(value, [*parts, key.raw])
            else:
                where = "/".join([*parts, key.raw])
                raise ParamsError(f"{self.name}:{key.line}: {where}: a value outside "
                                  f"{PARAMS_KEY} (ROS 2 refuses the file)")

    def _add_entry(self, parts: list[str], key: _Scalar, value: Any) -> None:
        fqn = "/".join(p.strip("/") for p in parts if p.strip("/"))
        if not isinstance(value, _Map):
            raise ParamsError(f"{self.name}:{key.line}: {fqn}: {PARAMS_KEY} must be a mapping "
                              "of parameters")
        tokens = fqn.split("/")
        entry = _Entry(fqn, "/".join(tokens[:-1]), tokens[-1], value, key.line, {},
                       _wildcard_regex("/" + fqn))
        self._flatten(entry, value, "")
        self._entries.append(entry)

    def _flatten(self, entry: _Entry, node: _Map, prefix: str) -> None:
        for key, value in node.pairs:
            name = prefix + key.raw
            if isinstance(value, _Map):
                self._flatten(entry, value, name + ".")
                continue
            where = f"{self.name}:{key.line}: {_path(entry.namespace, entry.node, name)}"
            if isinstance(value, _Seq):
                typed = []
                for item in value.items:
                    if not isinstance(item, _Scalar):
                        raise ParamsError(f"{where}: a list may hold scalars only")
                    typed.append(self._scalar_value(item, where))
                kinds = {type(v) for v in typed}
                if len(kinds) > 1:
                    names = " and ".join(sorted(_PY_TYPES[k] for k in kinds))
                    raise ParamsError(f"{where}: ROS 2 rejects a list that mixes {names}")
            else:
                typed = self._scalar_value(value, where)
            entry.params[name] = _Param(name, value, typed, key.line)

    @staticmethod
    def _scalar_value(node: _Scalar, where: str) -> Any:
        if node.style is None and node.raw == "" and node.tag is None:
            raise ParamsError(f"{where}: no value (ROS 2 refuses an empty value; quote '' "
                              "for an empty string)")
        return ros_scalar(node.raw, node.style, node.tag)

    # ---------------------------------------------------------------- reading
    @property
    def text(self) -> str:
        """The file's text (after edits)."""
        return self._text

    def __repr__(self) -> str:
        return f"ParamsFile({self.name!r}, {len(self._entries)} node entries)"

    def nodes(self) -> list[tuple[str, str]]:
        """Every ``(namespace, node)`` written in the file, in file order.

        A top-level node has namespace ``""``; wildcard entries appear as written
        (``("", "**")`` for ``/**``, ``("**", "clustering_node")`` for
        ``/**/clustering_node``).
        """
        out: list[tuple[str, str]] = []
        for e in self._entries:
            if (e.namespace, e.node) not in out:
                out.append((e.namespace, e.node))
        return out

    def namespaces_with(self, node: str) -> list[str]:
        """Namespaces that hold an entry for ``node``, in file order."""
        out: list[str] = []
        for ns, n in self.nodes():
            if n == node and ns not in out:
                out.append(ns)
        return out

    def _resolve(self, node: str, namespace: str | None) -> str:
        if namespace is None:
            found = self.namespaces_with(node)
            if not found:
                raise ParamsError(f"{self.name}: no node {node!r} in the file")
            return found[0]
        ns = namespace.strip("/")
        if not any(e.matches(ns, node) for e in self._entries):
            others = self.namespaces_with(node)
            hint = f" (namespaces with it: {', '.join(map(repr, others))})" if others else ""
            raise ParamsError(f"{self.name}: no node {node!r} in namespace {ns!r}{hint}")
        return ns

    def flat(self, node: str, namespace: str | None = None) -> dict[str, Any]:
        """The node's parameters as ``dotted.name -> value`` (nested maps flattened, as ROS names them).

        Entries that match the node (its own and wildcard ones) are merged in
        file order, later ones overriding. ``namespace=None`` takes the first
        namespace that has the node.
        """
        ns = self._resolve(node, namespace)
        out: dict[str, Any] = {}
        for e in self._entries:
            if e.matches(ns, node):
                for key, p in e.params.items():
                    out[key] = p.value
        return out

    def get(self, node: str, namespace: str | None = None) -> dict[str, Any]:
        """The typed values of the node's ``ros__parameters``, nested maps as nested dicts.

        Parameters
        ----------
        node : str
            Node name (``"clustering_node"``).
        namespace : str, optional
            ``"loki_1"``; ``""`` for a top-level node; None for the first namespace
            that has the node.
        """
        out: dict[str, Any] = {}
        for key, value in self.flat(node, namespace).items():
            *heads, last = key.split(".")
            d = out
            for h in heads:
                nxt = d.setdefault(h, {})
                if not isinstance(nxt, dict):  # 'a: 1' and 'a.b: 2' in one node
                    d = None
                    break
                d = nxt
            if d is None:
                out[key] = value
            else:
                d[last] = value
        return out

    def node_params(
        self, node: str | type[NodeParams], namespace: str | None = None
    ) -> NodeParams:
        """The node's schema object (:class:`PclPreprocessingParams`, :class:`ClusteringParams`).

        Keys missing from the file take the schema defaults (the deployed values).
        ``namespace=None`` reads the first namespace that has the node; the other
        namespaces are not compared with it (use :meth:`check` or read each).

        Raises
        ------
        ParamsError
            When the node is not in the file or its entry has errors (unknown keys,
            wrong types, values out of range), listing every problem.
        """
        cls = schema_for(node)
        ns = self._resolve(cls.node_name, namespace)
        errors = [p for p in self._node_problems(ns, cls.node_name, cls) if p.severity == "error"]
        if errors:
            raise ParamsError([str(p) for p in errors])
        values = self.flat(cls.node_name, ns)
        return cls(**{s.field: values[s.name] for s in specs(cls) if s.name in values})

    def diff(self, other: ParamsFile) -> list[tuple[str, Any, Any]]:
        """Parameters that differ from ``other``: ``(path, value here, value there)``.

        A value that one file lacks is None (ROS values are never None). Entries are
        compared as written (wildcard entries by their own names); ``1`` and ``1.0``
        differ, since ROS types them differently.
        """
        mine, theirs = self._written(), other._written()
        out = []
        for pair in list(mine) + [p for p in theirs if p not in mine]:
            a, b = mine.get(pair, {}), theirs.get(pair, {})
            for key in list(a) + [k for k in b if k not in a]:
                va, vb = a.get(key), b.get(key)
                if va is None or vb is None or not _same(va, vb):
                    out.append((_path(*pair, key), va, vb))
        return out

    def _written(self) -> dict[tuple[str, str], dict[str, Any]]:
        out: dict[tuple[str, str], dict[str, Any]] = {}
        for e in self._entries:
            d = out.setdefault((e.namespace, e.node), {})
            d.update({k: p.value for k, p in e.params.items()})
        return out

    # ---------------------------------------------------------------- checking
    def check(self) -> list[Problem]:
        """Problems of the nodes that have a schema: errors first, then warnings.

        Errors: unknown keys (with a did-you-mean), wrong types (a float key
        given as an int included: rclcpp refuses an integer for a double
        parameter, so write ``1.0``), values out of range, ``min > max`` pairs.
        Warnings: missing keys (the node falls back to its built-in default),
        values that hit a defect of the deployed node (odd ``step``), and
        ``voxel_grid_x_res != voxel_grid_y_res``.
        """
        problems: list[Problem] = []
        for ns, node in self.nodes():
            cls = NODE_SCHEMAS.get(node)
            if cls is not None:
                for p in self._node_problems(ns, node, cls):
                    if p not in problems:
                        problems.append(p)
        return [p for p in problems if p.severity == "error"] + [
            p for p in problems if p.severity != "error"]

    def _entry_problems(self, entry: _Entry, cls: type[NodeParams]) -> list[Problem]:
        by_name = {s.name: s for s in specs(cls)}
        out = []
        for key, p in entry.params.items():
            path = _path(entry.namespace, entry.node, key)
            spec = by_name.get(key)
            if spec is None:
                if not is_standard_key(key):
                    hint = suggest_key(key, list(by_name))
                    msg = "unknown key" + (f"; did you mean {hint!r}?" if hint else "")
                    out.append(Problem(path, msg, "error", p.line))
                continue
            msg = check_value(spec, p.value, ros_file=True)
            if msg is not None:
                out.append(Problem(path, msg, "error", p.line))
        return out

    def _node_problems(self, ns: str, node: str, cls: type[NodeParams]) -> list[Problem]:
        """Problems of the node as it runs in ``ns`` (own and wildcard entries)."""
        matching = [e for e in self._entries if e.matches(ns, node)]
        out = []
        for e in matching:
            if e.node == cls.node_name:
                out.extend(self._entry_problems(e, cls))
        out.extend(p for p, _ in self._node_issues(ns, node, cls, matching))
        return out

    def _node_issues(self, ns: str, node: str, cls: type[NodeParams],
                     matching: list[_Entry] | None = None) -> list[tuple[Problem, tuple]]:
        """Missing keys, cross-field problems and warnings over the merged values."""
        if matching is None:
            matching = [e for e in self._entries if e.matches(ns, node)]
        merged: dict[str, _Param] = {}
        for e in matching:
            merged.update(e.params)
        line = matching[-1].line if matching else None
        out = []
        valid = {}
        for spec in specs(cls):
            p = merged.get(spec.name)
            if p is None and spec.required:
                out.append((Problem(_path(ns, node, spec.name),
                                    "missing key; the node has no default for it and does not "
                                    "start", "error", line), (spec.name,)))
            elif p is None and not spec.optional:
                out.append((Problem(_path(ns, node, spec.name),
                                    "missing key; the node falls back to its built-in default",
                                    "warning", line), (spec.name,)))
            elif p is not None and check_value(spec, p.value, ros_file=True) is None:
                valid[spec.name] = p.value
        for issue in cls._cross_checks(valid):
            p = merged.get(issue.keys[0])
            out.append((Problem(_path(ns, node, issue.keys[0]), issue.message, issue.severity,
                                p.line if p else line), issue.keys))
        return out

    # ---------------------------------------------------------------- editing
    def set(self, node: str, key: str, value: Any, namespace: str | None = None) -> ParamsFile:
        """A new file with ``node``'s ``key`` set to ``value``.

        Parameters
        ----------
        node : str
            Node name.
        key : str
            Parameter name; nested maps use dots (``inflation_layer.inflation_radius``).
        value : bool, int, float, str or list
            Checked against the node's schema when it has one; otherwise it must
            keep the ROS type the file has (an int is written as a float into a
            float key, ``[1, 0]`` as ``[1.0, 0.0]`` into a float list).
        namespace : str, optional
            Only this namespace; None: every namespace that has the node.

        Returns
        -------
        ParamsFile
            The same text with only the value span(s) replaced (identical when
            the value is already there). A key missing from the node's entry is
            added as a new line after the entry's last key.

        Raises
        ------
        ParamsError
            Naming the key path (``loki_1.clustering_node.step: expected int, got
            '30.5'``); nothing is changed.
        """
        return self.set_many([(node, key, value)], namespace)

    def update(self, node: str, values: Mapping[str, Any],
               namespace: str | None = None) -> ParamsFile:
        """:meth:`set` for several keys of one node at once (cross-field checks see them all)."""
        return self.set_many([(node, k, v) for k, v in values.items()], namespace)

    def set_many(self, items: Iterable[tuple[str, str, Any]],
                 namespace: str | None = None) -> ParamsFile:
        """:meth:`set` for several ``(node, key, value)`` at once; all or nothing."""
        planned: dict[tuple[str, str, str], Any] = {}
        errors: list[str] = []
        for node, key, value in items:
            if namespace is not None:
                targets = [namespace.strip("/")]
            else:
                targets = self.namespaces_with(node)
                if not targets:
                    errors.append(f"{node}.{key}: no node {node!r} in {self.name}")
            for ns in targets:
                planned[(ns, node, key)] = value
        if errors:
            raise ParamsError(errors)
        return self._set_items([(*k, v) for k, v in planned.items()])

    def apply(self, params: NodeParams, namespace: str | None = None) -> ParamsFile:
        """A new file with every field of ``params`` that differs from the file written.

        Parameters
        ----------
        params : PclPreprocessingParams or ClusteringParams
            The tuned values.
        namespace : str, optional
            Only this namespace; None: every namespace that has the node.

        A key missing from the file counts as holding the schema default, so it is
        added only when the tuned value differs from that default.
        """
        cls = type(params)
        node = cls.node_name
        targets = [namespace.strip("/")] if namespace is not None else self.namespaces_with(node)
        if not targets:
            raise ParamsError(f"{self.name}: no node {node!r} in the file")
        items = []
        for ns in targets:
            current = self.flat(node, ns)
            for spec in specs(cls):
                value = getattr(params, spec.field)
                if not _same(current.get(spec.name, spec.default), value):
                    items.append((ns, node, spec.name, value))
        return self._set_items(items)

    def _set_items(self, items: list[tuple[str, str, str, Any]]) -> ParamsFile:
        edits, errors = [], []
        touched: dict[tuple[str, str], set[str]] = {}
        for ns, node, key, value in items:
            try:
                edit = self._plan(ns, node, key, value)
            except ParamsError as exc:
                errors.extend(exc.problems)
                continue
            touched.setdefault((ns, node), set()).add(key)
            if edit is not None:
                edits.append(edit)
        if errors:
            raise ParamsError(errors)
        if not edits:
            return self
        new = self._apply_edits(edits)
        cross = []
        for (ns, node), keys in touched.items():
            cls = NODE_SCHEMAS.get(node)
            if cls is None:
                continue
            for problem, involved in new._node_issues(ns, node, cls):
                if problem.severity == "error" and keys.intersection(involved):
                    cross.append(str(problem))
        if cross:
            raise ParamsError(cross)
        return new

    def _plan(self, ns: str, node: str, key: str, value: Any) -> _Edit | None:
        path = _path(ns, node, key)
        matching = [e for e in self._entries if e.matches(ns, node)]
        if not matching:
            others = self.namespaces_with(node)
            hint = f" (namespaces with it: {', '.join(map(repr, others))})" if others else ""
            raise ParamsError(f"{path}: no node {node!r} in namespace {ns!r}{hint}")
        cls = NODE_SCHEMAS.get(node)
        spec = None
        if cls is not None:
            by_name = {s.name: s for s in specs(cls)}
            spec = by_name.get(key)
            if spec is None and not is_standard_key(key):
                hint = suggest_key(key, list(by_name))
                raise ParamsError(f"{path}: unknown key" + (f"; did you mean {hint!r}?" if hint
                                                             else ""))
        holder = None
        for e in matching:
            if key in e.params:
                holder = e
        if holder is not None and not holder.is_literal(ns, node):
            raise ParamsError(
                f"{path}: the value comes from the wildcard entry '/{holder.fqn}' (line "
                f"{holder.line}); setting it there would change every node it matches"
            )
        old = holder.params[key] if holder is not None else None
        new_value = self._coerce(path, value, spec, old)
        if old is not None and _same(old.value, new_value):
            return None
        if old is None:
            literal = [e for e in matching if e.is_literal(ns, node)]
            if not literal:
                raise ParamsError(f"{path}: not in the file, and there is no entry for "
                                  f"{_path(ns, node)} to add it to")
            return self._insert_edit(literal[-1], path, key, new_value)
        return _Edit(self._replace_spans(path, old.node, new_value), ns, node, key, new_value)

    @staticmethod
    def _coerce(path: str, value: Any, spec: Any, old: _Param | None) -> Any:
        if spec is not None:
            msg = check_value(spec, value)
            if msg is not None:
                raise ParamsError(f"{path}: {msg}")
            if spec.type is list and (isinstance(value, list | tuple)
                                      or type(value).__name__ == "ndarray"):
                # a list key is written with its element type: [1.0, 0.0]
                items = value.tolist() if type(value).__name__ == "ndarray" else value
                return [spec.item_type(v) for v in items]
            if spec.type is list:  # a scalar in place of the list ("all")
                return _normalise(value, path)
            return spec.type(value)
        new = _normalise(value, path)
        if old is None:
            return new
        have = old.value
        if isinstance(have, list):
            if not isinstance(new, list):
                raise ParamsError(f"{path}: expected a {_ros_type(have)} (as in the file), "
                                  f"got {value!r}")
            if have:
                kind = type(have[0])
                if kind is float and all(type(v) in (int, float) for v in new):
                    new = [float(v) for v in new]
                if any(type(v) is not kind for v in new):
                    raise ParamsError(f"{path}: expected a {_ros_type(have)} (as in the file), "
                                      f"got {value!r}")
            return new
        if type(have) is float and type(new) is int:
            return float(new)
        if type(have) is not type(new):
            raise ParamsError(f"{path}: expected {_ros_type(have)} (as in the file), "
                              f"got {value!r}")
        return new

    def _replace_spans(self, path: str, node: _Scalar | _Seq, value: Any) -> list:
        text = self._text
        if isinstance(node, _Scalar) and isinstance(value, list):  # "all" -> ["person"]
            if node.style in ("|", ">") or node.tag is not None:
                raise ParamsError(f"{path}: cannot replace this scalar by a list in place "
                                  f"(line {node.line})")
            body = ", ".join(_format_scalar(v, node, flow=True) for v in value)
            return [(node.start, node.end, f"[{body}]")]
        if isinstance(node, _Seq) and not isinstance(value, list):  # ["person"] -> "all"
            if not node.flow:
                raise ParamsError(f"{path}: cannot replace a block list by a scalar in place "
                                  f"(line {node.line})")
            like = node.items[0] if node.items and isinstance(node.items[0], _Scalar) else None
            return [(node.start, node.end, _format_scalar(value, like))]
        if isinstance(node, _Scalar):
            if node.style in ("|", ">"):
                raise ParamsError(f"{path}: cannot edit a block scalar in place (line {node.line})")
            new_text = _format_scalar(value, node)
            if node.tag is not None:
                tag_token = text[node.start:node.end].split(None, 1)[0]
                if node.tag == _STR_TAG and isinstance(value, str):
                    new_text = f"{tag_token} {new_text}"
            return [(node.start, node.end, new_text)]
        items = node.items
        if len(items) == len(value) and all(isinstance(i, _Scalar) for i in items):
            spans = []
            for item, v in zip(items, value, strict=True):
                if not _same(ros_scalar(item.raw, item.style, item.tag), v):
                    spans.extend(self._replace_spans(path, item, v))
            return spans
        if not node.flow:
            raise ParamsError(f"{path}: cannot change the length of a block list in place "
                              f"(line {node.line})")
        like = items[0] if items else None
        sep, head, tail = ", ", "", ""
        if len(items) >= 2:
            sep = text[items[0].end:items[1].start]
        if items:
            head = text[node.start + 1:items[0].start]
            tail = text[items[-1].end:node.end - 1]
        body = sep.join(_format_scalar(v, like, flow=True) for v in value)
        return [(node.start, node.end, f"[{head}{body}{tail}]")]

    def _insert_edit(self, entry: _Entry, path: str, key: str, value: Any) -> _Edit:
        m = entry.map
        if m.flow or not m.pairs:
            raise ParamsError(f"{path}: not in the file, and its entry (line {entry.line}) is a "
                              "flow mapping; add the key by hand")
        indent = " " * m.pairs[0][0].col
        if isinstance(value, list):
            formatted = "[" + ", ".join(_format_scalar(v, None, flow=True) for v in value) + "]"
        else:
            formatted = _format_scalar(value, None)
        key_text = key if _PLAIN_KEY_RE.match(key) else _double_quoted(key)
        line = f"{indent}{key_text}: {formatted}"
        end = _content_end(m)
        nl = self._text.find("\n", end)
        if nl == -1:
            span = (len(self._text), len(self._text), self._newline + line)
        else:
            span = (nl + 1, nl + 1, line + self._newline)
        return _Edit([span], entry.namespace, entry.node, key, value)

    def _apply_edits(self, edits: list[_Edit]) -> ParamsFile:
        spans = sorted((s for e in edits for s in e.spans), key=lambda s: (s[0], s[1]))
        for a, b in zip(spans, spans[1:], strict=False):
            if a[1] > b[0]:
                raise ParamsError(f"{self.name}: overlapping edits at characters {a[0]}..{b[1]}")
        parts, pos = [], 0
        for start, end, replacement in spans:
            parts.append(self._text[pos:start])
            parts.append(replacement)
            pos = end
        parts.append(self._text[pos:])
        new = ParamsFile("".join(parts), self.name)
        for e in edits:
            got = new.flat(e.node, e.namespace).get(e.key)
            if not _same(got, e.value):
                raise ParamsError(f"{_path(e.namespace, e.node, e.key)}: could not write "
                                  f"{e.value!r} so that ROS 2 reads it back (got {got!r})")
        return new

    # ---------------------------------------------------------------- writing
    def save(self, path: str | os.PathLike) -> Path:
        """Write the text atomically (temporary file in the same folder, then rename).

        An existing file keeps its permissions; nothing is half-written when
        writing fails.

        Raises
        ------
        ParamsError
            When the file cannot be written.
        """
        out = Path(path)
        try:
            atomic_write_bytes(out, self._text.encode("utf-8"))
        except OSError as exc:
            raise ParamsError(f"{out}: cannot write: {exc.strerror or exc}") from None
        return out


def load_node_params(
    path: str | os.PathLike, namespace: str | None = None
) -> tuple[PclPreprocessingParams, ClusteringParams]:
    """Read the two tuned nodes of a params file.

    Parameters
    ----------
    path : str or Path
        The params file.
    namespace : str, optional
        Robot namespace (``"loki_1"``); None: the first namespace with each node.

    Raises
    ------
    ParamsError
        With every problem of both nodes when either is missing or invalid.
    """
    pf = ParamsFile.load(path)
    out, errors = [], []
    for cls in (PclPreprocessingParams, ClusteringParams):
        try:
            out.append(pf.node_params(cls, namespace))
        except ParamsError as exc:
            errors.extend(exc.problems)
    if errors:
        raise ParamsError(errors)
    return out[0], out[1]
