"""detection_matcher_node's approximate-time synchronisation replayed on stamps, and its schema."""

from __future__ import annotations

import difflib

import numpy as np
import pytest
import yaml
from conftest import REFERENCE_PARAMS as REF

from workbench.errors import ParamsError, WorkbenchError
from workbench.fusion import MATCHER_STREAMS, synchronise
from workbench.params import NODE_SCHEMAS, DetectionMatcherParams, MapLookupParams, ParamsFile


@pytest.fixture(scope="module")
def ref(ref_path) -> ParamsFile:
    return ParamsFile.load(ref_path)


def changed(a: str, b: str) -> tuple[list[str], list[str]]:
    diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0))
    return ([ln[1:] for ln in diff if ln.startswith("-") and not ln.startswith("---")],
            [ln[1:] for ln in diff if ln.startswith("+") and not ln.startswith("+++")])


# ------------------------------------------------------------------------------ synchroniser


def test_synchronised_streams_give_one_set_per_frame():
    rng = np.random.default_rng(3)
    t = np.arange(50) * 0.1
    clusters = t + 0.0
    proj = t + 0.0  # projection_node stamps its output with the clusters' header
    dets = t + rng.uniform(-0.02, 0.02, 50)
    r = synchronise([proj, dets, clusters], params=DetectionMatcherParams())
    assert r.names == MATCHER_STREAMS and (r.slop, r.queue_size) == (0.3, 100)
    assert r.sets.tolist() == [[i, i, i] for i in range(50)]
    assert r.skipped() == {"projections": [], "detections": [], "clusters": []}


def test_missing_camera_frames_skip_those_cluster_frames():
    t = np.arange(10) * 1.0
    dets = np.delete(t, [3, 7]) + 0.05
    r = synchronise([t, dets, t], slop=0.3, queue_size=100)
    assert r.sets[:, 0].tolist() == [0, 1, 2, 4, 5, 6, 8, 9]
    assert r.skipped() == {"projections": [3, 7], "detections": [], "clusters": [3, 7]}
    assert [len(x) for x in r.left] == [2, 0, 2]
    lines = r.report()
    assert "projections: 8 of 10 used; skipped 2" in lines[1] and "[3, 7]" in lines[1]


def test_streams_further_apart_than_the_slop_never_sync():
    t = np.arange(5) * 1.0
    r = synchronise([t, t + 0.4, t], slop=0.3, queue_size=100)
    assert len(r) == 0 and r.skipped()["detections"] == [0, 1, 2, 3, 4]
    # within the slop of each other but spanning exactly the slop: not emitted (max - min < slop)
    assert len(synchronise([[0.0], [0.25]], slop=0.25, queue_size=5)) == 0
    assert len(synchronise([[0.0], [0.24]], slop=0.25, queue_size=5)) == 1


def test_nearest_candidates_first_and_each_message_used_once():
    # detection 0.10 arrives last: candidates in projections 0.00 and 0.12 -> nearest 0.12
    r = synchronise([[0.0, 0.12], [0.10], [0.0, 0.12]], slop=0.2, queue_size=10,
                    arrivals=[[0.0, 0.12], [0.5], [0.0, 0.12]])
    assert r.sets.tolist() == [[1, 0, 1]]
    assert r.skipped() == {"projections": [0], "detections": [], "clusters": [0]}


def test_queue_overflow_drops_the_oldest():
    # b arrives 10 s late; queue_size 2: a keeps only its 2 newest messages
    a = [0.0, 1.0, 2.0, 3.0]
    r = synchronise([a, a], slop=0.5, queue_size=2, arrivals=[a, [10.0, 11.0, 12.0, 13.0]],
                    names=["a", "b"])
    assert r.dropped[0].tolist() == [0, 1] and r.dropped[1].tolist() == [0]
    assert r.sets.tolist() == [[2, 2], [3, 3]]
    assert r.left[1].tolist() == [1] and r.skipped() == {"a": [0, 1], "b": [0, 1]}
    assert r.emitted_at.tolist() == [12.0, 13.0]


def test_equal_stamps_on_one_topic_replace():
    r = synchronise([[1.0, 1.0], [1.0]], slop=0.1, queue_size=5, arrivals=[[0.0, 0.5], [2.0]])
    assert r.replaced[0].tolist() == [0] and r.sets.tolist() == [[1, 0]]


def test_bad_sync_input_is_named():
    with pytest.raises(WorkbenchError, match="slop"):
        synchronise([[0.0], [0.0]], slop=0.0)
    with pytest.raises(WorkbenchError, match="queue_size"):
        synchronise([[0.0], [0.0]], slop=0.1, queue_size=0)
    with pytest.raises(WorkbenchError, match=r"stamps\[1\]\[0\]: expected a finite stamp"):
        synchronise([[0.0], [np.nan]], slop=0.1)
    with pytest.raises(WorkbenchError, match="at least 2 streams"):
        synchronise([[0.0]], slop=0.1)
    with pytest.raises(WorkbenchError, match=r"arrivals\[0\]"):
        synchronise([[0.0], [0.0]], slop=0.1, arrivals=[[0.0, 1.0], [0.0]])
    assert len(synchronise([[], [], []], slop=0.1)) == 0


# ------------------------------------------------------------------------------ schemas


def test_deployed_file_gives_the_deployed_matcher_and_lookup_values(ref):
    plain = yaml.safe_load(REF.read_text())
    for ns in ("loki_1", "odin_1"):
        p = ref.node_params("detection_matcher_node", ns)
        assert isinstance(p, DetectionMatcherParams) and p == DetectionMatcherParams()
        assert p.to_dict() == plain[ns]["detection_matcher_node"]["ros__parameters"]
        assert (p.tresh, p.time_toll, p.queue_size, p.only_match) == (0.2, 0.3, 100, False)
        assert type(p.queue_size) is int and type(p.tresh) is float
        q = ref.node_params("map_lookup_node", ns)
        assert isinstance(q, MapLookupParams) and q == MapLookupParams()
        assert q.to_dict() == plain[ns]["map_lookup_node"]["ros__parameters"]
    assert NODE_SCHEMAS["detection_matcher_node"] is DetectionMatcherParams
    assert NODE_SCHEMAS["map_lookup_node"] is MapLookupParams
    assert not [p for p in ref.check()
                if "detection_matcher_node" in p.path or "map_lookup_node" in p.path]


def test_apply_changes_only_the_tuned_lines(ref):
    new = ref.apply(DetectionMatcherParams(tresh=0.35, only_match=True), "loki_1")
    removed, added = changed(ref.text, new.text)
    assert removed == ["      tresh: 0.2", "      only_match: false"]
    assert added == ["      tresh: 0.35", "      only_match: true"]
    assert new.node_params("detection_matcher_node", "loki_1").tresh == 0.35
    assert new.node_params("detection_matcher_node", "odin_1").tresh == 0.2
    assert ref.apply(DetectionMatcherParams()).text == ref.text
    assert ref.apply(MapLookupParams()).text == ref.text
    t = ref.apply(DetectionMatcherParams(time_toll=0.1, queue_size=10))
    removed, added = changed(ref.text, t.text)
    assert sorted(added) == sorted(["      time_toll: 0.1", "      queue_size: 10"] * 2)
    m = ref.apply(MapLookupParams(synchronised=True), "odin_1")
    assert changed(ref.text, m.text) == (["      synchronised: false"],
                                         ["      synchronised: true"])


@pytest.mark.parametrize("key,value,match", [
    ("tresh", 1.5, "tresh: out of range: expected 0..1 IoU, got 1.5"),
    ("tresh", -0.1, "tresh: out of range"),
    ("time_toll", 0.0, "time_toll: out of range: expected > 0 s"),
    ("queue_size", 0, "queue_size: out of range: expected >= 1 messages"),
    ("queue_size", 2.5, "queue_size: expected int, got 2.5"),
    ("only_match", "yes", "only_match: expected bool"),
])
def test_bad_values_are_named(ref, key, value, match):
    with pytest.raises(ParamsError, match=match):
        DetectionMatcherParams(**{key: value})
    with pytest.raises(ParamsError, match=f"loki_1.detection_matcher_node.{match}"):
        ref.set("detection_matcher_node", key, value, "loki_1")


def test_bad_values_in_the_file_are_reported(ref):
    text = ref.text.replace("      tresh: 0.2", "      tresh: 2", 1).replace(
        "      time_toll: 0.3", "      time_toll: 1", 1)
    problems = [str(p) for p in ParamsFile.from_text(text).check()]
    assert any("loki_1.detection_matcher_node.tresh" in p for p in problems)
    assert any("loki_1.detection_matcher_node.time_toll" in p and "float" in p
               for p in problems)
    with pytest.raises(ParamsError, match="synchronised: expected bool"):
        MapLookupParams(synchronised=1)
    with pytest.raises(ParamsError, match="unknown key; did you mean 'tresh'"):
        DetectionMatcherParams.from_dict({"thresh": 0.3})
    assert DetectionMatcherParams(tresh=0.0).warnings()
