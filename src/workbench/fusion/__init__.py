"""Fusion of the LiDAR and the camera: 3D boxes projected into the image, matched to 2D detections.

- :mod:`.projection`: ``projection_node`` exactly (:func:`project_boxes_deployed`) and a
  corrected projection (:func:`project_boxes`), both giving :class:`Projections2D`.
- :mod:`.matching`: the deployed IoU matcher, a one-to-one Hungarian matcher, per-class
  thresholds, IoU variants and the label transfer onto the 3D boxes.
- :mod:`.sync`: the approximate-time synchronisation of ``detection_matcher_node``'s three
  streams on recorded timestamps.
- :mod:`.map_lookup`: ``map_lookup_node`` on a nav2 occupancy map.
- :mod:`.evaluate`: the label transfer scored against ground truth (precision, recall, F1,
  the confusion matrix), sweeps over ``tresh`` and over an extrinsic error.
- :mod:`.frustum`: all_seaing's frustum association (LiDAR points inside each 2D box or
  mask, clustered, the best cluster boxed and labelled; optional colour refinement) and
  the merge of several cameras' obstacles in the robot frame.
"""

from .evaluate import (
    FusionCase,
    LabelFrameEval,
    best_tresh,
    cluster_truth,
    extrinsic_error_sweep,
    label_frame,
    rotate_extrinsic,
    score_labels,
    summarize_labels,
    sweep_tresh,
)
from .frustum import (
    FrustumAssociation,
    frustum_associate,
    frustum_association,
    merge_cameras,
    transform_box,
)
from .map_lookup import MapLookup, footprint_samples, map_lookup, unknown_obstacles
from .matching import (
    IOU_KINDS,
    MatcherFrame,
    Matches,
    detection_matcher,
    iou_matrix,
    match_deployed,
    match_hungarian,
    transfer_labels,
)
from .projection import (
    BOX_EDGES,
    T_OPTICAL_BODY,
    Projections2D,
    project_boxes,
    project_boxes_deployed,
)
from .sync import MATCHER_STREAMS, SyncResult, synchronise

__all__ = [
    "BOX_EDGES",
    "FrustumAssociation",
    "FusionCase",
    "LabelFrameEval",
    "IOU_KINDS",
    "MATCHER_STREAMS",
    "MapLookup",
    "MatcherFrame",
    "Matches",
    "Projections2D",
    "SyncResult",
    "T_OPTICAL_BODY",
    "best_tresh",
    "cluster_truth",
    "detection_matcher",
    "extrinsic_error_sweep",
    "footprint_samples",
    "frustum_associate",
    "frustum_association",
    "iou_matrix",
    "label_frame",
    "map_lookup",
    "match_deployed",
    "match_hungarian",
    "merge_cameras",
    "project_boxes",
    "project_boxes_deployed",
    "rotate_extrinsic",
    "score_labels",
    "summarize_labels",
    "sweep_tresh",
    "synchronise",
    "transfer_labels",
    "transform_box",
    "unknown_obstacles",
]
