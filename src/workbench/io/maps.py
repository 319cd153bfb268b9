"""nav2 occupancy maps: the map YAML and its PGM image, read as ``map_server`` loads them.

The YAML (FORMATS.md) holds ``image`` (relative to the YAML's folder), ``resolution``
(m / pixel), ``origin [x, y, yaw]`` (the pose of the *lower-left* pixel), ``occupied_thresh``,
``free_thresh``, ``negate`` and ``mode`` (``trinary`` when absent). Each pixel's shade is
``value / maxval`` (the mean of the colour channels for a colour image); its occupancy
probability is ``occ = 1 - shade`` (``shade`` with ``negate``), and nav2's ``map_io``
turns it into a cell value:

* ``trinary``: 100 (occupied) when ``occ > occupied_thresh``, 0 (free) when ``occ <
  free_thresh``, else -1 (unknown);
* ``scale``: the same ends, and in between ``rint((occ - free) / (occupied - free) * 100)``
  (a transparent pixel is unknown);
* ``raw``: ``round(shade * 255)`` when in 0..100, else -1.

The grid is stored as ``nav_msgs/OccupancyGrid`` orders it: row 0 is the image's *bottom*
row (y = origin y), so ``data[iy, ix]`` is the cell at ``origin + (ix + 0.5, iy + 0.5) *
resolution``. The origin's yaw is read and kept, and ignored by the lookups, as the nav2
costmap ignores it (the deployed map's own comment says so).

Examples
--------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> _ = (folder / "m.pgm").write_bytes(b"P5 2 2 255\\n" + bytes([0, 254, 205, 254]))
>>> _ = (folder / "m.yaml").write_text("image: m.pgm\\nresolution: 0.5\\norigin: [1.0, 2.0, 0.0]\\n"
...                                    "occupied_thresh: 0.65\\nfree_thresh: 0.196\\nnegate: 0\\n")
>>> m = read_nav2_map(folder / "m.yaml")
>>> m.data.tolist()  # row 0 = the image's bottom row
[[-1, 0], [100, 0]]
>>> m.values_at([[1.1, 2.9], [0.0, 0.0]]).tolist()
[100, -1]
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataMissingError, ShapeError, WorkbenchError
from .yamlfile import YamlError, decode_text, parse_yaml

__all__ = ["MAP_MODES", "MapFileError", "OccupancyMap", "read_nav2_map", "read_pgm",
           "write_nav2_map", "map_image", "nav2_map_files"]

#: nav2 map modes.
MAP_MODES = ("trinary", "scale", "raw")


class MapFileError(WorkbenchError):
    """A map YAML or image that cannot be read; the message names the file (and line) and
    the key."""

    def __init__(self, path: object, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.problem = problem
        self.line = line
        super().__init__(f"{self.path}:{line}: {problem}" if line is not None
                         else f"{self.path}: {problem}")


_PNM_TOKEN = re.compile(rb"(?:\s|#[^\n]*\n?)*([^\s#]+)")


def read_pgm(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Read a PGM image (binary ``P5`` or ASCII ``P2``, 8 or 16 bits).

    Returns
    -------
    image : (H, W) ndarray
        uint8 or uint16, row 0 at the top (as stored).
    maxval : int
        The file's maximum grey value.
    """
    path = Path(path)
    if not path.is_file():
        raise DataMissingError(f"{path}: map image not found")
    data = path.read_bytes()
    pos, fields = 0, []
    for _ in range(4):
        m = _PNM_TOKEN.match(data, pos)
        if m is None:
            raise MapFileError(path, "truncated PGM header (expected magic, width, height, "
                               "maxval)")
        fields.append(m.group(1))
        pos = m.end()
    magic = fields[0]
    if magic not in (b"P5", b"P2"):
        raise MapFileError(path, f"not a PGM image: magic {magic[:8]!r} (expected P5 or P2)")
    try:
        w, h, maxval = (int(f.decode("ascii")) for f in fields[1:])
    except (ValueError, UnicodeDecodeError):
        raise MapFileError(path, f"bad PGM header {b' '.join(fields)!r}") from None
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise MapFileError(path, f"bad PGM size {w}x{h} or maxval {maxval}")
    if magic == b"P2":
        vals = data[pos:].split()
        if len(vals) < w * h:
            raise MapFileError(path, f"truncated data: expected {w * h} values, got {len(vals)}")
        try:
            ints = [int(v.decode("ascii")) for v in vals[: w * h]]
        except (ValueError, UnicodeDecodeError):
            bad = next((v for v in vals[: w * h] if not v.isdigit()), vals[0])
            raise MapFileError(path, f"bad P2 pixel value {bad[:20]!r} (expected integers 0.."
                               f"{maxval})") from None
        bad_v = next((v for v in ints if not 0 <= v <= maxval), None)
        if bad_v is not None:
            raise MapFileError(path, f"P2 pixel value {bad_v} outside 0..{maxval} (maxval)")
        img = np.array(ints, dtype=np.uint16 if maxval > 255 else np.uint8).reshape(h, w)
        return img, maxval
    pos += 1  # the single whitespace after maxval
    dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
    need = w * h * dtype.itemsize
    if len(data) - pos < need:
        raise MapFileError(path, f"truncated data: expected {need} bytes, got {len(data) - pos}")
    img = np.frombuffer(data, dtype=dtype, count=w * h, offset=pos).reshape(h, w)
    return img.astype(np.uint16 if maxval > 255 else np.uint8), maxval


def _shade_and_alpha(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Pixel shade in [0, 1] (H, W) and, for an image with alpha, its opacity mask."""
    if path.suffix.lower() in (".pgm", ".pnm"):
        img, maxval = read_pgm(path)
        return img.astype(np.float64) / maxval, None
    import cv2

    if not path.is_file():
        raise DataMissingError(f"{path}: map image not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MapFileError(path, "cannot decode the map image")
    maxval = 65535.0 if img.dtype == np.uint16 else 255.0
    alpha = None
    if img.ndim == 3:
        if img.shape[2] == 4:
            alpha = img[..., 3] == maxval
            img = img[..., :3]
        img = img.astype(np.float64).mean(axis=2)
    return img.astype(np.float64) / maxval, alpha


class GridGeometry:
    """Geometry of a grid ``data`` (H, W) with row 0 at ``y = origin[1]``: the layout of
    :class:`OccupancyMap` and :class:`workbench.lidar.mapcrop.Costmap`."""

    data: np.ndarray
    resolution: float
    origin: np.ndarray

    @property
    def width(self) -> int:
        """Cells along x."""
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        """Cells along y."""
        return int(self.data.shape[0])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` in metres (for ``imshow(..., origin="lower")``)."""
        x0, y0 = self.origin[:2]
        return (float(x0), float(x0 + self.width * self.resolution), float(y0),
                float(y0 + self.height * self.resolution))

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices of world points: ``ix = floor((x - origin_x) / resolution)``.

        Parameters
        ----------
        xy : (N, 2) array_like
            Points in the map frame (metres).

        Returns
        -------
        ix, iy : (N,) int64 ndarray
        inside : (N,) bool ndarray
            The point lies on the grid (False for NaN).
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.size == 0:
            p = p.reshape(0, 2)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ShapeError(f"xy: expected shape (N, 2), got {p.shape}")
        with np.errstate(invalid="ignore"):
            f = np.floor((p - self.origin[:2]) / self.resolution)
            inside = (np.isfinite(f).all(axis=1) & (f[:, 0] >= 0) & (f[:, 0] < self.width)
                      & (f[:, 1] >= 0) & (f[:, 1] < self.height))
        f = np.where(inside[:, None], f, 0).astype(np.int64)
        return f[:, 0], f[:, 1], inside


@dataclass(frozen=True, eq=False)
class OccupancyMap(GridGeometry):
    """An occupancy grid as ``map_server`` publishes it.

    Parameters
    ----------
    data : (H, W) int8 ndarray
        Cell values 0 (free), 100 (occupied), -1 (unknown) (1..99 in ``scale`` mode);
        row 0 at ``y = origin[1]`` (the image's bottom row).
    resolution : float
        Metres per cell.
    origin : (3,) ndarray
        ``x, y, yaw`` of the lower-left cell's outer corner (the yaw is kept but ignored).
    occupied_thresh, free_thresh : float
    negate : bool
    mode : str
    image : str
        The image file it was read from.
    source : str
        The YAML file.
    """

    data: np.ndarray
    resolution: float
    origin: np.ndarray
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    negate: bool = False
    mode: str = "trinary"
    image: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        d = np.asarray(self.data)
        if d.ndim != 2 or d.size == 0:
            raise ShapeError(f"OccupancyMap.data: expected a non-empty (H, W) grid, got {d.shape}")
        object.__setattr__(self, "data", d.astype(np.int8, copy=False))
        o = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        if o.shape != (3,):
            raise ShapeError(f"OccupancyMap.origin: expected [x, y, yaw], got {o.shape}")
        object.__setattr__(self, "origin", o)
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise WorkbenchError(f"OccupancyMap.resolution: expected > 0 m, got "
                                 f"{self.resolution!r}")

    def values_at(self, xy: np.ndarray, outside: int = -1) -> np.ndarray:
        """``(N,)`` int cell values at world points; ``outside`` for points off the grid."""
        ix, iy, inside = self.cells(xy)
        return np.where(inside, self.data[iy, ix].astype(np.int64), int(outside))

    def to_image(self) -> np.ndarray:
        """``(H, W)`` the grid with row 0 at the top (the image's orientation)."""
        return self.data[::-1].copy()


def _number(doc: Mapping, key: str, path: Path) -> float:
    if key not in doc:
        raise MapFileError(path, f"{key}: missing (nav2's map_server requires it)")
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MapFileError(path, f"{key}: expected a number, got {v!r}")
    return float(v)


def read_nav2_map(path: str | os.PathLike) -> OccupancyMap:
    """Read a nav2 map (YAML + image) into an :class:`OccupancyMap`.

    Parameters
    ----------
    path : path-like
        The map YAML.

    Returns
    -------
    OccupancyMap

    Raises
    ------
    DataMissingError
        When the YAML or its image does not exist.
    MapFileError
        A missing or bad key (named), or an image that cannot be read.
    """
    path = Path(path)
    if not path.is_file():
        raise DataMissingError(f"{path}: map YAML not found")
    try:
        doc = parse_yaml(decode_text(path.read_bytes(), path), path)
    except YamlError as e:
        raise MapFileError(path, e.problem, e.line) from None
    if not isinstance(doc, Mapping):
        raise MapFileError(path, "expected a mapping of map keys")
    image = doc.get("image")
    if not isinstance(image, str) or not image.strip():
        raise MapFileError(path, f"image: expected the image file name, got {image!r}")
    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise MapFileError(path, f"resolution: expected > 0 m/pixel, got {resolution!r}")
    origin = doc.get("origin")
    if not isinstance(origin, list | tuple) or len(origin) != 3 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in origin):
        raise MapFileError(path, f"origin: expected [x, y, yaw] (3 numbers), got {origin!r}")
    occ_t = _number(doc, "occupied_thresh", path)
    free_t = _number(doc, "free_thresh", path)
    for key, v in (("occupied_thresh", occ_t), ("free_thresh", free_t)):
        if not 0.0 <= v <= 1.0:
            raise MapFileError(path, f"{key}: expected a probability in [0, 1], got {v!r}")
    negate = doc.get("negate", 0)
    if negate not in (0, 1) or (not isinstance(negate, bool | int)):
        raise MapFileError(path, f"negate: expected 0 or 1, got {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in MAP_MODES:
        raise MapFileError(path, f"mode: expected one of {', '.join(MAP_MODES)}, got {mode!r}")
    img_path = Path(image) if Path(image).is_absolute() else path.parent / image
    shade, alpha = _shade_and_alpha(img_path)
    occ = shade if negate else 1.0 - shade
    if mode == "raw":
        raw = np.round(shade * 255.0)
        cell = np.where((raw >= 0) & (raw <= 100), raw, -1)
    else:
        cell = np.full(shade.shape, -1.0)
        cell[occ > occ_t] = 100
        cell[occ < free_t] = 0
        if mode == "scale":
            mid = (occ >= free_t) & (occ <= occ_t)
            if occ_t > free_t:
                cell[mid] = np.rint((occ[mid] - free_t) / (occ_t - free_t) * 100.0)
            if alpha is not None:
                cell[~alpha] = -1
    return OccupancyMap(cell[::-1].astype(np.int8), resolution, np.array(origin, float), occ_t,
                        free_t, bool(negate), mode, str(img_path), str(path))


def map_image(grid: OccupancyMap, mode: str | None = None) -> np.ndarray:
    """The image nav2's ``map_saver`` writes for a grid, row 0 at the top.

    As ``nav2_map_server``'s ``map_io`` (``tryWriteMapToFile``), with ``free = rint(free_thresh
    * 100)`` and ``occupied = rint(occupied_thresh * 100)``:

    * ``trinary``: 205 for unknown (< 0 or > 100), 254 for ``cell <= free``, 0 for ``cell >=
      occupied``, else 205;
    * ``scale``: grey ``(100 - cell) / 100`` and an alpha channel, transparent for unknown
      (returned as ``(H, W, 2)`` uint8 grey + alpha; only a PNG keeps it);
    * ``raw``: the cell value itself as the grey level, 255 for unknown.

    Parameters
    ----------
    grid : OccupancyMap
    mode : {"trinary", "scale", "raw"}, optional
        Default the grid's own ``mode``.

    Returns
    -------
    (H, W) or (H, W, 2) uint8 ndarray
    """
    mode = grid.mode if mode is None else mode
    if mode not in MAP_MODES:
        raise WorkbenchError(f"mode: expected one of {', '.join(MAP_MODES)}, got {mode!r}")
    cell = grid.to_image().astype(np.int64)
    unknown = (cell < 0) | (cell > 100)
    if mode == "trinary":
        free_i = int(np.rint(grid.free_thresh * 100.0))
        occ_i = int(np.rint(grid.occupied_thresh * 100.0))
        img = np.full(cell.shape, 205, dtype=np.uint8)
        img[~unknown & (cell <= free_i)] = 254
        img[~unknown & (cell >= occ_i) & ~(cell <= free_i)] = 0
        return img
    if mode == "raw":
        return np.where(unknown, 255, cell).astype(np.uint8)
    grey = np.where(unknown, 127.5, (100.0 - cell) / 100.0 * 255.0)
    alpha = np.where(unknown, 0, 255)
    return np.stack([np.rint(grey), alpha], axis=-1).astype(np.uint8)


def write_nav2_map(path: str | os.PathLike, grid: OccupancyMap, *, mode: str | None = None,
                   image: str | None = None) -> Path:
    """Write a nav2 map (YAML + image) that :func:`read_nav2_map` and ``map_server`` load.

    The image is :func:`map_image` (``map_saver``'s pixels); the YAML holds ``image``,
    ``mode``, ``resolution``, ``origin``, ``negate: 0``, ``occupied_thresh`` and
    ``free_thresh`` (full precision; ``map_saver`` rounds to 3 digits). Both files are
    written atomically, the image first.

    Parameters
    ----------
    path : path-like
        The YAML file (its folder must exist).
    grid : OccupancyMap
        The cells; its ``resolution``, ``origin`` and thresholds go to the YAML.
    mode : {"trinary", "scale", "raw"}, optional
        Default the grid's ``mode``.
    image : str, optional
        Image file name beside the YAML (default the YAML's stem + ``.pgm``; ``.png`` for
        ``scale``, which needs the alpha channel).

    Returns
    -------
    Path
        The YAML written.

    Raises
    ------
    WorkbenchError
        For ``scale`` into a PGM (no alpha: unknown cells would be lost), or trinary
        thresholds under which the written pixels would not read back as written
        (e.g. ``free_thresh`` 0.25, ``map_saver``'s default, reads its own unknown grey
        205 back as free: ``1 - 205/255 = 0.196 < 0.25``).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> g = OccupancyMap(np.array([[0, 100], [-1, 0]]), 0.05, [-1.0, -2.0, 0.0])
    >>> back = read_nav2_map(write_nav2_map(folder / "map.yaml", g))
    >>> back.data.tolist(), back.origin.tolist()
    ([[0, 100], [-1, 0]], [-1.0, -2.0, 0.0])
    """
    from .atomic import atomic_write_bytes, atomic_write_text

    path = Path(path)
    text, image, data = nav2_map_files(grid, path.stem, mode=mode, image=image, where=path)
    atomic_write_bytes(path.parent / image, data)
    return atomic_write_text(path, text)


def nav2_map_files(grid: OccupancyMap, stem: str = "map", *, mode: str | None = None,
                   image: str | None = None, where: object = None) -> tuple[str, str, bytes]:
    """The two files of :func:`write_nav2_map` without writing them.

    Parameters
    ----------
    grid : OccupancyMap
    stem : str
        Name of the YAML without ``.yaml`` (the default image name's stem).
    mode, image
        As :func:`write_nav2_map`.
    where : path-like, optional
        The YAML's path, for messages.

    Returns
    -------
    yaml_text : str
    image : str
        The image's file name (``stem.pgm``, ``stem.png`` for ``scale``, or ``image``).
    image_bytes : bytes
    """
    path = Path(where) if where is not None else Path(f"{stem}.yaml")
    mode = grid.mode if mode is None else mode
    if mode not in MAP_MODES:
        raise WorkbenchError(f"mode: expected one of {', '.join(MAP_MODES)}, got {mode!r}")
    if image is None:
        image = stem + (".png" if mode == "scale" else ".pgm")
    if Path(image).name != image or not image.strip():
        raise WorkbenchError(f"image: expected a file name beside {path.name}, got {image!r}")
    suffix = Path(image).suffix.lower()
    if mode == "trinary":
        lo, hi = 1.0 - 254 / 255, 1.0 - 205 / 255
        if not (lo < grid.free_thresh <= hi <= grid.occupied_thresh < 1.0):
            raise WorkbenchError(
                f"{path}: trinary thresholds free_thresh {grid.free_thresh} and "
                f"occupied_thresh {grid.occupied_thresh} would not read back map_saver's "
                f"pixels (free 254: occ {lo:.4f}, unknown 205: occ {hi:.4f}, occupied 0: occ "
                f"1); need {lo:.4f} < free_thresh <= {hi:.4f} <= occupied_thresh < 1")
    img = map_image(grid, mode)
    if suffix in (".pgm", ".pnm"):
        if mode == "scale":
            raise WorkbenchError(f"{path}: mode 'scale' needs an image with alpha (.png), got "
                                 f"{image!r}")
        h, w = img.shape
        data = f"P5\n{w} {h}\n255\n".encode("ascii") + np.ascontiguousarray(img).tobytes()
    elif suffix == ".png":
        import cv2

        ok, buf = cv2.imencode(".png", img if img.ndim == 2 else
                               np.concatenate([np.repeat(img[..., :1], 3, axis=2),
                                               img[..., 1:]], axis=2))
        if not ok:
            raise WorkbenchError(f"{path}: cannot encode the map as PNG")
        data = buf.tobytes()
    else:
        raise WorkbenchError(f"image: expected a .pgm or .png file name, got {image!r}")
    o = [float(v) + 0.0 for v in grid.origin]
    text = (f"image: {image}\nmode: {mode}\nresolution: {float(grid.resolution)!r}\n"
            f"origin: [{o[0]!r}, {o[1]!r}, {o[2]!r}]\nnegate: 0\n"
            f"occupied_thresh: {float(grid.occupied_thresh)!r}\n"
            f"free_thresh: {float(grid.free_thresh)!r}\n")
    return text, image, data
