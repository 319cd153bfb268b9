"""2D detections as the deployed ROS 2 messages carry them.

The deployed detectors (``detectorv5_node``, the darknet ``detector_node``)
publish ``vision_msgs/Detection2DArray`` on ``preprocess/yolo_detections``;
``detection_matcher_node``, ``tracker_2d_node`` and ``viz_2d_yolo`` read it.
Per detection the message carries:

* ``results[0].hypothesis.class_id`` -- the class as a **string** (the class
  name by default; ``class_id="index"`` gives the decimal index instead),
* ``results[0].hypothesis.score`` -- the score (float64),
* ``bbox.center.position.x / .y`` -- the box centre in pixels,
  ``bbox.center.theta`` = 0,
* ``bbox.size_x / size_y`` -- the box width and height in pixels.

Nothing else of a :class:`~workbench.types.Detections2D` travels (no masks,
no model name); the header (stamp, frame id) is the image's. Centres and
sizes use the continuous pixel coordinates of ``xyxy``:
``cx = (x1 + x2) / 2``, ``size_x = x2 - x1``.
"""

from __future__ import annotations

import numpy as np

from ..errors import WorkbenchError
from ..types import Detections2D

__all__ = ["from_detection_msgs", "to_detection_msgs"]


def to_detection_msgs(
    dets: Detections2D,
    frame_id: str = "camera",
    stamp: float | None = None,
    class_id: str = "name",
) -> dict:
    """``vision_msgs/Detection2DArray`` as a dict (JSON / YAML ready).

    Parameters
    ----------
    dets : Detections2D
        Detections of one image.
    frame_id : str
        ``header.frame_id``.
    stamp : float, optional
        ``header.stamp`` in seconds (split into ``sec`` / ``nanosec``).
    class_id : {"name", "index"}
        What ``class_id`` holds: the class name or the index as a string.

    Returns
    -------
    dict
        ``{"header": {...}, "detections": [{"header", "results": [{"hypothesis":
        {"class_id", "score"}}], "bbox": {"center": {"position": {"x", "y"},
        "theta"}, "size_x", "size_y"}}]}``.
    """
    if class_id not in ("name", "index"):
        raise WorkbenchError(f"class_id: expected 'name' or 'index', got {class_id!r}")
    sec = int(np.floor(stamp)) if stamp is not None else 0
    nanosec = int(round((stamp - sec) * 1e9)) if stamp is not None else 0
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}
    ids = dets.labels if class_id == "name" else [str(int(i)) for i in dets.class_ids]
    ctr = (dets.xyxy[:, :2] + dets.xyxy[:, 2:]) / 2.0
    size = dets.xyxy[:, 2:] - dets.xyxy[:, :2]
    out = []
    for cid, s, c, wh in zip(ids, dets.scores, ctr, size, strict=True):
        out.append(
            {
                "header": dict(header),
                "results": [{"hypothesis": {"class_id": cid, "score": float(s)}}],
                "bbox": {
                    "center": {"position": {"x": float(c[0]), "y": float(c[1])}, "theta": 0.0},
                    "size_x": float(wh[0]),
                    "size_y": float(wh[1]),
                },
            }
        )
    return {"header": header, "detections": out}


def from_detection_msgs(msg: dict, names: tuple[str, ...] | list[str] = (),
                        source: str = "message") -> Detections2D:  # fmt: skip
    """Inverse of :func:`to_detection_msgs`.

    A ``class_id`` found in ``names`` gets that index; a decimal string is
    taken as the index; any other class name is appended to the names.
    """
    names = list(names)
    xyxy, scores, ids = [], [], []
    for i, d in enumerate(msg.get("detections", [])):
        try:
            hyp = d["results"][0]["hypothesis"]
            pos = d["bbox"]["center"]["position"]
            cx, cy = float(pos["x"]), float(pos["y"])
            w, h = float(d["bbox"]["size_x"]), float(d["bbox"]["size_y"])
            cid, score = str(hyp["class_id"]), float(hyp["score"])
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise WorkbenchError(f"detections[{i}]: not a vision_msgs Detection2D ({exc!r})") from None
        if cid in names:
            k = names.index(cid)
        elif cid.isdigit():
            k = int(cid)
        else:
            names.append(cid)
            k = len(names) - 1
        xyxy.append([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
        scores.append(score)
        ids.append(k)
    if ids and max(ids) >= len(names):
        names.extend(str(j) for j in range(len(names), max(ids) + 1))
    return Detections2D(np.asarray(xyxy, dtype=np.float64).reshape(-1, 4), scores, ids,
                        tuple(names), None, source)  # fmt: skip
