"""Cameras: models (pinhole + plumb_bob / rational_polynomial / equidistant), calibration files,
boards, intrinsic and LiDAR-camera extrinsic calibration."""

from .boards import Board, BoardDetection, BoardError
from .models import (
    DISTORTION_MODELS,
    CalibrationFileError,
    CameraModel,
    distort_normalized,
    undistort_normalized,
)

__all__ = [
    "Board",
    "BoardDetection",
    "BoardError",
    "CalibrationFileError",
    "DISTORTION_MODELS",
    "CameraModel",
    "distort_normalized",
    "undistort_normalized",
]
