"""Perception workbench: tune a camera + LiDAR obstacle pipeline on recorded data."""

from .errors import DataMissingError, ParamsError, PCDError, ShapeError, WorkbenchError
from .types import Box3D, Cloud, Detections2D

__version__ = "0.1.0"

__all__ = [
    "Box3D",
    "Cloud",
    "DataMissingError",
    "Detections2D",
    "PCDError",
    "ParamsError",
    "ShapeError",
    "WorkbenchError",
    "__version__",
]
