"""Multi-object tracking: trackers and their scoring (MOT metrics)."""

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

__all__ = [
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
