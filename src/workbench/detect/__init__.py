"""2D detection: ONNX detectors of the YOLO family, NMS, class names.

* :class:`Detector` runs any YOLO-family ONNX export on onnxruntime and
  returns :class:`workbench.types.Detections2D` in original-image pixels
  (layouts in :mod:`workbench.detect.layouts`, preprocessing presets in
  :data:`PRESETS`),
* :func:`nms` / :func:`box_iou` (vectorised numpy),
* :func:`read_class_names` (``.names`` / ``.txt`` / YAML),
* :func:`to_detection_msgs` / :func:`from_detection_msgs`: detections as the
  deployed ``vision_msgs/Detection2DArray`` carries them.
"""

from ..types import Detections2D
from .layouts import LAYOUTS, LayoutError
from .messages import from_detection_msgs, to_detection_msgs
from .names import ClassNamesError, read_class_names
from .nms import box_iou, nms
from .onnx_runner import PRESETS, Detector, ImageError, ModelError, Preprocess, read_image

__all__ = [
    "LAYOUTS",
    "PRESETS",
    "ClassNamesError",
    "Detections2D",
    "Detector",
    "ImageError",
    "LayoutError",
    "ModelError",
    "Preprocess",
    "box_iou",
    "from_detection_msgs",
    "nms",
    "read_class_names",
    "read_image",
    "to_detection_msgs",
]
