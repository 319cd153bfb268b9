"""The one exception family of the workbench.

Every error a user can cause (a bad file, a bad parameter, a missing data set)
is a :class:`WorkbenchError` whose message names what is wrong and what was
expected, so that command-line tools can print it as one line.
"""

from __future__ import annotations


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on bad input."""


class PCDError(WorkbenchError):
    """A PCD file that cannot be read or written.

    Parameters
    ----------
    path : str
        The file.
    problem : str
        What is wrong, e.g. ``"truncated data: expected 4000 bytes, got 12"``.
    line : int, optional
        1-based header line where the problem is, when it is in the header.
    """

    def __init__(self, path: object, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.problem = problem
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


class ParamsError(WorkbenchError):
    """A params file that cannot be read, or values that break a node's schema.

    ``problems`` holds one line per problem, each starting with the key path
    (``loki_1.clustering_node.step: expected int, got '30.5'``).
    """

    def __init__(self, problems: list[str] | str) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("; ".join(self.problems))


class DataMissingError(WorkbenchError):
    """A data file or folder the caller asked for does not exist."""


class ShapeError(WorkbenchError):
    """An array with an unexpected shape or dtype."""
