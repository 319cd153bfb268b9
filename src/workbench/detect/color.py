"""HSV colour segmentation as all_seaing's ``color_segmentation`` node does it.

Per image (OpenCV BGR, uint8): one ``cv2.cvtColor(..., COLOR_BGR2HSV)`` (OpenCV HSV:
H in 0..179, S and V in 0..255), then per colour of the ranges file, in file order:

1. ``cv2.inRange(hsv, [h_min, s_min, v_min], [h_max, s_max, v_max])`` (bounds
   inclusive); red wraps around H = 0, so it is split into ``red`` and ``red2`` whose
   masks are merged into the one class ``red`` (``red2`` is never a class of its own;
   the node adds the two uint8 masks, which is a union for a binary mask);
2. ``cv2.erode`` with a 5 x 5 kernel of ones, then ``cv2.dilate`` with 7 x 7 (one
   iteration each, OpenCV's default border): specks narrower than 5 px vanish, and
   the dilation grows what is left by one pixel beyond the erosion's shrink on each
   side (a solid rectangle's box comes out 1 px larger all round), closing gaps of up
   to 2 px;
3. the external contours of the mask, each to its bounding rectangle ``x, y, w, h``,
   published by the node as ``min = (x, y)``, ``max = (x + w, y + h)``, which is the
   box ``xyxy = (x, y, x + w, y + h)`` in the continuous pixel coordinates of
   :class:`~workbench.types.Detections2D` (pixel ``u`` covers ``[u, u + 1)``).

The workbench adds a minimum-area filter (``min_area`` pixels of the region after the
morphology; 0, the default, keeps everything as the node does) and returns the
regions' masks. Differences from the node: the node asks ``cv2.findContours`` for
``RETR_TREE``, so a hole inside a region (and a region inside a hole) gives it one
more box; the workbench reports the outer regions only (``RETR_EXTERNAL``). The node
has no confidence; every score here is 1.0.

Config files (the node's two parameters ``color_ranges_file`` and
``color_label_mappings_file``, each a flat YAML mapping)::

    # color_ranges.yaml: name: [h_min, h_max, s_min, s_max, v_min, v_max]
    orange: [10, 31, 125, 255, 60, 255]
    red: [0, 10, 175, 255, 70, 255]
    red2: [170, 179, 175, 255, 70, 255]

    # color_label_mappings.yaml: name: label id, or name: [label ids]
    red: 17
    green: [11, 12, 13]

The segmentation node writes ``label_dict[colour]`` into each box's integer label;
the list form maps a colour to the detector classes of that colour (all_seaing's
other nodes use it). :func:`read_color_config` / :func:`write_color_config` read and
write both files; writing into an existing file keeps its comments and key order.

Examples
--------
>>> import numpy as np
>>> img = np.zeros((60, 80, 3), np.uint8)
>>> img[10:30, 20:50] = (0, 0, 200)           # red in BGR (H = 0)
>>> seg = ColorSegmenter({"red": [0, 10, 100, 255, 50, 255],
...                       "red2": [170, 179, 100, 255, 50, 255]})
>>> d = seg.segment(img)          # 30 x 20 px: 1 px wider on each side after the morphology
>>> d.labels, d.xyxy.tolist(), d.source
(['red'], [[19.0, 9.0, 51.0, 31.0]], 'hsv')
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..errors import ShapeError, WorkbenchError
from ..io.atomic import atomic_write_text
from ..io.yamlfile import load_yaml
from ..types import Detections2D

__all__ = [
    "RANGE_KEYS",
    "ColorConfig",
    "ColorConfigError",
    "ColorSegmenter",
    "read_color_config",
    "segment_colors",
    "write_color_config",
]

#: The six values of a colour range, in file order (OpenCV HSV: H 0..179, S, V 0..255).
RANGE_KEYS = ("h_min", "h_max", "s_min", "s_max", "v_min", "v_max")
#: The colour whose range is merged into ``red`` (red wraps around H = 0).
RED, RED2 = "red", "red2"


class ColorConfigError(WorkbenchError):
    """A colour range or label mapping that is malformed (the message names file and key)."""


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _check_range(name: str, value: object, where: str) -> tuple[int, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
        raise ColorConfigError(f"{where}{name}: expected [h_min, h_max, s_min, s_max, v_min, "
                               f"v_max] (6 integers), got {value!r}")
    items = list(value)
    if len(items) != 6 or not all(_is_int(v) for v in items):
        raise ColorConfigError(f"{where}{name}: expected [h_min, h_max, s_min, s_max, v_min, "
                               f"v_max] (6 integers), got {items!r}")
    items = [int(v) for v in items]
    for key, v in zip(RANGE_KEYS, items, strict=True):
        if not 0 <= v <= 255:
            raise ColorConfigError(f"{where}{name}: {key} {v} is outside 0..255 (OpenCV HSV of "
                                   "a uint8 image: H 0..179, S and V 0..255)")
    for i in (0, 2, 4):
        if items[i] > items[i + 1]:
            hint = (f"; a hue range across 0 is split in two ({RED}: [0, ...] and {RED2}: "
                    "[..., 179])" if i == 0 else "")
            raise ColorConfigError(
                f"{where}{name}: {RANGE_KEYS[i]} {items[i]} > {RANGE_KEYS[i + 1]} {items[i + 1]}"
                f" (cv2.inRange would select nothing){hint}")
    return tuple(items)


def _check_label(name: str, value: object, where: str) -> int | tuple[int, ...]:
    if _is_int(value) and int(value) >= 0:
        return int(value)
    if isinstance(value, list | tuple) and value and all(_is_int(v) and int(v) >= 0
                                                         for v in value):
        return tuple(int(v) for v in value)
    raise ColorConfigError(f"{where}{name}: expected a label id (integer >= 0) or a non-empty "
                           f"list of them, got {value!r}")


@dataclass(frozen=True, eq=False)
class ColorConfig:
    """Colour ranges and label mappings, as the all_seaing config files hold them.

    Parameters
    ----------
    ranges : mapping of str to 6 ints
        ``name -> [h_min, h_max, s_min, s_max, v_min, v_max]`` in OpenCV HSV, in file
        order; ``red2`` (if any) is merged into ``red``.
    labels : mapping of str to int or list of int, optional
        ``name -> label id`` or ``name -> [label ids]``.
    source : str
        Where the ranges were read from (used in messages).

    Raises
    ------
    ColorConfigError
        Naming the colour (and the file) when a range is not 6 integers in 0..255 with
        each min <= max, when ``red2`` comes without ``red``, or a label is malformed.
    """

    ranges: Mapping[str, tuple[int, ...]]
    labels: Mapping[str, int | tuple[int, ...]] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        if not isinstance(self.ranges, Mapping) or not self.ranges:
            raise ColorConfigError(f"{where}expected a mapping name: [h_min, h_max, s_min, "
                                   f"s_max, v_min, v_max], got {self.ranges!r}")
        ranges = {str(k): _check_range(str(k), v, where) for k, v in self.ranges.items()}
        if RED2 in ranges and RED not in ranges:
            raise ColorConfigError(f"{where}{RED2}: without {RED} (red2 is only the other end "
                                   f"of red's hue range; the node ignores it alone)")
        if not isinstance(self.labels, Mapping):
            raise ColorConfigError(f"{where}labels: expected a mapping name: id, got "
                                   f"{self.labels!r}")
        labels = {str(k): _check_label(str(k), v, where) for k, v in self.labels.items()}
        object.__setattr__(self, "ranges", MappingProxyType(ranges))
        object.__setattr__(self, "labels", MappingProxyType(labels))

    @property
    def classes(self) -> tuple[str, ...]:
        """The class names, in file order (``red2`` merged into ``red``)."""
        return tuple(k for k in self.ranges if k != RED2)

    def label_ids(self, name: str) -> tuple[int, ...]:
        """The label id(s) of a colour (empty when the label mapping has none)."""
        v = self.labels.get(name)
        return () if v is None else (v,) if isinstance(v, int) else tuple(v)

    def with_range(self, name: str, values: object) -> ColorConfig:
        """A copy with one colour's range set (added at the end when new)."""
        ranges = dict(self.ranges)
        ranges[name] = values
        return ColorConfig(ranges, dict(self.labels), self.source)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ColorConfig):
            return NotImplemented
        return (list(self.ranges.items()) == list(other.ranges.items())
                and dict(self.labels) == dict(other.labels))

    def __repr__(self) -> str:
        return f"ColorConfig(ranges={dict(self.ranges)!r}, labels={dict(self.labels)!r})"


# ------------------------------------------------------------------------------ files


def _load_yaml_mapping(path: Path, what: str) -> dict:
    doc = load_yaml(path, what, ColorConfigError)
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ColorConfigError(f"{path}: expected a mapping of colour names ({what}), got "
                               f"{type(doc).__name__}")
    return doc


def read_color_config(path: str | os.PathLike,
                      labels_path: str | os.PathLike | None = None) -> ColorConfig:
    """Read a colour ranges file (and optionally its label mappings file).

    Parameters
    ----------
    path : path-like
        ``color_ranges_file``: ``name: [h_min, h_max, s_min, s_max, v_min, v_max]``.
    labels_path : path-like, optional
        ``color_label_mappings_file``: ``name: id`` or ``name: [id, ...]``.

    Raises
    ------
    ColorConfigError
        Naming the file (and line, or the colour) when a file is missing, not YAML, or
        holds a malformed entry.
    """
    p = Path(path)
    ranges = _load_yaml_mapping(p, "colour ranges")
    if not ranges:
        raise ColorConfigError(f"{p}: no colour ranges in the file")
    labels = {}
    if labels_path is not None:
        lp = Path(labels_path)
        labels = _load_yaml_mapping(lp, "label mappings")
        for k, v in labels.items():  # the label file's errors name the label file
            _check_label(str(k), v, f"{lp}: ")
    return ColorConfig(ranges, labels, str(p))


def _mapping_text(items: Mapping[str, object], old: str | None) -> str:
    """YAML text of a flat mapping of flow lists / ints; into ``old`` keeping its comments."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    def seq(values: object) -> CommentedSeq:
        s = CommentedSeq(list(values))
        s.fa.set_flow_style()
        return s

    if old is None or not old.strip():
        lines = []
        for k, v in items.items():
            body = "[" + ", ".join(map(str, v)) + "]" if isinstance(v, tuple | list) else str(v)
            lines.append(f"{k}: {body}")
        return "\n".join(lines) + "\n"
    yaml = YAML(typ="rt")
    yaml.width = 4096
    doc = yaml.load(old)
    if not isinstance(doc, CommentedMap):
        doc = CommentedMap()
    for k in [k for k in doc if k not in items]:
        del doc[k]
    for k, v in items.items():
        if isinstance(v, tuple | list):
            if isinstance(doc.get(k), CommentedSeq):
                doc[k][:] = list(v)
            else:
                doc[k] = seq(v)
        else:
            doc[k] = v
    buf = io.StringIO()
    yaml.dump(doc, buf)
    return buf.getvalue()


def write_color_config(path: str | os.PathLike, config: ColorConfig | Mapping,
                       labels_path: str | os.PathLike | None = None) -> Path:
    """Write the colour ranges file (and the label mappings file) atomically.

    Each range is a flow list on one line (``red: [0, 10, 175, 255, 70, 255]``), in the
    config's order. When the file exists, its comments and the order of the colours
    it already has are kept and only the values change (new colours are appended,
    colours no longer in the config removed).

    Parameters
    ----------
    path : path-like
        The ranges file.
    config : ColorConfig or mapping
        A :class:`ColorConfig`, or a ranges mapping.
    labels_path : path-like, optional
        Also write ``config.labels`` there.

    Returns
    -------
    Path
        The ranges file.

    Raises
    ------
    ColorConfigError
        When the config is malformed or a file cannot be written (nothing is
        half-written).
    """
    if not isinstance(config, ColorConfig):
        config = ColorConfig(config)
    out = Path(path)
    targets = [(out, dict(config.ranges))]
    if labels_path is not None:
        targets.append((Path(labels_path), dict(config.labels)))
    texts = []
    for target, items in targets:
        try:
            old = target.read_text(encoding="utf-8") if target.exists() else None
        except (OSError, UnicodeDecodeError):
            old = None
        texts.append((target, _mapping_text(items, old)))
    for target, text in texts:
        try:
            atomic_write_text(target, text)
        except OSError as exc:
            raise ColorConfigError(f"{target}: cannot write: {exc.strerror or exc}") from None
    return out


# ------------------------------------------------------------------------------ segmentation


def _check_image(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError(f"image_bgr: expected an (H, W, 3) uint8 BGR image, got shape "
                         f"{img.shape} dtype {img.dtype}")
    return np.ascontiguousarray(img)


def _kernel_size(value: object, name: str) -> int:
    if not _is_int(value) or int(value) < 0:
        raise ColorConfigError(f"{name}: expected a kernel size (integer >= 0, 0 for none), "
                               f"got {value!r}")
    return int(value)


class ColorSegmenter:
    """HSV colour segmentation of BGR images into :class:`~workbench.types.Detections2D`.

    Parameters
    ----------
    config : ColorConfig or mapping
        The colour ranges (``name: [h_min, h_max, s_min, s_max, v_min, v_max]``, OpenCV
        HSV) or a :class:`ColorConfig` (ranges and labels).
    erode, dilate : int
        Side of the square kernels of ones (5 and 7 as the node; 0 skips the step).
    min_area : int
        Drop regions with fewer pixels (after the morphology); 0 keeps all (the node).
    masks : bool
        Return each region's mask ((N, H, W) bool) in the detections.

    Attributes
    ----------
    config : ColorConfig
    names : tuple of str
        The class names (``red2`` merged into ``red``), the detections' ``names``.
    """

    def __init__(self, config: ColorConfig | Mapping, *, erode: int = 5, dilate: int = 7,
                 min_area: int = 0, masks: bool = True) -> None:
        self.config = config if isinstance(config, ColorConfig) else ColorConfig(config)
        self.erode = _kernel_size(erode, "erode")
        self.dilate = _kernel_size(dilate, "dilate")
        if not _is_int(min_area) or int(min_area) < 0:
            raise ColorConfigError(f"min_area: expected pixels (integer >= 0), got {min_area!r}")
        self.min_area = int(min_area)
        self.return_masks = bool(masks)
        self.names = self.config.classes
        r = self.config.ranges
        self._bounds = {
            name: [(np.array(r[n][0::2], np.uint8), np.array(r[n][1::2], np.uint8))
                   for n in ((RED, RED2) if name == RED and RED2 in r else (name,))]
            for name in self.names}
        self._k_erode = np.ones((self.erode, self.erode), np.uint8) if self.erode > 1 else None
        self._k_dilate = (np.ones((self.dilate, self.dilate), np.uint8) if self.dilate > 1
                          else None)

    def __repr__(self) -> str:
        return (f"ColorSegmenter({list(self.names)}, erode={self.erode}, dilate={self.dilate}, "
                f"min_area={self.min_area})")

    def hsv(self, image_bgr: np.ndarray) -> np.ndarray:
        """The image in OpenCV HSV (H 0..179), as the node converts it."""
        import cv2

        return cv2.cvtColor(_check_image(image_bgr), cv2.COLOR_BGR2HSV)

    def raw_mask(self, hsv: np.ndarray, name: str) -> np.ndarray:
        """``cv2.inRange`` of one class on an HSV image (red + red2 merged), uint8 0/255."""
        import cv2

        if name not in self._bounds:
            raise ColorConfigError(f"{name}: not a colour of this config "
                                   f"(colours: {', '.join(self.names)})")
        (lo, hi), *more = self._bounds[name]
        m = cv2.inRange(hsv, lo, hi)
        for lo2, hi2 in more:
            m = cv2.bitwise_or(m, cv2.inRange(hsv, lo2, hi2))
        return m

    def morphology(self, mask: np.ndarray) -> np.ndarray:
        """Erode (5 x 5) then dilate (7 x 7) a uint8 mask, as the node does."""
        import cv2

        if self._k_erode is not None:
            mask = cv2.erode(mask, self._k_erode)
        if self._k_dilate is not None:
            mask = cv2.dilate(mask, self._k_dilate)
        return mask

    def mask(self, image_bgr: np.ndarray, name: str, *, morphology: bool = True) -> np.ndarray:
        """The (H, W) bool mask of one class (after the morphology unless told not to)."""
        m = self.raw_mask(self.hsv(image_bgr), name)
        return (self.morphology(m) if morphology else m) > 0

    def segment(self, image_bgr: np.ndarray) -> Detections2D:
        """Colour regions of a BGR image as detections (classes in config order).

        Parameters
        ----------
        image_bgr : (H, W, 3) uint8 ndarray
            OpenCV BGR image.

        Returns
        -------
        Detections2D
            ``xyxy`` = ``(x, y, x + w, y + h)`` of each external contour's bounding
            rectangle, scores 1.0, ``names`` = :attr:`names`, the regions' masks when
            asked for, ``source`` ``"hsv"``.
        """
        import cv2

        hsv = self.hsv(image_bgr)
        H, W = hsv.shape[:2]
        need_labels = self.return_masks or self.min_area > 0
        boxes, ids, masks = [], [], []
        for ci, name in enumerate(self.names):
            m = self.morphology(self.raw_mask(hsv, name))
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            if not contours:
                continue
            rects = np.array([cv2.boundingRect(c) for c in contours], dtype=np.int64)
            if need_labels:  # each outer contour's region: its label at the contour's start
                lab = cv2.connectedComponents(m, connectivity=8, ltype=cv2.CV_32S)[1]
                region = [(lab[y:y + h, x:x + w] == lab[c[0, 0, 1], c[0, 0, 0]])
                          for c, (x, y, w, h) in zip(contours, rects, strict=True)]
                area = np.array([int(r.sum()) for r in region], dtype=np.int64)
                keep = np.flatnonzero(area >= self.min_area)
            else:
                keep = np.arange(len(rects))
            if not len(keep):
                continue
            x, y, w, h = rects[keep].T
            boxes.append(np.stack([x, y, x + w, y + h], axis=1).astype(np.float64))
            ids.append(np.full(len(keep), ci, dtype=np.int64))
            if self.return_masks:
                mk = np.zeros((len(keep), H, W), dtype=bool)
                for j, k in enumerate(keep):
                    xk, yk, wk, hk = rects[k]
                    mk[j, yk:yk + hk, xk:xk + wk] = region[k]
                masks.append(mk)
        if not boxes:
            empty = Detections2D.empty(self.names, "hsv")
            if self.return_masks:
                return Detections2D(empty.xyxy, empty.scores, empty.class_ids, self.names,
                                    np.zeros((0, H, W), bool), "hsv")
            return empty
        xyxy = np.concatenate(boxes)
        return Detections2D(
            xyxy=xyxy,
            scores=np.ones(len(xyxy)),
            class_ids=np.concatenate(ids),
            names=self.names,
            masks=np.concatenate(masks) if self.return_masks else None,
            source="hsv",
        )

    __call__ = segment


def segment_colors(image_bgr: np.ndarray, ranges: ColorConfig | Mapping, *, erode: int = 5,
                   dilate: int = 7, min_area: int = 0, masks: bool = True) -> Detections2D:
    """One-shot :meth:`ColorSegmenter.segment` (see :class:`ColorSegmenter` for the arguments).

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((40, 40, 3), np.uint8)
    >>> img[5:25, 5:15] = (0, 180, 0)             # green, H = 60
    >>> d = segment_colors(img, {"green": [50, 70, 100, 255, 50, 255]})
    >>> d.xyxy.tolist(), int(d.masks[0].sum())
    ([[4.0, 4.0, 16.0, 26.0]], 264)
    """
    return ColorSegmenter(ranges, erode=erode, dilate=dilate, min_area=min_area,
                          masks=masks).segment(image_bgr)
