"""The projection_node schema on the real deployed params file: K and D as list keys."""

from __future__ import annotations

import dataclasses
import difflib

import cv2
import numpy as np
import pytest
import yaml
from conftest import REFERENCE_PARAMS as REF
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from workbench.camera import CameraModel
from workbench.errors import ParamsError
from workbench.io.calibration import read_opencv_yaml
from workbench.params import (
    NODE_SCHEMAS,
    ParamsFile,
    ProjectionParams,
    camera_from_projection_params,
    projection_params_from_camera,
    specs,
)

#: The deployed values as SEMANTICS.md states them.
DEPLOYED_K = [531.7944, 0, 296.3159, 0, 530.179, 255.4285, 0, 0, 1]
DEPLOYED_D = [-0.4512, 0.7176, -0.0014, 0.0017, -1.2896]
K_LINE = "      K: [531.7944, 0.0, 296.3159, 0.0, 530.179, 255.4285, 0.0, 0.0, 1.0]"
D_LINE = "      D: [-0.4512, 0.7176, -0.0014, 0.0017, -1.2896]"


@pytest.fixture(scope="module")
def ref(ref_path) -> ParamsFile:
    return ParamsFile.load(ref_path)


def changed_lines(a: str, b: str) -> tuple[list[str], list[str]]:
    diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0))
    return ([ln[1:] for ln in diff if ln.startswith("-") and not ln.startswith("---")],
            [ln[1:] for ln in diff if ln.startswith("+") and not ln.startswith("+++")])


def plumb_bob_camera() -> CameraModel:
    K = [[535.915733961632, 0.0, 342.28315473308373], [0.0, 535.915733961632, 235.57082909788173],
         [0.0, 0.0, 1.0]]
    return CameraModel(K, [-0.2663726090966068, -0.03858889892230465, 0.0017831947042852964,
                           -0.0002812210044111547, 0.23839153080878486], 640, 480)


# ------------------------------------------------------------------------------ the deployed file


def test_deployed_file_gives_the_deployed_k_and_d(ref):
    plain = yaml.safe_load(REF.read_text())
    for ns in ("loki_1", "odin_1"):
        p = ref.node_params("projection_node", ns)
        assert isinstance(p, ProjectionParams)
        assert p.K == tuple(DEPLOYED_K) and p.D == tuple(DEPLOYED_D)
        assert all(type(v) is float for v in p.K + p.D)
        assert p == ProjectionParams()  # the schema defaults are the deployed values
        assert list(p.K) == plain[ns]["projection_node"]["ros__parameters"]["K"]
        assert (p.input_topic, p.output_topic, p.output_frame, p.debug) == (
            "detection/detections_clusters", "preprocess/projections", "image", False)
    assert NODE_SCHEMAS["projection_node"] is ProjectionParams
    assert not [p for p in ref.check() if "projection_node" in p.path]


def test_list_specs():
    by = {s.name: s for s in specs(ProjectionParams)}
    assert [s.name for s in specs(ProjectionParams)] == [
        "input_topic", "output_topic", "dbg_img_topic", "output_frame", "K", "D", "debug"]
    assert (by["K"].type, by["K"].item_type, by["K"].length) == (list, float, 9)
    assert (by["D"].type, by["D"].item_type, by["D"].length) == (list, float, 5)
    assert "plumb_bob" in by["D"].help and "row-major" in by["K"].help


def test_deployed_camera_projects_as_opencv():
    """camera_from_projection_params reads K row-major, as cv::Mat(3, 3, CV_64F, K) does."""
    cam = camera_from_projection_params(ProjectionParams(), 640, 480)
    assert cam.size == (640, 480) and cam.distortion_model == "plumb_bob"
    P = np.random.default_rng(0).uniform([-1, -0.8, 2], [1, 0.8, 10], (100, 3))
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), np.reshape(DEPLOYED_K, (3, 3)),
                               np.array(DEPLOYED_D))
    np.testing.assert_allclose(cam.project(P)[0], ref.reshape(-1, 2), atol=1e-6)


# ------------------------------------------------------------------------------ apply and save


def test_apply_a_calibrated_camera_changes_only_k_and_d(ref, tmp_path, shared_file):
    cam = read_opencv_yaml(shared_file("opencv_calib/chessboard/left_intrinsics.yml"))
    base = ref.node_params("projection_node", "loki_1")
    new = projection_params_from_camera(cam, base)
    out = ref.apply(new, "loki_1").save(tmp_path / "params.yaml")
    text = out.read_text()
    removed, added = changed_lines(REF.read_text(), text)
    assert removed == [K_LINE, D_LINE]
    assert added == [
        "      K: [535.915733961632, 0.0, 342.28315473308373, 0.0, 535.915733961632, "
        "235.57082909788173, 0.0, 0.0, 1.0]",
        "      D: [-0.2663726090966068, -0.03858889892230465, 0.0017831947042852964, "
        "-0.0002812210044111547, 0.23839153080878486]"]
    # everything else byte for byte: the texts differ only inside those two lines
    a, b = REF.read_bytes().split(b"\n"), out.read_bytes().split(b"\n")
    assert len(a) == len(b) and sum(x != y for x, y in zip(a, b, strict=True)) == 2
    plain = yaml.safe_load(text)
    got = plain["loki_1"]["projection_node"]["ros__parameters"]
    assert got["K"] == cam.K.ravel().tolist() and got["D"] == cam.D.tolist()
    assert all(type(v) is float for v in got["K"] + got["D"])
    assert plain["odin_1"]["projection_node"]["ros__parameters"]["K"] == [float(v) for v in
                                                                          DEPLOYED_K]
    back = ParamsFile.load(out)
    assert back.check() == []
    cam2 = camera_from_projection_params(back.node_params("projection_node", "loki_1"), 640, 480)
    assert np.array_equal(cam2.K, cam.K) and np.array_equal(cam2.D, cam.D)


def test_apply_in_every_namespace_and_unchanged_values(ref):
    new = ref.apply(projection_params_from_camera(plumb_bob_camera()))
    removed, _ = changed_lines(ref.text, new.text)
    assert removed == [K_LINE, D_LINE, K_LINE, D_LINE]
    assert ref.apply(ProjectionParams()).text == ref.text  # the deployed values: no change


def test_integers_are_written_as_floats(ref):
    p = dataclasses.replace(ProjectionParams(), K=[500, 0, 320, 0, 500, 240, 0, 0, 1],
                            D=np.zeros(5))
    assert p.K == (500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0) and p.D == (0.0,) * 5
    new = ref.apply(p, "loki_1")
    _, added = changed_lines(ref.text, new.text)
    assert added == ["      K: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]",
                     "      D: [0.0, 0.0, 0.0, 0.0, 0.0]"]
    # a file whose list holds integers: a change rewrites every element as a float
    text = ref.text.replace(K_LINE, "      K: [531, 0, 296, 0, 530, 255, 0, 0, 1]")
    ints = ParamsFile.from_text(text, "ints.yaml")
    problems = [str(p) for p in ints.check() if p.path == "loki_1.projection_node.K"]
    assert problems == ["loki_1.projection_node.K: float list given as integers; ROS 2 reads it "
                        "as an integer array and rclcpp refuses it for a double array parameter:"
                        " write [531.0, 0.0, 296.0, 0.0, 530.0, 255.0, 0.0, 0.0, 1.0]"]
    fixed = ints.set("projection_node", "K", [531, 0, 296, 0, 530, 255, 0, 0, 1], "loki_1")
    assert "      K: [531.0, 0.0, 296.0, 0.0, 530.0, 255.0, 0.0, 0.0, 1.0]" in fixed.text.splitlines()
    assert not [p for p in fixed.check() if p.path == "loki_1.projection_node.K"]


finite = st.floats(-5, 5, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(f=st.floats(1.0, 5000.0), K=st.tuples(finite, finite, finite, finite),
       D=st.lists(finite, min_size=5, max_size=5))
def test_random_k_d_read_back_with_one_line_each(ref, f, K, D):
    s, cx, aspect, cy = K
    k = [f, s, cx * 100, 0.0, f * (1 + abs(aspect) / 10), cy * 100, 0.0, 0.0, 1.0]
    p = dataclasses.replace(ProjectionParams(), K=k, D=D)
    new = ref.apply(p, "loki_1")
    assert new.node_params("projection_node", "loki_1") == p
    assert new.node_params("projection_node", "odin_1") == ProjectionParams()
    removed, added = changed_lines(ref.text, new.text)
    assert len(removed) == len(added) <= 2
    # a YAML 1.2 loader (ROS reads 1e-05 as a double too; a YAML 1.1 loader as a string)
    typed = YAML(typ="safe", pure=True).load(new.text)["loki_1"]["projection_node"][
        "ros__parameters"]
    assert typed["K"] == list(p.K) and typed["D"] == list(p.D)
    assert all(type(v) is float for v in typed["K"] + typed["D"])


# ------------------------------------------------------------------------------ bad values


@pytest.mark.parametrize(("key", "value", "match"), [
    ("K", [500.0, 0, 320, 0, 500, 240, 0, 0], r"K: expected a list of 9 floats, got 8 values"),
    ("K", [500.0, 0, "a", 0, 500, 240, 0, 0, 1],
     r"K: ROS 2 rejects a list that mixes float and int and str"),
    ("K", ["a"] * 9, r"K: element 0: expected float, got 'a'"),
    ("K", "500 0 320 0 500 240 0 0 1", r"K: expected a list of 9 floats, got '500"),
    ("K", [500, 0, 320, 0, 500, 240, 0, 0, 2], r"K: not a camera matrix: K\[8\] must be 1.0, got 2.0"),
    ("K", [0, 0, 320, 0, 500, 240, 0, 0, 1], r"K: not a camera matrix: fx = K\[0\] must be > 0"),
    ("K", [500, 0, 320, 0, -5, 240, 0, 0, 1], r"K: not a camera matrix: fy = K\[4\] must be > 0"),
    ("K", [500, 0, 320, 1, 500, 240, 0, 0, 1], r"K: not a camera matrix: K\[3\] must be 0.0"),
    ("K", [500, 0, 320, 0, 500, 240, 0, float("nan"), 1], r"K: element 7: expected a finite float"),
    ("D", [0.1, 0.0, 0.0, 0.0], r"D: expected a list of 5 floats, got 4 values"),
    ("D", [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], r"D: expected a list of 5 floats, got 8"),
    ("D", [0.1, float("inf"), 0.0, 0.0, 0.0], r"D: element 1: expected a finite float"),
    ("D", [[0.1, 0.0, 0.0, 0.0, 0.0]], r"D: expected a list of 5 floats, got a nested list"),
    ("D", [True, False, True, False, True], r"D: element 0: expected float, got True"),
])
def test_bad_values_are_rejected_with_the_key(ref, key, value, match):
    with pytest.raises(ParamsError, match=match):
        dataclasses.replace(ProjectionParams(), **{key: value})
    with pytest.raises(ParamsError, match=rf"loki_1\.projection_node\.{match}"):
        ref.set("projection_node", key, value, "loki_1")


def test_bad_values_in_the_file_are_reported_with_their_line(ref):
    text = ref.text.replace(D_LINE, "      D: [-0.4512, 0.7176, -0.0014, 0.0017]", 1).replace(
        K_LINE, "      K: [531.7944, 0.0, 296.3159, 0.0, 530.179, 255.4285, 0.0, 0.0, 0.0]", 1)
    problems = ParamsFile.from_text(text, "bad.yaml").check()
    errors = [(p.path, p.line, p.message) for p in problems if p.severity == "error"]
    k_line = ref.text.splitlines().index(K_LINE) + 1
    assert errors == [
        ("loki_1.projection_node.D", k_line + 1, "expected a list of 5 floats, got 4 values"),
        ("loki_1.projection_node.K", k_line, "not a camera matrix: K[8] must be 1.0, got 0.0"),
    ]


# ------------------------------------------------------------------------------ camera conversions


def test_projection_params_from_camera_keeps_the_base_keys():
    base = dataclasses.replace(ProjectionParams(), output_frame="camera_front", debug=True)
    p = projection_params_from_camera(plumb_bob_camera(), base)
    assert (p.output_frame, p.debug, p.input_topic) == ("camera_front", True, base.input_topic)
    assert p.K == tuple(plumb_bob_camera().K.ravel()) and p.D == tuple(plumb_bob_camera().D)
    cam = camera_from_projection_params(p, 640, 480)
    assert cam.name == "camera_front" and np.array_equal(cam.K, plumb_bob_camera().K)


@pytest.mark.parametrize(("model", "D"), [
    ("rational_polynomial", [-0.26, -0.04, 0.0018, -0.0003, 0.24, 0.01, 0.0, 0.0]),
    ("equidistant", [0.05, -0.01, 0.002, 0.0]),
])
def test_only_plumb_bob_cameras_go_to_projection_node(model, D):
    cam = CameraModel(plumb_bob_camera().K, D, 640, 480, model)
    with pytest.raises(ParamsError, match=rf"D: projection_node only takes 5 plumb_bob "
                       rf"coefficients \(k1 k2 p1 p2 k3\); this camera is {model} with "
                       rf"{len(D)} coefficients"):
        projection_params_from_camera(cam)
    with pytest.raises(ParamsError, match="base: expected ProjectionParams"):
        projection_params_from_camera(plumb_bob_camera(), base=object())
    with pytest.raises(ParamsError, match="p: expected ProjectionParams"):
        camera_from_projection_params(object(), 640, 480)
