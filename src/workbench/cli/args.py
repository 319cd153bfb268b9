"""Argument types of the command line: paths that know whether they are read or written, and
numbers checked at the parser.

Every sub-command declares its files with these types (``type=InPath``, ``type=OutFile``,
...). Before a command runs, :func:`guard_paths` checks every output against every input of
the same command (symlinks followed): an output that is an input is refused, an existing
output file is replaced only with ``--overwrite`` (added to every parser that writes files by
:func:`add_overwrite_flags`). Numbers are checked by the parser (a probability outside [0, 1],
a count below 1, a negative seed are one-line usage errors, exit 2).
"""

from __future__ import annotations

import argparse
import glob as globmod
import math
import os
from pathlib import Path

from ..io.atomic import OutputError, check_not_input, check_output_file, real_target

__all__ = [
    "InGlob",
    "InPath",
    "OutDir",
    "OutFile",
    "OutFolder",
    "add_overwrite_flags",
    "count",
    "finite",
    "guard_paths",
    "iou",
    "nonneg_float",
    "nonneg_int",
    "positive_float",
    "probability",
    "seed",
]

_PathBase = type(Path())


class InPath(_PathBase):
    """A file or folder the command reads."""


class OutFile(_PathBase):
    """A file the command writes: never an input; an existing one needs ``--overwrite``."""


class OutDir(_PathBase):
    """A folder the command writes whole (staged, then swapped in): never an input, never a
    folder that holds an input."""


class OutFolder(_PathBase):
    """A folder the command writes files into (each file checked by the command)."""


class InGlob(str):
    """A glob pattern of files the command reads (``'session/image/*.jpg'``)."""

    def files(self) -> list[str]:
        """The files the pattern matches, sorted (a folder: the files in it, and itself)."""
        found = sorted(globmod.glob(os.path.expanduser(self), recursive=True))
        inside = [str(p) for f in found if os.path.isdir(f) for p in sorted(Path(f).iterdir())]
        return found + inside


OUTPUT_TYPES = (OutFile, OutDir, OutFolder)


# ------------------------------------------------------------------ numbers
def _number(text: str, kind=float) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite(text: str) -> float:
    """Any finite number (nan and inf refused)."""
    return _number(text)


def probability(text: str) -> float:
    """A number in [0, 1] (a score or confidence threshold)."""
    v = _number(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a value in [0, 1], got {text}")
    return v


def iou(text: str) -> float:
    """An IoU threshold in (0, 1] (0 would match boxes that do not overlap)."""
    v = _number(text)
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected an IoU in (0, 1], got {text}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0."""
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return v


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    v = _number(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return v


#: Largest count accepted (frames, views, repetitions): beyond it the memory a command needs
#: would not fit a machine, so the parser says so instead of running out of memory.
MAX_COUNT = 10_000_000


def _int_from(text: str, low: int) -> int:
    v = int(_number(text, int))
    if v < low:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text}")
    if v > MAX_COUNT:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_COUNT:,}, got {text}")
    return v


def count(text: str) -> int:
    """An integer >= 1 (frames, hits, repetitions), at most :data:`MAX_COUNT`."""
    return _int_from(text, 1)


def nonneg_int(text: str) -> int:
    """An integer >= 0, at most :data:`MAX_COUNT`."""
    return _int_from(text, 0)


def seed(text: str) -> int:
    """A random seed: an integer in [0, 2**32 - 1] (numpy's and OpenCV's range)."""
    v = int(_number(text, int))
    if not 0 <= v <= 2**32 - 1:
        raise argparse.ArgumentTypeError(f"expected a seed in [0, 4294967295], got {text}")
    return v


# ------------------------------------------------------------------ paths
def add_overwrite_flags(parser: argparse.ArgumentParser) -> None:
    """Give ``--overwrite`` to every (sub-)parser that has an output path argument."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in {id(p): p for p in action.choices.values()}.values():
                add_overwrite_flags(sub)
    writes = any(a.type in OUTPUT_TYPES for a in parser._actions)
    if writes and "--overwrite" not in parser._option_string_actions:
        parser.add_argument("--overwrite", action="store_true",
                            help="replace output files that exist (a replaced params file "
                                 "keeps a timestamped backup)")
    flags = {a.dest: a.option_strings[0] if a.option_strings else
             (a.metavar if isinstance(a.metavar, str) else a.dest.upper())
             for a in parser._actions if a.dest != "help"}
    parser.set_defaults(_flags={**(parser.get_default("_flags") or {}), **flags})


def guard_paths(args: argparse.Namespace) -> list[tuple[str, str]]:
    """Check the outputs of a parsed command against its inputs; return the inputs.

    Raises
    ------
    OutputError
        An output that resolves to an input, an output folder that holds an input, an
        existing output file without ``--overwrite``, two outputs that are the same file.
    """
    flags = getattr(args, "_flags", None) or {}
    inputs: list[tuple[str, str]] = []
    outputs: list[tuple[str, Path]] = []
    for dest, value in vars(args).items():
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, InPath):
                inputs.append((flags.get(dest, dest), str(v)))
            elif isinstance(v, InGlob):
                inputs.extend((flags.get(dest, dest), f) for f in v.files())
            elif isinstance(v, OUTPUT_TYPES):
                outputs.append((flags.get(dest, dest), v))
    overwrite = bool(getattr(args, "overwrite", False))
    seen: dict[str, str] = {}
    for flag, out in outputs:
        target = real_target(out)
        if target in seen:
            raise OutputError(f"{flag} {out}: is also the output {seen[target]}")
        seen[target] = flag
        if isinstance(out, OutFile):
            check_output_file(out, overwrite=overwrite, inputs=inputs, flag=flag)
        else:
            check_not_input(out, inputs, flag, whole_folder=isinstance(out, OutDir))
            if os.path.lexists(out) and not os.path.isdir(real_target(out)):
                raise OutputError(f"{flag} {out}: exists and is not a folder")
    return inputs
