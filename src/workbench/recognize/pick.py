"""Recognition and pick poses: every cluster labelled, the pick list answered.

:func:`recognize_objects` runs the chain (:func:`~.chain.segment_tabletop`), the features
(:func:`~.features.extract_features`) and the classifier on every cluster and gives each
object its centroid (the seed's pick position) and oriented box (rotation about z, frame of
the cloud). :func:`answer_pick_list` answers a pick list with the seed project's output YAML::

    object_list:
    - test_scene_num: 1
      arm_name: right
      object_name: biscuits
      pick_pose: {position: {x, y, z}, orientation: {x, y, z, w}}
      place_pose: {position: {x, y, z}, orientation: {x, y, z, w}}

The arm is the dropbox whose ``group`` is the object's (``green`` -> ``right``, ``red`` ->
``left`` in the seed); the place pose is that dropbox's ``position``. The pick orientation is
the box's yaw as a quaternion about z (the seed leaves it zero).

Files (the seed's): a pick list ``object_list: [{name, group}]`` and a dropbox file
``dropbox: [{name, group, position: [x, y, z]}]``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_text
from ..io.yamlfile import load_yaml
from ..types import Box3D, Cloud
from .chain import TabletopError, TabletopParams, TabletopSegmentation, segment_tabletop
from .features import extract_features_many
from .model import TabletopModel

__all__ = [
    "Dropbox",
    "PickItem",
    "PickListAnswer",
    "RecognizedObject",
    "Recognition",
    "answer_pick_list",
    "pick_answer_yaml",
    "read_dropbox",
    "read_pick_list",
    "recognize_objects",
    "score_recognition",
    "write_pick_answer",
]


@dataclass(frozen=True, eq=False)
class RecognizedObject:
    """One labelled cluster.

    Attributes
    ----------
    label : str
    score : float
        The SVM's decision value for ``label``.
    centroid : (3,) ndarray
        Mean of the cluster's points (the pick position), frame of the cloud.
    box : Box3D
        Minimum-area oriented box (yaw about z), labelled.
    cloud : Cloud
        The cluster's points with colours.
    """

    label: str
    score: float
    centroid: np.ndarray
    box: Box3D
    cloud: Cloud

    def to_dict(self) -> dict:
        """JSON-ready representation (without the points)."""
        return {"label": self.label, "score": float(self.score),
                "centroid": [float(v) for v in self.centroid], "box": self.box.to_dict(),
                "n_points": len(self.cloud)}


@dataclass(frozen=True, eq=False)
class Recognition:
    """The chain's result and the labelled objects, largest cluster first."""

    segmentation: TabletopSegmentation
    objects: list[RecognizedObject]

    @property
    def labels(self) -> list[str]:
        """Label of every object."""
        return [o.label for o in self.objects]


def _feature_settings(model: TabletopModel, p: TabletopParams) -> dict:
    f = model.features
    return {"using_hsv": bool(f.get("using_hsv", p.using_hsv)), "bins": int(f.get("bins", p.bins)),
            "normal_radius": float(f.get("normal_radius", p.normal_radius))}


def recognize_objects(
    cloud: Cloud,
    model: TabletopModel,
    params: TabletopParams | None = None,
    *,
    fit: str = "min_area",
    dense_centroid: bool = True,
    min_height: float = 0.004,
) -> Recognition:
    """Segment ``cloud``, label every cluster with ``model`` and give it a pick pose.

    Parameters
    ----------
    cloud : Cloud
        An XYZRGB tabletop cloud (frame of ``params``; default the world frame, z up).
    model : TabletopModel
        The classifier; its stored feature settings win over ``params``' (the features must
        be the ones it was trained on).
    params : TabletopParams, optional
    fit : str
        Box fit of :func:`~workbench.lidar.fit_box` (``min_area``, ``pca``, ``aabb``...).
    dense_centroid : bool
        Centroid and box from the cluster's full-resolution points
        (:meth:`~.chain.TabletopSegmentation.dense_clusters`), else from its voxels (the
        seed's ``np.mean`` of the cluster).
    min_height : float
        Metres above the table plane a dense point must be (``dense_centroid``).

    Returns
    -------
    Recognition
    """
    from ..lidar import fit_box

    p = params or TabletopParams()
    seg = segment_tabletop(cloud, p)
    settings = _feature_settings(model, p)
    clouds = seg.cluster_clouds()
    feats = extract_features_many(clouds, **settings)  # the clouds' normals share the threads
    labels, scores = model.predict(feats) if clouds else ([], np.zeros(0))
    dense = seg.dense_clusters(min_height) if dense_centroid else [()] * len(clouds)
    objects = []
    for c, idx, lab, s in zip(clouds, dense, labels, scores, strict=True):
        pts = seg.dense.points[idx] if len(idx) else c.points
        pts = pts.astype(np.float64)
        box = fit_box(pts, fit=fit, frame=cloud.frame)
        box = Box3D(center=box.center, size=box.size, yaw=box.yaw, label=lab, score=float(s),
                    frame=cloud.frame)
        objects.append(RecognizedObject(label=lab, score=float(s), centroid=pts.mean(axis=0),
                                        box=box, cloud=c))
    return Recognition(segmentation=seg, objects=objects)


def score_recognition(
    objects: list[RecognizedObject] | Recognition,
    truth: list,
    *,
    max_distance: float = 0.05,
    centroid: str = "visible_centroid",
) -> dict:
    """Recognised objects against the truth: labels right and pick-position errors.

    Clusters and true objects are paired by their centroids (Hungarian, pairs farther than
    ``max_distance`` dropped).

    Parameters
    ----------
    objects : list of RecognizedObject or Recognition
    truth : list
        True objects with ``name`` and ``visible_centroid`` (3,) (the generator's
        ``TruthObject``; NaN centroid: unseen, skipped).
    max_distance : float
        Metres.
    centroid : str
        Attribute of the true objects to compare the pick position with
        (``visible_centroid``; the generator also gives ``pixel_centroid``).

    Returns
    -------
    dict
        ``objects`` (one row per true object: ``name``, ``label`` or None, ``error`` m or
        None), ``recognised`` (true objects paired with the right label), ``n_truth``,
        ``accuracy``, ``max_error`` (m, over the paired objects) and ``extra`` (clusters
        paired with no object).
    """
    from scipy.optimize import linear_sum_assignment

    objs = list(objects.objects if isinstance(objects, Recognition) else objects)
    seen = [t for t in truth if np.all(np.isfinite(getattr(t, centroid)))]
    rows = [{"name": t.name, "label": None, "error": None} for t in seen]
    if objs and seen:
        a = np.array([o.centroid for o in objs])
        b = np.array([getattr(t, centroid) for t in seen], dtype=np.float64)
        cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
        ri, ci = linear_sum_assignment(cost)
        paired = set()
        for i, j in zip(ri, ci, strict=True):
            if cost[i, j] <= max_distance:
                rows[j]["label"], rows[j]["error"] = objs[i].label, float(cost[i, j])
                paired.add(int(i))
        extra = len(objs) - len(paired)
    else:
        extra = len(objs)
    right = sum(r["label"] == r["name"] for r in rows)
    errors = [r["error"] for r in rows if r["error"] is not None]
    return {"objects": rows, "recognised": right, "n_truth": len(rows),
            "accuracy": right / len(rows) if rows else 1.0,
            "max_error": max(errors) if errors else None, "extra": extra}


# ------------------------------------------------------------------------------ pick list


@dataclass(frozen=True)
class PickItem:
    """One entry of a pick list: the object and the group (dropbox colour) it goes to."""

    name: str
    group: str


@dataclass(frozen=True)
class Dropbox:
    """One dropbox: the arm that serves it, its group and the place position."""

    name: str
    group: str
    position: tuple[float, float, float]


def _entries(doc: object, key: str, path: object, fields: tuple[str, ...]) -> list[dict]:
    if not isinstance(doc, dict) or not isinstance(doc.get(key), list):
        raise TabletopError(f"{path}: expected a mapping with a list {key!r} "
                            f"(entries with {', '.join(fields)})")
    out = []
    for i, e in enumerate(doc[key]):
        if not isinstance(e, dict) or any(f not in e for f in fields):
            raise TabletopError(f"{path}: {key}[{i}]: expected keys {', '.join(fields)}, got "
                                f"{e!r}")
        out.append(e)
    return out


def read_pick_list(path: str | os.PathLike) -> list[PickItem]:
    """Read a seed pick list (``object_list: [{name, group}]``)."""
    doc = load_yaml(path, "pick list", TabletopError)
    return [PickItem(str(e["name"]), str(e["group"]))
            for e in _entries(doc, "object_list", path, ("name", "group"))]


def read_dropbox(path: str | os.PathLike) -> list[Dropbox]:
    """Read a seed dropbox file (``dropbox: [{name, group, position: [x, y, z]}]``)."""
    doc = load_yaml(path, "dropbox", TabletopError)
    out = []
    for i, e in enumerate(_entries(doc, "dropbox", path, ("name", "group", "position"))):
        pos = e["position"]
        if not (isinstance(pos, list) and len(pos) == 3
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pos)):
            raise TabletopError(f"{path}: dropbox[{i}].position: expected [x, y, z] in metres, "
                                f"got {pos!r}")
        out.append(Dropbox(str(e["name"]), str(e["group"]), tuple(float(v) for v in pos)))
    return out


@dataclass(frozen=True)
class PickListAnswer:
    """The answer to a pick list.

    Attributes
    ----------
    entries : list of dict
        The seed's ``object_list`` entries, in pick-list order, for the objects found.
    missing : list of str
        Pick-list objects no cluster was recognised as.
    """

    entries: list[dict]
    missing: list[str]

    def to_dict(self) -> dict:
        """``{"object_list": entries}`` (the seed's output YAML document)."""
        return {"object_list": self.entries}


def _pose(position: np.ndarray | tuple, yaw: float = 0.0) -> dict:
    x, y, z = (float(v) for v in position)
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def answer_pick_list(
    objects: list[RecognizedObject] | Recognition,
    pick_list: list[PickItem],
    dropboxes: list[Dropbox],
    *,
    test_scene_num: int = 1,
    known: tuple[str, ...] | None = None,
) -> PickListAnswer:
    """Answer a pick list with the recognised objects (the seed's ``pr2_mover``).

    Each pick-list object takes the best-scoring unused cluster with its label.

    Parameters
    ----------
    objects : list of RecognizedObject or Recognition
    pick_list : list of PickItem
    dropboxes : list of Dropbox
        Must have one dropbox per group the pick list uses.
    test_scene_num : int
        The scene number written in every entry (1, 2 or 3 in the seed).
    known : tuple of str, optional
        Object names the classifier knows (``model.classes``): a pick list naming another
        object is refused.

    Raises
    ------
    TabletopError
        A pick list naming an object the model does not know, or a group without a dropbox.
    """
    objs = list(objects.objects if isinstance(objects, Recognition) else objects)
    boxes = {d.group: d for d in dropboxes}
    problems = []
    for item in pick_list:
        if known is not None and item.name not in known:
            problems.append(f"pick list names unknown object {item.name!r} (the model knows "
                            f"{', '.join(known)})")
        if item.group not in boxes:
            problems.append(f"pick list object {item.name!r}: no dropbox for group "
                            f"{item.group!r} (dropboxes: {', '.join(sorted(boxes)) or 'none'})")
    if problems:
        raise TabletopError("; ".join(problems))
    used: set[int] = set()
    entries, missing = [], []
    for item in pick_list:
        cand = [i for i, o in enumerate(objs) if o.label == item.name and i not in used]
        if not cand:
            missing.append(item.name)
            continue
        best = max(cand, key=lambda i: objs[i].score)
        used.add(best)
        o, box = objs[best], boxes[item.group]
        entries.append({"test_scene_num": int(test_scene_num), "arm_name": box.name,
                        "object_name": item.name, "pick_pose": _pose(o.centroid, o.box.yaw),
                        "place_pose": _pose(box.position)})
    return PickListAnswer(entries=entries, missing=missing)


def pick_answer_yaml(answer: PickListAnswer) -> str:
    """The answer as the seed's output YAML text."""
    import io

    from ruamel.yaml import YAML

    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = False
    buf = io.StringIO()
    yaml.dump(answer.to_dict(), buf)
    return buf.getvalue()


def write_pick_answer(path: str | os.PathLike, answer: PickListAnswer) -> Path:
    """Write the answer YAML atomically (``output_1.yaml`` in the seed)."""
    return atomic_write_text(path, pick_answer_yaml(answer))
