"""Detection metrics: match predicted boxes to ground truth and score them.

Matching is one-to-one and maximises the total IoU among pairs whose IoU is at
least the threshold (Hungarian assignment, as in the KITTI and nuScenes
evaluation tools), so a cluster that overlaps two objects counts once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .geometry import iou_bev
from .types import Box3D

__all__ = [
    "ChainFrame",
    "FrameEval",
    "evaluate_chain",
    "evaluate_frame",
    "ignore_mask",
    "iou_matrix",
    "match_boxes",
    "summarize",
    "sweep_clustering",
]


def iou_matrix(
    pred: Sequence[Box3D], gt: Sequence[Box3D], iou_fn: Callable[[Box3D, Box3D], float] = iou_bev
) -> np.ndarray:
    """Pairwise IoU, ``(len(pred), len(gt))``; zero where footprints are far apart."""
    out = np.zeros((len(pred), len(gt)))
    if not len(pred) or not len(gt):
        return out
    pc = np.array([b.center[:2] for b in pred])
    gc = np.array([b.center[:2] for b in gt])
    pr = np.array([np.hypot(*b.size[:2]) / 2 for b in pred])
    gr = np.array([np.hypot(*b.size[:2]) / 2 for b in gt])
    near = np.linalg.norm(pc[:, None] - gc[None], axis=2) < pr[:, None] + gr[None]
    for i, j in zip(*np.nonzero(near), strict=True):
        out[i, j] = iou_fn(pred[i], gt[j])
    return out


def match_boxes(
    pred: Sequence[Box3D],
    gt: Sequence[Box3D],
    iou_threshold: float = 0.3,
    iou_fn: Callable[[Box3D, Box3D], float] = iou_bev,
) -> list[tuple[int, int, float]]:
    """One-to-one matches ``(pred_index, gt_index, iou)`` with ``iou >= iou_threshold``."""
    iou = iou_matrix(pred, gt, iou_fn)
    if iou.size == 0:
        return []
    cost = np.where(iou >= iou_threshold, -iou, 0.0)
    rows, cols = linear_sum_assignment(cost)
    return [
        (int(r), int(c), float(iou[r, c]))
        for r, c in zip(rows, cols, strict=True)
        if iou[r, c] >= iou_threshold and iou[r, c] > 0
    ]


@dataclass(frozen=True)
class FrameEval:
    """Result of scoring one frame.

    ``matches`` holds ``(pred_index, gt_index, iou)``; ``ignored_gt`` are ground-truth
    indices that neither count as misses nor as hits (objects the sensor does not see).
    """

    n_pred: int
    n_gt: int
    matches: list[tuple[int, int, float]] = field(default_factory=list)
    ignored_gt: tuple[int, ...] = ()
    ignored_pred: tuple[int, ...] = ()

    @property
    def tp(self) -> int:
        return sum(1 for _, g, _ in self.matches if g not in self.ignored_gt)

    @property
    def fp(self) -> int:
        matched = {p for p, _, _ in self.matches}
        return self.n_pred - len(matched) - len(set(self.ignored_pred) - matched)

    @property
    def fn(self) -> int:
        matched = {g for _, g, _ in self.matches}
        return self.n_gt - len(matched | set(self.ignored_gt))

    def pred_status(self) -> list[str]:
        """Per prediction: ``"tp"``, ``"fp"`` or ``"ignored"`` (matched an ignored object)."""
        out = ["fp"] * self.n_pred
        for p, g, _ in self.matches:
            out[p] = "ignored" if g in self.ignored_gt else "tp"
        return out

    def gt_status(self) -> list[str]:
        """Per ground-truth object: ``"tp"``, ``"fn"`` or ``"ignored"``."""
        out = ["fn"] * self.n_gt
        for g in self.ignored_gt:
            out[g] = "ignored"
        for _, g, _ in self.matches:
            if out[g] != "ignored":
                out[g] = "tp"
        return out


def evaluate_frame(
    pred: Sequence[Box3D],
    gt: Sequence[Box3D],
    iou_threshold: float = 0.3,
    ignore_gt: Sequence[bool] | None = None,
    iou_fn: Callable[[Box3D, Box3D], float] = iou_bev,
) -> FrameEval:
    """Score one frame's predicted boxes against its ground truth.

    Parameters
    ----------
    pred, gt : sequence of Box3D
        Boxes in the same frame.
    iou_threshold : float
        Minimum IoU for a true positive (BEV by default).
    ignore_gt : sequence of bool, optional
        True for ground-truth objects to leave out (e.g. fewer points than a
        cluster needs); a prediction matched to one is neither a TP nor an FP.
    """
    matches = match_boxes(pred, gt, iou_threshold, iou_fn)
    ignored = tuple(i for i, flag in enumerate(ignore_gt or ()) if flag)
    ignored_pred = tuple(p for p, g, _ in matches if g in ignored)
    return FrameEval(len(pred), len(gt), matches, ignored, ignored_pred)


def summarize(frames: Sequence[FrameEval]) -> dict[str, float]:
    """Precision, recall, F1 and mean IoU of matches over frames (micro-averaged).

    Returns a dict with ``tp``, ``fp``, ``fn``, ``precision``, ``recall``, ``f1`` and
    ``mean_iou``; a ratio with an empty denominator is reported as 0.
    """
    tp = sum(f.tp for f in frames)
    fp = sum(f.fp for f in frames)
    fn = sum(f.fn for f in frames)
    ious = [iou for f in frames for _, g, iou in f.matches if g not in f.ignored_gt]
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "mean_iou": float(np.mean(ious)) if ious else 0.0,
    }


# --- the chain over a recording -------------------------------------------------------


@dataclass(frozen=True)
class ChainFrame:
    """The LiDAR chain's result on one recorded frame, scored against its ground truth."""

    index: int
    stages: dict[str, int]
    ms: dict[str, float]
    boxes: list[Box3D]
    gt: list[Box3D]
    eval: FrameEval


def ignore_mask(gt_points: Sequence[int] | None, min_gt_points: int) -> list[bool] | None:
    """Ground-truth objects to ignore: those hit by fewer than ``min_gt_points`` rays."""
    if gt_points is None:
        return None
    return [int(n) < min_gt_points for n in gt_points]


def evaluate_chain(
    recording,
    pre,
    clu,
    frames: Sequence[int] | None = None,
    iou_threshold: float = 0.3,
    min_gt_points: int = 10,
    progress: bool = False,
) -> tuple[list[ChainFrame], dict]:
    """Run the deployed LiDAR chain on recorded frames and score it.

    Parameters
    ----------
    recording : workbench.io.recording.Recording
        Frames with ground truth.
    pre, clu : PclPreprocessingParams, ClusteringParams
        The node parameters.
    frames : sequence of int, optional
        Frame indices (default: all).
    iou_threshold : float
        BEV IoU for a match.
    min_gt_points : int
        Objects hit by fewer raw points are ignored (neither found nor missed).

    Returns
    -------
    frames : list of ChainFrame
    summary : dict
        :func:`summarize` figures plus ``frames`` and ``ms`` (median per stage).
    """
    from tqdm.auto import tqdm

    from .pipeline import run_lidar_chain

    idx = list(range(len(recording))) if frames is None else list(frames)
    out = []
    for i in tqdm(idx, desc="lidar chain", disable=not progress, unit="frame"):
        res = run_lidar_chain(recording.cloud(i), pre, clu)
        gt = recording.ground_truth(i)
        boxes = res.clusters.boxes
        ev = evaluate_frame(boxes, gt, iou_threshold,
                            ignore_mask(recording.gt_points(i), min_gt_points))
        ms = {**res.pre.ms, **res.clusters.ms}
        out.append(ChainFrame(i, dict(res.pre.stages), ms, list(boxes), gt, ev))
    summary = summarize([f.eval for f in out])
    summary["frames"] = len(out)
    keys = dict.fromkeys(k for f in out for k in f.ms)  # stage order, first seen first
    summary["ms"] = {k: float(np.median([f.ms[k] for f in out if k in f.ms])) for k in keys}
    stage_keys = dict.fromkeys(k for f in out for k in f.stages)
    summary["points"] = {
        k: float(np.median([f.stages[k] for f in out if k in f.stages])) for k in stage_keys
    }
    return out, summary


def sweep_clustering(
    clouds: Sequence,
    gts: Sequence[Sequence[Box3D]],
    clu,
    key: str,
    values: Sequence,
    iou_threshold: float = 0.3,
    ignores: Sequence[Sequence[bool] | None] | None = None,
    repeat: int = 3,
    progress: bool = False,
) -> dict[str, list[float]]:
    """Sweep one clustering parameter over preprocessed frames.

    For each value, cluster and fit boxes on every cloud, and report the F1, the mean
    BEV IoU of matches and the median box-fitting time per frame (ms, the best of
    ``repeat`` runs per frame, so that a sweep is not dominated by noise).

    Returns
    -------
    dict
        ``{"value": [...], "f1": [...], "mean_iou": [...], "boxes_ms": [...], "cluster_ms": [...]}``
    """
    from dataclasses import replace

    from tqdm.auto import tqdm

    from .pipeline import cluster_and_fit

    out: dict[str, list[float]] = {
        "value": [], "f1": [], "mean_iou": [], "boxes_ms": [], "cluster_ms": []
    }
    ignores = ignores if ignores is not None else [None] * len(clouds)
    for v in tqdm(values, desc=f"sweep {key}", disable=not progress):
        params = replace(clu, **{key: v})
        evals, box_ms, clu_ms = [], [], []
        for cloud, gt, ign in zip(clouds, gts, ignores, strict=True):
            runs = [cluster_and_fit(cloud, params) for _ in range(max(repeat, 1))]
            box_ms.append(min(r.ms["boxes"] for r in runs))
            clu_ms.append(min(r.ms["cluster"] for r in runs))
            evals.append(evaluate_frame(runs[0].boxes, gt, iou_threshold, ign))
        s = summarize(evals)
        out["value"].append(v)
        out["f1"].append(s["f1"])
        out["mean_iou"].append(s["mean_iou"])
        out["boxes_ms"].append(float(np.median(box_ms)))
        out["cluster_ms"].append(float(np.median(clu_ms)))
    return out
