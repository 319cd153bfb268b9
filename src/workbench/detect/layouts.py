"""Output layouts of YOLO-family ONNX exports: recognise them and decode them.

Every decoder takes the model's outputs for one image (batch index 0) and
returns :class:`Candidates`: boxes ``x1, y1, x2, y2`` in the pixels of the
*network input* (the letterboxed tensor), one class per box (the best one),
scores above the confidence threshold, before NMS. All of them are
vectorised; the grids and centre priors are computed once per input size and
kept.

Layouts (``A`` = anchors/cells, derived from the input size, ``C`` classes):

``yolov5``
    ``(N, A, 5 + C)`` rows ``cx, cy, w, h, objectness, class scores``;
    score = objectness x class score. ``A = 3 * sum(H/s * W/s)``.
``yolov8`` (also YOLO11)
    ``(N, 4 + C, A)`` rows ``cx, cy, w, h, class scores``, no objectness;
    ``A = sum(H/s * W/s)``.
``end2end``
    ``(N, K, 6)`` rows ``x1, y1, x2, y2, score, class`` (YOLOv10 / YOLO26
    exports); no NMS.
``yolox``
    ``(N, A, 5 + C)`` raw grid outputs (the official export): ``xy = (xy +
    grid) * stride``, ``wh = exp(wh) * stride``, score = objectness x class
    (both already sigmoid, so only rows with objectness > conf are looked at);
    ``A = sum(H/s * W/s)``.
``darknet``
    YOLOv3/v4 exports of the pytorch-YOLOv4 converter (the common ONNX form
    of darknet models): ``boxes (N, A, 1, 4)`` as ``x1, y1, x2, y2`` divided
    by the input width/height, and ``confs (N, A, C)`` = objectness x class.
    Per-scale raw darknet heads (``(N, 3 * (5 + C), H/s, W/s)``) are not
    supported: they need the anchors of the ``.cfg``.
``nanodet``
    NanoDet (``nanodet-m``): per stride a class-score output ``(N, A_s, C)``
    (sigmoid applied) and a distribution output ``(N, A_s, 4 * (reg_max +
    1))``, sides in the order left, top, right, bottom; distance = softmax
    over the bins . [0 .. reg_max] x stride from the centre prior
    ``((x + offset) * stride, (y + offset) * stride)``, offset 0.5 for these
    per-stride exports. A single concatenated output ``(N, A, C + 4 *
    (reg_max + 1))`` (NanoDet-Plus, offset 0, strides 8..64) is decoded when
    ``layout="nanodet"`` is given.
``yolov8-seg``
    ``(N, 4 + C + nm, A)`` plus prototypes ``(N, nm, H/4, W/4)``; the
    detector turns the coefficients into masks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError

__all__ = [
    "LAYOUTS",
    "Candidates",
    "LayoutError",
    "LayoutInfo",
    "SCORE_TOLERANCE",
    "decode",
    "detect_layout",
    "grid_cells",
]

#: Every layout the decoders know.
LAYOUTS = ("yolov5", "yolov8", "end2end", "yolox", "darknet", "nanodet", "yolov8-seg")

#: Stride sets tried when recognising a layout from the anchor count.
STRIDE_SETS = ((8, 16, 32), (8, 16, 32, 64))


class LayoutError(WorkbenchError):
    """Model outputs that no known layout explains (or that break the chosen layout)."""


@dataclass(frozen=True)
class LayoutInfo:
    """What :func:`detect_layout` found.

    Attributes
    ----------
    name : str
        One of :data:`LAYOUTS`.
    num_classes : int or None
        ``C`` (None for ``end2end``, whose class ids are given).
    strides : tuple of int
        Strides of the grid (grid layouts).
    order : tuple of int
        Which outputs the decoder uses, in the decoder's order (e.g. the
        NanoDet class / distribution outputs per stride).
    """

    name: str
    num_classes: int | None
    strides: tuple[int, ...] = (8, 16, 32)
    order: tuple[int, ...] = (0,)


@dataclass(frozen=True, eq=False)
class Candidates:
    """Boxes above the confidence threshold, before NMS, in network-input pixels."""

    xyxy: np.ndarray  # (M, 4) float64
    scores: np.ndarray  # (M,) float64
    class_ids: np.ndarray  # (M,) int64
    coeffs: np.ndarray | None = None  # (M, nm) mask coefficients
    needs_nms: bool = True


def grid_cells(input_hw: tuple[int, int], strides: tuple[int, ...]) -> list[tuple[int, int]]:
    """Feature-map sizes ``(rows, cols)`` per stride: ``ceil(H / s), ceil(W / s)``."""
    h, w = input_hw
    return [(-(-h // s), -(-w // s)) for s in strides]


def _counts(input_hw: tuple[int, int]) -> dict[int, tuple[int, ...]]:
    out = {}
    for strides in STRIDE_SETS:
        out.setdefault(sum(a * b for a, b in grid_cells(input_hw, strides)), strides)
    return out


def _describe(shapes: list[tuple], input_hw: tuple[int, int]) -> str:
    seen = ", ".join(str(tuple(s)) for s in shapes)
    return (
        f"output shapes seen: {seen} (input {input_hw[0]}x{input_hw[1]}); "
        f"layouts known: {', '.join(LAYOUTS)}"
    )


def detect_layout(
    shapes: list[tuple[int, ...]],
    input_hw: tuple[int, int],
    layout: str | None = None,
    reg_max: int = 7,
    where: str = "model",
) -> LayoutInfo:
    """Recognise the layout from the output shapes (or check the one given).

    Parameters
    ----------
    shapes : list of tuple of int
        Output shapes in session order (batch first).
    input_hw : (int, int)
        Network input height and width (NCHW indices 2 and 3).
    layout : str, optional
        Force this layout (one of :data:`LAYOUTS`); the shapes must still fit it.
    reg_max : int
        NanoDet's largest distribution bin (8 bins for 7).
    where : str
        Model file name for the error message.

    Raises
    ------
    LayoutError
        Shapes no layout explains: the message lists the shapes seen and the
        layouts known.
    """
    shapes = [tuple(int(d) for d in s) for s in shapes]
    counts = _counts(input_hw)
    if layout is not None and layout not in LAYOUTS:
        raise LayoutError(f"{where}: unknown layout {layout!r}; layouts known: {', '.join(LAYOUTS)}")

    def fail(why: str = "") -> LayoutError:
        head = f"{where}: " + (f"outputs do not fit layout {layout!r}{why}; " if layout else "")
        if not layout:
            head += "no known layout explains the outputs; "
        return LayoutError(head + _describe(shapes, input_hw))

    nb = 4 * (reg_max + 1)
    three = [i for i, s in enumerate(shapes) if len(s) == 3]
    four = [i for i, s in enumerate(shapes) if len(s) == 4]

    # darknet: boxes (N, A, 1, 4) + confs (N, A, C)
    if layout in (None, "darknet") and len(shapes) == 2 and len(three) == 1 and len(four) == 1:
        b, c = shapes[four[0]], shapes[three[0]]
        if b[2] == 1 and b[3] == 4 and b[1] == c[1]:
            return LayoutInfo("darknet", c[2], (), (four[0], three[0]))
    # yolov8-seg: (N, 4 + C + nm, A) + protos (N, nm, Hp, Wp)
    if layout in (None, "yolov8-seg") and len(shapes) == 2 and len(three) == 1 and len(four) == 1:
        d, p = shapes[three[0]], shapes[four[0]]
        nm = p[1]
        if (d[2] in counts or layout) and d[1] > 4 + nm:
            return LayoutInfo("yolov8-seg", d[1] - 4 - nm, counts.get(d[2], ()), (three[0], four[0]))
    # nanodet, per stride: pairs (N, A_s, C) and (N, A_s, nb)
    if layout in (None, "nanodet") and len(shapes) >= 2 and len(shapes) % 2 == 0 and not four:
        info = _nanodet_pairs(shapes, input_hw, nb)
        if info is not None:
            return info
    if len(shapes) == 1 and len(three) == 1:
        _, a, b = shapes[0]
        if layout == "nanodet":
            if a in counts and b > nb:
                return LayoutInfo("nanodet", b - nb, counts[a], (0,))
            raise fail(f" (expected (N, A, C + {nb}) with A from the strides)")
        if layout in (None, "yolov8") and b in counts and a > 4:
            return LayoutInfo("yolov8", a - 4, counts[b])
        if layout in (None, "yolov5") and a % 3 == 0 and a // 3 in counts and b > 5:
            return LayoutInfo("yolov5", b - 5, counts[a // 3])
        if layout in (None, "yolox") and a in counts and b > 5:
            return LayoutInfo("yolox", b - 5, counts[a])
        if layout is None and b == 6:
            return LayoutInfo("end2end", None, ())
        # explicit layouts on shapes whose anchor count is not the standard one
        if layout == "yolov8" and a > 4:
            return LayoutInfo("yolov8", a - 4, ())
        if layout == "yolov5" and b > 5:
            return LayoutInfo("yolov5", b - 5, ())
        if layout == "end2end" and b >= 6:
            return LayoutInfo("end2end", None, ())
        if layout == "yolox":
            raise fail(" (the anchor count must be sum(H/s * W/s) over strides 8/16/32[/64])")
    raise fail()


def _nanodet_pairs(shapes: list[tuple], input_hw: tuple[int, int], nb: int) -> LayoutInfo | None:
    by_a: dict[int, list[int]] = {}
    for i, s in enumerate(shapes):
        by_a.setdefault(s[1], []).append(i)
    if any(len(v) != 2 for v in by_a.values()):
        return None
    for strides in STRIDE_SETS:
        cells = [a * b for a, b in grid_cells(input_hw, strides)]
        if sorted(cells) != sorted(by_a):
            continue
        cls_idx, reg_idx = [], []
        for n in cells:
            i, j = by_a[n]
            # the distribution output is the one with 4 * (reg_max + 1) columns; if both
            # have that many, the class output is the one listed first
            if shapes[i][2] == nb and shapes[j][2] != nb:
                i, j = j, i
            if shapes[j][2] != nb:
                return None
            cls_idx.append(i)
            reg_idx.append(j)
        ncls = {shapes[i][2] for i in cls_idx}
        if len(ncls) != 1:
            return None
        return LayoutInfo("nanodet", ncls.pop(), strides, tuple(cls_idx + reg_idx))
    return None


# ------------------------------------------------------------------------------ decoders
def _cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    b = b.astype(np.float64)
    half = b[:, 2:4] / 2.0
    return np.concatenate([b[:, :2] - half, b[:, :2] + half], axis=1)


class GridCache:
    """Cell offsets and strides per (input size, strides, offset), computed once."""

    def __init__(self) -> None:
        self._cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def get(self, input_hw: tuple[int, int], strides: tuple[int, ...], offset: float = 0.0):
        """``(A, 2)`` cell x, y (+ offset) and ``(A,)`` stride, row-major per stride."""
        key = (tuple(input_hw), tuple(strides), float(offset))
        if key not in self._cache:
            grids, strs = [], []
            for (rows, cols), s in zip(grid_cells(input_hw, strides), strides, strict=True):
                yv, xv = np.mgrid[0:rows, 0:cols]
                grids.append(np.stack([xv.ravel(), yv.ravel()], axis=1) + offset)
                strs.append(np.full(rows * cols, float(s)))
            self._cache[key] = (
                np.concatenate(grids).astype(np.float32),
                np.concatenate(strs).astype(np.float32),
            )
        return self._cache[key]


def _pick(scores: np.ndarray, conf: float) -> np.ndarray:
    return np.flatnonzero(scores > conf)


#: How far outside [0, 1] a decoded score or class probability may be (float16 rounding).
SCORE_TOLERANCE = 0.01


def _check_probabilities(name: str, what: str, *arrays: np.ndarray) -> None:
    """Scores / class probabilities of every layout are sigmoids or softmaxes in [0, 1]; a
    value far outside means the outputs are not in this layout (box coordinates or logits
    read as scores)."""
    for a in arrays:
        if a.size == 0:
            continue
        lo, hi = float(np.min(a)), float(np.max(a))
        if hi > 1.0 + SCORE_TOLERANCE or lo < -SCORE_TOLERANCE:
            raise LayoutError(
                f"outputs do not look like layout {name!r}: its {what} range over "
                f"[{lo:.4g}, {hi:.4g}], expected probabilities in [0, 1]")


def decode(
    info: LayoutInfo,
    outputs: list[np.ndarray],
    input_hw: tuple[int, int],
    conf: float,
    grids: GridCache,
    reg_max: int = 7,
    center_offset: float | None = None,
) -> Candidates:
    """Decode the outputs of one image (batch index 0) into :class:`Candidates`.

    A box is a candidate when its score is strictly greater than ``conf``;
    each box keeps its best class only.

    Raises
    ------
    LayoutError
        Scores or class probabilities outside [0, 1] (beyond :data:`SCORE_TOLERANCE`): the
        outputs are not in this layout (e.g. a YOLOX model decoded as NanoDet).
    """
    name = info.name
    if name == "yolov5":
        out = outputs[info.order[0]][0]
        obj = out[:, 4]
        idx = _pick(obj, conf)
        cls = out[idx, 5:]
        _check_probabilities(name, "objectness and class scores (columns 4, 5...)", obj, cls)
        best = cls.argmax(axis=1)
        scores = obj[idx] * cls[np.arange(len(idx)), best]
        keep = scores > conf
        idx, best, scores = idx[keep], best[keep], scores[keep]
        return Candidates(_cxcywh_to_xyxy(out[idx, :4]), scores.astype(np.float64), best)
    if name in ("yolov8", "yolov8-seg"):
        out = outputs[info.order[0]][0]  # (4 + C [+ nm], A)
        c = int(info.num_classes)
        cls = out[4 : 4 + c]
        scores = cls.max(axis=0)
        _check_probabilities(name, "class scores (rows 4..)", scores)
        idx = _pick(scores, conf)
        best = cls[:, idx].argmax(axis=0)
        coeffs = out[4 + c :, idx].T.astype(np.float32) if name == "yolov8-seg" else None
        return Candidates(
            _cxcywh_to_xyxy(out[:4, idx].T), scores[idx].astype(np.float64), best, coeffs
        )
    if name == "end2end":
        out = outputs[info.order[0]][0]
        _check_probabilities(name, "scores (column 4)", out[:, 4])
        idx = _pick(out[:, 4], conf)
        rows = out[idx].astype(np.float64)
        xyxy = np.concatenate(
            [np.minimum(rows[:, 0:2], rows[:, 2:4]), np.maximum(rows[:, 0:2], rows[:, 2:4])], axis=1
        )
        return Candidates(xyxy, rows[:, 4], np.rint(rows[:, 5]).astype(np.int64), None, False)
    if name == "yolox":
        out = outputs[info.order[0]][0]
        grid, stride = grids.get(input_hw, info.strides, 0.0)
        if len(grid) != len(out):
            raise LayoutError(f"yolox: {len(out)} rows but the grid has {len(grid)} cells")
        # class scores are sigmoids (<= 1), so score = obj x class <= obj: only the rows
        # with obj > conf can pass, and the class maximum is taken on those alone
        idx = _pick(out[:, 4], conf)
        cls = out[idx, 5:]
        _check_probabilities(name, "objectness and class scores (columns 4, 5...)",
                             out[:, 4], cls)
        best = cls.argmax(axis=1)
        scores = out[idx, 4] * cls[np.arange(len(idx)), best]
        keep = scores > conf
        idx, best, scores = idx[keep], best[keep], scores[keep]
        s = stride[idx, None]
        xy = (out[idx, 0:2] + grid[idx]) * s
        with np.errstate(over="ignore"):  # a huge log-size: an inf box, not a warning
            wh = np.exp(out[idx, 2:4]) * s
        return Candidates(
            _cxcywh_to_xyxy(np.concatenate([xy, wh], axis=1)), scores.astype(np.float64), best
        )
    if name == "darknet":
        boxes = outputs[info.order[0]][0][:, 0, :]
        confs = outputs[info.order[1]][0]
        scores = confs.max(axis=1)
        _check_probabilities(name, "class confidences", scores)
        idx = _pick(scores, conf)
        h, w = input_hw
        xyxy = boxes[idx].astype(np.float64) * np.array([w, h, w, h], dtype=np.float64)
        xyxy = np.concatenate(
            [np.minimum(xyxy[:, :2], xyxy[:, 2:]), np.maximum(xyxy[:, :2], xyxy[:, 2:])], axis=1
        )
        return Candidates(xyxy, scores[idx].astype(np.float64), confs[idx].argmax(axis=1))
    if name == "nanodet":
        nbins = reg_max + 1
        c = int(info.num_classes)
        if len(info.order) == 1:
            out = outputs[info.order[0]][0]
            cls, reg = out[:, :c], out[:, c:]
            offset = 0.0 if center_offset is None else center_offset
        else:
            k = len(info.order) // 2
            cls = np.concatenate([outputs[i][0] for i in info.order[:k]])
            reg = np.concatenate([outputs[i][0] for i in info.order[k:]])
            offset = 0.5 if center_offset is None else center_offset
        grid, stride = grids.get(input_hw, info.strides, offset)
        if len(grid) != len(cls):
            raise LayoutError(f"nanodet: {len(cls)} rows but the priors number {len(grid)}")
        scores = cls.max(axis=1)
        _check_probabilities(name, "class scores", scores)
        idx = _pick(scores, conf)
        logits = reg[idx].reshape(len(idx), 4, nbins).astype(np.float64)
        logits -= logits.max(axis=2, keepdims=True)
        p = np.exp(logits)
        p /= p.sum(axis=2, keepdims=True)
        dist = (p @ np.arange(nbins, dtype=np.float64)) * stride[idx, None]
        ctr = grid[idx].astype(np.float64) * stride[idx, None]
        xyxy = np.concatenate([ctr - dist[:, :2], ctr + dist[:, 2:]], axis=1)
        return Candidates(xyxy, scores[idx].astype(np.float64), cls[idx].argmax(axis=1))
    raise LayoutError(f"unknown layout {name!r}; layouts known: {', '.join(LAYOUTS)}")
