"""Run a YOLO-family ONNX detector on onnxruntime (CPU).

:class:`Detector` reads the input name, shape and dtype from the session, does
the model family's preprocessing (:data:`PRESETS`), recognises the output
layout (:mod:`workbench.detect.layouts`) unless told, decodes, applies NMS
and maps the boxes back to the pixels of the original image.

Example
-------
>>> det = Detector("yolox_nano.onnx", names="coco.names")      # doctest: +SKIP
>>> d = det.detect(cv2.imread("dog.jpg"))                      # doctest: +SKIP
>>> d.labels, d.scores, d.xyxy                                 # doctest: +SKIP
"""

from __future__ import annotations

import ast
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ShapeError, WorkbenchError
from ..types import Detections2D
from .layouts import LAYOUTS, GridCache, LayoutError, LayoutInfo, decode, detect_layout
from .names import ClassNamesError, parse_names_value, read_class_names
from .nms import nms

__all__ = [
    "DEFAULT_PRESET",
    "PRESETS",
    "Detector",
    "ImageError",
    "Letterbox",
    "ModelError",
    "Preprocess",
    "read_image",
]


class ModelError(WorkbenchError):
    """A model file that is missing, is not ONNX, or has inputs the runner cannot feed."""


class ImageError(WorkbenchError):
    """An image file that does not exist or does not decode, or an array that is no image."""


@dataclass(frozen=True)
class Preprocess:
    """How a model family turns a BGR image into its input tensor.

    Parameters
    ----------
    rgb : bool
        Feed channels as RGB (else BGR, OpenCV's order).
    letterbox : {"center", "topleft", "stretch"}
        Keep the aspect ratio and pad around the image (centred) or on the
        right/bottom (top-left), or resize to the input size (``stretch``).
    pad : float
        Pixel value of the padding, before normalisation.
    mean, std : (3,) tuple of float
        ``x = (pixel - mean) / std`` per channel, in the fed channel order
        (``std = 255`` for ``/255``).
    """

    rgb: bool = True
    letterbox: str = "center"
    pad: float = 114.0
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (255.0, 255.0, 255.0)

    def __post_init__(self) -> None:
        if self.letterbox not in ("center", "topleft", "stretch"):
            raise WorkbenchError(
                f"preprocess letterbox: expected center, topleft or stretch, got {self.letterbox!r}"
            )
        for key in ("mean", "std"):
            val = tuple(float(v) for v in getattr(self, key))
            if len(val) != 3:
                raise ShapeError(f"preprocess {key}: expected 3 values, got {len(val)}")
            object.__setattr__(self, key, val)
        if min(self.std) <= 0:
            raise WorkbenchError(f"preprocess std: expected positive values, got {self.std}")


#: Preprocessing of each model family.
PRESETS: dict[str, Preprocess] = {
    # ultralytics YOLOv5 / v8 / 11 / seg exports: RGB, centred letterbox with 114, /255
    "ultralytics": Preprocess(rgb=True, letterbox="center", pad=114.0),
    "yolov5": Preprocess(rgb=True, letterbox="center", pad=114.0),
    # YOLOX: BGR, top-left letterbox with 114, raw 0..255 values
    "yolox": Preprocess(rgb=False, letterbox="topleft", pad=114.0, std=(1.0, 1.0, 1.0)),
    # NanoDet: BGR, mean/std of its config, centred letterbox padded with 0 (its demos)
    "nanodet": Preprocess(
        rgb=False, letterbox="center", pad=0.0,
        mean=(103.53, 116.28, 123.675), std=(57.375, 57.12, 58.395),
    ),  # fmt: skip
    # darknet YOLOv3/v4 (pytorch-YOLOv4 export): RGB, resized without letterbox, /255
    "darknet": Preprocess(rgb=True, letterbox="stretch", pad=0.0),
}

#: The preset each layout uses unless told otherwise.
DEFAULT_PRESET = {
    "yolov5": "yolov5",
    "yolov8": "ultralytics",
    "yolov8-seg": "ultralytics",
    "end2end": "ultralytics",
    "yolox": "yolox",
    "nanodet": "nanodet",
    "darknet": "darknet",
}

_DTYPES = {"tensor(float)": np.float32, "tensor(float16)": np.float16}

# one session per (model file, mtime, threads): re-creating a Detector with other
# thresholds (a notebook slider) does not load the model again
_SESSIONS: dict[tuple, object] = {}


@dataclass(frozen=True)
class Letterbox:
    """Where the original image sits in the network input.

    ``x_in = x_orig * scale_x + left``, ``y_in = y_orig * scale_y + top``; the
    resized image covers ``[left, left + width) x [top, top + height)``.
    """

    scale_x: float
    scale_y: float
    left: int
    top: int
    width: int
    height: int
    image_hw: tuple[int, int]

    def to_original(self, xyxy: np.ndarray) -> np.ndarray:
        """Map ``(M, 4)`` input-pixel boxes to the original image, clipped to it."""
        out = np.empty_like(xyxy, dtype=np.float64)
        out[:, [0, 2]] = (xyxy[:, [0, 2]] - self.left) / self.scale_x
        out[:, [1, 3]] = (xyxy[:, [1, 3]] - self.top) / self.scale_y
        h, w = self.image_hw
        out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, float(w))
        out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, float(h))
        return out


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as a BGR ``uint8`` array; :class:`ImageError` when it does not decode."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image file not found")
    data = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ImageError(f"{path}: not an image OpenCV can decode")
    return img


def _session(path: Path, threads: int, spin: bool = False):
    import onnxruntime as ort

    key = (str(path.resolve()), path.stat().st_mtime_ns, threads, spin)
    sess = _SESSIONS.get(key)
    if sess is None:
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        # worker threads that spin-wait after a run take the cores from the decode, the
        # next image's preprocessing and anything else running (measured on 2 shared
        # cores: session.run 14 ms without spinning, 28-40 ms with)
        so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
        try:
            sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own InvalidProtobuf / Fail types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(
                f"{path}: not an ONNX model onnxruntime can load ({first[:200]})"
            ) from None
        if len(_SESSIONS) >= 8:
            _SESSIONS.pop(next(iter(_SESSIONS)))
        _SESSIONS[key] = sess
    return sess


class Detector:
    """A YOLO-family ONNX detector on onnxruntime's CPU provider.

    Parameters
    ----------
    model_path : str or Path
        The ``.onnx`` file.
    names : path or sequence of str, optional
        Class names (``.names`` / ``.txt`` / YAML file or a list); default the
        model's ``names`` metadata (ultralytics exports), else ``"0"``, ``"1"``...
        A count different from the model's class count is an error.
    layout : str, optional
        One of :data:`~workbench.detect.layouts.LAYOUTS`; default recognised from
        the output shapes.
    conf : float
        Keep boxes whose score is strictly greater.
    iou : float
        NMS IoU threshold (a box is dropped above it).
    preset : str or Preprocess, optional
        Preprocessing (:data:`PRESETS` name); default the layout's
        (:data:`DEFAULT_PRESET`).
    agnostic : bool
        Class-agnostic NMS (default class-wise).
    max_det : int
        At most this many detections per image.
    input_size : (int, int), optional
        ``(height, width)`` fed to a model whose input axes are dynamic
        (default the ``imgsz`` metadata of ultralytics exports, else 640x640);
        for static axes it must equal the model's fixed size (else a ModelError).
    threads : int, optional
        onnxruntime intra-op threads (default ``os.cpu_count()``).
    reg_max : int
        NanoDet's largest distribution bin.
    center_offset : float, optional
        NanoDet centre-prior offset in cells (default 0.5 for per-stride
        outputs, 0 for a concatenated NanoDet-Plus output).
    mask_threshold : float
        Segmentation: a pixel is in the mask when ``sigmoid(coeff @ proto)``
        exceeds it.
    spin : bool
        Let onnxruntime's threads spin-wait between runs (its default; faster
        on an idle dedicated machine, much slower on a shared one). Default off.
    """

    PRESETS = PRESETS
    LAYOUTS = LAYOUTS

    def __init__(
        self,
        model_path: str | Path,
        names: str | Path | Sequence[str] | None = None,
        layout: str | None = None,
        conf: float = 0.25,
        iou: float = 0.45,
        preset: str | Preprocess | None = None,
        agnostic: bool = False,
        max_det: int = 300,
        input_size: tuple[int, int] | None = None,
        threads: int | None = None,
        reg_max: int = 7,
        center_offset: float | None = None,
        mask_threshold: float = 0.5,
        spin: bool = False,
    ) -> None:
        self.model_path = Path(model_path)
        if not self.model_path.is_file():
            raise ModelError(f"{self.model_path}: model file not found")
        if layout is not None and layout not in LAYOUTS:
            raise LayoutError(f"unknown layout {layout!r}; layouts known: {', '.join(LAYOUTS)}")
        self.conf = float(conf)
        self.iou = float(iou)
        self.agnostic = bool(agnostic)
        self.max_det = int(max_det)
        if self.max_det < 1:
            raise WorkbenchError(f"max_det: expected >= 1, got {max_det}")
        self.reg_max = int(reg_max)
        self.center_offset = center_offset
        self.mask_threshold = float(mask_threshold)
        self.threads = max(1, int(threads if threads is not None else (os.cpu_count() or 1)))
        self.spin = bool(spin)
        self.session = _session(self.model_path, self.threads, self.spin)
        try:  # onnxruntime decodes these strings from the file only when asked
            meta = dict(self.session.get_modelmeta().custom_metadata_map or {})
            inputs = [(a.name, a.type, list(a.shape)) for a in self.session.get_inputs()]
            outputs = [(o.name, o.shape) for o in self.session.get_outputs()]
        except UnicodeDecodeError as exc:
            raise ModelError(f"{self.model_path}: the model's metadata or input / output names "
                             f"are not UTF-8 text ({exc.reason})") from None
        if len(inputs) != 1:
            raise ModelError(f"{self.model_path}: expected one input, the model has {len(inputs)}")
        in_name, in_type, shape = inputs[0]
        self.input_name = in_name
        if in_type not in _DTYPES:
            raise ModelError(
                f"{self.model_path}: input {in_name!r} has type {in_type}; expected float or float16"
            )
        self.input_dtype = np.dtype(_DTYPES[in_type])
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise ModelError(
                f"{self.model_path}: input {in_name!r} has shape {shape}; expected NCHW (N, 3, H, W)"
            )
        default_hw = _meta_imgsz(meta) or (640, 640)
        req = tuple(int(v) for v in input_size) if input_size is not None else default_hw
        fixed = [d if isinstance(d, int) and d > 0 else None for d in shape[2:4]]
        if input_size is not None and any(
                f is not None and f != r for f, r in zip(fixed, req, strict=True)):
            size = "x".join(str(f) if f is not None else "any" for f in fixed)
            raise ModelError(
                f"{self.model_path}: input size {req[0]}x{req[1]} (input_size, --input-size "
                f"HxW) asked, but the model's input {in_name!r} is fixed at {size} (static "
                "axes); leave it out or give the fixed size"
            )
        h = fixed[0] if fixed[0] is not None else req[0]
        w = fixed[1] if fixed[1] is not None else req[1]
        self.input_hw = (int(h), int(w))
        self.dynamic_input = not all(isinstance(d, int) and d > 0 for d in shape[1:])
        self.output_names = [name for name, _ in outputs]

        out_shapes = [shape for _, shape in outputs]
        if not all(all(isinstance(d, int) and d > 0 for d in s) for s in out_shapes):
            # dynamic output axes: look at the outputs of one blank input
            blank = np.zeros((1, 3, *self.input_hw), dtype=self.input_dtype)
            out_shapes = [o.shape for o in self._run(blank)]
        self.info: LayoutInfo = detect_layout(
            out_shapes, self.input_hw, layout, self.reg_max, where=str(self.model_path)
        )
        self.layout = self.info.name

        if isinstance(preset, Preprocess):
            self.preprocess, self.preset = preset, "custom"
        else:
            self.preset = preset or DEFAULT_PRESET[self.layout]
            if self.preset not in PRESETS:
                raise WorkbenchError(
                    f"unknown preset {self.preset!r}; presets known: {', '.join(PRESETS)}"
                )
            self.preprocess = PRESETS[self.preset]

        self.names = self._names(names, meta)
        self._grids = GridCache()
        self._canvas = np.empty((*self.input_hw, 3), dtype=np.uint8)
        self._blob = np.empty((1, 3, *self.input_hw), dtype=np.float32)
        self._box_key: tuple | None = None
        self._planes: dict[tuple, list[np.ndarray]] = {}
        self._box: Letterbox | None = None
        pp = self.preprocess
        std = np.asarray(pp.std, dtype=np.float32)
        self._gain = (1.0 / std)[:, None, None]
        self._bias = (-np.asarray(pp.mean, dtype=np.float32) / std)[:, None, None]
        self._identity = bool(np.all(self._gain == 1) and np.all(self._bias == 0))

    def _other_layout(self, shapes: list[tuple]) -> str:
        """What the output shapes say when the chosen layout decodes to nonsense."""
        try:
            found = detect_layout(shapes, self.input_hw, None, self.reg_max).name
        except LayoutError:
            found = None
        if found is None:
            return "; no layout is recognised from the output shapes alone"
        if found == self.layout:
            return (f"; the output shapes are those of layout {found!r}, so the model's "
                    "scores are not probabilities (an export without the final sigmoid?)")
        return (f"; the output shapes fit layout {found!r} (layout={found!r}, --layout "
                f"{found})")

    # ------------------------------------------------------------------ set-up helpers
    def _names(self, names, meta: dict) -> tuple[str, ...]:
        c = self.info.num_classes
        where = "names"
        if names is None and "names" in meta:
            names = parse_names_value(meta["names"], f"{self.model_path} metadata 'names'")
            where = f"{self.model_path} metadata 'names'"
        elif isinstance(names, (str, Path)):
            where = str(names)
            names = read_class_names(names)
        elif names is not None:
            names = tuple(str(n) for n in names)
            where = "names"
        if names is None:
            return tuple(str(i) for i in range(c or 0))
        if c is not None and len(names) != c:
            raise ClassNamesError(
                f"{where}: {len(names)} class names, but {self.model_path.name} "
                f"({self.layout}) has {c} classes"
            )
        return tuple(names)

    def __repr__(self) -> str:
        h, w = self.input_hw
        return (
            f"Detector({self.model_path.name!r}, layout={self.layout!r}, preset={self.preset!r}, "
            f"input={h}x{w}, classes={len(self.names)}, conf={self.conf}, iou={self.iou})"
        )

    def with_thresholds(self, **kwargs) -> Detector:
        """A copy with other ``conf``, ``iou``, ``agnostic``, ``max_det`` (same session)."""
        new = object.__new__(Detector)
        new.__dict__.update(self.__dict__)
        new._grids = self._grids
        new._canvas = self._canvas.copy()
        new._blob = self._blob.copy()
        new._planes = {}
        for key, val in kwargs.items():
            if key not in ("conf", "iou", "agnostic", "max_det", "mask_threshold"):
                raise WorkbenchError(f"with_thresholds: unknown setting {key!r}")
            setattr(new, key, type(getattr(self, key))(val))
        return new

    # ------------------------------------------------------------------ the three steps
    def prepare(self, image_bgr: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        """The input tensor ``(1, 3, H, W)`` of an image and where the image sits in it.

        The tensor is a buffer of the detector, overwritten by the next call.
        """
        import cv2

        img = _as_bgr(image_bgr)
        h, w = img.shape[:2]
        hin, win = self.input_hw
        pp = self.preprocess
        if self._box_key != (h, w):
            if pp.letterbox == "stretch":
                box = Letterbox(win / w, hin / h, 0, 0, win, hin, (h, w))
            else:
                r = min(hin / h, win / w)
                nw, nh = max(1, int(round(w * r))), max(1, int(round(h * r)))
                if pp.letterbox == "center":
                    left = int(round((win - nw) / 2 - 0.1))
                    top = int(round((hin - nh) / 2 - 0.1))
                else:
                    left = top = 0
                box = Letterbox(r, r, left, top, nw, nh, (h, w))
            self._canvas[...] = np.uint8(np.clip(round(pp.pad), 0, 255))
            self._box, self._box_key = box, (h, w)
            self._to_tensor(self._canvas, self._blob[0])  # the padding, once per image size
        box = self._box
        rows = slice(box.top, box.top + box.height)
        cols = slice(box.left, box.left + box.width)
        region = self._canvas[rows, cols]
        if (box.height, box.width) == (h, w):
            region[...] = img
        else:
            cv2.resize(img, (box.width, box.height), dst=region, interpolation=cv2.INTER_LINEAR)
        self._to_tensor(region, self._blob[0][:, rows, cols])
        blob = self._blob if self.input_dtype == np.float32 else self._blob.astype(self.input_dtype)
        return blob, box

    def _to_tensor(self, hwc: np.ndarray, chw_out: np.ndarray) -> None:
        """``(h, w, 3)`` uint8 pixels -> ``(3, h, w)`` float32 values, in place."""
        import cv2

        # cv2.split into preallocated contiguous planes, then contiguous conversions: faster
        # than one strided copy (and no fresh 100 kB buffers, with their page faults, per call)
        shape = hwc.shape[:2]
        planes = self._planes.get(shape)
        if planes is None:
            planes = [np.empty(shape, dtype=np.uint8) for _ in range(3)]
            self._planes = {shape: planes}
        cv2.split(hwc, planes)
        for c, plane in enumerate(planes):
            k = 2 - c if self.preprocess.rgb else c  # BGR plane c -> tensor channel k
            if self._identity:
                np.copyto(chw_out[k], plane, casting="unsafe")
            else:
                np.multiply(plane, self._gain[k], out=chw_out[k])
                chw_out[k] += self._bias[k]

    def _run(self, blob: np.ndarray) -> list[np.ndarray]:
        try:
            return self.session.run(None, {self.input_name: blob})
        except Exception as exc:
            raise ModelError(f"{self.model_path}: onnxruntime failed: {str(exc)[:300]}") from None

    def infer(self, blob: np.ndarray) -> list[np.ndarray]:
        """``session.run`` on a prepared tensor; the raw outputs."""
        return self._run(blob)

    def postprocess(self, outputs: list[np.ndarray], box: Letterbox) -> Detections2D:
        """Decode, NMS, masks, boxes back to the original image."""
        shapes = [tuple(o.shape) for o in outputs]
        if self.dynamic_input or self.info.strides == ():
            # shapes may differ from those seen at start-up
            info = detect_layout(shapes, self.input_hw, self.layout, self.reg_max,
                                 where=str(self.model_path))  # fmt: skip
            if info.num_classes != self.info.num_classes:
                raise LayoutError(
                    f"{self.model_path}: class count changed from {self.info.num_classes} to "
                    f"{info.num_classes} between runs"
                )
        else:
            info = self.info
        try:
            cand = decode(info, outputs, self.input_hw, self.conf, self._grids, self.reg_max,
                          self.center_offset)  # fmt: skip
        except LayoutError as exc:
            raise LayoutError(f"{self.model_path}: {exc}{self._other_layout(shapes)}") from None
        if cand.needs_nms:
            keep = nms(cand.xyxy, cand.scores, self.iou,
                       None if self.agnostic else cand.class_ids, self.max_det)  # fmt: skip
        else:
            keep = np.argsort(-cand.scores, kind="stable")[: self.max_det]
        ids = cand.class_ids[keep].astype(np.int64)
        if self.names and len(ids) and ids.max() >= len(self.names):
            raise ClassNamesError(
                f"{self.model_path}: class id {int(ids.max())} in the output, but only "
                f"{len(self.names)} class names"
            )
        xyxy = box.to_original(cand.xyxy[keep])
        masks = None
        if info.name == "yolov8-seg":
            protos = outputs[info.order[1]][0]
            masks = self._masks(cand.coeffs[keep], protos, box, xyxy)
        names = self.names or tuple(str(i) for i in range(int(ids.max()) + 1 if len(ids) else 0))
        return Detections2D(xyxy, cand.scores[keep], ids, names, masks, self.model_path.name)

    def _masks(self, coeffs: np.ndarray, protos: np.ndarray, box: Letterbox,
               xyxy: np.ndarray) -> np.ndarray:  # fmt: skip
        """Masks at the original size: sigmoid(coeff @ proto), upsampled, cropped to the box."""
        import cv2

        h, w = box.image_hw
        k = len(coeffs)
        if k == 0:
            return np.zeros((0, h, w), dtype=bool)
        nm, ph, pw = protos.shape
        logit = (coeffs.astype(np.float32) @ protos.reshape(nm, -1).astype(np.float32))
        prob = 1.0 / (1.0 + np.exp(-logit.reshape(k, ph, pw)))
        hin, win = self.input_hw
        out = np.empty((k, h, w), dtype=bool)
        for start in range(0, k, 256):  # cv2.resize takes at most 512 channels
            part = np.ascontiguousarray(prob[start : start + 256].transpose(1, 2, 0))
            up = cv2.resize(part, (win, hin), interpolation=cv2.INTER_LINEAR)
            if up.ndim == 2:
                up = up[:, :, None]
            up = up[box.top : box.top + box.height, box.left : box.left + box.width]
            orig = cv2.resize(np.ascontiguousarray(up), (w, h), interpolation=cv2.INTER_LINEAR)
            if orig.ndim == 2:
                orig = orig[:, :, None]
            out[start : start + 256] = orig.transpose(2, 0, 1) > self.mask_threshold
        # crop to the box: pixel (u, v) is inside when its centre (u + 0.5, v + 0.5) is
        cu = np.arange(w) + 0.5
        cv = np.arange(h) + 0.5
        inx = (cu[None, :] >= xyxy[:, 0:1]) & (cu[None, :] < xyxy[:, 2:3])
        iny = (cv[None, :] >= xyxy[:, 1:2]) & (cv[None, :] < xyxy[:, 3:4])
        out &= iny[:, :, None] & inx[:, None, :]
        return out

    def detect(self, image_bgr: np.ndarray) -> Detections2D:
        """Detections of one BGR (OpenCV order) ``uint8`` image ``(H, W, 3)``.

        Grey ``(H, W)`` and BGRA ``(H, W, 4)`` images are accepted too.
        """
        blob, box = self.prepare(image_bgr)
        return self.postprocess(self._run(blob), box)

    def detect_file(self, path: str | Path) -> Detections2D:
        """Read an image file (:func:`read_image`) and detect."""
        return self.detect(read_image(path))

    __call__ = detect


def _as_bgr(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ImageError(f"image: expected a uint8 array, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] == 0 or img.shape[1] == 0:
        raise ImageError(f"image: expected shape (H, W, 3) BGR, got {img.shape}")
    return img


def _meta_imgsz(meta: dict) -> tuple[int, int] | None:
    text = meta.get("imgsz")
    if not text:
        return None
    try:
        val = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return None
    if isinstance(val, int):
        return (val, val)
    if isinstance(val, (list, tuple)) and len(val) == 2:
        return (int(val[0]), int(val[1]))
    return None

