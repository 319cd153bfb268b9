"""What each node of a graph run publishes, as the deployed node would, and a bag of it.

:func:`node_rows` turns one output of a node into the rows of its message (SEMANTICS.md):
the clustering node's boxes with hypotheses ``[("Unknown", 0), ("Distance", -|centre|)]`` and
``id`` the box's index; the matcher's boxes with the matched class and score in place of
``"Unknown"``; the projection node's rectangles without hypotheses (the node does not copy
them); the trackers' tracks with ``id`` the track id. :func:`bag_messages` lists every message
of a run (and, with ``inputs``, the sensor data it ran on: clouds, images, camera info, TF,
the map and the nodes' parameters on ``/parameter_events``) under the topics the params file
names, and :func:`write_bag` writes them as a ROS 2 bag (sqlite3 or mcap) a user opens in
RViz or Foxglove beside the robot's.

Topics: a relative topic (``detection/detections_clusters``) is resolved under the robot
namespace (``/loki_1/detection/detections_clusters``), as a node in that namespace publishes
it; an absolute one (``/livox/lidar``) is kept.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WorkbenchError
from ..io.atomic import OutputError

__all__ = ["LATENCY_NS", "NODE_TYPES", "bag_messages", "node_rows", "node_stamp",
           "output_topic", "resolve_topic", "write_bag", "write_messages"]

#: The message type each role publishes.
NODE_TYPES = {
    "preprocess": "sensor_msgs/msg/PointCloud2",
    "cluster": "vision_msgs/msg/Detection3DArray",
    "map_lookup": "vision_msgs/msg/Detection3DArray",
    "projection": "vision_msgs/msg/Detection2DArray",
    "detector": "vision_msgs/msg/Detection2DArray",
    "matcher": "vision_msgs/msg/Detection3DArray",
    "tracker_2d": "vision_msgs/msg/Detection2DArray",
    "tracker_3d_clusters": "vision_msgs/msg/Detection3DArray",
    "tracker_3d_matches": "vision_msgs/msg/Detection3DArray",
}
#: Receive time after the stamp, per hop from the sensor (ns): the bag's order follows the
#: graph's (an input before the outputs computed from it).
LATENCY_NS = 1_000_000
_DEPTH = {"preprocess": 1, "cluster": 2, "map_lookup": 3, "projection": 3, "detector": 1,
          "matcher": 4, "tracker_2d": 2, "tracker_3d_clusters": 3, "tracker_3d_matches": 5}


_TRACKED = {"tracker_3d_clusters": "cluster", "tracker_3d_matches": "matcher"}


def resolve_topic(topic: str, namespace: str) -> str:
    """``topic`` as a node in ``namespace`` resolves it (``~/`` topics are private: kept)."""
    topic = str(topic)
    if topic.startswith("/"):
        return topic
    return f"/{namespace.strip('/')}/{topic}" if namespace else f"/{topic}"


def output_topic(graph, role: str) -> str | None:
    """The resolved topic ``role`` publishes on (the preprocessing node: the cloud the
    clustering node reads, its aggregate with ``enableAgg``)."""
    if role == "preprocess":
        if "cluster" in graph.params and graph.params["preprocess"].enableAgg:
            topic = graph.params["cluster"].input_topic
        else:
            topic = graph.params["preprocess"].output_cloud_topic
    else:
        outs = graph.topics.get(role, {}).get("out", {})
        topic = next(iter(outs.values()), None)
    return None if topic is None else resolve_topic(topic, graph.namespace)


def _distance(b) -> float:
    return -float(np.linalg.norm(b.center))


def _box_rows(boxes, labelled: bool) -> list[dict]:
    rows = []
    for i, b in enumerate(boxes):
        first = (b.label, float(b.score)) if labelled and b.label != "Unknown" else \
            ("Unknown", 0.0)
        rows.append({"center": b.center, "size": b.size, "yaw": b.yaw,
                     "hypotheses": [first, ("Distance", _distance(b))], "id": i})
    return rows


def _track3d_rows(arr, labels) -> list[dict]:
    from ..track.tracker3d import CLASS_ID, SCORE, TRACK_ID, YAW

    rows = []
    for r in np.asarray(arr, float).reshape(-1, 11):
        c = int(r[CLASS_ID])
        name = labels[c] if 0 <= c < len(labels) else "Unknown"
        rows.append({"center": r[:3], "size": r[3:6], "yaw": float(r[YAW]),
                     "hypotheses": [(name, float(r[SCORE]))], "id": int(r[TRACK_ID])})
    return rows


def _rect_rows(xyxy, centre=None, hyps=None, ids=None) -> list[dict]:
    xyxy = np.asarray(xyxy, float).reshape(-1, 4)
    rows = []
    for i, b in enumerate(xyxy):
        c = (b[:2] + b[2:]) / 2 if centre is None else centre[i]
        rows.append({"center": c, "size": b[2:] - b[:2],
                     "hypotheses": [] if hyps is None else [hyps[i]],
                     "id": "" if ids is None else ids[i]})
    return rows


def node_rows(role: str, item, info: Mapping | None = None) -> list[dict] | None:
    """The rows of the message ``role`` publishes for one output ``item`` (None: the node
    publishes nothing for it: no cluster, a skipped matcher frame, no input message)."""
    info = info or {}
    if item is None:
        return None
    if role == "cluster":
        return _box_rows(item.boxes, False) if item.boxes else None
    if role == "map_lookup":
        return _box_rows(item, False)
    if role == "matcher":
        if item.skipped:
            return None
        return _box_rows(item.boxes, True)
    if role == "projection":
        ok = np.asarray(item.valid, bool)
        return _rect_rows(np.asarray(item.xyxy)[ok], np.asarray(item.centre)[ok])
    if role == "detector":
        names = list(item.names)
        hyps = [(names[int(c)] if 0 <= int(c) < len(names) else str(int(c)), float(s))
                for c, s in zip(item.class_ids, item.scores, strict=True)]
        return _rect_rows(item.xyxy, hyps=hyps)
    if role == "tracker_2d":
        from ..track.sort import CLASS_ID, SCORE, TRACK_ID

        arr = np.asarray(item, float).reshape(-1, 8)
        names = list(info.get("names", ()))
        hyps = [(names[int(r[CLASS_ID])] if 0 <= int(r[CLASS_ID]) < len(names)
                 else str(int(r[CLASS_ID])), float(r[SCORE])) for r in arr]
        return _rect_rows(arr[:, :4], hyps=hyps, ids=[int(r[TRACK_ID]) for r in arr])
    if role in ("tracker_3d_clusters", "tracker_3d_matches"):
        return _track3d_rows(item, info.get("labels", []))
    raise WorkbenchError(f"{role}: no message rows for this node")


def node_stamp(run, role: str, m: int) -> int:
    """The header stamp of output ``m`` of ``role``: the published cloud's stamp for the
    nodes downstream of the preprocessing node, the frame's for the per-frame ones."""
    out = run.outputs[run.graph.names[role]]
    if role in ("detector", "tracker_2d"):
        return int(run.source.stamp_ns(out.frames[m]))
    if role == "preprocess":
        return int(run.published[m].stamp_ns)
    return int(run.published[m].stamp_ns)


def _frame_ids(run) -> dict[str, str]:
    g = run.graph
    pre = g.params["preprocess"]
    lidar = run.source.cloud(0).frame if len(run.source) else "lidar"
    cloud_frame = pre.map_frame if run.outputs[g.names["preprocess"]].info.get("map_frame") \
        else lidar
    image = getattr(g.params.get("projection"), "output_frame", "image")
    return {"lidar": lidar, "cloud": cloud_frame, "image": image}


def _det_names(run) -> list[str]:
    det = run.outputs.get(run.graph.names.get("detector", ""))
    for d in [] if det is None else det.items:
        if d is not None and len(d.names):
            return list(d.names)
    return []


def bag_messages(run, *, inputs: bool = False, roles: Iterable[str] | None = None,
                 typestore=None) -> list[tuple[str, str, int, Any]]:
    """Every message of a :class:`~workbench.pipeline.GraphRun`, ``(topic, type, receive
    ns, message)`` in receive order.

    ``inputs``: also the data the run read (each cloud with its fields, the image paired with
    it, the camera info, ``/tf`` with the poses, ``/tf_static`` with the extrinsic, ``/map``
    and every node's parameters on ``/parameter_events`` before the first message).
    """
    from ..io import rosmsgs

    ts = typestore or rosmsgs.typestore()
    g = run.graph
    frames = _frame_ids(run)
    out: list[tuple[str, str, int, Any]] = []
    wanted = [r for r in g.nodes if g.names[r] in run.outputs] if roles is None else list(roles)
    names = _det_names(run)
    for role in wanted:
        if role not in NODE_TYPES:
            continue
        o = run.outputs[g.names[role]]
        topic = output_topic(g, role)
        ty = NODE_TYPES[role]
        items = o.info["published"] if role == "preprocess" else o.items
        info = {"labels": o.info.get("labels", []), "names": names}
        up = _TRACKED.get(role)
        fed = None
        if up is not None:  # a tracker runs (and publishes) only on a message of its input
            up_out = run.outputs[g.names[up]]
            fed = [node_rows(up, x) is not None for x in up_out.items]
        for m, item in enumerate(items):
            if fed is not None and not fed[m]:
                continue
            stamp = node_stamp(run, role, m)
            t_ns = stamp + _DEPTH[role] * LATENCY_NS
            if role == "preprocess":
                msg = rosmsgs.pointcloud2_msg(ts, item.cloud.points, stamp, frames["cloud"])
            else:
                rows = node_rows(role, item, info)
                if rows is None:
                    continue
                frame = frames["image"] if ty.endswith("2DArray") else frames["cloud"]
                enc = rosmsgs.detection2d_array_msg if ty.endswith("2DArray") else \
                    rosmsgs.detection3d_array_msg
                msg = enc(ts, rows, stamp, frame)
            out.append((topic, ty, t_ns, msg))
    if inputs:
        out += _input_messages(run, ts, frames)
    out.sort(key=lambda m: m[2])
    return out


def _input_messages(run, ts, frames) -> list:
    from ..io import rosmsgs

    g, src = run.graph, run.source
    t = ts.types
    ns = g.namespace
    out = []
    lidar_topic = resolve_topic(g.params["preprocess"].input_topic, ns)
    det = g.params.get("detector")
    image_topic = resolve_topic(getattr(det, "input_img_topic", "sensor/camera_front"), ns)
    t0 = src.stamp_ns(0) if len(src) else 0
    # the nodes' parameters, as each announces them when it starts
    for role, p in g.params.items():
        out.append(("/parameter_events", rosmsgs.PARAMETER_EVENT, t0, rosmsgs.parameter_event_msg(
            ts, f"/{ns}/{g.names[role]}", _ros_values(p), t0)))
    poses = src.poses
    for k in range(len(src)):
        stamp = src.stamp_ns(k)
        cloud = src.cloud(k)
        out.append((lidar_topic, "sensor_msgs/msg/PointCloud2", stamp, _cloud_msg(
            ts, cloud, stamp, frames["lidar"])))
        img = src.image(k)
        if img is not None:
            out.append((image_topic, "sensor_msgs/msg/Image", stamp, _image_msg(
                ts, img, stamp, frames["image"])))
        if poses is not None:
            T = poses.at(stamp)
            out.append(("/tf", "tf2_msgs/msg/TFMessage", stamp, t["tf2_msgs/msg/TFMessage"](
                transforms=[_transform(ts, T, stamp, g.params["preprocess"].map_frame,
                                       frames["lidar"])])))
    cam = src.camera(0) if len(src) else None
    if cam is not None:
        out.append((image_topic.rsplit("/", 1)[0] + "/camera_info", "sensor_msgs/msg/CameraInfo",
                    t0, _camera_info_msg(ts, cam, t0, frames["image"])))
    T = src.T_cam_lidar(0) if len(src) else None
    if T is not None:
        from ..fusion.projection import T_OPTICAL_BODY

        T_image_lidar = np.linalg.inv(T_OPTICAL_BODY) @ np.asarray(T, float)
        out.append(("/tf_static", "tf2_msgs/msg/TFMessage", t0, t["tf2_msgs/msg/TFMessage"](
            transforms=[_transform(ts, np.linalg.inv(T_image_lidar), t0, frames["lidar"],
                                   frames["image"])])))
    occ = src.occupancy
    if occ is not None:
        out.append(("/map", rosmsgs.OCCUPANCY_GRID, t0, rosmsgs.occupancy_grid_msg(
            ts, occ, t0, g.params["preprocess"].map_frame)))
    return out


def _ros_values(p) -> dict[str, Any]:
    """A node's values as ROS parameters (``agg_window`` a double, as ROS reads it)."""
    out = {}
    for k, v in p.to_dict().items():
        if v is None:
            continue
        if isinstance(v, (list, tuple)) and not v:
            continue
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def _cloud_msg(ts, cloud, stamp: int, frame: str):
    """The input cloud with every field (float32 x y z, each extra field as stored)."""
    t = ts.types
    codes = {"f4": 7, "f8": 8, "u1": 2, "i1": 1, "u2": 4, "i2": 3, "u4": 6, "i4": 5}
    cols = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    extra = dict(getattr(cloud, "fields", {}) or {})
    for name, arr in extra.items():
        a = np.asarray(arr)
        cols.append((name, a.dtype.newbyteorder("<").str))
    rec = np.zeros(len(cloud.points), dtype=cols)
    for i, axis in enumerate("xyz"):
        rec[axis] = cloud.points[:, i]
    for name, arr in extra.items():
        rec[name] = arr
    fields = []
    for name in rec.dtype.names:
        code = codes[rec.dtype[name].str.lstrip("<>|")]
        fields.append(t["sensor_msgs/msg/PointField"](
            name=name, offset=rec.dtype.fields[name][1], datatype=code, count=1))
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    return t["sensor_msgs/msg/PointCloud2"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=frame),
        height=1, width=len(rec), fields=fields, is_bigendian=False,
        point_step=rec.dtype.itemsize, row_step=rec.dtype.itemsize * len(rec),
        data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=True)


def _image_msg(ts, bgr: np.ndarray, stamp: int, frame: str):
    t = ts.types
    img = np.ascontiguousarray(bgr, dtype=np.uint8)
    h, w = img.shape[:2]
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    return t["sensor_msgs/msg/Image"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=frame),
        height=h, width=w, encoding="bgr8", is_bigendian=0, step=3 * w,
        data=img.reshape(-1))


def _camera_info_msg(ts, cam, stamp: int, frame: str):
    t = ts.types
    K = np.asarray(cam.K, float).reshape(3, 3)
    D = np.asarray(cam.D, float).reshape(-1)
    P = np.hstack([K, np.zeros((3, 1))])
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    return t["sensor_msgs/msg/CameraInfo"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=frame),
        height=int(cam.height), width=int(cam.width),
        distortion_model=getattr(cam, "distortion_model", "plumb_bob") or "plumb_bob",
        d=D, k=K.reshape(-1), r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0,
        binning_y=0, roi=t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def _transform(ts, T: np.ndarray, stamp: int, parent: str, child: str):
    """``geometry_msgs/TransformStamped`` of ``T_parent_child``."""
    from scipy.spatial.transform import Rotation

    t = ts.types
    T = np.asarray(T, float)
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    return t["geometry_msgs/msg/TransformStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))


def write_messages(path: str | os.PathLike, messages, *, storage: str = "mcap",
                   overwrite: bool = False, typestore=None) -> Path:
    """Write ``(topic, type, receive ns, message)`` as a ROS 2 bag folder ``path``.

    The bag is written beside ``path`` and moved into place when complete: a failure leaves
    no half-written bag. An existing bag folder (one holding ``metadata.yaml`` and nothing but
    its storage files) is replaced only with ``overwrite``; anything else at ``path`` never.
    """
    import shutil
    import tempfile

    from rosbags.rosbag2 import StoragePlugin, Writer

    from ..io import rosmsgs

    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise WorkbenchError(f"--bag-storage: expected sqlite3 or mcap, got {storage!r}")
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputError(f"{path} exists (give --overwrite to replace it)")
    if path.exists() and not _is_bag_folder(path):
        raise OutputError(f"{path} exists and is not a bag folder (metadata.yaml and its "
                          ".db3 / .mcap files): not replaced")
    if not path.parent.is_dir():
        raise OutputError(f"{path.parent}: the folder does not exist")
    ts = typestore or rosmsgs.typestore()
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    work = tmp / path.name
    try:
        with Writer(work, version=8, storage_plugin=plugins[storage]) as w:
            conns = {}
            for topic, ty, t_ns, msg in messages:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, ty, typestore=ts)
                w.write(conns[topic], int(t_ns), ts.serialize_cdr(msg, ty))
        if path.exists():
            shutil.rmtree(path)
        os.replace(work, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _is_bag_folder(path: Path) -> bool:
    if not path.is_dir() or not (path / "metadata.yaml").is_file():
        return False
    return all(f.name == "metadata.yaml" or f.suffix in (".db3", ".mcap", ".zstd")
               or f.name.endswith(("-shm", "-wal")) for f in path.iterdir())


def write_bag(run, path, *, storage: str = "mcap", inputs: bool = False,
              overwrite: bool = False) -> Path:
    """Write a run's outputs (and, ``inputs``, its data) as a ROS 2 bag (:func:`bag_messages`)."""
    from ..io import rosmsgs

    ts = rosmsgs.typestore()
    return write_messages(path, bag_messages(run, inputs=inputs, typestore=ts),
                          storage=storage, overwrite=overwrite, typestore=ts)
