"""Params files read strictly: duplicate keys, unknown (misspelt) nodes, one namespace per
read, unknown keys refused at run time (``lenient=True`` ignores them with a warning)."""

from __future__ import annotations

import json
import warnings

import pytest

from workbench.cli import main
from workbench.errors import ParamsError
from workbench.params import (
    ClusteringParams,
    ParamsFile,
    PclPreprocessingParams,
    UnknownKeyWarning,
    load_node_params,
)

#: Two robots; in loki_1 the clustering node is misspelt (its values would never reach the
#: deployed clustering_node), odin_1's is right and differs from the defaults.
MISSPELT = """\
loki_1:
  pcl_preprocessing_node:
    ros__parameters:
      crop: true
  clustring_node:
    ros__parameters:
      step: 10
odin_1:
  pcl_preprocessing_node:
    ros__parameters:
      crop: true
  clustering_node:
    ros__parameters:
      step: 20
      min_cluster_size: 50
"""


def _message(exc: pytest.ExceptionInfo) -> str:
    return "\n".join(exc.value.problems)


# ------------------------------------------------------------------------------- duplicates


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # a parameter twice
        ("ns:\n  clustering_node:\n    ros__parameters:\n      step: 30\n      OBB: true\n"
         "      step: 10\n", ["p.yaml:6: duplicate key 'step' (first at line 4)"]),
        # a nested parameter twice
        ("ns:\n  costmap:\n    ros__parameters:\n      layer:\n        r: 0.5\n        r: 0.4\n",
         ["p.yaml:6: duplicate key 'r' (first at line 5)"]),
        # a node twice in one namespace
        ("ns:\n  clustering_node:\n    ros__parameters:\n      step: 30\n  other:\n"
         "    ros__parameters:\n      a: 1\n  clustering_node:\n    ros__parameters:\n"
         "      step: 10\n", ["p.yaml:8: duplicate key 'clustering_node' (first at line 2)"]),
        # a namespace twice at the top level
        ("ns:\n  a:\n    ros__parameters:\n      x: 1\nns:\n  b:\n    ros__parameters:\n"
         "      y: 2\n", ["p.yaml:5: duplicate key 'ns' (first at line 1)"]),
        # ros__parameters twice, and a quoted spelling of the same key
        ("n:\n  ros__parameters:\n    x: 1\n  ros__parameters:\n    'x': 2\n",
         ["p.yaml:4: duplicate key 'ros__parameters' (first at line 2)"]),
        ("n:\n  ros__parameters: {x: 1, 'x': 2}\n",
         ["p.yaml:2: duplicate key 'x' (first at line 2)"]),
        # every duplicate is named, not only the first
        ("n:\n  ros__parameters:\n    x: 1\n    x: 2\n    y: 1\n    y: 2\n",
         ["p.yaml:4: duplicate key 'x' (first at line 3)",
          "p.yaml:6: duplicate key 'y' (first at line 5)"]),
        # one node in two entries, written differently
        ("loki_1:\n  clustering_node:\n    ros__parameters:\n      step: 30\n"
         "/loki_1/clustering_node:\n  ros__parameters:\n    step: 10\n",
         ["p.yaml:5: duplicate node '/loki_1/clustering_node' (first at line 2)"]),
    ],
)
def test_duplicates_are_refused_naming_both_lines(text, expected):
    with pytest.raises(ParamsError) as exc:
        ParamsFile.from_text(text, "p.yaml")
    assert exc.value.problems == expected


def test_same_key_in_different_mappings_is_fine():
    text = ("loki_1:\n  clustering_node:\n    ros__parameters:\n      step: 30\n"
            "odin_1:\n  clustering_node:\n    ros__parameters:\n      step: 30\n")
    assert ParamsFile.from_text(text).namespaces_with("clustering_node") == ["loki_1", "odin_1"]


def test_duplicate_in_the_real_file_is_refused_by_every_reader(ref_path, tmp_path, capsys):
    text = ref_path.read_text()
    at = text.index("      step: 30\n") + len("      step: 30\n")
    bad = tmp_path / "dup.yaml"
    bad.write_text(text[:at] + "      step: 10\n" + text[at:])
    first = text[:at].count("\n")
    msg = f"{bad}:{first + 1}: duplicate key 'step' (first at line {first})"
    with pytest.raises(ParamsError) as exc:
        ParamsFile.load(bad)
    assert exc.value.problems == [msg]
    with pytest.raises(ParamsError, match="duplicate key 'step'"):
        load_node_params(bad)
    # params check exits 1 with it; params set writes nothing
    assert main(["params", "check", str(bad)]) == 1
    assert capsys.readouterr().out.splitlines() == [f"error: {msg}"]
    out = tmp_path / "out.yaml"
    assert main(["params", "set", str(bad), "clustering_node.step=12", "--out", str(out)]) == 2
    assert not out.exists()


# ------------------------------------------------------------------------------- unknown nodes


def test_check_reports_a_misspelt_node_with_a_suggestion():
    problems = ParamsFile.from_text(MISSPELT, "m.yaml").check()
    errors = [p for p in problems if p.severity == "error"]
    assert [str(p) for p in errors] == [
        "loki_1.clustring_node: unknown node; did you mean clustering_node?"]
    assert errors[0].line == 5


@pytest.mark.parametrize("name", ["clustering_node_2", "clustering_node2", "my_camera_node",
                                  "pcl_preprocessing_costmap", "lifecycle_manager_lidar"])
def test_other_nodes_without_a_schema_stay_accepted(name):
    text = f"ns:\n  {name}:\n    ros__parameters:\n      a: 1\n"
    assert ParamsFile.from_text(text).check() == []


def test_every_node_of_the_deployed_file_is_known_or_far_from_a_known_one(ref_path):
    assert ParamsFile.load(ref_path).check() == []


def test_misspelt_node_is_never_answered_from_another_namespace():
    pf = ParamsFile.from_text(MISSPELT, "m.yaml")
    assert pf.default_namespace() == "loki_1"
    with pytest.raises(ParamsError) as exc:
        pf.node_params("clustering_node")
    assert _message(exc) == (
        "m.yaml: no node 'clustering_node' in namespace 'loki_1' (chosen as no namespace was "
        "given; namespaces with it: 'odin_1'); loki_1.clustring_node (line 5): unknown node; "
        "did you mean clustering_node?")
    with pytest.raises(ParamsError, match="did you mean clustering_node"):
        pf.get("clustering_node")
    with pytest.raises(ParamsError, match="did you mean clustering_node"):
        pf.node_params("clustering_node", "loki_1")
    assert not pf.has_node("clustering_node") and pf.has_node("clustering_node", "odin_1")
    # asked for explicitly, odin_1's node is there
    assert pf.node_params("clustering_node", "odin_1").step == 20


def test_misspelt_node_in_the_real_file(ref_path, tmp_path, capsys):
    text = ref_path.read_text()
    assert text.count("  clustering_node:\n") == 2
    bad = tmp_path / "clustring.yaml"
    bad.write_text(text.replace("  clustering_node:\n", "  clustring_node:\n", 1))
    # odin_1's clustering_node differs, so taking it would show
    odin_at = text.index("odin_1:")
    body = bad.read_text()
    bad.write_text(body[:odin_at] + body[odin_at:].replace("step: 30", "step: 12", 1))
    pf = ParamsFile.load(bad)
    line = bad.read_text().splitlines().index("  clustring_node:") + 1
    problems = pf.check()
    assert [(str(p), p.line) for p in problems if p.severity == "error"] == [
        ("loki_1.clustring_node: unknown node; did you mean clustering_node?", line)]
    with pytest.raises(ParamsError) as exc:
        load_node_params(bad)
    assert len(exc.value.problems) == 1
    msg = exc.value.problems[0]
    assert "no node 'clustering_node' in namespace 'loki_1'" in msg
    assert "namespaces with it: 'odin_1'" in msg and "did you mean clustering_node?" in msg
    assert pf.node_params("clustering_node", "odin_1").step == 12  # only when asked for
    assert main(["params", "check", str(bad)]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "error: loki_1.clustring_node: unknown node; did you mean clustering_node?"]


def test_lidar_command_refuses_the_misspelt_node(tmp_path, capsys):
    from workbench.sim import simulate

    params = tmp_path / "m.yaml"
    params.write_text(MISSPELT)
    cloud = simulate(tmp_path / "rec", 1, 3, lidar="mid70", progress=False) / "pcl" / "pcl000000.pcd"
    assert main(["lidar", "--cloud", str(cloud), "--params", str(params)]) == 2
    err = capsys.readouterr().err
    assert "no node 'clustering_node' in namespace 'loki_1'" in err
    assert "did you mean clustering_node?" in err


# ------------------------------------------------------------------------------- one namespace


def test_namespace_is_chosen_once_for_every_node():
    # loki_1 has no clustering_node at all: not taken from odin_1
    text = ("map_server:\n  ros__parameters:\n    a: 1\n"
            "loki_1:\n  pcl_preprocessing_node:\n    ros__parameters:\n      crop: true\n"
            "odin_1:\n  clustering_node:\n    ros__parameters:\n      step: 20\n")
    pf = ParamsFile.from_text(text, "p.yaml")
    assert pf.default_namespace() == "loki_1"  # map_server has no schema
    assert pf.node_params("pcl_preprocessing_node").crop is True
    with pytest.raises(ParamsError) as exc:
        pf.node_params("clustering_node")
    assert _message(exc) == ("p.yaml: no node 'clustering_node' in namespace 'loki_1' (chosen "
                             "as no namespace was given; namespaces with it: 'odin_1')")
    assert pf.get("map_server", "") == {"a": 1}
    with pytest.raises(ParamsError, match="namespaces with it: ''"):
        pf.get("map_server")


def test_node_nested_below_the_chosen_namespace(ref_path):
    pf = ParamsFile.load(ref_path)
    assert pf.default_namespace() == "loki_1"
    assert pf.get("pcl_preprocessing_costmap")["robot_base_frame"] == "loki_1_odom"
    odin_first = ("odin_1:\n  pcl_preprocessing_node:\n    ros__parameters:\n      crop: true\n"
                  "loki_1:\n  pcl_preprocessing_costmap:\n    pcl_preprocessing_costmap:\n"
                  "      ros__parameters:\n        a: 1\n")
    with pytest.raises(ParamsError, match="namespaces with it: 'loki_1/pcl_preprocessing_"):
        ParamsFile.from_text(odin_first).get("pcl_preprocessing_costmap")


def test_wildcards_still_apply():
    text = ("/**:\n  ros__parameters:\n    use_sim_time: true\n"
            "/**/clustering_node:\n  ros__parameters:\n    step: 20\n"
            "loki_1:\n  pcl_preprocessing_node:\n    ros__parameters:\n      crop: true\n")
    pf = ParamsFile.from_text(text)
    assert pf.node_params("clustering_node").step == 20  # /**/clustering_node names it
    assert pf.get("clustering_node", "loki_1") == {"use_sim_time": True, "step": 20}
    assert pf.get("pcl_preprocessing_node") == {"use_sim_time": True, "crop": True}
    only = ParamsFile.from_text("/**/clustering_node:\n  ros__parameters:\n    step: 20\n")
    assert only.default_namespace() == ""
    assert only.node_params("clustering_node").step == 20
    # a /** entry alone does not make a (misspelt or absent) node present
    misspelt = "/**:\n  ros__parameters:\n    use_sim_time: true\n" + MISSPELT
    with pytest.raises(ParamsError, match="did you mean clustering_node"):
        ParamsFile.from_text(misspelt).node_params("clustering_node")


# ------------------------------------------------------------------------------- unknown keys


def test_unknown_key_raises_at_run_time_and_lenient_warns(tmp_path):
    text = MISSPELT.replace("clustring_node", "clustering_node").replace(
        "      step: 10\n", "      step: 10\n      cluster_tolerence: 0.3\n", 1)
    pf = ParamsFile.from_text(text, "k.yaml")
    assert [str(p) for p in pf.check() if p.severity == "error"] == [
        "loki_1.clustering_node.cluster_tolerence: unknown key; did you mean "
        "'cluster_tolerance'?"]
    with pytest.raises(ParamsError) as exc:
        pf.node_params("clustering_node")
    assert exc.value.problems == ["loki_1.clustering_node.cluster_tolerence: unknown key; "
                                  "did you mean 'cluster_tolerance'?"]
    with pytest.warns(UnknownKeyWarning, match=r"loki_1\.clustering_node\.cluster_tolerence: "
                      r"unknown key; did you mean 'cluster_tolerance'\? \(ignored: lenient\)"):
        clu = pf.node_params("clustering_node", lenient=True)
    assert clu == ClusteringParams(step=10)  # the key is ignored, as the node ignores it
    path = tmp_path / "k.yaml"
    path.write_text(text)
    with pytest.raises(ParamsError, match="cluster_tolerence: unknown key"):
        load_node_params(path)
    with pytest.warns(UnknownKeyWarning, match="cluster_tolerence"):
        pre, clu = load_node_params(path, lenient=True)
    assert pre == PclPreprocessingParams() and clu.step == 10


def test_lenient_still_refuses_wrong_values():
    text = "ns:\n  clustering_node:\n    ros__parameters:\n      step: 0\n      stepp: 1\n"
    pf = ParamsFile.from_text(text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ParamsError) as exc:
            pf.node_params("clustering_node", lenient=True)
    assert exc.value.problems == ["ns.clustering_node.step: out of range: expected 1..179 deg, "
                                  "got 0"]
    assert [str(w.message) for w in caught] == [
        "ns.clustering_node.stepp: unknown key; did you mean 'step'? (ignored: lenient)"]


# ------------------------------------------------------------------------------- check says ok


def test_check_says_ok(ref_path, tmp_path, capsys):
    assert main(["params", "check", str(ref_path)]) == 0
    assert capsys.readouterr().out == f"{ref_path}: ok (2 namespaces, 20 nodes checked)\n"
    small = tmp_path / "small.yaml"
    small.write_text("ns:\n  clustering_node:\n    ros__parameters:\n      step: 31\n")
    assert main(["params", "check", str(small)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f"{small}: ok (1 namespace, 1 node checked, 8 warnings)"
    assert all(line.startswith("warning: ") for line in out[:-1]) and len(out) == 9
    assert main(["params", "check", str(small), "--json"]) == 0  # JSON stays a list
    assert len(json.loads(capsys.readouterr().out)) == 8
