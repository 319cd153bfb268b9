"""Multi-object tracking: trackers and their scoring (MOT metrics)."""

from .metrics import MotFrame, MotScores, iou_distances, mot_frames, mot_metrics, score_frames

__all__ = [
    "MotFrame",
    "MotScores",
    "iou_distances",
    "mot_frames",
    "mot_metrics",
    "score_frames",
]
