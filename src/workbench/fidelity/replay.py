"""Replay a bag's inputs through the deployed-mode graph and compare with what the robot published.

Each node is replayed on the robot's own inputs (the messages its upstream node published
in the bag): a difference is then the node's own, not one inherited from upstream. Where the
bag lacks an input message (the recorder dropped it) the workbench's replay of that input
stands in, as the robot's node did receive it. Every output is encoded as the deployed node
publishes it (:mod:`workbench.pipeline.publish`) and decoded the same way as the bag's, then
compared with the tolerance rule of :class:`~workbench.fidelity.compare.Tolerance`.

Pairing follows the nodes' synchronisation: outputs are paired by header stamp (each node
stamps its output with its input's stamp); the matcher takes the detection message within
``time_toll`` of the clusters (approximate time), and a frame whose projections are not as
many as its boxes is skipped, as the node does.

Each difference gets the first cause that can be checked:

``params``      the node re-run with the parameters recorded in the bag (``/parameter_events``)
                gives the robot's output;
``defect``      the node re-run with a deployed defect switched the other way gives it (the
                robot runs a node without, or with, the defect the workbench models);
``dropped``     the bag has no message of the node at this stamp, but a node downstream
                published one computed from it;
``skipped``     the matcher published nothing: the bag's projections are fewer than its boxes;
``order``       the message was received after a later one;
``ransac``      the floor plane is a random fit: another RANSAC seed changes the workbench's
                own cloud at this stamp;
``unexplained`` none of these.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import WorkbenchError
from ..io.bag import BagError
from ..io.rosmsgs import MsgTypeError
from .compare import Tolerance, compare_boxes, compare_clouds, pair_boxes

__all__ = ["CAUSES", "COMPARED", "Difference", "FidelityReport", "NodeReport", "fidelity"]

#: The nodes compared, in graph order.
COMPARED = ("preprocess", "cluster", "map_lookup", "projection", "matcher",
            "tracker_2d", "tracker_3d_clusters", "tracker_3d_matches")
#: What each cause means (the report and notebook 10 print these).
CAUSES = {
    "params": "the node re-run with the parameters recorded in the bag (/parameter_events) "
              "gives the robot's output: the robot ran other values than the file's",
    "defect": "the node re-run with a deployed defect switched the other way gives the "
              "robot's output: the robot's node differs from the deployed one modelled here",
    "dropped": "the bag has no message of this node here, but a node downstream published one "
               "computed from it: the recording dropped it",
    "skipped": "the matcher published nothing: the bag's projections are fewer than its boxes "
               "(the node skips such a frame)",
    "order": "the message was received after a later one (out of order)",
    "ransac": "the floor plane is a random fit: another RANSAC seed changes the workbench's own "
              "cloud here",
    "unexplained": "no checked cause explains it (params in the bag, the deployed defects, "
                   "dropped or reordered messages, the matcher's skip, RANSAC)",
}
_DOWNSTREAM = {"preprocess": ("cluster",),
               "cluster": ("projection", "matcher", "map_lookup", "tracker_3d_clusters"),
               "projection": ("matcher",), "matcher": ("tracker_3d_matches",),
               "detector": ("tracker_2d", "matcher")}
_SWITCHES = {"cluster": ("deployed_odd_step", "deployed_size"), "matcher": ("matcher",),
             "tracker_3d_clusters": ("tracker",), "tracker_3d_matches": ("tracker",)}
_TRACKERS = ("tracker_2d", "tracker_3d_clusters", "tracker_3d_matches")


@dataclass
class Difference:
    """One message where the robot and the workbench disagree."""

    node: str
    role: str
    stamp_ns: int
    frame: int | None
    kind: str
    details: list[dict]
    cause: str = "unexplained"
    why: str = ""

    def to_dict(self) -> dict:
        return {"node": self.node, "role": self.role, "stamp_ns": self.stamp_ns,
                "frame": self.frame,
                "kind": self.kind, "details": _jsonable(self.details), "cause": self.cause,
                "why": self.why}


@dataclass
class NodeReport:
    """One node's agreement over the bag."""

    node: str
    role: str
    topic: str
    compared: int = 0
    agree: int = 0
    differ: int = 0
    only_deployed: int = 0
    only_workbench: int = 0
    id_map: dict[str, str] = field(default_factory=dict)
    note: str = ""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class FidelityReport:
    """What :func:`fidelity` found (``to_dict`` is ``workbench fidelity --json``)."""

    bag: str
    params: str
    namespace: str
    nodes: dict[str, NodeReport]
    differences: list[Difference]
    params_in_bag: dict[str, dict[str, list]]
    replay: dict
    tolerance: Tolerance
    notes: list[str] = field(default_factory=list)
    #: ``{node: {stamp: (deployed, workbench)}}`` the decoded messages, for drawing
    messages: dict = field(default_factory=dict, repr=False)
    #: header stamp -> the input frame (the bag's cloud message) of that stamp
    frames: dict[int, int] = field(default_factory=dict, repr=False)
    #: the image size of the 2D nodes' pixels (the bag's camera), when known
    image_size: tuple[int, int] | None = None

    @property
    def agrees(self) -> bool:
        return not self.differences

    def difference(self, node: str, stamp_ns: int) -> Difference | None:
        """The difference of ``node`` at ``stamp_ns`` (None: they agree there)."""
        return next((d for d in self.differences if d.node == node and d.stamp_ns == stamp_ns),
                    None)

    def by_node(self) -> dict[str, list[Difference]]:
        out: dict[str, list[Difference]] = {}
        for d in self.differences:
            out.setdefault(d.node, []).append(d)
        return out

    def to_dict(self) -> dict:
        return {"bag": self.bag, "params": self.params, "namespace": self.namespace,
                "agrees": self.agrees,
                "nodes": {n: r.to_dict() for n, r in self.nodes.items()},
                "differences": [d.to_dict() for d in self.differences],
                "params_in_bag": self.params_in_bag, "replay": self.replay,
                "tolerance": self.tolerance.to_dict(), "causes": CAUSES, "notes": self.notes}

    def table(self) -> list[list[str]]:
        rows = [["node", "messages", "agree", "differ", "only robot", "only workbench",
                 "causes"]]
        by = self.by_node()
        for name, r in self.nodes.items():
            causes: dict[str, int] = {}
            for d in by.get(name, []):
                causes[d.cause] = causes.get(d.cause, 0) + 1
            rows.append([name, str(r.compared), str(r.agree), str(r.differ),
                         str(r.only_deployed), str(r.only_workbench),
                         ", ".join(f"{k} {v}" for k, v in causes.items()) or (r.note or "-")])
        return rows


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


# --------------------------------------------------------------------------- the bag side
def _topics(graph, overrides: Mapping[str, str] | None) -> dict[str, str]:
    """Role -> the bag topic its output is read from (the params file's, resolved under the
    namespace; an override keyed by node name or by that topic replaces it)."""
    from ..pipeline.publish import output_topic

    overrides = dict(overrides or {})
    out = {}
    for role in (*COMPARED, "detector"):
        if role not in graph.names:
            continue
        t = output_topic(graph, role)
        if t is None:
            continue
        name = graph.names[role]
        out[role] = overrides.get(name, overrides.get(t, t))
    return out


def _check_types(bag_types: Mapping[str, str], topics: Mapping[str, str], ts) -> None:
    from ..pipeline.publish import NODE_TYPES

    for role, topic in topics.items():
        ty = bag_types.get(topic)
        if ty is None:
            continue
        if ty not in ts.types:
            pkg, _, name = ty.partition("/msg/")
            raise MsgTypeError(
                f"{topic} is a {ty}, which the workbench cannot decode: give --msg-dir DIR, "
                f"the folder that holds {pkg}/msg/{name}.msg (and the packages it uses)")
        want = NODE_TYPES[role]
        fields = set(getattr(ts.types[ty], "__dataclass_fields__", {}))
        need = {"header", "data"} if want.endswith("PointCloud2") else {"header", "detections"}
        if ty != want and not need <= fields:
            raise MsgTypeError(f"{topic} is a {ty}, not a {want} (the message "
                               f"{role} publishes) and it has no {sorted(need - fields)} "
                               "fields to read it by; map the node to its topic with --topics")


def _decode(role: str, msg, src: str):
    from ..io.bag import cloud_from_pointcloud2
    from ..io.rosmsgs import boxes_from_detection2d_array, boxes_from_detection3d_array
    from ..pipeline.publish import NODE_TYPES

    try:
        if role == "preprocess":
            c = cloud_from_pointcloud2(msg, src)
            return c.points.astype(np.float64)
        if NODE_TYPES[role].endswith("2DArray"):
            return boxes_from_detection2d_array(msg)
        return boxes_from_detection3d_array(msg)
    except AttributeError as exc:
        raise MsgTypeError(f"{src}: the message lacks a field the {role} node publishes "
                           f"({exc})") from None


@dataclass
class _Msg:
    index: int
    receive_ns: int
    stamp_ns: int
    value: Any


def _read_topic(bag, role: str, topic: str) -> tuple[dict[int, _Msg], list[int], list[str]]:
    """``{stamp: message}``, the stamps received out of order, notes."""
    out: dict[int, _Msg] = {}
    notes, late = [], []
    latest = None
    for i, (t_ns, msg) in enumerate(bag.messages(topic)):
        value = _decode(role, msg, f"{bag.path.name} {topic} #{i}")
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if stamp in out:
            notes.append(f"{topic}: message {i} repeats the stamp of message "
                         f"{out[stamp].index}; the first is compared")
            continue
        if latest is not None and stamp < latest:
            late.append(stamp)
        latest = stamp if latest is None else max(latest, stamp)
        out[stamp] = _Msg(i, int(t_ns), stamp, value)
    return out, late, notes


def _params_in_bag(bag, graph) -> dict[str, dict[str, Any]]:
    """``{role: {key: value}}`` the nodes announced on ``/parameter_events`` (the last value
    of each key), for the nodes of the graph's namespace."""
    from ..io.rosmsgs import params_from_parameter_event

    if "/parameter_events" not in bag.topics:
        return {}
    by_name = {name: role for role, name in graph.names.items()}
    out: dict[str, dict[str, Any]] = {}
    ns = graph.namespace.strip("/")
    for _t, msg in bag.messages("/parameter_events"):
        node, values = params_from_parameter_event(msg)
        parts = node.strip("/").split("/")
        if len(parts) > 1 and parts[0] != ns:
            continue
        role = by_name.get(parts[-1])
        if role is not None:
            out.setdefault(role, {}).update(values)
    return out


def _differing(p, values: Mapping[str, Any]) -> dict[str, list]:
    """``{key: [file value, bag value]}`` of the schema's keys whose bag value differs."""
    known = p.to_dict()
    out = {}
    for k, v in values.items():
        if k not in known or v is None:
            continue
        a = known[k]
        if isinstance(a, float) and isinstance(v, (int, float)) and not isinstance(v, bool):
            same = math.isclose(a, float(v), rel_tol=1e-12, abs_tol=1e-12)
        elif isinstance(a, tuple):
            same = list(a) == list(v)
        else:
            same = a == v
        if not same:
            out[k] = [a if not isinstance(a, tuple) else list(a), v]
    return out


# --------------------------------------------------------------------------- the replay
class _Replay:
    """The isolated node runs over one bag (module docstring)."""

    def __init__(self, graph, bag, deployed: dict, tol: Tolerance, ts) -> None:
        from ..pipeline.graph import _Context
        from ..pipeline.sources import BagSource

        self.g = graph
        self.bag = bag
        self.deployed = deployed
        self.tol = tol
        self.ts = ts
        self.src = BagSource(bag)
        self.run = graph.run(self.src, nodes=[r for r in ("cluster", "projection")
                                              if r in graph.nodes])
        self.ctx = _Context(graph, self.src, False)
        self.ctx.outs["preprocess"] = self.run.outputs[graph.names["preprocess"]]
        self.frames = {self.src.stamp_ns(k): k for k in range(len(self.src))}
        pre = self.run.outputs[graph.names["preprocess"]]
        self.map_frame = bool(pre.info.get("map_frame"))
        self.cloud_frame = graph.params["preprocess"].map_frame if self.map_frame else \
            (bag.frame_id or "lidar")
        self.published = {int(p.stamp_ns): p for p in pre.info["published"]}
        self.iso: dict[str, dict[int, Any]] = {}
        #: the projections the replay computed from the robot's boxes: the matcher reads
        #: their rectangles (the message carries the projected centre and the size only)
        self.projections: dict[int, Any] = {}

    # inputs: the robot's message, else the workbench's own
    def input(self, role: str, stamp: int):
        d = self.deployed.get(role, {}).get(stamp)
        if d is not None:
            return d.value
        return self.iso.get(role, {}).get(stamp)

    def input_stamps(self, role: str) -> list[int]:
        return sorted(set(self.deployed.get(role, {})) | {
            s for s, v in self.iso.get(role, {}).items() if v is not None})

    def frame_of(self, stamp: int) -> int | None:
        return self.frames.get(stamp)

    # encoding as the node publishes
    def boxes3d(self, rows, stamp):
        from ..io.rosmsgs import boxes_from_detection3d_array, detection3d_array_msg

        if rows is None:
            return None
        return boxes_from_detection3d_array(detection3d_array_msg(self.ts, rows, stamp,
                                                                  self.cloud_frame))

    def boxes2d(self, rows, stamp):
        from ..io.rosmsgs import boxes_from_detection2d_array, detection2d_array_msg

        if rows is None:
            return None
        return boxes_from_detection2d_array(detection2d_array_msg(self.ts, rows, stamp, "image"))

    @staticmethod
    def as_box3d(b, frame) -> list:
        from ..types import Box3D

        return [Box3D(b.center[i], b.size[i], float(b.yaw[i]), label=b.label[i] or "Unknown",
                      score=float(b.score[i]), frame=frame) for i in range(len(b))]

    # the nodes
    def compute(self, role: str, params=None, options=None) -> dict[int, Any]:
        params = params if params is not None else self.g.params[role]
        options = {**self.g.options, **(options or {})}
        return getattr(self, f"_{role}")(params, options)

    def _preprocess(self, params, options) -> dict[int, Any]:
        if params is self.g.params["preprocess"] and options == self.g.options:
            pub = self.published
        else:
            g2 = _graph_with(self.g, "preprocess", params, options)
            pre = g2.run(self.src, nodes=["preprocess"]).outputs[g2.names["preprocess"]]
            pub = {int(p.stamp_ns): p for p in pre.info["published"]}
        return {s: np.asarray(p.cloud.points, dtype="<f4").astype(np.float64)
                for s, p in pub.items()}

    def _cluster(self, params, options) -> dict[int, Any]:
        from ..pipeline.chain import cluster_and_fit
        from ..pipeline.publish import node_rows
        from ..types import Cloud

        out = {}
        for s in self.input_stamps("preprocess"):
            pts = self.input("preprocess", s)
            res = cluster_and_fit(Cloud(np.asarray(pts, float), frame=self.cloud_frame), params,
                                  fit=options["fit"], deployed_size=bool(options["deployed_size"]),
                                  deployed_odd_step=bool(options["deployed_odd_step"]))
            out[s] = self.boxes3d(node_rows("cluster", res), s)
        return out

    def _map_lookup(self, params, options) -> dict[int, Any]:
        from ..fusion.map_lookup import unknown_obstacles
        from ..pipeline.publish import node_rows

        occ = self.src.occupancy
        out = {}
        for s in self.input_stamps("cluster"):
            b = self.input("cluster", s)
            if b is None or occ is None or not self.map_frame:
                continue
            kept = unknown_obstacles(self.as_box3d(b, self.cloud_frame), occ)
            out[s] = self.boxes3d(node_rows("map_lookup", kept), s)
        return out

    def _projection(self, params, options) -> dict[int, Any]:
        from ..fusion import project_boxes_deployed
        from ..pipeline.publish import node_rows

        out = {}
        for s in self.input_stamps("cluster"):
            b = self.input("cluster", s)
            p = self.published.get(s)
            k = self.frame_of(s)
            if b is None or k is None:
                continue
            shim = p if p is not None else _Stamp(s)
            cam, T = self.ctx.camera_at(k), self.ctx.T_cam_cloud(shim, k)
            if cam is None or T is None:
                continue
            proj = project_boxes_deployed(self.as_box3d(b, self.cloud_frame), cam, T,
                                          on_nan="flag")
            self.projections[s] = proj
            out[s] = self.boxes2d(node_rows("projection", proj), s)
        return out

    def detections(self, stamp: int, slop_s: float):
        """The detector message the matcher synchronises with (nearest within the slop)."""
        dets = self.deployed.get("detector", {})
        if not dets:
            return None
        best = min(dets, key=lambda t: abs(t - stamp))
        return dets[best].value if abs(best - stamp) <= slop_s * 1e9 else None

    def _matcher(self, params, options) -> dict[int, Any]:
        from ..fusion import detection_matcher
        from ..pipeline.publish import node_rows
        from ..types import Detections2D

        out = {}
        for s in self.input_stamps("cluster"):
            b, pr = self.input("cluster", s), self.input("projection", s)
            d = self.detections(s, float(params.time_toll))
            proj = self.projections.get(s)
            if b is None or pr is None or d is None or proj is None:
                continue
            if len(pr) != len(b):  # the node skips the frame
                out[s] = None
                continue
            names = sorted(set(d.label))
            dets = Detections2D(d.xyxy, d.score, np.array([names.index(x) for x in d.label],
                                                           dtype=np.int64), tuple(names))
            res = detection_matcher(self.as_box3d(b, self.cloud_frame), proj, dets,
                                    params=params, matcher=options["matcher"])
            out[s] = self.boxes3d(node_rows("matcher", res), s)
        return out

    def _track3d(self, role, up, params, options) -> dict[int, Any]:
        from ..pipeline.publish import node_rows
        from ..track import runs

        trk = runs.tracker_3d(options["tracker"], params)
        out = {}
        for s in self.input_stamps(up):
            b = self.input(up, s)
            if b is None:
                continue
            arr = trk.update(self.as_box3d(b, self.cloud_frame))
            out[s] = self.boxes3d(node_rows(role, arr, {"labels": list(trk.labels)}), s)
        return out

    def _tracker_3d_clusters(self, params, options):
        return self._track3d("tracker_3d_clusters", "cluster", params, options)

    def _tracker_3d_matches(self, params, options):
        return self._track3d("tracker_3d_matches", "matcher", params, options)

    def _tracker_2d(self, params, options) -> dict[int, Any]:
        from ..pipeline.publish import node_rows
        from ..track import runs

        trk = runs.tracker_2d("deepsort", params)
        names: list[str] = []
        out = {}
        for s in sorted(self.deployed.get("detector", {})):
            d = self.deployed["detector"][s].value
            for x in d.label:
                if x not in names:
                    names.append(x)
            cls = np.array([names.index(x) for x in d.label], float)
            arr = np.column_stack([d.xyxy, d.score, cls]).reshape(-1, 6)
            out[s] = self.boxes2d(node_rows("tracker_2d", trk.update(arr),
                                            {"names": names}), s)
        return out


@dataclass
class _Stamp:
    stamp_ns: int


def _graph_with(graph, role, params, options):
    """A new graph like ``graph`` with ``role``'s values and the switches replaced (its own
    empty cache: the replay's graph keeps its outputs)."""
    from ..pipeline.graph import Graph

    return Graph({**graph.params, role: params}, graph.names, graph.topics, graph.namespace,
                 options=dict(options), chain=graph.chain, detector=graph.detector,
                 seed=graph.seed, camera=graph.camera, T_cam_lidar=graph.T_cam_lidar,
                 params_file=graph.params_file, notes=graph.notes)


def _compare(role: str, d, w, tol: Tolerance) -> list[dict]:
    """The differences of one stamp (``d`` / ``w`` None: that side published nothing)."""
    if d is None and w is None:
        return []
    if d is None:
        return [{"kind": "only_workbench"}]
    if w is None:
        return [{"kind": "only_deployed"}]
    if role == "preprocess":
        c = compare_clouds(d, w, tol)
        if len(c["only_deployed"]) or len(c["only_workbench"]):
            return [{"kind": "points", "n": list(c["n"]),
                     "only_deployed": len(c["only_deployed"]),
                     "only_workbench": len(c["only_workbench"])}]
        return []
    two_d = role in ("projection", "tracker_2d", "detector")
    return compare_boxes(d, w, tol, two_d=two_d, labels=role not in ("projection",))


def _kind(details: list[dict]) -> str:
    kinds = [x["kind"] for x in details]
    if kinds == ["only_workbench"]:
        return "missing_in_bag"
    if kinds == ["only_deployed"]:
        return "extra_in_bag"
    return ",".join(sorted(set(kinds)))


# --------------------------------------------------------------------------- the report
def fidelity(bag_path: str | os.PathLike, params: str | os.PathLike, namespace: str | None = None,
             *, topics: Mapping[str, str] | None = None, nodes: Sequence[str] | None = None,
             msg_dirs: Sequence[str | os.PathLike] = (), tol: Tolerance | None = None,
             progress: bool = False) -> FidelityReport:
    """Replay ``bag_path`` through the deployed-mode graph of ``params`` and compare every
    node's output with the robot's (module docstring).

    Parameters
    ----------
    bag_path : path
        A ROS 2 bag with the sensor inputs and the deployed nodes' outputs.
    params : path
        The params file the robot ran.
    namespace : str, optional
        Robot namespace (default: the file's).
    topics : mapping, optional
        Node name or deployed topic -> the topic it was recorded under.
    nodes : sequence of str, optional
        Node names (or roles) to compare; default every node whose output is in the bag.
    msg_dirs : sequence of path
        Folders of ``<package>/msg/*.msg`` for the deployment's own message types.
    tol : Tolerance, optional

    Raises
    ------
    BagError
        The bag has none of the output topics (those looked for and the bag's are listed),
        no input cloud topic, or a clock that runs backwards on its input topic.
    MsgTypeError
        An output topic of a type the workbench cannot decode (named, with how to register it).
    """
    from tqdm.auto import tqdm

    from ..io.bag import bag_topics
    from ..io.rosmsgs import typestore
    from ..pipeline import Graph
    from ..pipeline.publish import resolve_topic
    from ..pipeline.sources import open_deployed_bag

    tol = tol or Tolerance()
    t_start = time.perf_counter()
    graph = Graph.from_params(params, namespace, mode="deployed")
    ts = typestore(msg_dirs)  # a bad --msg-dir fails here, before the bag is read
    types = bag_topics(bag_path, msg_dirs=msg_dirs)
    where = _topics(graph, topics)
    wanted = [r for r in COMPARED if r in where]
    if nodes:
        by_name = {graph.names[r]: r for r in graph.names}
        sel = []
        for n in nodes:
            r = by_name.get(n, n if n in COMPARED else None)
            if r is None or r not in where:
                raise WorkbenchError(f"--nodes: {n!r} is not a compared node of the graph "
                                     f"({', '.join(graph.names[r] for r in wanted)})")
            sel.append(r)
        wanted = [r for r in wanted if r in sel]
    present = [r for r in wanted if where[r] in types]
    lidar = resolve_topic(graph.params["preprocess"].input_topic, graph.namespace)
    listing = ", ".join(f"{t} [{ty}]" for t, ty in types.items()) or "none"
    if not present:
        looked = ", ".join(f"{where[r]} ({graph.names[r]})" for r in wanted)
        raise BagError(f"{bag_path}: none of the deployed output topics is in the bag (looked "
                       f"for {looked}; the bag has {listing}); map them with --topics")
    if lidar not in types:
        raise BagError(f"{bag_path}: no input cloud topic {lidar} (the preprocessing node's "
                       f"input_topic; the bag has {listing})")
    bag = open_deployed_bag(graph, bag_path, msg_dirs=msg_dirs, topics=types)
    try:
        _check_types(types, {r: where[r] for r in [*present, "detector"] if r in where},
                     bag.typestore)
        stamps = [s * 1_000_000_000 + n for s, n in bag.timestamps]
        back = [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]]
        if back:
            i = back[0]
            raise BagError(f"{bag_path}: the clock runs backwards on {lidar}: message {i} is "
                           f"stamped {stamps[i] / 1e9:.3f} s after {stamps[i - 1] / 1e9:.3f} s "
                           f"({len(back)} time(s)); a bag recorded across a player loop or a "
                           "sim-time reset: split it where the clock jumps")
        notes: list[str] = []
        deployed: dict[str, dict[int, _Msg]] = {}
        late: dict[str, set[int]] = {}
        needed = _with_upstream(present)
        in_bag_roles = [r for r in needed if r in where and where[r] in types]
        for role in [*in_bag_roles, *(["detector"] if where.get("detector") in types else [])]:
            deployed[role], lt, n = _read_topic(bag, role, where[role])
            late[role] = set(lt)
            notes += n
        if "matcher" in present and "detector" not in deployed:
            notes.append(f"{where.get('detector')}: the detector's output is not in the bag: "
                         "the matcher is not replayed")
            present.remove("matcher")
        if "tracker_2d" in present and "detector" not in deployed:
            present.remove("tracker_2d")
        in_bag = _params_in_bag(bag, graph)
        params_diff = {graph.names[r]: _differing(graph.params[r], v) for r, v in in_bag.items()}
        params_diff = {k: v for k, v in params_diff.items() if v}
        rep = _Replay(graph, bag, deployed, tol, ts)
        reports: dict[str, NodeReport] = {}
        diffs: list[Difference] = []
        messages: dict = {}
        explain_s = 0.0
        for role in tqdm([r for r in COMPARED if r in needed and r in graph.names],
                         desc="fidelity", disable=not progress, unit="node"):
            name = graph.names[role]
            w_all = rep.compute(role)
            rep.iso[role] = w_all  # an input of the nodes after it
            if role not in present:
                continue
            d_all = deployed[role]
            nr = NodeReport(name, role, where[role])
            stamps_r = sorted(set(d_all) | {s for s, v in w_all.items() if v is not None})
            messages[name] = {s: (d_all[s].value if s in d_all else None, w_all.get(s))
                              for s in stamps_r}
            ids: dict[str, str] = {}
            variants: dict[str, dict[int, Any]] = {}
            for s in stamps_r:
                d = d_all[s].value if s in d_all else None
                w = w_all.get(s)
                det = _compare(role, d, w, tol)
                if role in _TRACKERS and d is not None and w is not None:
                    det += _id_switches(d, w, ids, tol, role)
                nr.compared += 1
                if not det:
                    nr.agree += 1
                    continue
                nr.differ += 1
                kind = _kind(det)
                nr.only_deployed += kind == "extra_in_bag"
                nr.only_workbench += kind == "missing_in_bag"
                diff = Difference(name, role, s, rep.frame_of(s), kind, det)
                t0 = time.perf_counter()
                _explain(diff, rep, role, d, in_bag.get(role, {}), variants, late, where, tol)
                explain_s += time.perf_counter() - t0
                diffs.append(diff)
            nr.id_map = dict(ids)
            reports[name] = nr
        missing = [r for r in wanted if r not in present]
        for r in missing:
            notes.append(f"{graph.names[r]}: {where[r]} is not in the bag (not compared)")
        total = time.perf_counter() - t_start
        seconds = total - explain_s  # the replay and comparison, not the causes' re-runs
        n = len(stamps)
        rate = (n - 1) / ((stamps[-1] - stamps[0]) / 1e9) if n > 1 and stamps[-1] > stamps[0] \
            else None
        fps = n / seconds if seconds > 0 else None
        replay = {"frames": n, "seconds": round(seconds, 3),
                  "explain_seconds": round(explain_s, 3), "total_seconds": round(total, 3),
                  "fps": None if fps is None else round(fps, 2),
                  "bag_rate_hz": None if rate is None else round(rate, 3),
                  "real_time_factor": None if rate is None or fps is None else
                  round(fps / rate, 2)}
        cam = rep.src.camera(0) if len(rep.src) else None
        return FidelityReport(str(bag_path), str(params), graph.namespace, reports, diffs,
                              params_diff, replay, tol, notes, messages, dict(rep.frames),
                              None if cam is None else (int(cam.width), int(cam.height)))
    finally:
        bag.close()


_INPUTS = {"cluster": ("preprocess",), "map_lookup": ("cluster",), "projection": ("cluster",),
           "matcher": ("cluster", "projection"), "tracker_3d_clusters": ("cluster",),
           "tracker_3d_matches": ("matcher",), "tracker_2d": ()}


def _with_upstream(roles: Sequence[str]) -> list[str]:
    """``roles`` and every node whose output they read (the replay computes those too)."""
    out = set(roles)
    todo = list(roles)
    while todo:
        for up in _INPUTS.get(todo.pop(), ()):
            if up not in out:
                out.add(up)
                todo.append(up)
    return [r for r in COMPARED if r in out]


def _id_switches(d, w, ids: dict[str, str], tol: Tolerance, role: str) -> list[dict]:
    """Track-id correspondence: a deployed id keeps one workbench id; where it changes, a
    switch (ids numbered differently on the two sides are not a difference)."""
    gate = tol.pair_px if role == "tracker_2d" else tol.pair_m
    out = []
    rev = {v: k for k, v in ids.items()}
    for i, j in pair_boxes(d.center, w.center, gate):
        a, b = d.ids[i], w.ids[j]
        if a in ids and ids[a] != b:
            out.append({"kind": "id_switch", "deployed_id": a, "was": ids[a], "now": b})
        elif a not in ids and b in rev and rev[b] != a:
            out.append({"kind": "id_switch", "workbench_id": b, "was": rev[b], "now": a})
        ids[a] = b
        rev[b] = a
    return out


def _agrees(role, d, w, tol) -> bool:
    return not _compare(role, d, w, tol)


def _explain(diff: Difference, rep: _Replay, role: str, d, bag_values: Mapping, variants: dict,
             late: Mapping[str, set], where: Mapping[str, str], tol: Tolerance) -> None:
    """Set ``diff.cause`` / ``diff.why`` to the first cause that checks (module docstring)."""
    s = diff.stamp_ns
    g = rep.g
    if diff.kind == "missing_in_bag":
        downs = [where[d] for d in _DOWNSTREAM.get(role, ()) if s in rep.deployed.get(d, {})]
        if downs:
            diff.cause = "dropped"
            diff.why = (f"no {where[role]} message at this stamp, but {', '.join(downs)} "
                        f"{'has' if len(downs) == 1 else 'have'} one computed from it")
            return
    if diff.kind == "missing_in_bag" and role == "matcher":
        b = rep.deployed.get("cluster", {}).get(s)
        p = rep.deployed.get("projection", {}).get(s)
        if b is not None and p is not None and len(p.value) != len(b.value):
            diff.cause = "skipped"
            diff.why = f"{len(p.value)} projections for {len(b.value)} boxes in the bag"
            return
    p = g.params[role]
    changed = _differing(p, bag_values)
    if changed:
        if "params" not in variants:
            try:
                known = {k: v for k, v in bag_values.items() if k in p.to_dict() and v is not None}
                p2 = type(p).from_dict({**p.to_dict(), **known})
                variants["params"] = rep.compute(role, params=p2)
            except (WorkbenchError, TypeError, ValueError):
                variants["params"] = None
        alt = variants["params"]
        if alt is not None and _agrees(role, d, alt.get(s), tol):
            diff.cause = "params"
            diff.why = "; ".join(f"{k} is {v[1]!r} in the bag, {v[0]!r} in the file"
                                 for k, v in changed.items())
            return
    from ..pipeline.graph import SWITCHES

    for sw in _SWITCHES.get(role, ()):
        spec = SWITCHES[sw]
        flipped = spec.improved if g.options[sw] == spec.deployed else spec.deployed
        if flipped == g.options[sw]:
            continue
        key = f"switch:{sw}"
        if key not in variants:
            variants[key] = rep.compute(role, options={sw: flipped})
        if _agrees(role, d, variants[key].get(s), tol):
            diff.cause = "defect"
            side = "without" if g.options[sw] == spec.deployed else "with"
            diff.why = (f"the robot's {g.names[role]} runs {side} the deployed defect: "
                        f"{spec.deployed_text}")
            return
    if s in late.get(role, set()):
        diff.cause = "order"
        diff.why = f"{where[role]}: received after a message with a later stamp"
        return
    if role == "preprocess" and g.params["preprocess"].detectFloor:
        if "ransac" not in variants:
            seeds = list(range(1, 9))
            variants["ransac"] = [rep.compute(role, options={"floor_seed": k}) for k in seeds]
        base = rep.iso[role].get(s)
        if any(not _agrees(role, base, v.get(s), tol) for v in variants["ransac"]):
            diff.cause = "ransac"
            diff.why = "detectFloor: another RANSAC seed changes the workbench's cloud here"
            return
    if diff.kind == "missing_in_bag":
        diff.why = f"no {where[role]} message at this stamp; nothing downstream has one either"
    else:
        diff.why = _summary(diff.details)
    diff.cause = "unexplained"


def _summary(details: list[dict]) -> str:
    """One line of what differs (the largest deltas first)."""
    parts = []
    for x in details[:4]:
        k = x["kind"]
        if "delta" in x:
            parts.append(f"{k} of box {x.get('deployed')} off by {x['delta']:.4g} "
                         f"{x.get('unit', '')}".strip())
        elif k == "count":
            parts.append(f"{x['deployed']} boxes in the bag, {x['workbench']} replayed")
        elif k == "points":
            parts.append(f"{x['only_deployed']} points only in the bag, {x['only_workbench']} "
                         "only replayed")
        elif k == "label":
            parts.append(f"box {x['deployed']} is {x['deployed_label']!r} in the bag, "
                         f"{x['workbench_label']!r} replayed")
        else:
            parts.append(k.replace("_", " "))
    return "; ".join(parts)

