"""workbench.fidelity and ``workbench fidelity``: a bag written from a deployed-mode run (inputs
and outputs, sqlite3 and mcap) replays with no difference; each single perturbation is found
at the right node and frames with the right cause and nothing else; float32 round-off never
counts; bad bags get one clear line.

The truth of each perturbation is the perturbation itself: which frames it changes is read
from the two runs' outputs (the file's values and the robot's), not from the report.
"""

import dataclasses
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.fidelity import CAUSES, Tolerance, compare_boxes, compare_clouds, fidelity
from workbench.io import rosmsgs
from workbench.io.bag import BagError
from workbench.pipeline import Graph
from workbench.pipeline.publish import bag_messages, write_messages
from workbench.sample import ensure_sample, sample_params_path

PARAMS = sample_params_path()
CLUSTERS = "/loki_1/detection/detections_clusters"
AGG = "/loki_1/preprocess/filteredPcl/agg"
LIDAR = "/livox/lidar"


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """A generated room with a seed no other test uses (13), 24 frames."""
    from workbench.sim import simulate

    return simulate(tmp_path_factory.mktemp("fid") / "rec", frames=24, seed=13, lidar="mid70",
                    camera="plumb_bob", write_map=True, map_furniture=False, progress=False)


@pytest.fixture(scope="module")
def file_run(room):
    """The run with the file's values: what the workbench replays."""
    return Graph.from_params(PARAMS).run(room)


def _bag(tmp_path, run, name="robot", storage="mcap", edit=None):
    msgs = bag_messages(run, inputs=True)
    if edit is not None:
        msgs = edit(msgs)
    return write_messages(tmp_path / name, msgs, storage=storage)


def _cluster_stamps(run) -> dict[int, list]:
    """Published stamp -> the clusters' boxes (centre, size, yaw) of a run."""
    out = run.outputs["clustering_node"]
    return {int(p.stamp_ns): [np.r_[b.center, b.size, b.yaw] for b in c.boxes]
            for p, c in zip(run.published, out.items, strict=True)}


def _frames_differing(a: dict, b: dict) -> set[int]:
    diff = set()
    for s in set(a) | set(b):
        x, y = a.get(s, []), b.get(s, [])
        if len(x) != len(y) or not all(np.allclose(u, v, atol=1e-6) for u, v in
                                       zip(sorted(x, key=tuple), sorted(y, key=tuple),
                                           strict=True)):
            diff.add(s)
    return diff


# ------------------------------------------------------------------------------ agreement
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_faithful_bag_has_no_difference(tmp_path, file_run, storage):
    bag = _bag(tmp_path, file_run, storage=storage)
    r = fidelity(bag, PARAMS)
    assert r.agrees, [d.to_dict() for d in r.differences[:3]]
    names = set(r.nodes)
    assert {"pcl_preprocessing_node", "clustering_node", "projection_node",
            "detection_matcher_node", "tracker_2d_node", "tracker_3d_node_clusters",
            "tracker_3d_node_matches"} <= names
    n_pub = sum(1 for c in file_run.outputs["clustering_node"].items if c.boxes)
    assert r.nodes["clustering_node"].compared == n_pub and n_pub >= 5
    assert r.nodes["tracker_2d_node"].compared == len(file_run.source)
    assert r.replay["bag_rate_hz"] == pytest.approx(10.0) and r.replay["fps"] > 0


# ------------------------------------------------------------------------------ one change at a time
def _only(r, node):
    assert {d.node for d in r.differences} == {node}, [d.to_dict() for d in r.differences]
    return r.differences


def test_another_cluster_tolerance_is_the_params_in_the_bag(tmp_path, room, file_run):
    g = Graph.from_params(PARAMS)
    g.set_params("clustering_node", cluster_tolerance=0.08)
    robot = g.run(room)
    r = fidelity(_bag(tmp_path, robot), PARAMS)
    diffs = _only(r, "clustering_node")
    truth = _frames_differing(_cluster_stamps(robot), _cluster_stamps(file_run))
    assert truth and {d.stamp_ns for d in diffs} == truth
    assert all(d.cause == "params" and "cluster_tolerance is 0.08" in d.why for d in diffs)
    assert r.params_in_bag == {"clustering_node": {"cluster_tolerance": [0.3, 0.08]}}


def test_a_dropped_clusters_message(tmp_path, file_run):
    dropped = {}

    def drop(msgs):
        idx = [i for i, m in enumerate(msgs) if m[0] == CLUSTERS]
        m = msgs.pop(idx[3])
        dropped["stamp"] = m[3].header.stamp.sec * 10**9 + m[3].header.stamp.nanosec
        return msgs

    r = fidelity(_bag(tmp_path, file_run, edit=drop), PARAMS)
    (d,) = _only(r, "clustering_node")
    assert d.stamp_ns == dropped["stamp"] and d.kind == "missing_in_bag"
    assert d.cause == "dropped"
    assert d.frame == next(p.closing for p in file_run.published
                           if p.stamp_ns == dropped["stamp"])


def test_an_odd_step_without_the_deployed_defect(tmp_path, room):
    """The file says step 5; the robot's clustering node does not have the odd-step defect
    that the deployed node has (and the workbench models in deployed mode)."""
    text = Path(PARAMS).read_text(encoding="utf-8")
    assert "step: 30" in text
    params5 = tmp_path / "params_step5.yaml"
    params5.write_text(text.replace("step: 30", "step: 5"), encoding="utf-8")
    g = Graph.from_params(params5, options={"deployed_odd_step": False})
    robot = g.run(room)
    replayed = Graph.from_params(params5).run(room)
    r = fidelity(_bag(tmp_path, robot), params5)
    diffs = _only(r, "clustering_node")
    truth = _frames_differing(_cluster_stamps(robot), _cluster_stamps(replayed))
    assert truth and {d.stamp_ns for d in diffs} == truth
    assert all(d.cause == "defect" and "odd step" in d.why for d in diffs)
    assert all(set(d.kind.split(",")) <= {"size", "yaw", "center"} for d in diffs)


def test_one_box_shifted_5_cm(tmp_path, room, monkeypatch):
    import workbench.pipeline.graph as graph_module

    real = graph_module.cluster_and_fit
    calls = {"n": 0, "stamp": None}

    def shifted(cloud, *a, **k):
        res = real(cloud, *a, **k)
        calls["n"] += 1
        if calls["n"] == 4:
            b = res.boxes[0]
            res.boxes[0] = dataclasses.replace(b, center=b.center + np.array([0.05, 0, 0]))
        return res

    monkeypatch.setattr(graph_module, "cluster_and_fit", shifted)
    robot = Graph.from_params(PARAMS).run(room)
    monkeypatch.setattr(graph_module, "cluster_and_fit", real)
    stamp = int(robot.published[3].stamp_ns)
    r = fidelity(_bag(tmp_path, robot), PARAMS)
    (d,) = _only(r, "clustering_node")
    assert d.stamp_ns == stamp and d.kind == "center" and d.cause == "unexplained"
    (detail,) = d.details
    assert detail["delta"] == pytest.approx(0.05, abs=1e-6)


def test_the_matchers_tresh_changed(tmp_path, room, file_run):
    g = Graph.from_params(PARAMS)
    g.set_params("detection_matcher_node", tresh=0.6)
    robot = g.run(room)
    r = fidelity(_bag(tmp_path, robot), PARAMS)
    diffs = _only(r, "detection_matcher_node")

    def labels(run):
        out = run.outputs["detection_matcher_node"]
        return {int(p.stamp_ns): [b.label for b in (m.boxes if m else [])]
                for p, m in zip(run.published, out.items, strict=True)}

    a, b = labels(robot), labels(file_run)
    truth = {s for s in a if a[s] != b.get(s)}
    assert truth and {d.stamp_ns for d in diffs} == truth
    assert all(d.cause == "params" and "tresh is 0.6" in d.why for d in diffs)


# ------------------------------------------------------------------------------ the tolerance
def test_float32_round_off_never_counts():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-60, 60, (4000, 3))
    f32 = pts.astype(np.float32)
    ulps = np.nextafter(np.nextafter(f32, np.float32(np.inf)), np.float32(np.inf))  # 2 ulps
    tol = Tolerance()
    c = compare_clouds(pts, ulps.astype(np.float64), tol)
    assert not len(c["only_deployed"]) and not len(c["only_workbench"])
    moved = pts.copy()
    moved[7] += [1e-4, 0, 0]  # 0.1 mm: far above float32 round-off at 60 m (~4 um)
    c = compare_clouds(pts, moved, tol)
    assert len(c["only_deployed"]) == 1 and len(c["only_workbench"]) == 1

    ts = rosmsgs.typestore()

    def boxes(centres):
        rows = [{"center": c, "size": [0.5, 0.4, 1.7], "yaw": 0.3,
                 "hypotheses": [("Unknown", 0.0)], "id": i} for i, c in enumerate(centres)]
        return rosmsgs.boxes_from_detection3d_array(rosmsgs.detection3d_array_msg(
            ts, rows, 0, "map"))

    cs = rng.uniform(-50, 50, (6, 3))
    assert compare_boxes(boxes(cs), boxes(cs.astype(np.float32).astype(float)), tol) == []
    off = cs.copy()
    off[2, 1] += 2e-3
    (d,) = compare_boxes(boxes(cs), boxes(off), tol)
    assert d["kind"] == "center" and d["delta"] == pytest.approx(2e-3, rel=1e-6)


def test_a_bag_through_float32_agrees(tmp_path, file_run):
    """The aggregates and the cluster boxes as a float32 node would round them: no difference."""
    ts = rosmsgs.typestore()

    def round32(msgs):
        out = []
        for topic, ty, t, m in msgs:
            if topic == AGG:
                from workbench.io.bag import cloud_from_pointcloud2

                p = cloud_from_pointcloud2(m).points.astype(np.float32)
                p = np.nextafter(p, np.float32(np.inf))  # one more ulp than the message holds
                m = rosmsgs.pointcloud2_msg(ts, p, m.header.stamp.sec * 10**9
                                            + m.header.stamp.nanosec, m.header.frame_id)
            elif topic == CLUSTERS:
                for det in m.detections:
                    pos = det.bbox.center.position
                    pos.x, pos.y, pos.z = (float(np.float32(v)) for v in (pos.x, pos.y, pos.z))
                    size = det.bbox.size
                    size.x, size.y, size.z = (float(np.float32(v)) for v in
                                              (size.x, size.y, size.z))
            out.append((topic, ty, t, m))
        return out

    r = fidelity(_bag(tmp_path, file_run, edit=round32), PARAMS)
    assert r.agrees, [d.to_dict() for d in r.differences[:3]]


def test_causes_are_explained():
    assert set(CAUSES) == {"params", "defect", "dropped", "skipped", "order", "ransac",
                           "unexplained"}


# ------------------------------------------------------------------------------ the CLI and bad input
def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "workbench", *map(str, args)],
                          capture_output=True, text=True, check=False, cwd=cwd)


def test_the_cli_writes_the_report_and_exits_1_on_a_difference(tmp_path, room):
    g = Graph.from_params(PARAMS)
    g.set_params("detection_matcher_node", tresh=0.6)
    bag = _bag(tmp_path, g.run(room))
    p = _cli("fidelity", "--bag", bag, "--params", PARAMS, "--out", "rep", "--no-progress",
             cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    assert "detection_matcher_node" in p.stderr and "real time" in p.stdout
    doc = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert doc["nodes"]["detection_matcher_node"]["differ"] > 0
    assert (tmp_path / "rep" / "worst_detection_matcher_node.png").is_file()
    lines = (tmp_path / "rep" / "differences.jsonl").read_text().splitlines()
    assert len(lines) == len(doc["differences"])


def test_run_bag_out_writes_a_bag_that_replays_clean(tmp_path):
    p = _cli("run", "--data", ensure_sample(), "--out", "o", "--bag-out", "sample_bag",
             "--bag-inputs", "--bag-storage", "sqlite3", "--no-progress", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "sample_bag" / "metadata.yaml").is_file()
    again = _cli("run", "--data", ensure_sample(), "--out", "o2", "--bag-out", "sample_bag",
                 "--no-progress", cwd=tmp_path)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    assert not (tmp_path / "o2").exists()
    p = _cli("fidelity", "--bag", "sample_bag", "--params", PARAMS, "--out", "rep",
             "--no-progress", cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_bag_without_the_output_topics(tmp_path, file_run):
    only_inputs = _bag(tmp_path, file_run, edit=lambda ms: [m for m in ms if m[0] in (
        LIDAR, "/tf", "/tf_static", "/map")])
    p = _cli("fidelity", "--bag", only_inputs, "--params", PARAMS, "--out", "rep",
             cwd=tmp_path)
    assert p.returncode == 2
    line = p.stderr.strip()
    assert len(line.splitlines()) == 1
    assert "none of the deployed output topics" in line and CLUSTERS in line and LIDAR in line
    assert not (tmp_path / "rep").exists()


def test_a_type_it_cannot_decode_names_it_and_how_to_register(tmp_path, file_run):
    """Clusters recorded as the deployment's own type, in a bag that does not carry its
    definition (as Humble's sqlite3 bags): named, with --msg-dir; with --msg-dir it decodes."""
    from rosbags.typesys import get_types_from_msg

    msgdir = tmp_path / "msgs" / "robot_msgs" / "msg"
    msgdir.mkdir(parents=True)
    definition = "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n"
    (msgdir / "Clusters.msg").write_text(definition)
    ts = rosmsgs.typestore()
    ts.register(get_types_from_msg(definition, "robot_msgs/msg/Clusters"))
    Custom = ts.types["robot_msgs/msg/Clusters"]
    msgs = [(t, "robot_msgs/msg/Clusters", r, Custom(header=m.header, detections=m.detections))
            if t == CLUSTERS else (t, ty, r, m) for t, ty, r, m in bag_messages(
                file_run, inputs=True, typestore=ts)]
    bag = write_messages(tmp_path / "custom", msgs, storage="sqlite3", typestore=ts)
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:  # the bag no longer carries the type's definition
        con.execute("DELETE FROM message_definitions WHERE topic_type = ?",
                    ("robot_msgs/msg/Clusters",))
    p = _cli("fidelity", "--bag", bag, "--params", PARAMS, "--out", "rep", cwd=tmp_path)
    assert p.returncode == 2
    assert "robot_msgs/msg/Clusters" in p.stderr and "--msg-dir" in p.stderr
    assert "robot_msgs/msg/Clusters.msg" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "rep").exists()
    p = _cli("fidelity", "--bag", bag, "--params", PARAMS, "--msg-dir", tmp_path / "msgs",
             "--out", "rep", "--no-progress", cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_bag_whose_clock_runs_backwards(tmp_path, file_run):
    def back(msgs):
        out = []
        for t, ty, r, m in msgs:
            if t == LIDAR and m.header.stamp.nanosec == 500_000_000 and m.header.stamp.sec == 1:
                m.header.stamp.sec, m.header.stamp.nanosec = 0, 450_000_000  # 1.5 s -> 0.45 s
            out.append((t, ty, r, m))
        return out

    bag = _bag(tmp_path, file_run, edit=back)
    with pytest.raises(BagError, match="clock runs backwards on /livox/lidar"):
        fidelity(bag, PARAMS)


def test_track_ids_numbered_otherwise_agree_and_a_switch_is_found(tmp_path, file_run):
    """The robot's 2D tracker numbers its tracks from 100 (a consistent mapping: no
    difference); then, from one frame on, two tracks trade ids (a switch where it starts)."""
    TRACKS = "/loki_1/preprocess/yolo_tracker"
    counts = [len(m[3].detections) for m in bag_messages(file_run) if m[0] == TRACKS]
    k_swap = next(k for k, n in enumerate(counts) if n >= 2 and k > 3)

    def renumber(swap_from=None):
        def edit(msgs):
            k = 0
            for t, _ty, _r, m in msgs:
                if t != TRACKS:
                    continue
                for det in m.detections:
                    det.id = str(int(det.id) + 100)
                if swap_from is not None and k >= swap_from and len(m.detections) >= 2:
                    a, b = m.detections[0].id, m.detections[1].id
                    m.detections[0].id, m.detections[1].id = b, a
                k += 1
            return msgs
        return edit

    r = fidelity(_bag(tmp_path, file_run, "renumbered", edit=renumber()), PARAMS,
                 nodes=["tracker_2d_node"])
    assert r.agrees, [d.to_dict() for d in r.differences[:3]]
    assert all(int(a) == int(b) + 100 for a, b in r.nodes["tracker_2d_node"].id_map.items())
    r = fidelity(_bag(tmp_path, file_run, "swapped", edit=renumber(k_swap)), PARAMS,
                 nodes=["tracker_2d_node"])
    stamp = int(file_run.source.stamp_ns(k_swap))
    diffs = _only(r, "tracker_2d_node")
    assert diffs[0].stamp_ns == stamp and diffs[0].kind == "id_switch"
    assert all(d.kind == "id_switch" for d in diffs)
    assert set(r.nodes) == {"tracker_2d_node"}


def test_a_bag_recorded_under_other_topic_names(tmp_path, file_run):
    """The clusters recorded as /robot/clusters: not compared until --topics maps them."""
    renamed = _bag(tmp_path, file_run, "renamed", edit=lambda ms: [
        ("/robot/clusters" if t == CLUSTERS else t, ty, r, m) for t, ty, r, m in ms])
    r = fidelity(renamed, PARAMS)
    assert "clustering_node" not in r.nodes
    assert any(CLUSTERS in n and "not in the bag" in n for n in r.notes)
    (tmp_path / "topics.yaml").write_text("clustering_node: /robot/clusters\n")
    p = _cli("fidelity", "--bag", renamed, "--params", PARAMS, "--topics", "topics.yaml",
             "--nodes", "clustering_node", "--out", "rep", "--json", "--no-progress",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["agrees"] and doc["nodes"]["clustering_node"]["topic"] == "/robot/clusters"
    assert doc["nodes"]["clustering_node"]["compared"] >= 5


def test_the_robots_ransac_drew_other_samples(tmp_path, room):
    """The robot's floor RANSAC seeded otherwise (7, not PCL's 12345): only the preprocessing
    node differs, by a few points, at frames where another seed changes the workbench's own
    cloud (cause ransac); the clustering node, fed the robot's cloud, agrees."""
    robot = Graph.from_params(PARAMS, options={"floor_seed": 7}).run(room)
    r = fidelity(_bag(tmp_path, robot), PARAMS)
    diffs = _only(r, "pcl_preprocessing_node")
    assert diffs and all(d.cause == "ransac" and d.kind == "points" for d in diffs)
    assert r.nodes["clustering_node"].differ == 0
