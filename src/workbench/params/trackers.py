"""Schemas of the 2D trackers beside the deployed DeepSORT: ByteTrack and OC-SORT.

Not deployed nodes (``node_name`` empty): schemas with the same per-key checks, help and
widgets (:class:`~workbench.ui.ParamPanel`) as the nodes', so notebook 07 and ``workbench
track`` tune them like a node. The keys are the trackers' own (the names of supervision's
ByteTrack and of the OC-SORT package); the defaults are those packages' defaults except the score thresholds,
which are the papers' MOT settings (0.6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .schema import NodeParams, param

__all__ = ["ByteTrackParams", "OCSortParams", "TRACKER_SCHEMAS"]


@dataclass(frozen=True)
class ByteTrackParams(NodeParams):
    """ByteTrack (Zhang et al. 2022): every detection is associated, the low-score ones too.

    High-score detections (above ``track_activation_threshold``) are matched first against
    every track, tracked and lost (IoU fused with the score, accepted up to
    ``minimum_matching_threshold`` of cost); then the detections between
    ``low_score_threshold`` and the activation threshold against the tracks still unmatched
    (IoU >= 0.5): an occluded, blurred object keeps its track instead of losing it as a
    single-threshold tracker does. A track is born from a high detection above the threshold
    + 0.1 and is kept lost for ``frame_rate / 30 * lost_track_buffer`` frames.

    Still fails where IoU fails: a fast or far object whose boxes do not overlap from frame to
    frame, and two objects crossing (no appearance).
    """

    node_name: ClassVar[str] = ""

    track_activation_threshold: float = param(
        0.6, min=0.0, max=1.0, step=0.05, help="Score above which a detection is 'high': "
        "matched first, and (above this + 0.1) able to start a track. 0.6 as the ByteTrack "
        "paper's MOT setting (supervision's default 0.25 makes every detection of a MOT15 det "
        "file, scored 0.5 to 1, a high one: the second stage would never run).")
    low_score_threshold: float = param(
        0.1, min=0.0, max=1.0, step=0.05, help="Score above which a 'low' detection is still "
        "matched (second stage); below it a detection is ignored.")
    minimum_matching_threshold: float = param(
        0.8, min=0.0, max=1.0, step=0.05, help="Largest fused cost (1 - IoU x score) of a "
        "first-stage match.")
    lost_track_buffer: int = param(30, min=0, step=1, unit="frames",
                                   help="Frames (at 30 fps) a lost track waits to be matched "
                                   "again.")
    frame_rate: float = param(30.0, min=0.0, exclusive_min=True, step=1.0, unit="fps",
                              help="The sequence's frame rate: scales the lost buffer.")
    minimum_consecutive_frames: int = param(1, min=1, step=1, unit="frames",
                                            help="Matched frames before a track is output.")

    def tracker_kwargs(self) -> dict:
        return {k: getattr(self, k) for k in (
            "track_activation_threshold", "lost_track_buffer", "minimum_matching_threshold",
            "frame_rate", "minimum_consecutive_frames", "low_score_threshold")}


@dataclass(frozen=True)
class OCSortParams(NodeParams):
    """OC-SORT (Cao et al. 2023): SORT corrected by the observations where the filter drifts.

    Observation-centric re-update: a track found again after a gap re-runs its filter along a
    virtual path between its last observation and the new one, so the velocity the filter
    built while coasting does not carry on. Observation-centric momentum: the association cost
    adds, weighted by ``inertia``, how far a detection's direction from the track's
    observation ``delta_t`` frames back differs from the track's own direction. Recovery: the
    detections left are matched against the unmatched tracks' last observations. ``use_byte``
    adds ByteTrack's second stage on the detections between 0.1 and ``det_thresh``.

    Still fails where motion alone cannot tell: long occlusions, objects that meet and part
    (no appearance), boxes that change shape abruptly.
    """

    node_name: ClassVar[str] = ""

    det_thresh: float = param(0.6, min=0.0, max=1.0, step=0.05,
                              help="Score above which a detection is associated (and below "
                              "which, with use_byte, it is a low-score one). The OC-SORT "
                              "authors' MOT setting 0.6 (the package's own default is 0.05).")
    max_age: int = param(30, min=0, step=1, unit="frames",
                         help="Frames a track survives unmatched.")
    min_hits: int = param(3, min=0, step=1, unit="frames",
                          help="Matched frames in a row before a track is output.")
    iou_threshold: float = param(0.3, min=0.0, max=1.0, step=0.05,
                                 help="Smallest IoU of a match.")
    delta_t: int = param(3, min=1, step=1, unit="frames",
                         help="Frames between the observations that give a track's direction "
                         "(the momentum term).")
    inertia: float = param(0.2, min=0.0, step=0.05,
                           help="Weight of the direction-consistency cost (0: plain IoU).")
    asso_func: str = param("iou", choices=("iou", "giou", "diou", "ciou", "ct_dist"),
                           help="Similarity of the BYTE and recovery stages.")
    use_byte: bool = param(False, help="Also match the low-score detections (ByteTrack's "
                           "second stage).")

    def tracker_kwargs(self) -> dict:
        return {k: getattr(self, k) for k in ("det_thresh", "max_age", "min_hits",
                                              "iou_threshold", "delta_t", "asso_func",
                                              "inertia", "use_byte")}


#: Tracker kind -> schema (the trackers that are not a deployed node).
TRACKER_SCHEMAS: dict[str, type[NodeParams]] = {"bytetrack": ByteTrackParams,
                                                "ocsort": OCSortParams}
