"""One deployed message against the workbench's, field by field, with a stated tolerance.

The tolerance rule (:class:`Tolerance`): what the robot publishes went through float32 (the
clouds are float32 ``PointXYZ``; PCL computes centroids and boxes in float32) and the
workbench computes in float64, so two values are the same when they differ by less than
float32 round-off can make them differ, and far less than anything a user tunes:

* a point has a partner in the other cloud within ``point_abs + point_rel * |p|`` (1 um +
  8 float32 ulps of its range: 8 * 2**-23 = 9.5e-7 of it, where rounding one coordinate moves
  it by at most 2**-24 of its value);
* box centres and sizes agree within ``box_abs + box_rel * |value|`` per axis (0.1 mm +
  8 float32 ulps), the yaw within ``yaw_rad`` (1e-4 rad, 0.006 degrees; taken modulo 2 pi);
* 2D boxes within ``pixel`` (0.01 px: the deployed rectangles are whole pixels, their
  centre a projected float);
* scores within ``score`` (1e-6); labels and counts exactly.

Boxes are paired one to one by their centres (the optimal assignment within ``pair_m``);
a box left without a partner is a box only one side published.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..assign import gated_assignment

__all__ = ["F32_ULP", "Tolerance", "compare_boxes", "compare_clouds", "pair_boxes"]

#: float32's unit roundoff relative to a value (2**-23: one ulp at 1.0).
F32_ULP = 2.0 ** -23


@dataclass(frozen=True)
class Tolerance:
    """How far apart two values may be and still be the same (module docstring)."""

    point_abs: float = 1e-6
    point_rel: float = 8 * F32_ULP
    box_abs: float = 1e-4
    box_rel: float = 8 * F32_ULP
    yaw_rad: float = 1e-4
    pixel: float = 1e-2
    score: float = 1e-6
    pair_m: float = 0.5
    pair_px: float = 20.0

    def to_dict(self) -> dict:
        return asdict(self)


def compare_clouds(a: np.ndarray, b: np.ndarray, tol: Tolerance) -> dict:
    """Points of ``a`` (deployed) without a partner in ``b`` (workbench) and the reverse.

    Returns ``{"n": (len a, len b), "only_deployed": (k, 3) array, "only_workbench": (m, 3)}``.
    """
    from scipy.spatial import cKDTree

    a = np.asarray(a, float).reshape(-1, 3)
    b = np.asarray(b, float).reshape(-1, 3)

    def unmatched(p, q):
        if not len(p):
            return p
        if not len(q):
            return p
        d, _ = cKDTree(q).query(p, k=1)
        r = tol.point_abs + tol.point_rel * np.linalg.norm(p, axis=1)
        return p[~(d <= r)]

    return {"n": (len(a), len(b)), "only_deployed": unmatched(a, b),
            "only_workbench": unmatched(b, a)}


def pair_boxes(ca: np.ndarray, cb: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """One-to-one pairs of centres ``ca`` (N, d) and ``cb`` (M, d) nearer than ``gate``,
    the summed distance smallest."""
    ca = np.asarray(ca, float)
    cb = np.asarray(cb, float)
    if not len(ca) or not len(cb):
        return []
    d = np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=2)
    return gated_assignment(d, d <= gate)


def _close(a, b, abs_tol, rel_tol) -> np.ndarray:
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return np.abs(a - b) <= abs_tol + rel_tol * np.maximum(np.abs(a), np.abs(b))


def _wrap(x: float) -> float:
    return (x + math.pi) % (2 * math.pi) - math.pi


def compare_boxes(d, w, tol: Tolerance, *, two_d: bool = False, labels: bool = True) -> list[dict]:
    """The differences between a deployed and a workbench message of boxes
    (:class:`~workbench.io.rosmsgs.Boxes3D` or ``Boxes2D``), one dict per difference:

    ``{"kind": "count" | "only_deployed" | "only_workbench" | "center" | "size" | "yaw" |
    "label" | "score", "deployed": index, "workbench": index, "delta": float, ...}``.
    """
    out: list[dict] = []
    gate = tol.pair_px if two_d else tol.pair_m
    pairs = pair_boxes(d.center, w.center, gate)
    if len(d) != len(w):
        out.append({"kind": "count", "deployed": len(d), "workbench": len(w)})
    seen_d = {i for i, _ in pairs}
    seen_w = {j for _, j in pairs}
    for i in range(len(d)):
        if i not in seen_d:
            out.append({"kind": "only_deployed", "deployed": i,
                        "center": [round(float(v), 4) for v in d.center[i]]})
    for j in range(len(w)):
        if j not in seen_w:
            out.append({"kind": "only_workbench", "workbench": j,
                        "center": [round(float(v), 4) for v in w.center[j]]})
    for i, j in pairs:
        base = {"deployed": int(i), "workbench": int(j)}
        if two_d:
            for key in ("center", "size"):
                delta = float(np.abs(getattr(d, key)[i] - getattr(w, key)[j]).max())
                if delta > tol.pixel:
                    out.append({"kind": key, **base, "delta": delta, "unit": "px"})
        else:
            for key in ("center", "size"):
                a, b = getattr(d, key)[i], getattr(w, key)[j]
                if not _close(a, b, tol.box_abs, tol.box_rel).all():
                    out.append({"kind": key, **base, "delta": float(np.abs(a - b).max()),
                                "unit": "m"})
            dy = abs(_wrap(float(d.yaw[i]) - float(w.yaw[j])))
            if dy > tol.yaw_rad:
                out.append({"kind": "yaw", **base, "delta": dy, "unit": "rad",
                            "deployed_deg": round(math.degrees(float(d.yaw[i])), 3),
                            "workbench_deg": round(math.degrees(float(w.yaw[j])), 3)})
        if labels and d.label[i] != w.label[j]:
            out.append({"kind": "label", **base, "deployed_label": d.label[i],
                        "workbench_label": w.label[j]})
        if labels and abs(float(d.score[i]) - float(w.score[j])) > tol.score:
            out.append({"kind": "score", **base,
                        "delta": abs(float(d.score[i]) - float(w.score[j]))})
    return out
