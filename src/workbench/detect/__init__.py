"""2D detection: ONNX detectors of the YOLO family, NMS, class names.

* :class:`Detector` runs any YOLO-family ONNX export on onnxruntime and
  returns :class:`workbench.types.Detections2D` in original-image pixels,
* :func:`nms` / :func:`box_iou` (vectorised numpy),
* :func:`read_class_names` (``.names`` / ``.txt`` / YAML).
"""

from ..types import Detections2D
from .names import ClassNamesError, read_class_names
from .nms import box_iou, nms
from .simulated import DetectorNoise, SimulatedDetector, SimulatedFrame, simulate_detections

__all__ = [
    "ClassNamesError",
    "Detections2D",
    "DetectorNoise",
    "SimulatedDetector",
    "SimulatedFrame",
    "box_iou",
    "nms",
    "read_class_names",
    "simulate_detections",
]
