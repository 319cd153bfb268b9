"""ipywidgets panels built from the param schemas.

:class:`ParamPanel` is the validated panel of one node's parameters that every
notebook reuses; :class:`LidarTuner` is the LiDAR clustering tuner built on two;
:class:`IntrinsicsPanel` (notebook 03) and :class:`ExtrinsicsPanel` (notebook 04) are the camera
calibration panels; :class:`DetectionPanel`, :class:`ColorPanel` and :class:`LanePanel` (notebook
05) tune the 2D detectors; :class:`FusionPanel` (notebook 06) the projection and the matcher;
:class:`TrackingPanel` (notebook 07) the tracker nodes and :class:`TrackerComparePanel` SORT,
DeepSORT, ByteTrack and OC-SORT side by side; :class:`PreprocessingPanel` (notebook 02)
every LiDAR filter step by step in a 3D view; :class:`TabletopPanel` (notebook 08) the tabletop
recognition chain; :class:`TunePanel` (notebooks 01, 06, 07, 09) Optuna's search over the node
graph, scored on held-out frames; :class:`FidelityPanel` (notebook 10) a bag's fidelity report.
"""

from .color_panel import ColorPanel
from .detection_panel import DetectionPanel, Frame2D, Frames2D
from .extrinsics_panel import ExtrinsicsPanel, PoseOffsets
from .fidelity_panel import FidelityPanel
from .fusion_panel import FusionPanel
from .intrinsics_panel import IntrinsicsPanel
from .lane_panel import LanePanel
from .lidar_panel import LidarTuner
from .pairs_panel import PointPairsPanel
from .preprocess_panel import PreprocessingPanel
from .tabletop_panel import TabletopPanel
from .tracker_compare_panel import TrackerComparePanel
from .tracking_panel import TrackingPanel
from .tune_panel import TunePanel
from .widgets import ParamPanel, param_widgets, widget_for

__all__ = ["ColorPanel", "DetectionPanel", "ExtrinsicsPanel", "FidelityPanel", "Frame2D",
           "Frames2D", "FusionPanel", "IntrinsicsPanel", "LanePanel", "LidarTuner", "ParamPanel",
           "PointPairsPanel", "PoseOffsets", "PreprocessingPanel", "TabletopPanel",
           "TrackerComparePanel", "TrackingPanel", "TunePanel", "param_widgets", "widget_for"]
