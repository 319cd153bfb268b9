"""The ``workbench`` command line: thin entry points over the package.

Each sub-command lives in its own module here with a ``register(subparsers)``
function that adds its parser and sets ``func`` (a callable taking the parsed
arguments and returning an exit code). Files are declared with the path types of
:mod:`.args` (read or written), and before a command runs every output is checked against
its inputs (:func:`.args.guard_paths`).

Exit codes: 0 done; 1 the run worked but fails its own quality check (a calibration that is
not good enough, a criterion not met, differences found); 2 bad input (a file, an argument).
Every :class:`WorkbenchError`, every ``OSError`` (a missing folder, a read-only target, a
folder in the way), a file that is not text and a request too large for the memory become
one line on stderr naming the path and the cause, and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from ..errors import WorkbenchError
from .args import add_overwrite_flags, guard_paths

# sub-command modules, in the order they appear in --help (a dash in a name is an
# underscore in its module: mot-eval -> mot_eval.py)
COMMANDS = ["sim", "lidar", "params", "demo", "run", "tune", "calibrate", "detect", "bench", "fuse", "mot-eval", "track", "tabletop", "export", "lab", "eval", "fidelity"]


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (the usage is in ``--help``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="workbench",
        description="Tune a camera + LiDAR obstacle pipeline on recorded data.",
        epilog="Exit codes: 0 done; 1 the run worked but fails its own quality check (a "
               "calibration that is not good enough, params check errors, params diff "
               "differences); 2 bad input (one line on stderr names the file, key or argument). "
               "No command writes over one of its inputs, and an existing output is replaced "
               "only with --overwrite.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    add_overwrite_flags(parser)
    return parser


def os_error_line(exc: OSError) -> str:
    """One line for an ``OSError``: the path(s) and the cause (``strerror``)."""
    cause = exc.strerror or exc.__class__.__name__
    if exc.filename is not None and exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {cause}"
    if exc.filename is not None:
        return f"{exc.filename}: {cause}"
    return str(exc) or cause


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed
        return int(exc.code or 0)
    name = args.command
    try:
        with warnings.catch_warnings():  # a warning is one line too
            warnings.showwarning = lambda message, *_a, **_k: print(
                f"workbench {name}: warning: {message}", file=sys.stderr)
            args._inputs = guard_paths(args)  # (flag, path) of every input, for commands
            return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"workbench {name}: error: {exc}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as exc:
        print(f"workbench {name}: error: a file is not UTF-8 text ({exc.reason} at byte "
              f"{exc.start}); expected a text file", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"workbench {name}: error: not enough memory for this input; use fewer frames "
              f"or smaller files", file=sys.stderr)
        return 2
    except SystemExit as exc:  # a command's own usage error (parser.error), already printed
        return int(exc.code or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `workbench lidar ... --json | head`: the reader left
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:
        print(f"workbench {name}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
