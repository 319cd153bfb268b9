"""The three tracker node schemas on the real deployed params file.

The expected values and key order come from the file itself, read by a plain YAML
loader (which, like ROS 2, reads the unquoted ``model_path: None`` as the string "None").
"""

from __future__ import annotations

import dataclasses
import difflib

import pytest
from conftest import REFERENCE_PARAMS as REF
from ruamel.yaml import YAML

from workbench.cli import main
from workbench.errors import ParamsError
from workbench.params import (
    NODE_SCHEMAS,
    ParamsFile,
    Tracker2DParams,
    Tracker3DClustersParams,
    Tracker3DMatchesParams,
    specs,
)

NAMESPACES = ("loki_1", "odin_1")
NODES = {"tracker_2d_node": Tracker2DParams,
         "tracker_3d_node_clusters": Tracker3DClustersParams,
         "tracker_3d_node_matches": Tracker3DMatchesParams}


@pytest.fixture(scope="module")
def ref(ref_path) -> ParamsFile:
    return ParamsFile.load(ref_path)


@pytest.fixture(scope="module")
def plain(ref) -> dict:
    """The file as a plain YAML 1.2 loader reads it (independent of ParamsFile)."""
    return YAML(typ="safe", pure=True).load(REF.read_text())


def changed_lines(a: str, b: str) -> tuple[list[str], list[str]]:
    diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0))
    return ([ln[1:] for ln in diff if ln.startswith("-") and not ln.startswith("---")],
            [ln[1:] for ln in diff if ln.startswith("+") and not ln.startswith("+++")])


def problems(text: str, node: str) -> list[tuple[str, str, str]]:
    return [(p.path, p.severity, p.message) for p in ParamsFile.from_text(text).check()
            if node in p.path]


# ------------------------------------------------------------------------------ the deployed file


def test_schemas_are_registered_with_the_deployed_keys_in_file_order(plain):
    for node, cls in NODES.items():
        assert NODE_SCHEMAS[node] is cls and cls.node_name == node
        for ns in NAMESPACES:
            assert [s.name for s in specs(cls)] == list(plain[ns][node]["ros__parameters"])
    by = {s.name: s for s in specs(Tracker2DParams)}
    assert by["dim"].choices == (2, 3) and by["metric"].choices == ("euclidean", "cosine")
    assert (by["budget"].type, by["max_age"].type, by["n_init"].type, by["dim"].type) == (
        int, int, int, int)  # SEMANTICS.md: integers that must stay integers
    assert by["max_iou_distance"].type is float and by["model_path"].type is str


def test_deployed_values_in_both_namespaces(ref, plain):
    for node, cls in NODES.items():
        for ns in NAMESPACES:
            in_file = plain[ns][node]["ros__parameters"]
            got = ref.node_params(node, ns)
            assert isinstance(got, cls) and got == cls()  # the defaults are the deployed values
            assert got.to_dict() == in_file and list(got.to_dict()) == list(in_file)
            assert type(got.matching_threshold) is float and type(got.max_age) is int
    assert ref.node_params("tracker_3d_node_matches", "loki_1").model_path == "None"
    assert plain["loki_1"]["tracker_3d_node_clusters"]["ros__parameters"]["model_path"] == "None"
    assert (Tracker2DParams().max_age, Tracker3DClustersParams().max_age) == (
        plain["loki_1"]["tracker_2d_node"]["ros__parameters"]["max_age"],
        plain["loki_1"]["tracker_3d_node_clusters"]["ros__parameters"]["max_age"])


def test_params_check_is_clean(ref, capsys):
    assert [p for p in ref.check() if "tracker" in p.path] == []
    for cls in NODES.values():
        assert cls().warnings() == []
    assert main(["params", "check", str(REF)]) == 0
    assert "tracker" not in capsys.readouterr().out


# ------------------------------------------------------------------------------ apply and save


def test_apply_changes_only_the_tuned_lines(ref, tmp_path):
    m = dataclasses.replace(ref.node_params("tracker_3d_node_matches", "loki_1"), max_age=5,
                            n_init=2, max_iou_distance=0.7)
    t2 = dataclasses.replace(ref.node_params("tracker_2d_node", "odin_1"), metric="cosine",
                             matching_threshold=0.3, budget=100)
    out = ref.apply(m, "loki_1").apply(t2, "odin_1").save(tmp_path / "params.yaml")
    removed, added = changed_lines(REF.read_text(), out.read_text())
    assert removed == ["      max_iou_distance: 0.9", "      max_age: 3", "      n_init: 3",
                       '      metric: "euclidean"', "      matching_threshold: 0.2",
                       "      budget: 10"]
    assert added == ["      max_iou_distance: 0.7", "      max_age: 5", "      n_init: 2",
                     '      metric: "cosine"', "      matching_threshold: 0.3",
                     "      budget: 100"]
    la, lb = REF.read_bytes().split(b"\n"), out.read_bytes().split(b"\n")
    assert len(la) == len(lb) and sum(a != b for a, b in zip(la, lb, strict=True)) == 6
    doc = YAML(typ="safe", pure=True).load(out.read_text())
    got = doc["loki_1"]["tracker_3d_node_matches"]["ros__parameters"]
    assert (got["max_age"], got["n_init"], got["max_iou_distance"]) == (5, 2, 0.7)
    assert doc["odin_1"]["tracker_3d_node_matches"]["ros__parameters"]["max_age"] == 3
    assert doc["odin_1"]["tracker_2d_node"]["ros__parameters"]["metric"] == "cosine"
    back = ParamsFile.load(out)
    assert back.check() == []
    assert back.node_params("tracker_3d_node_matches", "loki_1") == m
    assert back.node_params("tracker_2d_node", "odin_1") == t2
    assert back.node_params("tracker_3d_node_clusters", "loki_1") == Tracker3DClustersParams()
    for cls in NODES.values():  # the deployed values change nothing
        assert ref.apply(cls()).text == ref.text


def test_apply_in_every_namespace_keeps_model_path_none(ref):
    new = ref.apply(dataclasses.replace(Tracker3DClustersParams(), max_age=10))
    removed, added = changed_lines(ref.text, new.text)
    assert removed == ["      max_age: 3"] * 2 and added == ["      max_age: 10"] * 2
    assert new.text.count("      model_path: None\n") == ref.text.count(
        "      model_path: None\n") == 4  # the unquoted None stays as it was written


def test_cli_set_a_tracker_key(ref_path, tmp_path, capsys):
    out = tmp_path / "out.yaml"
    assert main(["params", "set", str(ref_path), "tracker_3d_node_clusters.n_init=2",
                 "--namespace", "loki_1", "--out", str(out)]) == 0
    assert changed_lines(ref_path.read_text(), out.read_text()) == (["      n_init: 3"],
                                                              ["      n_init: 2"])
    assert main(["params", "set", str(ref_path), "tracker_2d_node.metric=manhattan",
                 "--out", str(tmp_path / "bad.yaml")]) == 2  # bad input: exit 2
    assert "loki_1.tracker_2d_node.metric: expected one of 'euclidean', 'cosine'" in \
        capsys.readouterr().err
    assert not (tmp_path / "bad.yaml").exists()


# ------------------------------------------------------------------------------ bad values


@pytest.mark.parametrize(("cls", "field", "value", "message"), [
    (Tracker2DParams, "dim", 4, "dim: expected one of 2, 3, got 4"),
    (Tracker2DParams, "dim", 3, "dim: tracker_2d_node is the 2D tracker (it reads "
     "Detection2DArray); dim 3 makes the node subscribe to Detection3DArray"),
    (Tracker3DMatchesParams, "dim", 2, "dim: tracker_3d_node_matches is the 3D tracker"),
    (Tracker2DParams, "metric", "l2", "metric: expected one of 'euclidean', 'cosine', got 'l2'"),
    (Tracker2DParams, "matching_threshold", -0.1,
     "matching_threshold: out of range: expected >= 0 distance, got -0.1"),
    (Tracker2DParams, "budget", -1, "budget: out of range: expected >= 0 samples, got -1"),
    (Tracker2DParams, "budget", 10.0, "budget: expected int, got 10.0"),
    (Tracker3DClustersParams, "max_iou_distance", 1.2,
     "max_iou_distance: out of range: expected 0..1 1 - IoU, got 1.2"),
    (Tracker3DClustersParams, "max_age", -1, "max_age: out of range: expected >= 0 frames"),
    (Tracker3DClustersParams, "n_init", True, "n_init: expected int, got True"),
    (Tracker2DParams, "model_path", "None", "model_path: 'None' is not a path: ROS 2 reads it "
     "as a string, so the 2D node looks for a file of that name"),
    (Tracker2DParams, "model_path", "", "model_path: '' is not a path"),
    (Tracker2DParams, "input_det_topic", " ", "input_det_topic: an empty topic name"),
    (Tracker3DMatchesParams, "output_det_topic", "detection/matched_detections",
     "output_det_topic: 'detection/matched_detections' is also input_det_topic"),
])
def test_bad_values_are_rejected_naming_the_key(cls, field, value, message):
    with pytest.raises(ParamsError) as exc:
        dataclasses.replace(cls(), **{field: value})
    assert exc.value.problems[0].startswith(message), exc.value.problems


def test_warnings_for_values_that_do_not_do_what_they_say():
    assert Tracker2DParams(budget=0).warnings() == [
        "budget: 0 keeps every sample, not none (deep_sort trims a track's samples to "
        "samples[-budget:], and [-0:] is the whole list)"]
    samples = [1, 2, 3]
    assert samples[-0:] == samples  # the slice the warning is about
    assert Tracker3DClustersParams(max_iou_distance=1.0).warnings()[0].startswith(
        "max_iou_distance: 1.0 matches tracks and detections that do not overlap at all")
    assert Tracker3DClustersParams(max_iou_distance=0.99).warnings() == []
    for n in (0, 1):
        assert Tracker3DMatchesParams(n_init=n).warnings() == [
            f"n_init: {n} confirms a track on its second hit, as 2 does (a track starts "
            "tentative with 1 hit and is confirmed only in an update, when hits >= n_init)"]
    assert Tracker3DMatchesParams(n_init=2).warnings() == []
    assert Tracker2DParams(metric="cosine", matching_threshold=2.0).warnings()[0].startswith(
        "matching_threshold: 2.0 >= 2, the largest cosine distance")
    assert Tracker2DParams(metric="euclidean", matching_threshold=2.0).warnings() == []
    assert Tracker3DClustersParams(model_path="model/x.pb").warnings() == [
        "model_path: 'model/x.pb' is not used: the 3D tracker loads no encoder (every "
        "appearance distance is 0)"]
    for spelled in ("None", "null", "~"):
        assert Tracker3DClustersParams(model_path=spelled).warnings() == []


def test_bad_values_in_the_file_are_errors_naming_the_path(ref):
    lines = ref.text.split("\n")
    start = lines.index("  tracker_2d_node:")  # loki_1's
    edits = {'      model_path: "model/tracker-mars-small128.pb"': "      model_path: None",
             "      matching_threshold: 0.2": "      matching_threshold: 1",
             "      max_age: 30": "      max_age: 30.0"}
    for i in range(start, start + 13):
        lines[i] = edits.get(lines[i], lines[i])
    got = problems("\n".join(lines), "tracker_2d_node")
    assert ("loki_1.tracker_2d_node.matching_threshold", "error",
            "float key given as int 1; ROS 2 reads it as an integer, write 1.0 (rclcpp refuses "
            "an integer for a double parameter)") in got
    assert ("loki_1.tracker_2d_node.max_age", "error", "expected int, got 30.0") in got
    assert any(p == "loki_1.tracker_2d_node.model_path" and s == "error" and
               m.startswith("'None' is not a path") for p, s, m in got)
    assert not [g for g in got if g[0].startswith("odin_1")]
    # a 3D node given dim 2 in the file
    text = ref.text.replace("      dim: 3\n", "      dim: 2\n", 1)
    assert problems(text, "tracker_3d") == [
        ("loki_1.tracker_3d_node_clusters.dim", "error", "tracker_3d_node_clusters is the 3D "
         "tracker (it reads Detection3DArray); dim 2 makes the node subscribe to "
         "Detection2DArray on input_det_topic instead")]
    with pytest.raises(ParamsError, match=r"loki_1\.tracker_3d_node_matches\.max_age: out of "
                       r"range: expected >= 0 frames, got -1"):
        ref.set("tracker_3d_node_matches", "max_age", -1, "loki_1")
    with pytest.raises(ParamsError, match=r"n_inti: unknown key; did you mean 'n_init'\?"):
        ref.set("tracker_3d_node_matches", "n_inti", 2)


def test_missing_keys_warn(ref):
    text = ref.text.replace("      budget: 10\n", "", 1)
    got = problems(text, "tracker")
    assert got == [("loki_1.tracker_2d_node.budget", "warning",
                    "missing key; the node falls back to its built-in default")]


def test_from_dict_and_unknown_keys():
    p = Tracker3DMatchesParams.from_dict({"max_age": 7, "metric": "cosine"})
    assert (p.max_age, p.metric, p.n_init) == (7, "cosine", 3)
    assert Tracker3DMatchesParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParamsError, match=r"max_ages: unknown key; did you mean 'max_age'\?"):
        Tracker2DParams.from_dict({"max_ages": 3})


# ------------------------------------------------------------------------------ the widget panel


def test_panel_builds_dropdowns_and_reverts_a_rejected_value():
    from workbench.ui import ParamPanel

    seen = []
    panel = ParamPanel(Tracker3DClustersParams(), on_change=seen.append)
    assert list(panel.widgets) == [s.name for s in specs(Tracker3DClustersParams)]
    assert list(panel.widgets["metric"].options) == ["euclidean", "cosine"]
    panel.widgets["max_age"].value = 6
    assert panel.params.max_age == 6 and seen[-1] is panel.params
    panel.widgets["dim"].value = 2  # the 2D tracker on the clusters' topic: refused
    assert panel.params.dim == 3 and panel.widgets["dim"].value == 3
    assert "dim: tracker_3d_node_clusters is the 3D tracker" in panel.problem
    assert len(seen) == 1
