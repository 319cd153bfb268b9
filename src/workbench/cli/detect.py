"""``workbench detect``: run a YOLO-family ONNX detector on images.

    workbench detect --model M.onnx [--names FILE] [--conf 0.25] [--iou 0.45]
        [--layout NAME] [--preset NAME] [--agnostic] [--max-det N] [--input-size HxW]
        IMAGE_OR_DIR... [--draw OUT_DIR] [--mot FILE] [--json]

Prints one line per image (``--json``: a list of ``{"image", "detections":
[{"class", "score", "xyxy"}]}``, ``xyxy`` in pixels of the original image).
A folder runs over its images in name order with a progress bar on stderr.
``--draw`` writes each image with its boxes into OUT_DIR (same file name);
``--mot`` writes the detections as MOT challenge rows (image k in the order
processed = frame k + 1, id -1, conf = score). Exit 2 with one line on a
model that is not ONNX, an image that does not decode, or bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .args import InPath, OutFile, OutFolder, count, probability

__all__ = ["draw_names", "image_paths", "register", "run"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``detect`` sub-command."""
    from ..detect.layouts import LAYOUTS
    from ..detect.onnx_runner import PRESETS

    p = subparsers.add_parser(
        "detect",
        help="run a YOLO-family ONNX detector on images",
        description="Run an ONNX detector (YOLOv5/v8/11, end-to-end, YOLOX, darknet, NanoDet, "
        "YOLOv8-seg; layout recognised from the outputs) on images or folders of images.",
    )
    p.add_argument("inputs", nargs="+", type=InPath, metavar="IMAGE_OR_DIR",
                   help="image files or folders")
    p.add_argument("--model", required=True, type=InPath, help="the .onnx model file")
    p.add_argument("--names", type=InPath, default=None,
                   help="class names (.names / .txt, one per line, or YAML); default: model metadata")
    p.add_argument("--conf", type=probability, default=0.25, help="score threshold (default 0.25)")
    p.add_argument("--iou", type=probability, default=0.45, help="NMS IoU threshold (default 0.45)")
    p.add_argument("--layout", choices=LAYOUTS, default=None,
                   help="output layout (default: recognised from the output shapes)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="preprocessing (default: the layout's)")
    p.add_argument("--agnostic", action="store_true", help="class-agnostic NMS")
    p.add_argument("--max-det", type=count, default=300, help="detections per image (default 300)")
    p.add_argument("--input-size", default=None, metavar="HxW",
                   help="input size for models with dynamic axes, e.g. 480x640")
    p.add_argument("--threads", type=count, default=None, help="onnxruntime threads (default: all)")
    p.add_argument("--draw", type=OutFolder, default=None, metavar="OUT_DIR",
                   help="write annotated images into this folder")
    p.add_argument("--mot", type=OutFile, default=None, metavar="FILE",
                   help="write the detections as MOT challenge txt")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def image_paths(inputs: list[str]) -> list[Path]:
    """Files named, and the image files of folders named (sorted by name)."""
    from ..detect.onnx_runner import ImageError

    out: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            files = sorted(f for f in path.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise ImageError(f"{path}: folder holds no image files ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(files)
        elif path.is_file():
            out.append(path)
        else:
            raise ImageError(f"{path}: no such image file or folder")
    return out


def draw_names(paths: list[Path]) -> list[str]:
    """The file name each image's drawing gets in ``--draw``: its own name (``_1``, ``_2``
    added when two inputs share one), as PNG when OpenCV cannot write the suffix."""
    used: set[str] = set()
    out = []
    for path in paths:
        suffix = path.suffix.lower()
        ext = suffix if suffix in (".jpg", ".jpeg", ".png", ".bmp") else ".png"
        name, k = path.stem + ext, 1
        while name in used:
            name = f"{path.stem}_{k}{ext}"
            k += 1
        used.add(name)
        out.append(name)
    return out


def _input_size(text: str | None) -> tuple[int, int] | None:
    from ..errors import WorkbenchError

    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise WorkbenchError(f"--input-size: expected HxW such as 480x640, got {text!r}") from None
    if h < 1 or w < 1:
        raise WorkbenchError(f"--input-size: expected positive sizes, got {text!r}")
    return h, w


def draw_detections(image, dets):
    """A copy of the BGR image with boxes, class names and scores drawn."""
    import cv2
    import numpy as np

    out = image.copy()
    if dets.masks is not None and len(dets):
        colour = np.zeros_like(out)
        colour[dets.masks.any(axis=0)] = (0, 200, 255)
        out = cv2.addWeighted(out, 1.0, colour, 0.4, 0.0)
    for (x1, y1, x2, y2), lab, s, c in zip(dets.xyxy, dets.labels, dets.scores, dets.class_ids,
                                          strict=True):  # fmt: skip
        rng = np.random.default_rng(int(c))
        col = tuple(int(v) for v in rng.integers(64, 256, 3))
        p1, p2 = (int(round(x1)), int(round(y1))), (int(round(x2)) - 1, int(round(y2)) - 1)
        cv2.rectangle(out, p1, p2, col, 2)
        text = f"{lab} {s:.2f}"
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        ty = max(p1[1], th + base)
        cv2.rectangle(out, (p1[0], ty - th - base), (p1[0] + tw, ty), col, -1)
        cv2.putText(out, text, (p1[0], ty - base), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
    return out


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench detect``; returns the exit code."""
    import cv2
    from tqdm.auto import tqdm

    from ..detect import Detector, read_image
    from ..errors import WorkbenchError
    from ..io.atomic import atomic_write_bytes, check_output_file
    from ..io.mot import MotTable, write_mot

    if not 0.0 <= args.conf <= 1.0 or not 0.0 <= args.iou <= 1.0:
        raise WorkbenchError(f"--conf and --iou must lie in [0, 1], got {args.conf}, {args.iou}")
    if args.max_det < 1:
        raise WorkbenchError(f"--max-det must be >= 1, got {args.max_det}")
    paths = image_paths(args.inputs)
    drawn = draw_names(paths)
    inputs = [("IMAGE", str(p)) for p in paths] + [("--model", str(args.model))]
    if args.draw is not None:  # every drawn file checked before the first is written
        for name in drawn:
            check_output_file(args.draw / name, overwrite=args.overwrite, inputs=inputs,
                              flag="--draw", makes_folder=True)
    if args.mot is not None:
        check_output_file(args.mot, overwrite=args.overwrite, inputs=inputs, flag="--mot")
    det = Detector(
        args.model, names=args.names, layout=args.layout, conf=args.conf, iou=args.iou,
        preset=args.preset, agnostic=args.agnostic, max_det=args.max_det,
        input_size=_input_size(args.input_size), threads=args.threads,
    )  # fmt: skip
    if args.draw is not None:
        if args.draw.exists() and not args.draw.is_dir():
            raise WorkbenchError(f"--draw {args.draw}: exists and is not a folder")
        args.draw.mkdir(parents=True, exist_ok=True)
    results, all_dets = [], []
    show = not args.quiet and len(paths) > 1
    for path, name in tqdm(list(zip(paths, drawn, strict=True)), desc="detect", unit="image",
                           disable=not show, file=sys.stderr):
        image = read_image(path)
        d = det.detect(image)
        all_dets.append(d)
        results.append({"image": str(path), "detections": d.to_dicts()})
        if args.draw is not None:
            ext = Path(name).suffix
            ok, buf = cv2.imencode(ext, draw_detections(image, d))
            if not ok:
                raise WorkbenchError(f"{path}: cannot encode the annotated image as {ext}")
            atomic_write_bytes(args.draw / name, buf.tobytes())
    if args.mot is not None:
        write_mot(args.mot, MotTable.from_detections(all_dets))
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for r in results:
            parts = [f"{d['class']} {d['score']:.2f} [{', '.join(f'{v:.1f}' for v in d['xyxy'])}]"
                     for d in r["detections"]]  # fmt: skip
            print(f"{r['image']}: {len(parts)} detections" + ("; " + "; ".join(parts) if parts else ""))
    return 0
