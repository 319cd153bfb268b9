"""MOT challenge text files (detections, ground truth, tracker output).

One row per box, comma separated::

    frame, id, x, y, w, h, conf, x3d, y3d, z3d        (MOT15: det.txt, gt.txt, results)
    frame, id, x, y, w, h, conf, class, visibility    (MOT16/17/20 gt.txt)
    frame, id, x, y, w, h, conf                       (short form)

``frame`` is 1-based; ``x, y`` is the top-left corner and ``w, h`` the size, in
pixels. Detections have ``id = -1`` and ``conf`` their score; in ground truth
``conf`` is a flag, 0 marking a row to ignore (:meth:`MotTable.considered`);
tracker outputs write ``conf = -1``. Which form a file has is told by its
column count (every row must have the same count).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ShapeError, WorkbenchError
from .atomic import atomic_write_text

__all__ = ["MotError", "MotTable", "read_mot", "write_mot"]


#: Frames, ids and classes must be integers below this (exact in float64 and int64).
_MAX_INT = 2**53


class MotError(WorkbenchError):
    """A MOT txt file that cannot be read (the message names the file and line)."""


@dataclass(frozen=True, eq=False)
class MotTable:
    """The rows of a MOT txt file, as arrays (file order kept).

    Parameters
    ----------
    frames : (N,) int ndarray
        1-based frame numbers.
    ids : (N,) int ndarray
        Track / object ids, -1 for detections.
    tlwh : (N, 4) float ndarray
        Top-left x, y and width, height in pixels.
    conf : (N,) float ndarray
        Score (detections), flag 0/1 (ground truth; 0 = ignore) or -1.
    xyz : (N, 3) float ndarray or None
        World coordinates of the MOT15 form (-1 when unused).
    classes : (N,) int ndarray or None
        Class column of the MOT16+ ground-truth form.
    visibility : (N,) float ndarray or None
        Visibility ratio column of the MOT16+ ground-truth form.
    """

    frames: np.ndarray
    ids: np.ndarray
    tlwh: np.ndarray
    conf: np.ndarray
    xyz: np.ndarray | None = None
    classes: np.ndarray | None = None
    visibility: np.ndarray | None = None

    def __post_init__(self) -> None:
        tlwh = np.asarray(self.tlwh, dtype=np.float64)
        if tlwh.size == 0:
            tlwh = tlwh.reshape(0, 4)
        if tlwh.ndim != 2 or tlwh.shape[1] != 4:
            raise ShapeError(f"MotTable.tlwh: expected shape (N, 4), got {tlwh.shape}")
        n = len(tlwh)
        object.__setattr__(self, "tlwh", tlwh)
        for key, dtype in (("frames", np.int64), ("ids", np.int64), ("conf", np.float64)):
            arr = np.asarray(getattr(self, key)).reshape(-1)
            if len(arr) != n:
                raise ShapeError(f"MotTable.{key}: expected {n} values, got {len(arr)}")
            object.__setattr__(self, key, arr.astype(dtype))
        if self.xyz is not None:
            xyz = np.asarray(self.xyz, dtype=np.float64).reshape(-1, 3) if n else np.zeros((0, 3))
            if len(xyz) != n:
                raise ShapeError(f"MotTable.xyz: expected shape ({n}, 3), got {xyz.shape}")
            object.__setattr__(self, "xyz", xyz)
        if (self.classes is None) != (self.visibility is None):
            raise ShapeError("MotTable: classes and visibility come together (MOT16+ gt form)")
        if self.classes is not None and self.xyz is not None:
            raise ShapeError("MotTable: a file has either x3d/y3d/z3d or class/visibility columns")
        for key, dtype in (("classes", np.int64), ("visibility", np.float64)):
            val = getattr(self, key)
            if val is not None:
                arr = np.asarray(val).reshape(-1)
                if len(arr) != n:
                    raise ShapeError(f"MotTable.{key}: expected {n} values, got {len(arr)}")
                object.__setattr__(self, key, arr.astype(dtype))

    def __len__(self) -> int:
        return len(self.tlwh)

    @property
    def xyxy(self) -> np.ndarray:
        """``(N, 4)`` boxes ``x1, y1, x2, y2`` (``x2 = x + w``)."""
        return np.concatenate([self.tlwh[:, :2], self.tlwh[:, :2] + self.tlwh[:, 2:]], axis=1)

    @property
    def frame_numbers(self) -> np.ndarray:
        """The distinct frame numbers, sorted."""
        return np.unique(self.frames)

    def select(self, mask_or_index: np.ndarray) -> MotTable:
        """The rows of a boolean mask or index array."""
        idx = np.asarray(mask_or_index)

        def take(a):
            return None if a is None else a[idx]

        return replace(
            self, frames=self.frames[idx], ids=self.ids[idx], tlwh=self.tlwh[idx],
            conf=self.conf[idx], xyz=take(self.xyz), classes=take(self.classes),
            visibility=take(self.visibility),
        )  # fmt: skip

    def frame(self, number: int) -> MotTable:
        """The rows of one (1-based) frame."""
        return self.select(self.frames == int(number))

    def considered(self) -> MotTable:
        """Ground truth without the rows to ignore (``conf == 0``)."""
        return self.select(self.conf != 0)

    def detections(self, number: int, names: tuple[str, ...] = ("person",),
                   class_id: int = 0, source: str = "mot"):  # fmt: skip
        """The rows of one frame as :class:`~workbench.types.Detections2D` (score = conf)."""
        from ..types import Detections2D

        rows = self.frame(number)
        return Detections2D(rows.xyxy, rows.conf, np.full(len(rows), class_id, dtype=np.int64),
                            tuple(names), None, source)  # fmt: skip

    @classmethod
    def from_detections(cls, per_frame: list, first_frame: int = 1) -> MotTable:
        """Detection rows (id -1, conf = score, xyz -1) from one ``Detections2D`` per frame.

        ``per_frame[k]`` becomes frame ``first_frame + k``.
        """
        frames, tlwh, conf = [], [], []
        for k, d in enumerate(per_frame):
            frames.append(np.full(len(d), first_frame + k, dtype=np.int64))
            tlwh.append(np.concatenate([d.xyxy[:, :2], d.xyxy[:, 2:] - d.xyxy[:, :2]], axis=1))
            conf.append(d.scores)
        n = int(sum(len(f) for f in frames))
        return cls(
            frames=np.concatenate(frames) if frames else np.zeros(0, dtype=np.int64),
            ids=np.full(n, -1),
            tlwh=np.concatenate(tlwh) if tlwh else np.zeros((0, 4)),
            conf=np.concatenate(conf) if conf else np.zeros(0),
            xyz=np.full((n, 3), -1.0),
        )


def read_mot(path: str | Path, unique_ids: bool = False) -> MotTable:
    """Read a MOT challenge txt file (7, 9 or 10 columns).

    Parameters
    ----------
    path : str or Path
    unique_ids : bool
        A tracker result or ground truth: an id (other than -1) written twice in one frame is
        an error. Detection files (``det.txt``, every id -1) leave it off.

    Raises
    ------
    MotError
        A missing file, a row that is not numbers, a row whose column count
        differs from the first row's, a non-integer frame or id (or one beyond
        2**53), a frame < 1, a negative width/height, or (``unique_ids``) an id
        repeated in a frame; the message names the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MotError(f"{path}: MOT file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MotError(f"{path}: cannot read ({exc})") from None
    rows: list[list[float]] = []
    lines: list[int] = []
    first_line: dict[tuple[int, int], int] = {}
    ncol = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = [p.strip() for p in line.replace(";", ",").split(",")]
        if parts and parts[-1] == "":  # a trailing comma
            parts = parts[:-1]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise MotError(f"{path}:{lineno}: expected comma-separated numbers, got {raw!r}") from None
        if ncol is None:
            if len(vals) not in (7, 9, 10):
                raise MotError(
                    f"{path}:{lineno}: expected 7, 9 or 10 columns (frame, id, x, y, w, h, conf"
                    f"[, x3d, y3d, z3d | class, visibility]), got {len(vals)}"
                )
            ncol = len(vals)
        elif len(vals) != ncol:
            raise MotError(f"{path}:{lineno}: expected {ncol} columns as on the first row, got {len(vals)}")
        if not all(np.isfinite(vals)):
            raise MotError(f"{path}:{lineno}: non-finite value in {raw!r}")
        if vals[0] != int(vals[0]) or vals[1] != int(vals[1]):
            raise MotError(f"{path}:{lineno}: frame and id must be integers, got {raw!r}")
        if max(abs(vals[0]), abs(vals[1])) >= _MAX_INT:
            raise MotError(f"{path}:{lineno}: frame and id must be integers below 2**53, got "
                           f"{raw.strip()[:80]!r}")
        if vals[0] < 1:
            raise MotError(f"{path}:{lineno}: frames are 1-based, got frame {int(vals[0])}")
        if vals[4] < 0 or vals[5] < 0:
            raise MotError(f"{path}:{lineno}: negative width/height in {raw!r}")
        if ncol == 9 and (vals[7] != int(vals[7]) or abs(vals[7]) >= _MAX_INT):
            raise MotError(f"{path}:{lineno}: class must be an integer, got {parts[7]!r}")
        if unique_ids and vals[1] != -1:
            key = (int(vals[0]), int(vals[1]))
            if key in first_line:
                raise MotError(f"{path}:{lineno}: frame {key[0]}: id {key[1]} appears twice "
                               f"(first on line {first_line[key]}); a tracker result or ground "
                               "truth has one box per id and frame")
            first_line[key] = lineno
        rows.append(vals)
        lines.append(lineno)
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, ncol or 7)
    return MotTable(
        frames=arr[:, 0].astype(np.int64),
        ids=arr[:, 1].astype(np.int64),
        tlwh=arr[:, 2:6],
        conf=arr[:, 6],
        xyz=arr[:, 7:10] if ncol == 10 else None,
        classes=arr[:, 7].astype(np.int64) if ncol == 9 else None,
        visibility=arr[:, 8] if ncol == 9 else None,
    )


def _fmt(v: float) -> str:
    v = float(v)
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def write_mot(path: str | Path, table: MotTable) -> Path:
    """Write ``table`` as a MOT txt file (atomically); values round-trip exactly.

    The columns follow the table: 10 with ``xyz``, 9 with ``classes`` /
    ``visibility``, else 7.
    """
    cols = [table.frames, table.ids, *table.tlwh.T, table.conf]
    if table.xyz is not None:
        cols += list(table.xyz.T)
    elif table.classes is not None:
        cols += [table.classes, table.visibility]
    lines = [",".join(_fmt(v) for v in row) for row in zip(*cols, strict=True)] if len(table) else []
    return atomic_write_text(path, "".join(line + "\n" for line in lines))
