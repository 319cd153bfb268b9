"""The span composer: a params file's YAML as a tree of nodes that know their source spans.

ruamel.yaml's event parser gives the structure and, for every event, its start
and end marks in the text. :func:`compose` turns the events into
:class:`Scalar` / :class:`Seq` / :class:`Map` nodes holding those character
offsets (and the 1-based line, 0-based column), so that an edit can replace
exactly a value's characters and leave every other byte as it is. The tree is
never dumped through ruamel. Aliases are refused (rcl refuses them); a key
must be a scalar, and a key written twice in one mapping (a parameter, a node or
a namespace) is an error naming both lines: YAML loaders (and rcl) silently keep
the last one, so the file would not say what runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml import events as ev
from ruamel.yaml.error import YAMLError

from ..errors import ParamsError

__all__ = ["Map", "Scalar", "Seq", "compose", "content_end"]


@dataclass
class Scalar:
    """A scalar: its text as YAML delivers it, style, tag and span ``[start, end)``."""

    raw: str
    style: str | None
    tag: str | None
    start: int
    end: int
    line: int  # 1-based
    col: int  # 0-based


@dataclass
class Seq:
    """A sequence (block or flow) and its span."""

    items: list
    flow: bool
    start: int
    end: int
    line: int
    col: int


@dataclass
class Map:
    """A mapping: ``(key Scalar, value node)`` pairs in file order, and its span."""

    pairs: list
    flow: bool
    start: int
    end: int
    line: int
    col: int


def content_end(node: Scalar | Seq | Map) -> int:
    """Index just after the last character of a node's own text."""
    if isinstance(node, Scalar) or node.flow:
        return node.end
    if isinstance(node, Seq):
        return content_end(node.items[-1]) if node.items else node.start
    if not node.pairs:
        return node.start
    key, value = node.pairs[-1]
    return max(key.end, content_end(value))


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
        self.duplicates: list[str] = []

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
        if self.duplicates:
            raise ParamsError(self.duplicates)
        return docs

    def _node(self, e: Any) -> Scalar | Seq | Map:
        start = e.start_mark.index + self.offset
        line, col = e.start_mark.line + 1, e.start_mark.column
        if isinstance(e, ev.AliasEvent):
            raise ParamsError(
                f"{self.name}:{line}: aliases are not supported (ROS 2 refuses them)"
            )
        if isinstance(e, ev.ScalarEvent):
            return Scalar(e.value, e.style or None, e.tag, start, e.end_mark.index + self.offset,
                           line, col)
        if isinstance(e, ev.SequenceStartEvent):
            items = []
            while not isinstance(self.events[self.pos], ev.SequenceEndEvent):
                items.append(self._node(self._next()))
            end_event = self._next()
            return Seq(items, bool(e.flow_style), start,
                        end_event.end_mark.index + self.offset, line, col)
        if isinstance(e, ev.MappingStartEvent):
            pairs = []
            seen: dict[str, Scalar] = {}
            while not isinstance(self.events[self.pos], ev.MappingEndEvent):
                key = self._node(self._next())
                if not isinstance(key, Scalar):
                    raise ParamsError(f"{self.name}:{key.line}: a key must be a plain name")
                first = seen.setdefault(key.raw, key)
                if first is not key:
                    self.duplicates.append(f"{self.name}:{key.line}: duplicate key {key.raw!r} "
                                           f"(first at line {first.line})")
                pairs.append((key, self._node(self._next())))
            end_event = self._next()
            return Map(pairs, bool(e.flow_style), start,
                        end_event.end_mark.index + self.offset, line, col)
        raise ParamsError(f"{self.name}:{line}: unexpected YAML event {type(e).__name__}")


def compose(text: str, name: str, offset: int = 0) -> list[Scalar | Seq | Map]:
    """The documents of ``text`` as node trees with spans.

    Parameters
    ----------
    text : str
        YAML text.
    name : str
        File name used in messages.
    offset : int
        Added to every span (1 when a byte-order mark was cut off the text).

    Returns
    -------
    list of Scalar, Seq or Map
        One root node per document.

    Raises
    ------
    ParamsError
        Not YAML (naming the file and line), an alias, a key that is not a scalar, or
        keys written twice in one mapping (every such key, with both lines).

    Examples
    --------
    >>> (doc,) = compose("a: [1, 2]  # c\\n", "x.yaml")
    >>> key, value = doc.pairs[0]
    >>> key.raw, (value.start, value.end), [i.raw for i in value.items]
    ('a', (3, 9), ['1', '2'])
    """
    return _Composer(text, name, offset).documents()
