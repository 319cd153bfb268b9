"""Multi-object tracking: trackers and their scoring (MOT metrics)."""

from .kalman import BoxKalmanBank, sort_box_filter
from .metrics import (
    HOTA_ALPHAS,
    HotaScores,
    MotFrame,
    MotScores,
    hota,
    hota_frames,
    hota_from_similarity,
    iou_distances,
    mot_frames,
    mot_metrics,
    score_frames,
)
from .sort import COLUMNS as SORT_COLUMNS
from .sort import Sort

__all__ = [
    "SORT_COLUMNS",
    "BoxKalmanBank",
    "Sort",
    "sort_box_filter",
    "HOTA_ALPHAS",
    "HotaScores",
    "MotFrame",
    "MotScores",
    "hota",
    "hota_frames",
    "hota_from_similarity",
    "iou_distances",
    "mot_frames",
    "mot_metrics",
    "score_frames",
]
