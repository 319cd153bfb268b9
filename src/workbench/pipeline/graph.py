"""The deployed node graph as data: one node per deployed node, run over recorded data.

``pcl_preprocessing_node -> clustering_node -> projection_node``, ``detector node ->
detection_matcher_node -> tracker_2d_node / tracker_3d_node_clusters /
tracker_3d_node_matches``, and ``map_lookup_node`` when the data has a map. Each
:class:`NodeDef` names the deployed node, its params schema, the params keys of its input
and output topics and the stage function it runs; :meth:`Graph.from_params` reads the
topics and the values from a params file (one namespace), so the drawing of the graph is
the file's.

The downstream nodes consume what the deployed graph feeds them: with poses (and a map for
``mapCrop``), ``pcl_preprocessing_node`` publishes map-frame clouds, aggregated over
``agg_window`` when ``enableAgg`` is on (:func:`~workbench.pipeline.preprocess_sequence`),
and the clustering, projection, matcher and 3D trackers run once per published cloud; the
projection maps the boxes from the map frame to the camera with the pose at the published
stamp. ``chain="single_frame"`` is the explicit per-frame mode (sensor frame, no map crop,
no aggregation), the chain the notebooks used before the graph.

Every node's output is kept per message (:class:`NodeOutput`) and timed. Results are cached
per node, keyed by the node, its params, the behaviour switches it reads and the key of its
inputs: changing ``tresh`` re-runs the matcher and the tracker fed by it, nothing upstream
(:attr:`Graph.calls` counts the node runs).

``mode="deployed"`` reproduces the nodes' behaviour as SEMANTICS.md states it, defects
included; ``mode="improved"`` switches the corrected behaviours on; each switch of
:data:`SWITCHES` may also be set alone (``options={"matcher": "hungarian"}``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..errors import ParamsError, WorkbenchError
from ..lidar.ground import PCL_SEED
from ..params.schema import schema_for
from ..types import Box3D, Detections2D
from .chain import cluster_and_fit, preprocess
from .sources import Source, open_source

__all__ = ["MODES", "NODES", "SWITCHES", "Graph", "GraphRun", "NodeDef", "NodeOutput"]


@dataclass(frozen=True)
class Switch:
    """One behaviour of a deployed node that the workbench can correct.

    Attributes
    ----------
    name : str
    deployed, improved : object
        The value that reproduces the node, and the corrected one.
    node : str
        The deployed node whose behaviour it is.
    deployed_text : str
        What the deployed node does (said when a value tuned otherwise is exported).
    """

    name: str
    deployed: object
    improved: object
    node: str
    deployed_text: str


#: The behaviour switches, deployed value first (SEMANTICS.md).
SWITCHES: dict[str, Switch] = {s.name: s for s in (
    Switch("floor_seed", PCL_SEED, PCL_SEED, "pcl_preprocessing_node",
           "the floor RANSAC draws PCL's samples (SampleConsensusModel seeded 12345)"),
    Switch("deployed_size", True, False, "clustering_node",
           "an axis-aligned box (OBB false) reports its max corner as its size"),
    Switch("deployed_odd_step", True, False, "clustering_node",
           "an odd step rotates by step - 1 degrees per pass while reporting k * step"),
    Switch("fit", None, None, "clustering_node",
           "the box is the step rotation search (OBB true) or the axis-aligned box"),
    Switch("matcher", "deployed", "hungarian", "detection_matcher_node",
           "each projection takes its argmax-IoU detection (several clusters may share one)"),
    Switch("tracker", "deployed", "improved", "tracker_3d_node_*",
           "the 3D tracker loses the yaw and takes the class from the first hypothesis "
           "(\"Distance\" after matching)"),
)}

#: The two named modes.
MODES = {"deployed": {k: s.deployed for k, s in SWITCHES.items()},
         "improved": {k: s.improved for k, s in SWITCHES.items()}}


@dataclass(frozen=True)
class NodeDef:
    """One deployed node of the graph.

    Attributes
    ----------
    role : str
        The node's place in the graph (``"preprocess"``, ``"cluster"``, ...).
    names : tuple of str
        Its deployed node name(s), the first found in the params file is used.
    inputs, outputs : tuple of str
        The params keys that name its input and output topics.
    upstream : tuple of str
        The roles whose outputs it consumes.
    stage : str
        The workbench function it runs.
    switches : tuple of str
        The :data:`SWITCHES` it reads.
    per : {"frame", "cloud"}
        One output per source frame, or per cloud the preprocessing node publishes.
    """

    role: str
    names: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    upstream: tuple[str, ...]
    stage: str
    switches: tuple[str, ...] = ()
    per: str = "cloud"


#: The deployed graph, in an order that runs every node after its inputs.
NODES: dict[str, NodeDef] = {n.role: n for n in (
    NodeDef("preprocess", ("pcl_preprocessing_node",), ("input_topic",),
            ("output_cloud_topic",), (), "workbench.pipeline.preprocess_sequence",
            ("floor_seed",), per="frame"),
    NodeDef("cluster", ("clustering_node",), ("input_topic",), ("output_topic",),
            ("preprocess",), "workbench.pipeline.cluster_and_fit",
            ("deployed_size", "deployed_odd_step", "fit")),
    NodeDef("map_lookup", ("map_lookup_node",), ("input_topic",), ("output_boxes_topic",),
            ("cluster",), "workbench.fusion.unknown_obstacles"),
    NodeDef("projection", ("projection_node",), ("input_topic",), ("output_topic",),
            ("cluster",), "workbench.fusion.project_boxes_deployed"),
    NodeDef("detector", ("detectorv5_node", "detector_node"), ("input_img_topic",),
            ("output_det_topic",), (), "workbench.detect (simulated / hsv / ONNX)",
            per="frame"),
    NodeDef("matcher", ("detection_matcher_node",),
            ("Project2D_topic", "Detect2D_topic", "Detect3D_topic"), ("Output3D_topic",),
            ("projection", "detector", "cluster"), "workbench.fusion.detection_matcher",
            ("matcher",)),
    NodeDef("tracker_2d", ("tracker_2d_node",), ("input_det_topic",), ("output_det_topic",),
            ("detector",), "workbench.track.runs.tracker_2d (deep_sort)", per="frame"),
    NodeDef("tracker_3d_clusters", ("tracker_3d_node_clusters",), ("input_det_topic",),
            ("output_det_topic",), ("cluster",), "workbench.track.runs.tracker_3d",
            ("tracker",)),
    NodeDef("tracker_3d_matches", ("tracker_3d_node_matches",), ("input_det_topic",),
            ("output_det_topic",), ("matcher",), "workbench.track.runs.tracker_3d",
            ("tracker",)),
)}


@dataclass
class NodeOutput:
    """What one node produced over a run.

    Attributes
    ----------
    node : str
        The deployed node name.
    items : list
        One output per message: per source frame (``per="frame"``) or per published cloud.
    frames : list of int
        The source position of each item (for a published cloud: the frame that published
        it, its last frame with ``enableAgg`` off).
    ms : list of float
        Compute time of each item, milliseconds.
    info : dict
        Node-specific extras (the preprocessing node's per-frame record, notes).
    """

    node: str
    items: list
    frames: list[int]
    ms: list[float]
    info: dict = field(default_factory=dict)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def _digest(obj: object) -> str:
    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if dataclasses.is_dataclass(o):
            return dataclasses.asdict(o)
        return repr(o)

    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=default).encode()).hexdigest()


class Graph:
    """The deployed node graph of one namespace of a params file.

    Build it with :meth:`from_params`; change a node's values with :meth:`set_params`; run
    it with :meth:`run`.

    Attributes
    ----------
    namespace : str
    nodes : dict of str to NodeDef
        Role -> node, the ones that run.
    names : dict of str to str
        Role -> the deployed node name.
    params : dict of str to NodeParams
        Role -> the values in force.
    topics : dict of str to dict
        Role -> ``{"in": {key: topic}, "out": {key: topic}}`` as the params file names them.
    options : dict
        The behaviour switches in force (:data:`SWITCHES`).
    mode : str
        ``"deployed"``, ``"improved"`` or ``"custom"`` (switches set one by one).
    chain : {"deployed", "single_frame"}
    calls : collections.Counter
        Role -> how many times the node has run (a cached result is not a run).
    notes : list of str
    """

    def __init__(self, params: dict, names: dict, topics: dict, namespace: str, *,
                 mode: str = "deployed", options: dict | None = None,
                 chain: str = "deployed", detector: str = "simulated", seed: int = 0,
                 camera=None, T_cam_lidar=None, params_file=None, notes=None) -> None:
        if mode not in MODES:
            raise WorkbenchError(f"mode: expected one of {sorted(MODES)}, got {mode!r}")
        if chain not in ("deployed", "single_frame"):
            raise WorkbenchError(f"chain: expected 'deployed' or 'single_frame', got {chain!r}")
        unknown = sorted(set(options or {}) - set(SWITCHES))
        if unknown:
            raise WorkbenchError(f"options: unknown switch {unknown[0]!r} (known: "
                                 f"{', '.join(SWITCHES)})")
        self.params = dict(params)
        self.names = dict(names)
        self.topics = dict(topics)
        self.namespace = namespace
        self.options = {**MODES[mode], **(options or {})}
        self.mode = mode if not options or self.options == MODES[mode] else "custom"
        self.chain = chain
        self.detector = detector
        self.seed = int(seed)
        self.camera = camera
        self.T_cam_lidar = None if T_cam_lidar is None else np.asarray(T_cam_lidar, float)
        self.params_file = params_file
        self.notes = list(notes or [])
        self.nodes = {r: NODES[r] for r in NODES if r in self.names}
        self.calls: Counter = Counter()
        self._cache: OrderedDict[str, NodeOutput] = OrderedDict()
        #: node outputs kept (least recently used dropped first): a sweep over many values
        #: keeps the upstream outputs it reuses and forgets the trials it has scored
        self.cache_size = 64

    # --- building ---------------------------------------------------------------------

    @classmethod
    def from_params(cls, params_file, namespace: str | None = None, *, session=None,
                    mode: str = "deployed", options: dict | None = None,
                    chain: str = "deployed", detector: str = "simulated", seed: int = 0,
                    camera=None, T_cam_lidar=None, lenient: bool = False) -> Graph:
        """The graph of ``namespace`` of a params file (default: its default namespace).

        Parameters
        ----------
        params_file : path-like or ParamsFile
        namespace : str, optional
        session : Session, optional
            The values in force and the calibration come from the session
            (:meth:`workbench.session.Session.node_params`, ``.camera``, ``.T_cam_lidar``).
        mode : {"deployed", "improved"}
        options : dict, optional
            Single switches of :data:`SWITCHES` over the mode's.
        chain : {"deployed", "single_frame"}
        detector : str
            ``"simulated"`` (a generated recording's truth through the noise model),
            ``"hsv"`` (the sample classes' colour ranges) or the path of an ONNX model.
        seed : int
            Seed of the simulated detector.
        camera, T_cam_lidar : optional
            The calibration (over the session's). Default: the camera of ``projection_node``'s
            K and D at the data's image size, and the data's own extrinsic (KITTI's calib, a
            generated recording's truth; said in :attr:`notes`).
        lenient : bool
            Read a node with unknown keys (warned) instead of refusing it.
        """
        from ..params.rosyaml import ParamsFile

        pf = params_file if isinstance(params_file, ParamsFile) else ParamsFile.load(params_file)
        ns = pf.default_namespace() if namespace is None else namespace.strip("/")
        params, names, topics, notes = {}, {}, {}, []
        for role, nd in NODES.items():
            name = next((n for n in nd.names if pf.has_node(n, ns)), None)
            if name is None:
                name = nd.names[0]
                if role == "map_lookup":
                    continue  # optional: runs only when the file has it
                notes.append(f"{name}: not in {ns} of the params file; its deployed defaults")
                values = schema_for(name)()
            elif session is not None:
                values = session.node_params(name, ns)
            else:
                values = pf.node_params(name, ns, lenient=lenient)
            params[role], names[role] = values, name
            topics[role] = {"in": {k: getattr(values, k, None) for k in nd.inputs},
                            "out": {k: getattr(values, k, None) for k in nd.outputs}}
        if session is not None:
            camera = camera if camera is not None else session.camera
            T_cam_lidar = T_cam_lidar if T_cam_lidar is not None else session.T_cam_lidar
        g = cls(params, names, topics, ns, mode=mode, options=options, chain=chain,
                detector=detector, seed=seed, camera=camera, T_cam_lidar=T_cam_lidar,
                params_file=pf, notes=notes)
        g.notes += g.topic_notes()
        return g

    def topic_notes(self) -> list[str]:
        """Where the params file's topics do not connect the nodes as the graph runs them."""
        out = []
        pre = self.params.get("preprocess")
        published = None
        if pre is not None:
            base = str(pre.output_cloud_topic)
            published = f"{base}/agg" if pre.enableAgg else base
        expect = {
            "cluster": {"input_topic": published},
            "projection": {"input_topic": self._out("cluster", "output_topic")},
            "matcher": {"Project2D_topic": self._out("projection", "output_topic"),
                        "Detect2D_topic": self._out("detector", "output_det_topic"),
                        "Detect3D_topic": self._out("cluster", "output_topic")},
            "tracker_2d": {"input_det_topic": self._out("detector", "output_det_topic")},
            "tracker_3d_clusters": {"input_det_topic": self._out("cluster", "output_topic")},
            "tracker_3d_matches": {"input_det_topic": self._out("matcher", "Output3D_topic")},
        }
        for role, keys in expect.items():
            for key, want in keys.items():
                got = self.topics.get(role, {}).get("in", {}).get(key)
                if want is not None and got is not None and \
                        str(got).strip("/") != str(want).strip("/"):
                    out.append(f"{self.names.get(role, role)}.{key} is {got!r} but the graph "
                               f"feeds it {want!r}: the deployed node would receive nothing")
        return out

    def _out(self, role: str, key: str):
        return self.topics.get(role, {}).get("out", {}).get(key)

    def edges(self) -> list[tuple[str, str, str]]:
        """``(from node, to node, topic)`` for every connection the graph runs."""
        out = []
        for role, nd in self.nodes.items():
            for up in nd.upstream:
                if up not in self.nodes:
                    continue
                topic = next(iter(self.topics[up]["out"].values()), "")
                if up == "preprocess" and self.params["preprocess"].enableAgg:
                    topic = f"{topic}/agg"
                out.append((self.names[up], self.names[role], str(topic)))
        return out

    def describe(self) -> list[dict]:
        """One row per node: name, inputs and outputs (topics), the params it reads, the stage."""
        from ..params.schema import specs

        rows = []
        for role, nd in self.nodes.items():
            topic_keys = set(nd.inputs) | set(nd.outputs)
            rows.append({"node": self.names[role], "role": role,
                         "inputs": dict(self.topics[role]["in"]),
                         "outputs": dict(self.topics[role]["out"]),
                         "params": [s.name for s in specs(self.params[role])
                                    if s.name not in topic_keys],
                         "stage": nd.stage,
                         "switches": {k: self.options[k] for k in nd.switches},
                         "per": nd.per})
        return rows

    # --- changing ---------------------------------------------------------------------

    def role_of(self, node: str) -> str:
        """The role of a deployed node name (or a role)."""
        if node in self.nodes:
            return node
        for role, name in self.names.items():
            if name == node:
                return role
        raise WorkbenchError(f"{node!r} is not a node of this graph (nodes: "
                             f"{', '.join(self.names.values())})")

    def clear_cache(self) -> None:
        """Forget every node output kept (the next run computes all of it again)."""
        self._cache.clear()

    def set_params(self, node: str, params=None, **values) -> None:
        """Put new values in force for one node (a schema instance, or keys to replace).

        Raises ParamsError for a value the node's schema refuses (the old values stay).
        """
        role = self.role_of(node)
        cur = self.params[role]
        new = params if params is not None else dataclasses.replace(cur, **values)
        if type(new) is not type(cur):
            raise ParamsError(f"{self.names[role]}: expected {type(cur).__name__}, got "
                              f"{type(new).__name__}")
        self.params[role] = new

    def set_options(self, **switches) -> None:
        """Change behaviour switches (:data:`SWITCHES`); the mode becomes ``"custom"``."""
        unknown = sorted(set(switches) - set(SWITCHES))
        if unknown:
            raise WorkbenchError(f"unknown switch {unknown[0]!r} (known: {', '.join(SWITCHES)})")
        self.options.update(switches)
        self.mode = next((m for m, v in MODES.items() if v == self.options), "custom")

    # --- running ----------------------------------------------------------------------

    def run(self, source=None, *, frames=None, kitti=None, bag=None, nodes=None,
            progress: bool = False) -> GraphRun:
        """Run every node (or ``nodes`` and what they need) over a recording, KITTI or a bag.

        Parameters
        ----------
        source : path, Recording or Source
        frames : sequence of int, optional
            Frame indices (KITTI: frame ids) in the order they are fed.
        kitti, bag : path, optional
            A KITTI ``training/`` folder or a ROS 2 bag instead of ``source``.
        nodes : iterable of str, optional
            Roles or node names to run (with their inputs); default every node.
        progress : bool

        Returns
        -------
        GraphRun
        """
        src = open_source(source, kitti=kitti, bag=bag, frames=frames)
        wanted = list(self.nodes) if nodes is None else [self.role_of(n) for n in nodes]
        ctx = _Context(self, src, progress)
        outputs = {}
        for role in self.nodes:
            if role in wanted or any(role in self._needs(w) for w in wanted):
                outputs[self.names[role]] = ctx.output(role)
        return GraphRun(self, src, outputs, ctx.notes, dict(ctx.calibration))

    def _needs(self, role: str) -> set[str]:
        out: set[str] = set()
        for up in NODES[role].upstream:
            if up in self.nodes:
                out |= {up} | self._needs(up)
        return out


class _Context:
    """One run of a graph over one source: computes (or takes from the cache) each node."""

    def __init__(self, graph: Graph, src: Source, progress: bool) -> None:
        self.g = graph
        self.src = src
        self.progress = progress
        self.keys: dict[str, str] = {}
        self.outs: dict[str, NodeOutput] = {}
        self.notes: list[str] = list(graph.notes)
        self.calibration: dict = {}
        self._camera, self._T = self._calibration()

    # keys and caching
    def key(self, role: str) -> str:
        if role not in self.keys:
            g = self.g
            nd = NODES[role]
            parts = [role, g.names[role], g.params[role].to_dict(),
                     {k: g.options[k] for k in nd.switches},
                     [self.key(u) for u in nd.upstream if u in g.nodes]]
            if not [u for u in nd.upstream if u in g.nodes]:
                parts.append([self.src.key, g.chain])
            if role == "detector":
                parts.append([g.detector, g.seed])
            if role == "projection":
                cam = self._camera
                parts.append([None if cam is None else [cam.K, list(cam.D), cam.width,
                                                        cam.height],
                              None if self._T is None else self._T])
            self.keys[role] = _digest(parts)
        return self.keys[role]

    def output(self, role: str) -> NodeOutput:
        if role in self.outs:
            return self.outs[role]
        k = self.key(role)
        cache = self.g._cache
        out = cache.get(k)
        if out is None:
            out = getattr(self, f"_run_{role}")()
            cache[k] = out
            self.g.calls[role] += 1
            while len(cache) > max(int(self.g.cache_size), 1):  # least recently used goes
                cache.pop(next(iter(cache)))
        else:
            cache.move_to_end(k)
        self.notes += [n for n in out.info.get("notes", []) if n not in self.notes]
        self.outs[role] = out
        return out

    # calibration
    def _calibration(self):
        from ..params.schema import camera_from_projection_params

        g, src = self.g, self.src
        cam, T = g.camera, g.T_cam_lidar
        size_from = src.camera(0) if len(src) else None
        if cam is not None:
            self.calibration["camera"] = "given (session or argument)"
        elif "projection" in g.params and size_from is not None:
            cam = camera_from_projection_params(g.params["projection"], size_from.width,
                                                size_from.height)
            self.calibration["camera"] = (f"{g.names['projection']} K and D (params file), "
                                          f"{size_from.width}x{size_from.height} from the data")
        elif size_from is not None:
            cam = size_from
            self.calibration["camera"] = "the data's camera"
        if T is not None:
            self.calibration["extrinsic"] = "given (session or argument)"
        elif src.kind == "kitti":
            self.calibration["extrinsic"] = "KITTI calib (per frame)"
        elif src.T_cam_lidar(0) is not None:
            T = src.T_cam_lidar(0)
            self.calibration["extrinsic"] = (
                "the bag's TF (cloud frame -> image frame)" if src.kind == "bag" else
                "the generated recording's TRUE extrinsic (no calibration given)")
        if src.kind == "kitti" and g.camera is None:
            self.calibration["camera"] = "KITTI calib (per frame)"
        return cam, T

    def camera_at(self, k: int):
        return self.src.camera(k) if self.src.kind == "kitti" and self.g.camera is None \
            else self._camera

    def T_at(self, k: int):
        if self.src.kind == "kitti" and self.g.T_cam_lidar is None:
            return self.src.T_cam_lidar(k)
        return self._T

    # --- the nodes --------------------------------------------------------------------

    def _use_sequence(self) -> tuple[bool, str | None]:
        pre = self.g.params["preprocess"]
        if self.g.chain == "single_frame":
            return False, "single-frame chain: sensor frame, no map crop, no aggregation"
        if not (pre.mapCrop or pre.enableAgg):
            return False, None
        if self.src.poses is None:
            return False, ("no poses (T_map_lidar): mapCrop and enableAgg need the map frame; "
                           "every cloud is clustered alone in the sensor frame")
        return True, None

    def _run_preprocess(self) -> NodeOutput:
        from tqdm.auto import tqdm

        from .sequence import PublishedCloud, SequenceFrame, preprocess_sequence

        g, src = self.g, self.src
        pre = g.params["preprocess"]
        seed = g.options["floor_seed"]
        seq, why = self._use_sequence()
        notes = [why] if why else []
        if seq:
            costmap = None
            if pre.mapCrop:
                if src.occupancy is None:
                    notes.append("mapCrop on but the data has no map: mapCrop skipped")
                    pre = dataclasses.replace(pre, mapCrop=False)
                else:
                    from .sequence import deployed_costmap

                    costmap, cnotes = deployed_costmap(g.params_file, pre, src.occupancy,
                                                       g.namespace)
                    notes += cnotes
            t0 = time.perf_counter()
            frames, published, snotes = preprocess_sequence(
                src, pre, poses=src.poses, costmap=costmap, floor_seed=seed,
                progress=self.progress)
            total = _ms(t0)
            notes += snotes
            per_frame = [sum(f.ms.values()) for f in frames]
            scale = total / max(sum(per_frame), 1e-9)
            ms = [m * scale for m in per_frame]  # reading the clouds included
        else:
            frames, published, ms = [], [], []
            for k in tqdm(range(len(src)), desc="pcl_preprocessing_node",
                          disable=not self.progress, unit="frame"):
                t0 = time.perf_counter()
                res = preprocess(src.cloud(k), pre, floor_seed=seed)
                ms.append(_ms(t0))
                stamp = src.stamp_ns(k)
                frames.append(SequenceFrame(k, stamp, dict(res.stages), dict(res.ms),
                                            role="single", aggregate=len(published)))
                published.append(PublishedCloud([k], None, stamp, res.cloud))
                for n in res.notes:
                    if n not in notes:
                        notes.append(n)
        return NodeOutput(g.names["preprocess"], frames, list(range(len(frames))), ms,
                          {"published": published, "notes": notes, "map_frame": seq})

    def published(self) -> list:
        return self.output("preprocess").info["published"]

    def _pos(self, p) -> int:
        """The source position of the frame that published ``p``."""
        return p.closing if p.closing is not None else p.frames[-1]

    def _per_cloud(self, role: str, fn) -> NodeOutput:
        items, frames, ms = [], [], []
        for m, p in enumerate(self.published()):
            t0 = time.perf_counter()
            items.append(fn(m, p))
            ms.append(_ms(t0))
            frames.append(self._pos(p))
        return NodeOutput(self.g.names[role], items, frames, ms)

    def _run_cluster(self) -> NodeOutput:
        o, clu = self.g.options, self.g.params["cluster"]
        return self._per_cloud("cluster", lambda m, p: cluster_and_fit(
            p.cloud, clu, fit=o["fit"], deployed_size=bool(o["deployed_size"]),
            deployed_odd_step=bool(o["deployed_odd_step"])))

    def _run_map_lookup(self) -> NodeOutput:
        from ..fusion.map_lookup import unknown_obstacles

        occ = self.src.occupancy
        clusters = self.output("cluster").items
        if occ is None or not self.output("preprocess").info["map_frame"]:
            out = self._per_cloud("map_lookup", lambda m, p: None)
            out.info["notes"] = ["map_lookup_node skipped: needs map-frame boxes and a map"]
            return out
        return self._per_cloud("map_lookup", lambda m, p: unknown_obstacles(
            clusters[m].boxes, occ))  # the node's threshold 0.2 is fixed in code

    def T_cam_cloud(self, p, k: int) -> np.ndarray | None:
        """The cloud's frame -> camera at the published stamp (map frame: through the pose)."""
        T = self.T_at(k)
        if T is None:
            return None
        if self.output("preprocess").info["map_frame"]:
            T_map_lidar = self.src.poses.at(int(p.stamp_ns))
            return T @ np.linalg.inv(T_map_lidar)
        return T

    def _run_projection(self) -> NodeOutput:
        from ..fusion import project_boxes_deployed

        clusters = self.output("cluster").items

        def one(m, p):
            k = self._pos(p)
            cam, T = self.camera_at(k), self.T_cam_cloud(p, k)
            if cam is None or T is None:
                return None
            return project_boxes_deployed(clusters[m].boxes, cam, T, on_nan="flag")

        out = self._per_cloud("projection", one)
        if any(x is None for x in out.items):
            out.info["notes"] = ["projection_node: no camera or no extrinsic (give a session "
                                 "with a calibration, or the camera and T_cam_lidar)"]
        return out

    def _run_detector(self) -> NodeOutput:
        from tqdm.auto import tqdm

        g, src = self.g, self.src
        conf = float(getattr(g.params["detector"], "conf_thres", 0.0))
        name, detect = self._detector()
        items, ms = [], []
        for k in tqdm(range(len(src)), desc=g.names["detector"], disable=not self.progress,
                      unit="frame"):
            t0 = time.perf_counter()
            d = detect(k)
            if d is not None and name != "hsv":
                d = d.select(d.scores > conf)
            items.append(d)
            ms.append(_ms(t0))
        return NodeOutput(g.names["detector"], items, list(range(len(src))), ms,
                          {"detector": name, "conf": conf if name != "hsv" else 0.0})

    def _detector(self):
        from pathlib import Path

        g, src = self.g, self.src
        if g.detector == "simulated":
            if src.kind != "recording" or not src.has_truth:
                raise WorkbenchError("detector 'simulated' needs a generated recording (its "
                                     "true 2D boxes); give an ONNX model or 'hsv'")
            from ..detect import SimulatedDetector

            sim = SimulatedDetector(seed=g.seed)
            return "simulated", lambda k: sim.recording(src.recording, src.indices[k]).detections
        if g.detector == "hsv":
            from ..detect.color import ColorSegmenter
            from .chain import sample_color_config

            seg = ColorSegmenter(sample_color_config(), masks=False)
            return "hsv", lambda k: (lambda im: None if im is None else seg.segment(im))(
                src.image(k))
        from ..detect import Detector

        det = Detector(Path(g.detector))
        return Path(g.detector).name, lambda k: (lambda im: None if im is None
                                                  else det.detect(im))(src.image(k))

    def _run_matcher(self) -> NodeOutput:
        from ..fusion import detection_matcher

        clusters = self.output("cluster").items
        proj = self.output("projection").items
        dets = self.output("detector").items
        mp, kind = self.g.params["matcher"], self.g.options["matcher"]

        def one(m, p):
            d = dets[self._pos(p)]
            if proj[m] is None or d is None:
                return None
            return detection_matcher(clusters[m].boxes, proj[m], d, params=mp, matcher=kind)

        return self._per_cloud("matcher", one)

    def _run_tracker_2d(self) -> NodeOutput:
        from ..track import runs

        trk = runs.tracker_2d("deepsort", self.g.params["tracker_2d"])
        items, ms = [], []
        for d in self.output("detector").items:
            t0 = time.perf_counter()
            arr = np.zeros((0, 6)) if d is None else \
                np.column_stack([d.xyxy, d.scores, d.class_ids]).reshape(-1, 6)
            items.append(trk.update(arr))
            ms.append(_ms(t0))
        return NodeOutput(self.g.names["tracker_2d"], items, list(range(len(items))), ms)

    def _track_3d(self, role: str, boxes_per_cloud: list) -> NodeOutput:
        from ..track import runs

        trk = runs.tracker_3d(self.g.options["tracker"], self.g.params[role])
        out = self._per_cloud(role, lambda m, p: trk.update(boxes_per_cloud[m]))
        out.info["labels"] = list(getattr(trk, "labels", []))
        return out

    def _run_tracker_3d_clusters(self) -> NodeOutput:
        return self._track_3d("tracker_3d_clusters",
                              [c.boxes for c in self.output("cluster").items])

    def _run_tracker_3d_matches(self) -> NodeOutput:
        return self._track_3d("tracker_3d_matches",
                              [[] if mf is None else mf.boxes
                               for mf in self.output("matcher").items])


@dataclass
class GraphRun:
    """One run of a :class:`Graph`: every node's output per message, timings, metrics.

    Attributes
    ----------
    graph : Graph
    source : Source
    outputs : dict of str to NodeOutput
        Deployed node name -> its output.
    notes : list of str
    calibration : dict
        Where the camera and the extrinsic came from.
    """

    graph: Graph
    source: Source
    outputs: dict[str, NodeOutput]
    notes: list[str]
    calibration: dict

    def __getitem__(self, node: str) -> NodeOutput:
        return self.outputs[self.graph.names.get(node, node)]

    @property
    def published(self) -> list:
        """The clouds the preprocessing node published (:class:`PublishedCloud`)."""
        return self[self.graph.names["preprocess"]].info["published"]

    def timings(self) -> dict[str, dict]:
        """Per node: messages, total and median compute milliseconds, and runs so far."""
        return {name: {"messages": len(o.ms), "total_ms": round(float(sum(o.ms)), 3),
                       "median_ms": round(float(np.median(o.ms)), 3) if o.ms else 0.0,
                       "runs": int(self.graph.calls[self.graph.role_of(name)])}
                for name, o in self.outputs.items()}

    # --- per-message JSON -------------------------------------------------------------

    def records(self, node: str) -> list[dict]:
        """One JSON-ready dict per message of ``node`` (``workbench run``'s JSON lines)."""
        role = self.graph.role_of(node)
        out = self[node]
        src = self.source
        recs = []
        for m, (item, k, ms) in enumerate(zip(out.items, out.frames, out.ms, strict=True)):
            r = {"message": m, "frame": int(src.indices[k]), "ms": round(float(ms), 3)}
            r.update(_record(role, item, self, m))
            recs.append(r)
        return recs

    # --- metrics ----------------------------------------------------------------------

    def truth(self, min_points: int = 10) -> list[tuple[list[Box3D], list[bool] | None]] | None:
        """Per published cloud: the truth in its frame and the objects to ignore (None
        without truth). An aggregate is scored against its last cloud's truth (map frame)."""
        src = self.source
        if not src.has_truth or src.kind != "recording":
            return None
        from .sequence import aggregate_truth

        pubs = self.published
        if self[self.graph.names["preprocess"]].info["map_frame"]:
            shim = SimpleNamespace(aggregates=[SimpleNamespace(frames=[src.indices[k]
                                                                       for k in p.frames])
                                               for p in pubs])
            return aggregate_truth(src.recording, shim, poses=src.poses,
                                   map_frame=self.graph.params["preprocess"].map_frame,
                                   min_gt_points=min_points)
        out = []
        for p in pubs:
            i = src.indices[p.frames[-1]]
            gt = src.recording.ground_truth(i)
            pts = src.recording.gt_points(i)
            out.append((gt, [int(n) < min_points for n in pts] if pts else None))
        return out

    def metrics(self, iou_threshold: float = 0.3, only=None) -> dict:
        """Scores of every node (or the node names in ``only``) against the truth of a
        generated recording (empty without).

        ``clustering_node``: P/R/F1 by BEV IoU; the detector: 2D P/R/F1 at IoU 0.5;
        ``detection_matcher_node``: label-transfer P/R/F1; the trackers: MOTA, IDF1, ID
        switches (3D: centre distance <= 1 m; 2D: IoU >= 0.5).
        """
        from ..evaluate import evaluate_frame, summarize

        g, names = self.graph, self.graph.names
        res: dict = {}
        want = None if only is None else set(only)

        def scored(role: str) -> bool:
            n = names.get(role)
            return n in self.outputs and (want is None or n in want)

        lidar = names["preprocess"] in self.outputs
        if not self.source.has_truth:
            return {}
        truth = self.truth() if lidar else None
        if lidar and truth is None:
            return {}
        if scored("cluster"):
            clusters = self[names["cluster"]].items
            evals = [evaluate_frame(c.boxes, gt, iou_threshold, ign)
                     for c, (gt, ign) in zip(clusters, truth, strict=True)]
            s = summarize(evals)
            res[names["cluster"]] = {k: s[k] for k in ("precision", "recall", "f1", "tp", "fp",
                                                       "fn") if k in s}
            res[names["cluster"]]["messages"] = len(clusters)
        if scored("detector"):
            res[names["detector"]] = self._detector_metrics()
        if scored("matcher"):
            res[names["matcher"]] = self._matcher_metrics(truth, iou_threshold)
        for role in ("tracker_3d_clusters", "tracker_3d_matches"):
            if scored(role):
                res[names[role]] = self._track3d_metrics(role, truth)
        if scored("tracker_2d") and self._has_2d_truth():
            res[names["tracker_2d"]] = self._track2d_metrics()
        res["mode"] = g.mode
        res["chain"] = g.chain
        return res

    def _has_2d_truth(self) -> bool:
        src = self.source
        return src.kind == "recording" and src.has_truth and \
            "boxes_2d" in src.recording.gt_entry(src.indices[0])

    def _camera_frames(self):
        from .chain import CameraFrame

        det = self[self.graph.names["detector"]]
        name = det.info["detector"]
        return name, [CameraFrame(self.source.indices[k], self.source.image_name(k) or "",
                                  {name: d if d is not None else Detections2D.empty()})
                      for k, d in enumerate(det.items)]

    def _detector_metrics(self) -> dict:
        from ..evaluate import evaluate_camera_chain

        if not self._has_2d_truth():
            return {}
        name, frames = self._camera_frames()
        ev = evaluate_camera_chain(self.source.recording, frames, 0.5, {name: 0.0})[name]
        d = ev.to_dict()
        return {k: d[k] for k in ("precision", "recall", "f1", "tp", "fp", "fn") if k in d}

    def _matcher_metrics(self, truth, iou_threshold: float) -> dict:
        from ..fusion.evaluate import label_frame, summarize_labels

        src = self.source
        frames = []
        for mf, p, (gt, ign) in zip(self[self.graph.names["matcher"]].items, self.published,
                                    truth, strict=True):
            if mf is None or mf.matches is None:
                continue
            i = src.indices[p.closing if p.closing is not None else p.frames[-1]]
            seen = {int(b["track_id"]) for b in src.recording.gt_entry(i).get("boxes_2d", [])
                    if b.get("box") is not None}
            frames.append(label_frame(mf.boxes, gt, visible=[t.track_id in seen for t in gt],
                                      ignore_gt=ign, iou_threshold=iou_threshold))
        s = summarize_labels(frames)
        return {k: s[k] for k in ("precision", "recall", "f1", "tp", "fp", "fn")} | \
            {"messages": len(frames)}

    def _track3d_metrics(self, role: str, truth) -> dict:
        from ..track import runs

        out = self[self.graph.names[role]]
        gt = [[b for b, ig in zip(t, ign or [False] * len(t), strict=True) if not ig]
              for t, ign in truth]
        dets = [[] for _ in gt]
        seq = runs.Sequence3D(dets, gt, role)
        s = runs.evaluate_3d(seq, out.items, out.info.get("labels", []), max_distance=1.0)
        return {k: s.get(k) for k in ("mota", "idf1", "hota", "idsw", "fp", "fn", "tracks")}

    def _track2d_metrics(self) -> dict:
        from ..track import runs

        name, frames = self._camera_frames()
        seq = runs.sequence_from_recording(self.source.recording, frames, name, 0.0)
        s = runs.score_tracks_2d(seq, self[self.graph.names["tracker_2d"]].items)
        return {k: s.get(k) for k in ("mota", "idf1", "hota", "idsw", "fp", "fn", "tracks")}

    # --- files ------------------------------------------------------------------------

    def summary(self) -> dict:
        """``summary.json``: the graph, where its calibration came from, timings, metrics."""
        g = self.graph
        return {"source": {"kind": self.source.kind, "path": self.source.name,
                           "frames": len(self.source)},
                "namespace": g.namespace, "mode": g.mode, "chain": g.chain,
                "switches": dict(g.options), "calibration": dict(self.calibration),
                "nodes": g.describe(),
                "edges": [list(e) for e in g.edges()],
                "published": len(self.published),
                "timings": self.timings(), "metrics": self.metrics(),
                "notes": list(self.notes)}


def _boxes(boxes) -> list[dict]:
    return [b.to_dict() for b in boxes]


def _dets(d: Detections2D | None) -> list[dict] | None:
    return None if d is None else d.to_dicts()


def _tracks(arr) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(arr, dtype=float)]


def _record(role: str, item, run: GraphRun, m: int) -> dict:
    """The JSON of one message of a node."""
    if role == "preprocess":
        return {"stamp_ns": int(item.stamp_ns), "role": item.role, "cloud": item.aggregate,
                "stages": {k: int(v) for k, v in item.stages.items()},
                "stage_ms": {k: round(float(v), 3) for k, v in item.ms.items()}}
    if role == "cluster":
        p = run.published[m]
        return {"frames": [int(run.source.indices[k]) for k in p.frames],
                "stamp_ns": int(p.stamp_ns), "n_points": len(p.cloud),
                "cluster_sizes": [int(len(c)) for c in item.clusters],
                "boxes": _boxes(item.boxes)}
    if role == "map_lookup":
        return {"boxes": None if item is None else _boxes(item)}
    if role == "projection":
        return {"projections": None if item is None else item.to_dicts()}
    if role == "detector":
        return {"detections": _dets(item)}
    if role == "matcher":
        if item is None:
            return {"boxes": None, "skipped": "no projection or no image"}
        return {"boxes": _boxes(item.boxes), "skipped": item.skipped,
                "det_index": None if item.matches is None else
                [int(v) for v in item.matches.det_index]}
    return {"tracks": _tracks(item)}

