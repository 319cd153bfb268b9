"""ipywidgets panels built from the param schemas."""

from .lidar_panel import LidarTuner
from .widgets import param_widgets, widget_for

__all__ = ["LidarTuner", "param_widgets", "widget_for"]
