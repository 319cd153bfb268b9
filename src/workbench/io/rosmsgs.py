"""The messages the deployed nodes publish, to and from the workbench's types.

The typestore is rosbags' ROS 2 Humble store with ``vision_msgs`` (its Humble definitions,
bundled in ``workbench/resources/msg``) and any ``.msg`` files a user points to
(:func:`typestore`): a deployment with its own message package registers it from its
``<package>/msg/*.msg`` folder.

Encoders build what each node publishes (SEMANTICS.md):

* :func:`pointcloud2_msg`: x y z float32 (the preprocessing node publishes ``PointXYZ``).
* :func:`detection3d_array_msg`: ``clustering_node`` (hypotheses ``[("Unknown", 0),
  ("Distance", -|centre|)]``, ``id`` the box's index), ``detection_matcher_node`` (the
  matched class and score in place of ``"Unknown"``) and the 3D trackers (``id`` the track).
* :func:`detection2d_array_msg`: ``projection_node`` (centre the projected 3D centre, size
  the integer rectangle; no hypotheses: the node does not copy them), the detector and the 2D
  tracker (``id`` the track).
* :func:`parameter_event_msg`: ``/parameter_events`` as a node announces its parameters.

Decoders give plain arrays (:func:`boxes_from_detection3d_array`,
:func:`boxes_from_detection2d_array`, :func:`params_from_parameter_event`,
:func:`occupancy_from_grid`), so a deployed message and the workbench's output encoded the
same way are compared field by field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WorkbenchError

__all__ = [
    "DETECTION2D_ARRAY", "DETECTION3D_ARRAY", "OCCUPANCY_GRID", "PARAMETER_EVENT",
    "Boxes2D", "Boxes3D", "MsgTypeError", "boxes_from_detection2d_array",
    "boxes_from_detection3d_array", "detection2d_array_msg", "detection3d_array_msg",
    "occupancy_from_grid", "occupancy_grid_msg", "parameter_event_msg",
    "params_from_parameter_event", "pointcloud2_msg", "typestore",
]

DETECTION3D_ARRAY = "vision_msgs/msg/Detection3DArray"
DETECTION2D_ARRAY = "vision_msgs/msg/Detection2DArray"
PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
_NS = 1_000_000_000
_BUNDLED = Path(__file__).resolve().parent.parent / "resources" / "msg"


class MsgTypeError(WorkbenchError):
    """A message type the typestore does not know, or a ``.msg`` folder that does not parse."""


def _msg_files(folder: Path) -> list[tuple[str, Path]]:
    """``(type name, file)`` of every ``<pkg>/msg/<Name>.msg`` under ``folder``."""
    out = []
    for f in sorted(folder.rglob("*.msg")):
        if f.parent.name != "msg":
            raise MsgTypeError(f"{f}: a .msg file must sit in <package>/msg/ (the package "
                               "name is read from the folder)")
        out.append((f"{f.parent.parent.name}/msg/{f.stem}", f))
    return out


def typestore(msg_dirs: Iterable[str | os.PathLike] = ()):
    """rosbags' ROS 2 Humble typestore with ``vision_msgs`` and the ``.msg`` files of
    ``msg_dirs`` (each a folder holding ``<package>/msg/*.msg``) registered.

    Raises
    ------
    MsgTypeError
        A folder that does not exist or a definition that does not parse (named).
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    folders = [_BUNDLED, *(Path(d) for d in msg_dirs)]
    types: dict = {}
    for folder in folders:
        if not folder.is_dir():
            raise MsgTypeError(f"--msg-dir: {folder} is not a folder (give the folder that "
                               "holds <package>/msg/*.msg)")
        for name, f in _msg_files(folder):
            try:
                types.update(get_types_from_msg(f.read_text(encoding="utf-8"), name))
            except Exception as exc:  # rosbags' parser errors
                raise MsgTypeError(f"{f}: not a .msg definition rosbags can read "
                                   f"({type(exc).__name__}: {exc})") from None
    try:
        ts.register(types)
    except Exception as exc:  # a type that refers to one nobody defined
        raise MsgTypeError(f"the .msg definitions do not register ({type(exc).__name__}: "
                           f"{exc}); give the folders of every package they use") from None
    return ts


# --------------------------------------------------------------------------- encoders
def _header(ts, stamp_ns: int, frame_id: str):
    t = ts.types
    sec, nsec = divmod(int(stamp_ns), _NS)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                     frame_id=frame_id)


def pointcloud2_msg(ts, xyz: np.ndarray, stamp_ns: int, frame_id: str):
    """A ``sensor_msgs/PointCloud2`` of x y z float32 (dense, little endian)."""
    t = ts.types
    pts = np.ascontiguousarray(np.asarray(xyz, dtype="<f4").reshape(-1, 3))
    fields = [t["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1)
              for i, n in enumerate("xyz")]
    return t["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, stamp_ns, frame_id), height=1, width=len(pts), fields=fields,
        is_bigendian=False, point_step=12, row_step=12 * len(pts),
        data=np.frombuffer(pts.tobytes(), dtype=np.uint8), is_dense=True)


def _quat_z(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def _hyp(ts, class_id: str, score: float):
    t = ts.types
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=t["geometry_msgs/msg/Quaternion"](
                                             x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36))
    return t["vision_msgs/msg/ObjectHypothesisWithPose"](
        hypothesis=t["vision_msgs/msg/ObjectHypothesis"](class_id=str(class_id),
                                                         score=float(score)), pose=pose)


def detection3d_array_msg(ts, rows: Sequence[Mapping[str, Any]], stamp_ns: int, frame_id: str):
    """A ``vision_msgs/Detection3DArray``; each row ``{"center", "size", "yaw",
    "hypotheses": [(class_id, score), ...], "id"}``."""
    t = ts.types
    dets = []
    for r in rows:
        c = [float(v) for v in r["center"]]
        s = [float(v) for v in r["size"]]
        qx, qy, qz, qw = _quat_z(float(r.get("yaw", 0.0)))
        bbox = t["vision_msgs/msg/BoundingBox3D"](
            center=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=c[0], y=c[1], z=c[2]),
                orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)),
            size=t["geometry_msgs/msg/Vector3"](x=s[0], y=s[1], z=s[2]))
        dets.append(t["vision_msgs/msg/Detection3D"](
            header=_header(ts, stamp_ns, frame_id),
            results=[_hyp(ts, cid, sc) for cid, sc in r.get("hypotheses", ())], bbox=bbox,
            id=str(r.get("id", ""))))
    return t["vision_msgs/msg/Detection3DArray"](header=_header(ts, stamp_ns, frame_id),
                                                 detections=dets)


def detection2d_array_msg(ts, rows: Sequence[Mapping[str, Any]], stamp_ns: int, frame_id: str):
    """A ``vision_msgs/Detection2DArray``; each row ``{"center": (u, v), "size": (w, h),
    "hypotheses": [(class_id, score), ...], "id"}``."""
    t = ts.types
    dets = []
    for r in rows:
        u, v = (float(x) for x in r["center"])
        w, h = (float(x) for x in r["size"])
        bbox = t["vision_msgs/msg/BoundingBox2D"](
            center=t["vision_msgs/msg/Pose2D"](position=t["vision_msgs/msg/Point2D"](x=u, y=v),
                                               theta=0.0), size_x=w, size_y=h)
        dets.append(t["vision_msgs/msg/Detection2D"](
            header=_header(ts, stamp_ns, frame_id),
            results=[_hyp(ts, cid, sc) for cid, sc in r.get("hypotheses", ())], bbox=bbox,
            id=str(r.get("id", ""))))
    return t["vision_msgs/msg/Detection2DArray"](header=_header(ts, stamp_ns, frame_id),
                                                 detections=dets)


def _param_value(ts, v):
    P = ts.types["rcl_interfaces/msg/ParameterValue"]
    kw = dict(type=0, bool_value=False, integer_value=0, double_value=0.0, string_value="",
              byte_array_value=np.zeros(0, np.uint8), bool_array_value=np.zeros(0, bool),
              integer_array_value=np.zeros(0, np.int64), double_array_value=np.zeros(0),
              string_array_value=[])
    if isinstance(v, bool):
        kw.update(type=1, bool_value=v)
    elif isinstance(v, int):
        kw.update(type=2, integer_value=v)
    elif isinstance(v, float):
        kw.update(type=3, double_value=v)
    elif isinstance(v, str):
        kw.update(type=4, string_value=v)
    elif isinstance(v, (list, tuple)) and all(isinstance(x, bool) for x in v) and v:
        kw.update(type=6, bool_array_value=np.array(v, bool))
    elif isinstance(v, (list, tuple)) and all(isinstance(x, int) for x in v) and v:
        kw.update(type=7, integer_array_value=np.array(v, np.int64))
    elif isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v):
        kw.update(type=8, double_array_value=np.array(v, float))
    elif isinstance(v, (list, tuple)):
        kw.update(type=9, string_array_value=[str(x) for x in v])
    else:
        raise WorkbenchError(f"parameter value {v!r}: not a ROS parameter type")
    return P(**kw)


def parameter_event_msg(ts, node: str, values: Mapping[str, Any], stamp_ns: int, *,
                        changed: bool = False):
    """``rcl_interfaces/ParameterEvent`` of ``node`` (``/ns/name``): ``values`` as new
    parameters (a node starting) or, ``changed``, as changed ones (``ros2 param set``)."""
    t = ts.types
    sec, nsec = divmod(int(stamp_ns), _NS)
    params = [t["rcl_interfaces/msg/Parameter"](name=k, value=_param_value(ts, v))
              for k, v in values.items()]
    return t[PARAMETER_EVENT](
        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), node=node,
        new_parameters=[] if changed else params, changed_parameters=params if changed else [],
        deleted_parameters=[])


def occupancy_grid_msg(ts, grid, stamp_ns: int, frame_id: str = "map"):
    """A ``nav_msgs/OccupancyGrid`` of an :class:`~workbench.io.maps.OccupancyMap`."""
    t = ts.types
    ox, oy, oyaw = (float(v) for v in grid.origin)
    qx, qy, qz, qw = _quat_z(oyaw)
    info = t["nav_msgs/msg/MapMetaData"](
        map_load_time=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
        resolution=float(grid.resolution), width=grid.width, height=grid.height,
        origin=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=ox, y=oy, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))
    return t[OCCUPANCY_GRID](header=_header(ts, stamp_ns, frame_id), info=info,
                             data=np.ascontiguousarray(grid.data, dtype=np.int8).reshape(-1))


# --------------------------------------------------------------------------- decoders
def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def _yaw(q) -> float:
    """The rotation about z of a quaternion as stored (not normalised first: a deployed
    message with an invalid quaternion decodes the same on both sides)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


@dataclass
class Boxes3D:
    """The boxes of one ``Detection3DArray``.

    Attributes
    ----------
    stamp_ns : int
    frame_id : str
    center, size : (N, 3) float64 ndarray
    yaw : (N,) float64 ndarray
    label : list of str
        The first hypothesis' class (``""`` when none).
    score : (N,) float64 ndarray
        The first hypothesis' score.
    ids : list of str
        ``id`` (the deployed nodes' tracking id).
    """

    stamp_ns: int
    frame_id: str
    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    label: list[str]
    score: np.ndarray
    ids: list[str]

    def __len__(self) -> int:
        return len(self.label)


@dataclass
class Boxes2D:
    """The boxes of one ``Detection2DArray`` (centre and size as published; ``xyxy`` the
    rectangle ``centre -+ size / 2``)."""

    stamp_ns: int
    frame_id: str
    center: np.ndarray
    size: np.ndarray
    label: list[str]
    score: np.ndarray
    ids: list[str]

    def __len__(self) -> int:
        return len(self.label)

    @property
    def xyxy(self) -> np.ndarray:
        return np.hstack([self.center - self.size / 2, self.center + self.size / 2])


def _first_hyp(d) -> tuple[str, float]:
    if not len(d.results):
        return "", 0.0
    h = d.results[0].hypothesis
    return str(h.class_id), float(h.score)


def boxes_from_detection3d_array(msg) -> Boxes3D:
    dets = list(msg.detections)
    n = len(dets)
    c = np.array([[d.bbox.center.position.x, d.bbox.center.position.y,
                   d.bbox.center.position.z] for d in dets], float).reshape(n, 3)
    s = np.array([[d.bbox.size.x, d.bbox.size.y, d.bbox.size.z] for d in dets],
                 float).reshape(n, 3)
    yaw = np.array([_yaw(d.bbox.center.orientation) for d in dets], float).reshape(n)
    hyps = [_first_hyp(d) for d in dets]
    return Boxes3D(_stamp_ns(msg.header), str(msg.header.frame_id), c, s, yaw,
                   [h[0] for h in hyps], np.array([h[1] for h in hyps], float).reshape(n),
                   [str(d.id) for d in dets])


def boxes_from_detection2d_array(msg) -> Boxes2D:
    dets = list(msg.detections)
    n = len(dets)
    c = np.array([[d.bbox.center.position.x, d.bbox.center.position.y] for d in dets],
                 float).reshape(n, 2)
    s = np.array([[d.bbox.size_x, d.bbox.size_y] for d in dets], float).reshape(n, 2)
    hyps = [_first_hyp(d) for d in dets]
    return Boxes2D(_stamp_ns(msg.header), str(msg.header.frame_id), c, s,
                   [h[0] for h in hyps], np.array([h[1] for h in hyps], float).reshape(n),
                   [str(d.id) for d in dets])


def _value(v) -> Any:
    kind = int(v.type)
    if kind == 1:
        return bool(v.bool_value)
    if kind == 2:
        return int(v.integer_value)
    if kind == 3:
        return float(v.double_value)
    if kind == 4:
        return str(v.string_value)
    if kind == 6:
        return [bool(x) for x in v.bool_array_value]
    if kind == 7:
        return [int(x) for x in v.integer_array_value]
    if kind == 8:
        return [float(x) for x in v.double_array_value]
    if kind == 9:
        return [str(x) for x in v.string_array_value]
    return None  # not set / byte array


def params_from_parameter_event(msg) -> tuple[str, dict[str, Any]]:
    """``(node, {name: value})`` of the new and changed parameters of one event."""
    out = {}
    for p in [*msg.new_parameters, *msg.changed_parameters]:
        out[str(p.name)] = _value(p.value)
    return str(msg.node), out


def occupancy_from_grid(msg, source: str = ""):
    """A ``nav_msgs/OccupancyGrid`` as an :class:`~workbench.io.maps.OccupancyMap` (its
    origin's yaw read from the quaternion)."""
    from .maps import OccupancyMap

    info = msg.info
    data = np.asarray(msg.data, dtype=np.int8)
    if data.size != int(info.width) * int(info.height):
        raise WorkbenchError(f"{source}: OccupancyGrid holds {data.size} cells, its info "
                             f"says {info.width} x {info.height}")
    o = info.origin
    return OccupancyMap(data.reshape(int(info.height), int(info.width)),
                        float(info.resolution),
                        np.array([o.position.x, o.position.y, _yaw(o.orientation)]),
                        source=source)
