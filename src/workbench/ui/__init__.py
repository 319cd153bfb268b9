"""ipywidgets panels built from the param schemas.

:class:`ParamPanel` is the validated panel of one node's parameters that every
notebook reuses; :class:`LidarTuner` is the LiDAR clustering tuner built on two.
"""

from .lidar_panel import LidarTuner
from .widgets import ParamPanel, param_widgets, widget_for

__all__ = ["LidarTuner", "ParamPanel", "param_widgets", "widget_for"]
