"""Params schemas and the ROS 2 params YAML round trip, on the real deployed file."""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from workbench.errors import ParamsError
from workbench.params import (
    NODE_SCHEMAS,
    ClusteringParams,
    ParamsFile,
    ParamSpec,
    PclPreprocessingParams,
    format_value,
    load_node_params,
    parse_ros_value,
    ros_scalar,
    specs,
)

NAMESPACES = ["loki_1", "odin_1"]


@pytest.fixture(scope="module")
def ref(ref_path) -> ParamsFile:
    return ParamsFile.load(ref_path)


def changed_lines(a: str, b: str) -> tuple[list[str], list[str]]:
    """(removed, added) lines between two texts."""
    diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0))
    removed = [ln[1:] for ln in diff if ln.startswith("-") and not ln.startswith("---")]
    added = [ln[1:] for ln in diff if ln.startswith("+") and not ln.startswith("+++")]
    return removed, added


# ------------------------------------------------------------------------------- round trip


def test_round_trip_is_byte_identical(ref_path, ref, tmp_path):
    data = ref_path.read_bytes()
    assert ref.text.encode("utf-8") == data
    out = ref.save(tmp_path / "copy.yaml")
    assert out.read_bytes() == data
    # the tricky lines are there, untouched
    assert '      Output3D_topic: "detection/matched_detections" \n' in ref.text
    assert "\n        \n" in ref.text


@pytest.mark.parametrize(
    ("node", "key", "value", "old_line", "new_line"),
    [
        ("clustering_node", "cluster_tolerance", 0.3,
         "      cluster_tolerance: 0.2 #in meters", "      cluster_tolerance: 0.3 #in meters"),
        ("clustering_node", "min_cluster_size", 12,
         "      min_cluster_size: 30", "      min_cluster_size: 12"),
        ("clustering_node", "OBB", False, "      OBB: true", "      OBB: false"),
        ("detectorv5_node", "view_img", True, "      view_img: False", "      view_img: True"),
        ("detectorv5_node", "device", "cuda:0",
         "      device: 'cpu' #'cuda:0' ", "      device: 'cuda:0' #'cuda:0' "),
        ("detection_matcher_node", "Output3D_topic", "detection/fused",
         '      Output3D_topic: "detection/matched_detections" ',
         '      Output3D_topic: "detection/fused" '),
        ("projection_node", "K", [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
         "      K: [531.7944, 0.0, 296.3159, 0.0, 530.179, 255.4285, 0.0, 0.0, 1.0]",
         "      K: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]"),
        ("projection_node", "D", [0, 0, 0, 0, 0],
         "      D: [-0.4512, 0.7176, -0.0014, 0.0017, -1.2896]",
         "      D: [0.0, 0.0, 0.0, 0.0, 0.0]"),
        ("pcl_preprocessing_node", "agg_window", 3e8,
         "      agg_window: 2e8", "      agg_window: 3e8"),
        ("pcl_preprocessing_node", "filter_x_max", 30,
         "      filter_x_max: 25.0", "      filter_x_max: 30.0"),
        ("pcl_preprocessing_node", "input_topic", "/livox/lidar2",
         '      input_topic: "/livox/lidar"', '      input_topic: "/livox/lidar2"'),
        ("tracker_3d_node_clusters", "model_path", "model/x.pb",
         "      model_path: None", "      model_path: model/x.pb"),
        ("lifecycle_manager_lidar", "node_names", ["a", "b"],
         '      node_names: ["pcl_preprocessing_node"]', '      node_names: ["a", "b"]'),
    ],
)
def test_one_value_change_is_one_line(ref, node, key, value, old_line, new_line):
    new = ref.set(node, key, value, namespace="loki_1")
    removed, added = changed_lines(ref.text, new.text)
    assert removed == [old_line]
    assert added == [new_line]
    got = new.get(node, "loki_1")[key]
    expected = [float(v) for v in value] if key == "D" else float(value) if (
        key == "filter_x_max") else value
    assert got == expected and type(got) is type(expected)
    assert ref.get(node, "odin_1") == new.get(node, "odin_1")


def test_nested_key_in_doubly_nested_node(ref):
    assert ref.namespaces_with("pcl_preprocessing_costmap") == [
        "loki_1/pcl_preprocessing_costmap", "odin_1/pcl_preprocessing_costmap"]
    costmap = ref.get("pcl_preprocessing_costmap", "loki_1/pcl_preprocessing_costmap")
    assert costmap["inflation_layer"]["inflation_radius"] == 0.5
    assert costmap["obstacle_layer"]["livox"]["clearing"] is True
    assert costmap["global_frame"] == "map"
    new = ref.set("pcl_preprocessing_costmap", "inflation_layer.inflation_radius", 0.4)
    removed, added = changed_lines(ref.text, new.text)
    assert removed == ["          inflation_radius: 0.5 #0.1"] * 2
    assert added == ["          inflation_radius: 0.4 #0.1"] * 2


def test_layout(ref):
    nodes = ref.nodes()
    assert nodes[0] == ("", "map_server")
    assert ref.namespaces_with("clustering_node") == NAMESPACES
    assert ref.get("map_server", "")["yaml_filename"] == "./maps/small_testbed_ceitec_map_10cmpx.yaml"
    assert ref.get("pcl_preprocessing_costmap")["robot_base_frame"] == "loki_1_odom"
    assert ref.get("cam_image_node", "odin_1")["frame_id"] == "odin_1_camera_front"
    assert ref.get("detector_node", "loki_1") == {
        "network": {"config": "./model/yolov3-tiny.cfg", "weights": "./model/yolov3-tiny.weights",
                    "class_names": "./model/coco.names"},
        "detection": {"threshold": 0.25, "nms_threshold": 0.45},
    }
    with pytest.raises(ParamsError, match="no node 'clustering_node' in namespace 'thor_1'"):
        ref.get("clustering_node", "thor_1")


def test_ros_typing_of_the_real_file(ref):
    pre = ref.get("pcl_preprocessing_node", "loki_1")
    assert pre["agg_window"] == 2e8 and type(pre["agg_window"]) is float
    assert pre["mapTreshold"] == 200 and type(pre["mapTreshold"]) is int
    assert ref.get("tracker_3d_node_clusters", "loki_1")["model_path"] == "None"
    v5 = ref.get("detectorv5_node", "loki_1")
    assert v5["view_img"] is False and v5["device"] == "cpu" and v5["processed_classes"] == ["person"]
    assert ref.get("lifecycle_manager_lidar", "odin_1")["autostart"] is True
    assert ref.get("projection_node", "loki_1")["K"][0] == 531.7944
    assert ref.get("viz_2d_yolo", "loki_1")["output_topic"] == "~/dbg_images"


@pytest.mark.parametrize(
    ("raw", "style", "expected"),
    [
        ("2e8", None, 2e8), ("None", None, "None"), ("null", None, "null"), ("~", None, "~"),
        ("True", None, True), ("off", None, False), ("y", None, True), ("NO", None, False),
        ("30", None, 30), ("-7", None, -7), ("0x1f", None, 31), ("010", None, 8),
        ("08", None, 8.0), ("1.", None, 1.0), (".5", None, 0.5), ("1e-3", None, 1e-3),
        (".inf", None, math.inf), ("-.inf", None, -math.inf), ("1e999", None, "1e999"),
        ("9223372036854775808", None, 9223372036854775808.0), ("1_000", None, "1_000"),
        ("30", "'", "30"), ("true", '"', "true"), ("30.5", None, 30.5), ("abc", None, "abc"),
    ],
)
def test_ros_scalar_rules(raw, style, expected):
    got = ros_scalar(raw, style)
    assert got == expected and type(got) is type(expected)


def test_nan_is_a_double():
    assert math.isnan(ros_scalar(".nan")) and math.isnan(ros_scalar("nan"))
    assert ros_scalar("5", tag="tag:yaml.org,2002:str") == "5"


def test_format_value():
    assert format_value(1) == "1"
    assert format_value(1.0) == "1.0"
    assert format_value(0.1 + 0.2) == "0.30000000000000004"
    assert format_value(0.3) == "0.3"
    assert format_value([1, 0.5]) == "[1.0, 0.5]"
    assert format_value("true") == '"true"'
    assert format_value('a "b"\n') == '"a \\"b\\"\\n"'
    assert parse_ros_value("[1, 2]") == [1, 2]
    with pytest.raises(ParamsError, match="mixes"):
        parse_ros_value("[1, 2.0]")
    with pytest.raises(ParamsError, match="mixes"):
        format_value([1, "a"])


# ------------------------------------------------------------------------------- set / apply


def test_set_without_namespace_changes_every_namespace(ref):
    new = ref.set("clustering_node", "step", 10)
    removed, added = changed_lines(ref.text, new.text)
    assert removed == ["      step: 30"] * 2 and added == ["      step: 10"] * 2
    assert [new.node_params("clustering_node", ns).step for ns in NAMESPACES] == [10, 10]


def test_set_with_namespace_changes_only_it(ref):
    new = ref.set("clustering_node", "step", 10, namespace="odin_1")
    assert len(changed_lines(ref.text, new.text)[1]) == 1
    assert new.node_params("clustering_node", "loki_1").step == 30
    assert new.node_params("clustering_node", "odin_1").step == 10


def test_setting_the_same_value_leaves_text_identical(ref):
    assert ref.set("clustering_node", "step", 30).text == ref.text
    assert ref.set("pcl_preprocessing_node", "agg_window", 200000000).text == ref.text
    assert ref.set("detectorv5_node", "view_img", False).text == ref.text
    assert ref.apply(ClusteringParams()).text == ref.text
    assert ref.apply(PclPreprocessingParams()).text == ref.text


def test_apply_sets_every_field_that_differs(ref):
    tuned = dataclasses.replace(ClusteringParams(), step=12, cluster_tolerance=0.35, OBB=False)
    new = ref.apply(tuned, "loki_1")
    removed, added = changed_lines(ref.text, new.text)
    assert added == ["      cluster_tolerance: 0.35 #in meters", "      OBB: false",
                     "      step: 12"]
    assert new.node_params(ClusteringParams, "loki_1") == tuned
    assert new.node_params(ClusteringParams, "odin_1") == ClusteringParams()


def test_error_messages_name_the_key_path(ref):
    with pytest.raises(ParamsError) as exc:
        ref.set("clustering_node", "step", "30.5", namespace="loki_1")
    assert exc.value.problems == ["loki_1.clustering_node.step: expected int, got '30.5'"]
    with pytest.raises(ParamsError) as exc:
        ref.set("clustering_node", "stepp", 3)
    assert exc.value.problems == [
        "loki_1.clustering_node.stepp: unknown key; did you mean 'step'?",
        "odin_1.clustering_node.stepp: unknown key; did you mean 'step'?",
    ]
    with pytest.raises(ParamsError, match=r"loki_1.clustering_node.step: expected int, got 30.0"):
        ref.set("clustering_node", "step", 30.0, "loki_1")
    with pytest.raises(ParamsError, match=r"step: out of range: expected 1..179 deg, got 180"):
        ref.set("clustering_node", "step", 180, "loki_1")
    with pytest.raises(ParamsError, match="min_cluster_size: 6000 > max_cluster_size 5000"):
        ref.set("clustering_node", "min_cluster_size", 6000, "loki_1")
    # both at once pass the cross-field check
    ok = ref.update("clustering_node", {"min_cluster_size": 6000, "max_cluster_size": 9000})
    assert ok.node_params("clustering_node").min_cluster_size == 6000
    with pytest.raises(ParamsError, match="voxel_grid_x_res: out of range: expected > 0 m"):
        ref.set("pcl_preprocessing_node", "voxel_grid_x_res", 0.0)
    # keys without a schema keep the file's type
    with pytest.raises(ParamsError, match="queue_size: expected int \\(as in the file\\)"):
        ref.set("viz_2d_yolo", "queue_size", 1.5)
    with pytest.raises(ParamsError, match="queue_size: expected int, got 1.5"):
        ref.set("detection_matcher_node", "queue_size", 1.5)
    with pytest.raises(ParamsError, match="K: ROS 2 rejects a list that mixes int and str"):
        ref.set("projection_node", "K", [1, "a"])


def test_float_key_never_written_as_int(ref):
    new = ref.set("pcl_preprocessing_node", "voxel_grid_z_res", 1, "loki_1")
    assert "      voxel_grid_z_res: 1.0" in new.text.splitlines()
    assert new.node_params("pcl_preprocessing_node").voxel_grid_z_res == 1.0


def test_plain_string_that_would_change_type_is_quoted(ref):
    new = ref.set("tracker_3d_node_clusters", "model_path", "true", "loki_1")
    assert '      model_path: "true"' in new.text.splitlines()
    assert new.get("tracker_3d_node_clusters", "loki_1")["model_path"] == "true"
    new = ref.set("tracker_3d_node_clusters", "model_path", "a: b # c", "loki_1")
    assert new.get("tracker_3d_node_clusters", "loki_1")["model_path"] == "a: b # c"


def test_missing_key_is_a_warning_and_set_adds_it():
    text = ("ns:\n  clustering_node:\n    ros__parameters:\n      cluster_tolerance: 0.2\n"
            "      step: 30   # deg\n\n  other_node:\n    ros__parameters:\n      a: 1\n")
    pf = ParamsFile.from_text(text, "t.yaml")
    problems = pf.check()
    assert {p.severity for p in problems} == {"warning"}
    assert "ns.clustering_node.OBB: missing key; the node falls back to its built-in default" in [
        str(p) for p in problems]
    assert pf.node_params("clustering_node").OBB is True
    new = pf.set("clustering_node", "OBB", False)
    assert new.text == text.replace("# deg\n", "# deg\n      OBB: false\n")


def test_check_reports_errors_and_warnings(ref):
    text = (ref.text.replace("step: 30", "step: '30.5'", 1)
            .replace("      OBB: true", "      OBB: true\n      stepp: 3", 1)
            .replace("step: 30\n", "step: 31\n", 1)
            .replace("filter_x_min: 0.1", "filter_x_min: 1", 1))
    problems = ParamsFile.from_text(text, "bad.yaml").check()
    assert [str(p) for p in problems] == [
        "loki_1.pcl_preprocessing_node.filter_x_min: float key given as int 1; ROS 2 reads it "
        "as an integer, write 1.0 (rclcpp refuses an integer for a double parameter)",
        "loki_1.clustering_node.stepp: unknown key; did you mean 'step'?",
        "loki_1.clustering_node.step: expected int, got '30.5'",
        "odin_1.clustering_node.step: odd step 31: the deployed node rotates by 30 degrees per "
        "pass while reporting k*31 (use an even step)",
    ]
    assert [p.severity for p in problems] == ["error"] * 3 + ["warning"]
    assert problems[2].line == text.splitlines().index("      step: '30.5'") + 1


def test_reference_file_is_valid(ref, ref_path):
    assert ref.check() == []
    pre, clu = load_node_params(ref_path)
    assert pre == PclPreprocessingParams() and clu == ClusteringParams()
    assert load_node_params(ref_path, "odin_1") == (pre, clu)


def test_load_node_params_raises_with_all_problems(ref, tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(ref.text.replace("step: 30", "step: 0", 1)
                    .replace("mapTreshold: 200", "mapTreshold: 300", 1))
    with pytest.raises(ParamsError) as exc:
        load_node_params(path)
    assert exc.value.problems == [
        "loki_1.pcl_preprocessing_node.mapTreshold: out of range: expected 0..255 cost, got 300",
        "loki_1.clustering_node.step: out of range: expected 1..179 deg, got 0",
    ]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("a: [\n", r"f.yaml:2: not valid YAML"),
        ("just text\n", r"f.yaml:1: not a ROS 2 params file"),
        ("a:\n  b:\n    c: 1\n", r"f.yaml:3: a/b/c: a value outside ros__parameters"),
        ("# nothing\n", r"f.yaml:1: not a ROS 2 params file \(no ros__parameters anywhere\)"),
        ("n:\n  ros__parameters:\n    x: [1, 2.0]\n", r"f.yaml:3: n.x: ROS 2 rejects a list"),
        ("n: &a\n  ros__parameters: {x: 1}\nm: *a\n", r"f.yaml:3: aliases are not supported"),
        ("n:\n  ros__parameters:\n    x:\n", r"f.yaml:3: n.x: no value"),
    ],
)
def test_bad_files_name_file_and_line(text, match):
    with pytest.raises(ParamsError, match=match):
        ParamsFile.from_text(text, "f.yaml")


def test_bad_bytes_and_missing_file(tmp_path):
    from workbench.errors import DataMissingError

    (tmp_path / "latin1.yaml").write_bytes(b"n:\n  ros__parameters:\n    x: \xe9\n")
    with pytest.raises(ParamsError, match=r"latin1.yaml:3: not UTF-8"):
        ParamsFile.load(tmp_path / "latin1.yaml")
    with pytest.raises(DataMissingError, match="no such file"):
        ParamsFile.load(tmp_path / "nope.yaml")


def test_crlf_file_keeps_its_line_endings(ref):
    crlf = ref.text.replace("\n", "\r\n")
    pf = ParamsFile.from_text(crlf)
    assert pf.text == crlf
    new = pf.set("clustering_node", "step", 10, "loki_1")
    assert new.text == crlf.replace("step: 30\r\n", "step: 10\r\n", 1)
    added = ParamsFile.from_text("n:\r\n  ros__parameters:\r\n    a: 1\r\n").set("n", "b", 2.0)
    assert added.text == "n:\r\n  ros__parameters:\r\n    a: 1\r\n    b: 2.0\r\n"


def test_wildcards_apply_in_file_order():
    text = (
        "/**:\n  ros__parameters:\n    use_sim_time: true\n"
        "/**/clustering_node:\n  ros__parameters:\n    step: 20\n"
        "loki_1:\n  clustering_node:\n    ros__parameters:\n      OBB: false\n"
        "odin_1:\n  clustering_node:\n    ros__parameters:\n      step: 40\n"
    )
    pf = ParamsFile.from_text(text)
    assert pf.nodes() == [("", "**"), ("**", "clustering_node"), ("loki_1", "clustering_node"),
                          ("odin_1", "clustering_node")]
    assert pf.get("clustering_node", "loki_1") == {"use_sim_time": True, "step": 20, "OBB": False}
    assert pf.node_params("clustering_node", "odin_1").step == 40
    with pytest.raises(ParamsError, match="comes from the wildcard entry '/\\*\\*/clustering_node'"):
        pf.set("clustering_node", "step", 10, "loki_1")
    new = pf.set("clustering_node", "step", 10, "**")
    assert new.node_params("clustering_node", "loki_1").step == 10
    assert new.node_params("clustering_node", "odin_1").step == 40


def test_save_is_atomic(ref, tmp_path, monkeypatch):
    target = tmp_path / "out.yaml"
    target.write_bytes(b"old content\n")

    def boom(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(ParamsError, match="cannot write: No space left on device"):
        ref.save(target)
    assert target.read_bytes() == b"old content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.yaml"]


# ------------------------------------------------------------------------------- schemas


def test_schema_defaults_equal_the_deployed_file(ref_path):
    """Independent check: a plain YAML loader, not ParamsFile."""
    doc = YAML(typ="safe", pure=True).load(ref_path.read_text())

    def flatten(d, prefix=""):  # nested blocks as ROS 2 names their keys: network.config
        out = {}
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    for ns in NAMESPACES:
        for node, cls in NODE_SCHEMAS.items():
            written = flatten(doc[ns][node]["ros__parameters"])
            # optional keys: declared by the node, commented out in the deployed file
            assert [s.name for s in specs(cls) if not s.optional] == list(written)
            for spec in specs(cls):
                if spec.optional:
                    assert spec.name not in written
                    continue
                value = written[spec.name]
                if spec.type is float and isinstance(value, str):  # YAML 1.1 reads 2e8 so
                    value = float(value)
                default = list(spec.default) if spec.type is list else spec.default
                assert value == default, (ns, node, spec.name)
                assert type(value) is spec.type or (spec.type is float and spec.name == "agg_window")


def test_specs_metadata():
    for cls in NODE_SCHEMAS.values():
        for spec in specs(cls):
            assert isinstance(spec, ParamSpec)
            assert spec.type in (bool, int, float, str, list)
            if spec.type is list and spec.item_type is float:  # K, D: a fixed number
                assert len(spec.default) == spec.length
            elif spec.type is list:  # processed_classes: class names or "all"
                assert spec.item_type is str and spec.scalar_choices == ("all",)
            assert spec.help and spec.help.endswith(".")
            if spec.type in (int, float) and spec.name not in ("filter_x_min",):
                assert spec.unit
    step = {s.name: s for s in specs(ClusteringParams)}["step"]
    assert (step.min, step.max, step.unit, step.step) == (1, 179, "deg", 1)
    voxel = {s.name: s for s in specs(PclPreprocessingParams)}["voxel_grid_x_res"]
    assert voxel.exclusive_min and voxel.min == 0.0
    assert specs(ClusteringParams()) == specs(ClusteringParams)


def test_dataclass_validation():
    c = ClusteringParams()
    assert dataclasses.replace(c, step=10).step == 10
    with pytest.raises(ParamsError, match=r"^step: expected int, got '30.5'$"):
        dataclasses.replace(c, step="30.5")
    with pytest.raises(ParamsError, match=r"step: expected int, got 30.0"):
        dataclasses.replace(c, step=30.0)
    with pytest.raises(ParamsError, match="min_cluster_size: 10 > max_cluster_size 5"):
        dataclasses.replace(c, min_cluster_size=10, max_cluster_size=5)
    with pytest.raises(ParamsError, match="OBB: expected bool, got 1"):
        dataclasses.replace(c, OBB=1)
    assert dataclasses.replace(c, step=31).warnings() == [
        "step: odd step 31: the deployed node rotates by 30 degrees per pass while reporting "
        "k*31 (use an even step)"]
    p = dataclasses.replace(PclPreprocessingParams(), filter_x_min=1)
    assert p.filter_x_min == 1.0 and type(p.filter_x_min) is float
    with pytest.raises(ParamsError, match="filter_z_min: 3.0 > filter_z_max 2.0"):
        dataclasses.replace(p, filter_z_min=3.0)
    assert "voxel_grid_x_res 0.05 != voxel_grid_y_res 0.025" in dataclasses.replace(
        p, voxel_grid_x_res=0.05).warnings()[0]
    with pytest.raises(ParamsError, match=r"stepp: unknown key; did you mean 'step'\?"):
        ClusteringParams.from_dict({"stepp": 3})
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.step = 3


# ------------------------------------------------------------------------------- properties


def _value_strategy(spec: ParamSpec) -> st.SearchStrategy:
    if spec.type is bool:
        return st.booleans()
    if spec.type is int:
        return st.integers(int(spec.min), int(spec.max) if spec.max is not None else 10**6)
    if spec.type is float:
        low = spec.min if spec.min is not None else -1e3
        high = spec.max if spec.max is not None else 1e9 if spec.unit == "ns" else 1e3
        return st.floats(low, high, exclude_min=spec.exclusive_min, allow_nan=False,
                         allow_infinity=False)
    return st.text(st.characters(exclude_categories=("Cs",)), max_size=12)


@st.composite
def _assignments(draw, cls):
    chosen = draw(st.lists(st.sampled_from(specs(cls)), min_size=1, max_size=6, unique=True))
    return cls, {s.name: draw(_value_strategy(s)) for s in chosen}


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(_assignments(PclPreprocessingParams), _assignments(ClusteringParams)))
def test_random_values_read_back_with_one_line_per_key(ref, data):
    cls, values = data
    before = ref.node_params(cls, "loki_1")
    try:
        after = dataclasses.replace(before, **values)
    except ParamsError:
        assume(False)
    new = ref.apply(after, "loki_1")
    assert new.node_params(cls, "loki_1") == after
    assert new.node_params(cls, "odin_1") == before
    n_changed = sum(getattr(after, k) != getattr(before, k) for k in values)
    removed, added = changed_lines(ref.text, new.text)
    assert len(removed) == len(added) == n_changed
    for line in added:
        assert line.split(":", 1)[0].strip() in values
    typed = new.get(cls.node_name, "loki_1")
    for key in values:
        assert typed[key] == getattr(after, key) and type(typed[key]) is type(getattr(after, key))



# ---------------------------------------------------------------------------- the module split


def _relative_imports(path: Path) -> set[str]:
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1}


def test_generic_file_model_modules_do_not_know_the_schemas():
    import workbench.params as package

    folder = Path(package.__file__).parent
    for name in ("rcl", "spans", "address", "edits"):
        imported = _relative_imports(folder / f"{name}.py")
        assert not imported & {"schema", "checks", "rosyaml"}, (name, imported)
    assert "schema" in _relative_imports(folder / "checks.py")


def test_old_import_paths_are_the_new_objects():
    from workbench.params import address, checks, rcl, rosyaml, spans

    assert rosyaml.ros_scalar is rcl.ros_scalar and rosyaml.format_value is rcl.format_value
    assert rosyaml.Problem is checks.Problem
    assert all(hasattr(rosyaml, name) for name in rosyaml.__all__)
    text = "/**:\n  ros__parameters:\n    a: 1\nns:\n  n:\n    ros__parameters:\n      b: 2\n"
    entries = address.read_entries(spans.compose(text, "x"), "x")
    assert address.merged_values(entries, "ns", "n") == {"a": 1, "b": 2}
    assert rosyaml.ParamsFile.from_text(text).flat("n", "ns") == {"a": 1, "b": 2}
