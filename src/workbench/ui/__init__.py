"""ipywidgets panels built from the param schemas.

:class:`ParamPanel` is the validated panel of one node's parameters that every
notebook reuses; :class:`LidarTuner` is the LiDAR clustering tuner built on two;
:class:`IntrinsicsPanel` (notebook 03) and :class:`ExtrinsicsPanel` (notebook 04) are the camera
calibration panels.
"""

from .extrinsics_panel import ExtrinsicsPanel, PoseOffsets
from .intrinsics_panel import IntrinsicsPanel
from .lidar_panel import LidarTuner
from .widgets import ParamPanel, param_widgets, widget_for

__all__ = ["ExtrinsicsPanel", "IntrinsicsPanel", "LidarTuner", "ParamPanel", "PoseOffsets",
           "param_widgets", "widget_for"]
