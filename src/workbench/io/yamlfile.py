"""Reading a user's YAML file (safe loader, YAML 1.2) with errors that name the file and line."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["load_yaml"]


def load_yaml(path: str | os.PathLike, what: str, error: Callable[[str], Exception]) -> object:
    """The document of ``path`` (``None`` for an empty file).

    Parameters
    ----------
    path : path-like
        The file.
    what : str
        What the file is, for the messages ("pick list", "colour ranges").
    error : callable
        The exception class (or factory) raised with one message when the file is missing,
        cannot be read as UTF-8 text or is not valid YAML (``FILE:LINE: not valid YAML: ...``).
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{p}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{p}: cannot read the {what} file: {exc}") from None
    try:
        return YAML(typ="safe", pure=True).load(text)
    except YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise error(f"{p}{line}: not valid YAML: "
                    f"{getattr(exc, 'problem', None) or exc}") from None
