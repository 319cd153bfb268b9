"""2D detection: ONNX detectors of the YOLO family, NMS, class names.

* :class:`Detector` runs any YOLO-family ONNX export on onnxruntime and
  returns :class:`workbench.types.Detections2D` in original-image pixels
  (layouts in :mod:`workbench.detect.layouts`, preprocessing presets in
  :data:`PRESETS`),
* :func:`nms` (OpenCV's or numpy, the same rule) / :func:`box_iou`,
* :func:`read_class_names` (``.names`` / ``.txt`` / YAML),
* :func:`to_detection_msgs` / :func:`from_detection_msgs`: detections as the
  deployed ``vision_msgs/Detection2DArray`` carries them,
* :class:`SimulatedDetector` / :func:`simulate_detections`: a generated scene's true
  boxes through a noise model (:mod:`workbench.detect.simulated`, source "simulated"),
* :func:`detect_lanes`: classical lane markings (:mod:`workbench.detect.lanes`),
* :class:`ColorSegmenter` / :func:`segment_colors`: HSV colour segmentation as
  all_seaing's node does it, its config files (:func:`read_color_config`,
  :func:`write_color_config`; :mod:`workbench.detect.color`, source "hsv").
"""

from ..types import Detections2D
from .color import (
    ColorConfig,
    ColorConfigError,
    ColorSegmenter,
    read_color_config,
    segment_colors,
    write_color_config,
)
from .lanes import LaneFit, LaneParams, LaneResult, T_cam_ground_from_lidar, detect_lanes
from .layouts import LAYOUTS, LayoutError
from .messages import from_detection_msgs, to_detection_msgs
from .names import ClassNamesError, read_class_names
from .nms import box_iou, nms
from .onnx_runner import PRESETS, Detector, ImageError, ModelError, Preprocess, read_image
from .simulated import DetectorNoise, SimulatedDetector, SimulatedFrame, simulate_detections

__all__ = [
    "LAYOUTS",
    "PRESETS",
    "ClassNamesError",
    "ColorConfig",
    "ColorConfigError",
    "ColorSegmenter",
    "Detections2D",
    "Detector",
    "DetectorNoise",
    "ImageError",
    "LaneFit",
    "LaneParams",
    "LaneResult",
    "LayoutError",
    "ModelError",
    "Preprocess",
    "SimulatedDetector",
    "SimulatedFrame",
    "T_cam_ground_from_lidar",
    "box_iou",
    "detect_lanes",
    "from_detection_msgs",
    "nms",
    "read_class_names",
    "read_color_config",
    "read_image",
    "segment_colors",
    "simulate_detections",
    "to_detection_msgs",
    "write_color_config",
]
