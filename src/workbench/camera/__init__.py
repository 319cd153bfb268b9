"""Cameras: models (pinhole + plumb_bob / rational_polynomial / equidistant), calibration files,
boards, intrinsic and LiDAR-camera extrinsic calibration."""

from .boards import Board, BoardDetection, BoardError
from .intrinsics import (
    CalibrationError,
    CalibrationInputError,
    Coverage,
    IntrinsicsCalibrator,
    IntrinsicsResult,
    calibrate_intrinsics,
    recalibrate,
)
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
    "CalibrationError",
    "CalibrationInputError",
    "Coverage",
    "IntrinsicsCalibrator",
    "IntrinsicsResult",
    "calibrate_intrinsics",
    "recalibrate",
    "CalibrationFileError",
    "DISTORTION_MODELS",
    "CameraModel",
    "distort_normalized",
    "undistort_normalized",
]
