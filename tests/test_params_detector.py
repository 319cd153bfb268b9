"""The detectorv5_node and detector_node schemas on the real deployed params file.

detector_node keeps its keys in nested blocks (``network: {config, ...}``,
``detection: {threshold, nms_threshold}``), which ROS 2 names with dots; the
expected values come from the file itself, read by a plain YAML loader.
"""

from __future__ import annotations

import dataclasses
import difflib
import math

import pytest
from conftest import REFERENCE_PARAMS as REF
from ruamel.yaml import YAML

from workbench.cli import main
from workbench.errors import ParamsError
from workbench.params import (
    NODE_SCHEMAS,
    DetectorParams,
    DetectorV5Params,
    ParamsFile,
    specs,
)

NAMESPACES = ("loki_1", "odin_1")


@pytest.fixture(scope="module")
def ref(ref_path) -> ParamsFile:
    return ParamsFile.load(ref_path)


@pytest.fixture(scope="module")
def plain(ref) -> dict:
    """The file as a plain YAML 1.2 loader reads it (independent of ParamsFile)."""
    return YAML(typ="safe", pure=True).load(REF.read_text())


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def changed_lines(a: str, b: str) -> tuple[list[str], list[str]]:
    diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0))
    return ([ln[1:] for ln in diff if ln.startswith("-") and not ln.startswith("---")],
            [ln[1:] for ln in diff if ln.startswith("+") and not ln.startswith("+++")])


def only_lines_differ(a: bytes, b: bytes) -> int:
    """The number of lines that differ, asserting that the line count is the same."""
    la, lb = a.split(b"\n"), b.split(b"\n")
    assert len(la) == len(lb)
    return sum(x != y for x, y in zip(la, lb, strict=True))


# ------------------------------------------------------------------------------ the deployed file


def test_both_schemas_are_registered_with_the_deployed_key_names():
    assert NODE_SCHEMAS["detectorv5_node"] is DetectorV5Params
    assert NODE_SCHEMAS["detector_node"] is DetectorParams
    by = {s.name: s for s in specs(DetectorParams)}
    assert list(by) == ["network.config", "network.weights", "network.class_names",
                        "detection.threshold", "detection.nms_threshold"]
    assert by["detection.threshold"].field == "detection_threshold"
    assert all(by[k].required for k in ("network.config", "network.weights",
                                         "network.class_names"))
    v5 = {s.name: s for s in specs(DetectorV5Params)}
    assert v5["weights"].optional and v5["data"].optional and not v5["conf_thres"].optional
    assert v5["processed_classes"].scalar_choices == ("all",)
    assert "classes" not in v5  # commented out as 'classes: None' (a file cannot write None)


def test_deployed_values_in_both_namespaces(ref, plain):
    for ns in NAMESPACES:
        v5_file = flatten(plain[ns]["detectorv5_node"]["ros__parameters"])
        v5 = ref.node_params("detectorv5_node", ns)
        assert isinstance(v5, DetectorV5Params)
        assert v5 == DetectorV5Params()  # the schema defaults are the deployed values
        got = {k: (list(v) if isinstance(v, tuple) else v) for k, v in v5.to_dict().items()
               if k not in ("weights", "data")}
        assert got == v5_file and list(got) == list(v5_file)  # values and file order
        assert (v5.conf_thres, v5.iou_thres, v5.max_det, v5.imagez_height, v5.imagez_width,
                v5.processed_classes, v5.device, v5.agnostic_nms) == (
            v5_file["conf_thres"], v5_file["iou_thres"], v5_file["max_det"],
            v5_file["imagez_height"], v5_file["imagez_width"],
            tuple(v5_file["processed_classes"]), v5_file["device"], v5_file["agnostic_nms"])
        assert v5.view_img is False and v5.half is False  # 'False' is a bool to ROS too

        d_file = flatten(plain[ns]["detector_node"]["ros__parameters"])
        d = ref.node_params("detector_node", ns)
        assert isinstance(d, DetectorParams) and d == DetectorParams()
        assert d.to_dict() == d_file and list(d.to_dict()) == list(d_file)
        assert (d.detection_threshold, d.detection_nms_threshold) == (
            plain[ns]["detector_node"]["ros__parameters"]["detection"]["threshold"],
            plain[ns]["detector_node"]["ros__parameters"]["detection"]["nms_threshold"])
        assert d.network_weights == d_file["network.weights"]
        assert type(d.detection_threshold) is float


def test_params_check_is_clean(ref, capsys):
    assert [p for p in ref.check() if "detector" in p.path] == []
    assert main(["params", "check", str(REF)]) == 0
    assert "detector" not in capsys.readouterr().out


# ------------------------------------------------------------------------------ apply and save


def test_apply_changes_only_the_tuned_lines(ref, tmp_path):
    v5 = dataclasses.replace(ref.node_params("detectorv5_node", "loki_1"), conf_thres=0.4,
                             iou_thres=0.5, processed_classes="all")
    d = dataclasses.replace(ref.node_params("detector_node", "loki_1"),
                            detection_threshold=0.3, network_weights="./model/tuned.weights")
    out = ref.apply(v5, "loki_1").apply(d, "loki_1").save(tmp_path / "params.yaml")
    removed, added = changed_lines(REF.read_text(), out.read_text())
    assert removed == ['        weights:  "./model/yolov3-tiny.weights"',
                       "        threshold: 0.25",
                       "      conf_thres: 0.25",
                       "      iou_thres: 0.45",
                       '      processed_classes: ["person"] # put "all" for all classes']
    assert added == ['        weights:  "./model/tuned.weights"',
                     "        threshold: 0.3",
                     "      conf_thres: 0.4",
                     "      iou_thres: 0.5",
                     '      processed_classes: "all" # put "all" for all classes']
    assert only_lines_differ(REF.read_bytes(), out.read_bytes()) == 5  # the rest byte for byte
    doc = YAML(typ="safe", pure=True).load(out.read_text())
    got = doc["loki_1"]["detectorv5_node"]["ros__parameters"]
    assert (got["conf_thres"], got["iou_thres"], got["processed_classes"]) == (0.4, 0.5, "all")
    assert doc["loki_1"]["detector_node"]["ros__parameters"]["detection"]["threshold"] == 0.3
    assert doc["odin_1"]["detectorv5_node"]["ros__parameters"]["processed_classes"] == ["person"]
    back = ParamsFile.load(out)
    assert back.check() == []
    assert back.node_params("detectorv5_node", "loki_1") == v5
    assert back.node_params("detector_node", "loki_1") == d
    assert back.node_params("detector_node", "odin_1") == DetectorParams()
    # the deployed values change nothing
    assert ref.apply(DetectorV5Params()).text == ref.text
    assert ref.apply(DetectorParams()).text == ref.text


def test_apply_in_every_namespace(ref):
    new = ref.apply(dataclasses.replace(DetectorParams(), detection_nms_threshold=0.5))
    removed, added = changed_lines(ref.text, new.text)
    assert removed == ["        nms_threshold: 0.45"] * 2
    assert added == ["        nms_threshold: 0.5"] * 2


def test_processed_classes_all_or_a_list(ref):
    loki = ref.node_params("detectorv5_node", "loki_1")
    all_ = dataclasses.replace(loki, processed_classes="all")
    assert all_.processed_classes == "all"
    text = ref.apply(all_, "loki_1").text
    listed = ParamsFile.from_text(text).apply(
        dataclasses.replace(loki, processed_classes=["person", "car"]), "loki_1")
    _, added = changed_lines(ref.text, listed.text)
    assert added == ['      processed_classes: ["person", "car"] # put "all" for all classes']
    assert listed.node_params("detectorv5_node", "loki_1").processed_classes == ("person", "car")
    # back to the deployed list: the file is the deployed one again
    assert ParamsFile.from_text(listed.text).apply(loki, "loki_1").text == ref.text
    # written by hand: plain all (a string to ROS), a list with all, a single class name
    line = '      processed_classes: ["person"] # put "all" for all classes'
    assert ref.text.count(line) == 2

    def problems(value: str) -> list[str]:
        pf = ParamsFile.from_text(ref.text.replace(line, f"      processed_classes: {value}"))
        return [f"{p.severity}: {p}" for p in pf.check() if "processed_classes" in p.path]

    assert problems("all") == []
    assert problems("[person, bicycle, car]") == []
    assert problems('"person"') == [
        f"error: {ns}.detectorv5_node.processed_classes: expected 'all' or a list of strings, "
        "got 'person'" for ns in NAMESPACES]
    assert problems("[]") == [
        f"error: {ns}.detectorv5_node.processed_classes: expected a list of strings, got an "
        "empty list (ROS 2 cannot type it)" for ns in NAMESPACES]
    assert problems("[1, 2]")[0] == (
        "error: loki_1.detectorv5_node.processed_classes: element 0: expected str, got 1")
    assert problems('["all", "person"]')[0].startswith(
        'warning: loki_1.detectorv5_node.processed_classes: "all" inside a list of classes')
    with pytest.raises(ParamsError, match="processed_classes: expected 'all' or a list of "
                       "strings, got 'everything'"):
        DetectorV5Params(processed_classes="everything")


# ------------------------------------------------------------------------------ bad values


@pytest.mark.parametrize(("cls", "field", "value", "message"), [
    (DetectorV5Params, "conf_thres", 1.5, "conf_thres: out of range: expected 0..1 score, got 1.5"),
    (DetectorV5Params, "iou_thres", -0.1, "iou_thres: out of range: expected 0..1 IoU, got -0.1"),
    (DetectorV5Params, "max_det", 0, "max_det: out of range: expected >= 1 detections, got 0"),
    (DetectorV5Params, "imagez_height", 0, "imagez_height: out of range: expected >= 1 px, got 0"),
    (DetectorV5Params, "imagez_width", 640.0, "imagez_width: expected int, got 640.0"),
    (DetectorV5Params, "agnostic_nms", 1, "agnostic_nms: expected bool, got 1"),
    (DetectorV5Params, "device", "gpu", "device: 'gpu' is not a device YOLOv5's select_device"),
    (DetectorV5Params, "weights", "", "weights: an empty path"),
    (DetectorParams, "detection_threshold", 1.2,
     "detection.threshold: out of range: expected 0..1 score, got 1.2"),
    (DetectorParams, "detection_nms_threshold", "0.4",
     "detection.nms_threshold: expected float, got '0.4'"),
    (DetectorParams, "network_config", " ", "network.config: an empty path: darknet"),
])
def test_bad_values_are_rejected_naming_the_key(cls, field, value, message):
    with pytest.raises(ParamsError) as exc:
        dataclasses.replace(cls(), **{field: value})
    assert exc.value.problems[0].startswith(message), exc.value.problems


def test_valid_device_spellings():
    for device in ("cpu", "CPU", "0", "cuda:0", "0,1", "", "mps"):
        assert DetectorV5Params(device=device).device == device
    assert DetectorV5Params(device="cpu", half=True).warnings() == [
        "half: half has no effect on device 'cpu' (YOLOv5 uses FP16 on CUDA only)"]


def test_nms_threshold_zero_switches_darknet_nms_off():
    """detector_network.cpp: ``if (nms_threshold > 0.0f) do_nms_sort(...)``."""
    assert DetectorParams(detection_nms_threshold=0.0).warnings() == [
        "detection.nms_threshold: 0 switches NMS off in the deployed node (it runs do_nms_sort "
        "only when nms_threshold > 0)"]
    assert DetectorParams(detection_nms_threshold=0.01).warnings() == []


def test_image_sizes_round_up_as_yolov5_does():
    """check_img_size: make_divisible(x, 32) = ceil(x / 32) * 32, with a logged warning."""
    for size in (600, 641, 1000, 33, 1):
        p = DetectorV5Params(imagez_height=size)
        up = math.ceil(size / 32) * 32
        assert p.warnings() == [f"imagez_height: {size} is not a multiple of YOLOv5's stride "
                                f"32: check_img_size rounds it up to {up} (and logs a warning)"]
    assert DetectorV5Params(imagez_height=480, imagez_width=640).warnings() == []


def test_bad_values_in_the_file_are_errors_naming_the_path(ref):
    text = ref.text.replace("        threshold: 0.25", "        threshold: 1")
    text = text.replace("      max_det: 1000", "      max_det: 0", 1)
    got = [(p.path, p.severity, p.message) for p in ParamsFile.from_text(text).check()]
    assert ("loki_1.detector_node.detection.threshold", "error",
            "float key given as int 1; ROS 2 reads it as an integer, write 1.0 (rclcpp refuses "
            "an integer for a double parameter)") in got
    assert ("loki_1.detectorv5_node.max_det", "error",
            "out of range: expected >= 1 detections, got 0") in got
    assert not [g for g in got if g[0].startswith("odin_1.detectorv5")]
    with pytest.raises(ParamsError, match=r"loki_1\.detector_node\.detection\.threshold: out "
                       r"of range: expected 0\.\.1 score, got 2\.0"):
        ref.set("detector_node", "detection.threshold", 2.0, "loki_1")
    with pytest.raises(ParamsError, match=r"detection\.treshold: unknown key; did you mean "
                       r"'detection\.threshold'\?"):
        ref.set("detector_node", "detection.treshold", 0.3)
    # an int for a float key is written as a float
    new = ref.set("detector_node", "detection.threshold", 1, "odin_1")
    assert changed_lines(ref.text, new.text)[1] == ["        threshold: 1.0"]


def test_missing_keys(ref):
    # network.* have no default in the node: an error; weights/data are optional; others warn
    text = ref.text.replace('        config: "./model/yolov3-tiny.cfg"\n', "", 1)
    text = text.replace("      max_det: 1000\n", "", 1)
    pf = ParamsFile.from_text(text, "edited.yaml")
    got = [(p.path, p.severity, p.message) for p in pf.check()]
    assert got == [
        ("loki_1.detector_node.network.config", "error",
         "missing key; the node has no default for it and does not start"),
        ("loki_1.detectorv5_node.max_det", "warning",
         "missing key; the node falls back to its built-in default")]
    with pytest.raises(ParamsError, match="network.config: missing key"):
        pf.node_params("detector_node", "loki_1")
    assert pf.node_params("detectorv5_node", "loki_1").max_det == 1000


def test_optional_weights_are_added_only_when_set(ref):
    new = ref.apply(dataclasses.replace(DetectorV5Params(), weights="config/best.onnx"), "odin_1")
    removed, added = changed_lines(ref.text, new.text)
    assert removed == [] and added == ['      weights: "config/best.onnx"']
    assert new.check() == []
    assert new.node_params("detectorv5_node", "odin_1").weights == "config/best.onnx"
    doc = YAML(typ="safe", pure=True).load(new.text)
    assert doc["odin_1"]["detectorv5_node"]["ros__parameters"]["weights"] == "config/best.onnx"


def test_from_dict_takes_dotted_or_attribute_names():
    a = DetectorParams.from_dict({"detection.threshold": 0.3})
    b = DetectorParams.from_dict({"detection_threshold": 0.3})
    assert a == b and a.detection_threshold == 0.3
    assert DetectorParams.from_dict(a.to_dict()) == a
    with pytest.raises(ParamsError, match="given twice"):
        DetectorParams.from_dict({"detection.threshold": 0.3, "detection_threshold": 0.3})
    with pytest.raises(ParamsError, match=r"detection\.thresh: unknown key; did you mean "
                       r"'detection\.threshold'\?"):
        DetectorParams.from_dict({"detection.thresh": 0.3})


def test_cli_set_a_nested_key(ref_path, tmp_path, capsys):
    out = tmp_path / "out.yaml"
    assert main(["params", "set", str(ref_path), "detector_node.detection.threshold=0.35",
                 "detectorv5_node.processed_classes=all", "--namespace", "loki_1",
                 "--out", str(out)]) == 0
    removed, added = changed_lines(ref_path.read_text(), out.read_text())
    assert added == ["        threshold: 0.35",
                     '      processed_classes: "all" # put "all" for all classes']
    assert main(["params", "set", str(ref_path), "detector_node.detection.threshold=1.5",
                 "--out", str(tmp_path / "bad.yaml")]) == 2  # bad input: exit 2
    assert "loki_1.detector_node.detection.threshold: out of range" in capsys.readouterr().err
    assert not (tmp_path / "bad.yaml").exists()


# ------------------------------------------------------------------------------ the widget panel


def test_param_panels_build_and_revert_a_rejected_value():
    from workbench.ui import ParamPanel

    seen = []
    panel = ParamPanel(DetectorParams(), on_change=seen.append)
    assert list(panel.widgets) == [s.name for s in specs(DetectorParams)]
    panel.widgets["detection.threshold"].value = 0.3
    assert panel.params.detection_threshold == 0.3 and panel.problem is None
    assert seen[-1] is panel.params
    panel.widgets["network.config"].value = ""
    assert panel.params.network_config == "./model/yolov3-tiny.cfg"
    assert panel.widgets["network.config"].value == "./model/yolov3-tiny.cfg"
    assert "network.config: an empty path" in panel.problem and len(seen) == 1

    v5 = ParamPanel(DetectorV5Params())
    assert list(v5.widgets) == [s.name for s in specs(DetectorV5Params)]
    w = v5.widgets["processed_classes"]
    assert w.value == "person"
    w.value = "all"
    assert v5.params.processed_classes == "all" and w.value == "all"
    w.value = "person, car"
    assert v5.params.processed_classes == ("person", "car")
    v5.widgets["device"].value = "gpu"
    assert v5.params.device == "cpu" and v5.widgets["device"].value == "cpu"
    assert "select_device" in v5.problem
    v5.widgets["imagez_width"].value = 600
    assert v5.params.imagez_width == 600 and "rounds it up to 608" in v5.warning.value
