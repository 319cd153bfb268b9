"""The widget panels driven like a user: set widget values, click buttons, check files."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, replace
from typing import ClassVar

import ipywidgets as w
import numpy as np
import pytest

import workbench.params as wparams
from workbench.errors import ParamsError
from workbench.io.recording import Recording
from workbench.params import ClusteringParams, NodeParams, specs
from workbench.params.rosyaml import ParamsFile
from workbench.params.schema import Issue, param
from workbench.sample import sample_params_path
from workbench.sim import simulate
from workbench.ui import LidarTuner, ParamPanel
from workbench.ui.lidar_panel import CLUSTERING_UNUSED, PREPROCESSING_UNUSED


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    simulate(out, frames=3, seed=3, lidar="mid70", progress=False)
    return Recording.open(out)


@pytest.fixture(scope="module")
def tuner(recording):
    """One tuner for the tests that restore what they change (building one costs a frame)."""
    return LidarTuner(recording)


def _panels(tuner):
    return {"pcl_preprocessing_node": tuner.pre_panel, "clustering_node": tuner.clu_panel}


def _another_valid_value(params: NodeParams, key: str):
    """A value of ``key`` other than the current one that the schema accepts."""
    spec = next(s for s in specs(params) if s.name == key)
    cur = getattr(params, key)
    if spec.type is bool:
        candidates = [not cur]
    elif spec.choices:
        candidates = [c for c in spec.choices if c != cur]
    elif spec.type in (int, float):
        step = spec.step or (1 if spec.type is int else 0.01)
        candidates = [cur + step, cur - step]
    elif spec.type is str:
        candidates = [cur + "_tuned"]
    else:  # a list key
        candidates = [type(cur)(v + 1 for v in cur)]
    for value in candidates:
        try:
            replace(params, **{key: value})
        except ParamsError:
            continue
        return value
    raise AssertionError(f"no other valid value for {key} (current {cur!r})")


def _widget_value(panel: ParamPanel, key: str, value):
    wid = panel.widgets[key]
    if isinstance(wid, w.Text) and not isinstance(value, str):
        return ", ".join(map(repr, value))
    return value


def test_every_tunable_key_has_a_widget(tuner):
    assert {"cluster_tolerance", "min_cluster_size", "max_cluster_size", "OBB", "step"} <= set(
        tuner.clu_widgets)
    assert {"crop", "detectFloor", "downSample", "filter_x_min", "filter_z_max",
            "voxel_grid_x_res", "mapTreshold"} <= set(tuner.pre_widgets)
    # every key of both schemas is shown, strings included
    for name, panel in _panels(tuner).items():
        assert list(panel.widgets) == [s.name for s in specs(wparams.NODE_SCHEMAS[name])]


def test_every_enabled_widget_changes_the_params_and_the_view(tuner):
    """Fails when any widget's callback, or a panel's link to the view, is disconnected."""
    checked = 0
    for node, panel in _panels(tuner).items():
        enabled = panel.enabled
        assert enabled, node
        for key in enabled:
            assert not panel.widgets[key].disabled, key
            before_params = panel.params
            before_metrics = tuner.metrics.value
            old = getattr(before_params, key)
            new = _another_valid_value(before_params, key)
            panel.widgets[key].value = _widget_value(panel, key, new)
            assert getattr(panel.params, key) == new, f"{node}.{key}: params not updated"
            assert panel.problem is None, panel.problem
            # the view was recomputed from the new values and shows the change
            assert tuner.shown == (tuner.frame.value, tuner.pre, tuner.clu), f"{node}.{key}"
            assert tuner.metrics.value != before_metrics, f"{node}.{key}: view not redrawn"
            assert f"{key} {old!r} → {new!r}" in tuner.metrics.value
            # and back (also a valid change)
            panel.widgets[key].value = _widget_value(panel, key, old)
            assert panel.params == before_params, f"{node}.{key}: not restored"
            assert tuner.shown[1:] == (tuner.pre, tuner.clu)
            checked += 1
    assert checked >= 17  # 12 preprocessing keys + 5 clustering keys in use on one frame
    # the frame slider drives the view too
    first = tuner.last
    tuner.frame.value = 1
    assert tuner.shown[0] == 1 and tuner.last is not first
    assert "<b>frame 1</b>" in tuner.metrics.value
    tuner.frame.value = 0
    assert "nothing" in tuner.metrics.value  # everything restored: export would change nothing


def test_set_value_then_export_writes_only_that_change(recording, tmp_path):
    tuner = LidarTuner(recording)
    tuner.clu_widgets["step"].value = 10
    tuner.pre_widgets["voxel_grid_z_res"].value = 0.05
    assert tuner.clu.step == 10 and tuner.pre.voxel_grid_z_res == 0.05
    tuner.export_path.value = str(tmp_path / "tuned.yaml")
    tuner.export_button.click()
    assert "wrote" in tuner.export_status.value
    original = sample_params_path().read_text().splitlines()
    tuned = (tmp_path / "tuned.yaml").read_text().splitlines()
    changed = [ln for ln in difflib.unified_diff(original, tuned, lineterm="", n=0)
               if ln.startswith("+") and not ln.startswith("+++")]
    namespaces = ParamsFile.load(sample_params_path()).namespaces_with("clustering_node")
    assert len(changed) == 2 * len(namespaces)
    assert all("step: 10" in ln or "voxel_grid_z_res: 0.05" in ln for ln in changed)
    pre, clu = (ParamsFile.load(tmp_path / "tuned.yaml").node_params(n)
                for n in ("pcl_preprocessing_node", "clustering_node"))
    assert clu.step == 10 and pre.voxel_grid_z_res == 0.05


def test_changing_a_param_updates_the_view(recording):
    tuner = LidarTuner(recording)
    before = len(tuner.last[1].boxes)
    tuner.clu_widgets["min_cluster_size"].value = tuner.clu_widgets["max_cluster_size"].value
    assert len(tuner.last[1].boxes) <= before
    assert "clusters" in tuner.metrics.value


# (node, key, rejected value, what the error must say besides the key)
REJECTED = [
    ("clustering_node", "min_cluster_size", 6000, "max_cluster_size"),  # min above max
    ("clustering_node", "max_cluster_size", 2, "min_cluster_size"),  # max below min
    ("pcl_preprocessing_node", "filter_x_min", 30.0, "filter_x_max"),  # crop box min above max
    ("pcl_preprocessing_node", "voxel_grid_x_res", 0.0, "out of range"),  # leaf must be > 0
]


@pytest.mark.parametrize("node, key, bad, why", REJECTED, ids=[r[1] for r in REJECTED])
def test_rejected_value_reverts_shows_the_error_and_export_writes_the_value_in_force(
        recording, tmp_path, node, key, bad, why):
    tuner = LidarTuner(recording)
    panel = _panels(tuner)[node]
    kept = getattr(panel.params, key)
    shown_before = tuner.shown
    panel.widgets[key].value = bad
    # the widget is back to the value in force, nothing was recomputed
    assert panel.widgets[key].value == kept
    assert getattr(panel.params, key) == kept
    assert tuner.shown == shown_before
    # the error is visible, names the key and why
    assert panel.problem is not None and key in panel.problem and why in panel.problem
    assert key in panel.error.value and why in panel.error.value
    assert panel.error.layout.display != "none"
    assert "rejected" in panel.notes[key].value and panel.notes[key].layout.display != "none"
    # export writes the value in force, not the rejected one
    out = tuner.export(tmp_path / "tuned.yaml")
    assert getattr(ParamsFile.load(out).node_params(node), key) == kept
    assert ParamsFile.load(out).text == ParamsFile.load(sample_params_path()).text
    # the error stays while nothing valid happened (another frame is not a param change)
    tuner.frame.value = 1
    assert panel.problem is not None and key in panel.error.value
    # the next valid change clears it
    other = next(k for k in panel.enabled if k != key and not isinstance(
        getattr(panel.params, k), bool))
    panel.widgets[other].value = _another_valid_value(panel.params, other)
    assert panel.problem is None
    assert panel.error.value == "" and panel.error.layout.display == "none"
    assert panel.notes[key].value == "" and panel.notes[key].layout.display == "none"


def test_keys_the_view_does_not_use_are_disabled_with_the_reason(recording):
    tuner = LidarTuner(recording)
    for panel, unused in ((tuner.pre_panel, PREPROCESSING_UNUSED),
                          (tuner.clu_panel, CLUSTERING_UNUSED)):
        for key, reason in unused.items():
            wid = panel.widgets[key]
            assert wid.disabled, key
            assert reason in wid.tooltip, key
            assert reason in panel.notes[key].value and panel.notes[key].layout.display != "none"
    for key in ("mapCrop", "enableAgg", "agg_window", "map_frame", "costmap_node_name",
                "local_costmap_namespace"):
        assert tuner.pre_widgets[key].disabled, key
    # what is off disables what depends on it, and turning it on again enables it
    tuner.pre_widgets["crop"].value = False
    assert all(tuner.pre_widgets[f"filter_{a}_min"].disabled for a in "xyz")
    assert "crop is off" in tuner.pre_panel.notes["filter_x_max"].value
    tuner.pre_widgets["crop"].value = True
    assert not tuner.pre_widgets["filter_x_max"].disabled
    assert tuner.pre_panel.notes["filter_x_max"].value == ""
    tuner.clu_widgets["OBB"].value = False
    assert tuner.clu_widgets["step"].disabled and "OBB is off" in tuner.clu_widgets["step"].tooltip


def test_string_keys_are_shown(tuner):
    pf = ParamsFile.load(sample_params_path())
    for node, panel in _panels(tuner).items():
        for spec in specs(wparams.NODE_SCHEMAS[node]):
            if spec.type is str:
                wid = panel.widgets[spec.name]
                assert isinstance(wid, w.Text), spec.name
                assert wid.value == getattr(pf.node_params(node), spec.name)


def test_step_sweep(tuner):
    res = tuner.sweep_step([10, 45, 90], frames=[0], repeat=1)
    assert res["frames"] == [0]
    assert res["value"] == [10, 45, 90]
    assert all(0 <= v <= 1 for v in res["mean_iou"] + res["f1"])
    assert all(t >= 0 for t in res["boxes_ms"])


def test_sweep_button_plots_into_the_panel(tuner):
    tuner.sweep_steps.value = "45, 90"
    tuner.sweep_button.click()
    fig = tuner.last_sweep
    assert fig is not None
    (ax, ax_time) = fig.axes
    assert [ln.get_xdata().tolist() for ln in ax.lines] == [[45, 90], [45, 90]]
    assert ax_time.get_ylabel() == "box fitting (ms/frame)"


# --- ParamPanel on its own: a schema with string and list keys -----------------------------

_K = (500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class DemoCameraParams(NodeParams):
    """A schema with a string, a bounded float and a list key (K, 9 floats)."""

    node_name: ClassVar[str] = "demo_camera_node"

    image_topic: str = param("/camera/image_raw", help="Input image topic.")
    K: tuple[float, ...] = param(_K, help="Camera matrix, row-major (9 numbers).")
    gain: float = param(1.0, min=0.0, max=2.0, step=0.1, help="Image gain.")

    @classmethod
    def _cross_checks(cls, values):
        k = values.get("K")
        if k is not None and len(k) != 9:
            return [Issue(("K",), f"expected 9 numbers, got {len(k)}")]
        return []


def test_panel_list_and_string_keys():
    seen = []
    panel = ParamPanel(DemoCameraParams(), seen.append)
    k, topic = panel.widgets["K"], panel.widgets["image_topic"]
    assert isinstance(k, w.Text) and isinstance(topic, w.Text)
    assert [float(v) for v in k.value.split(",")] == list(_K)
    assert isinstance(panel.widgets["gain"], w.FloatSlider)
    # a valid list: parsed through the schema, the callback gets the new params
    k.value = "600, 0, 320, 0, 600, 240, 0, 0, 1"
    assert panel.params.K == (600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0)
    assert seen == [panel.params] and panel.changed_key == "K"
    assert k.value == "600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0"  # normalised
    # not a number / wrong length: rejected, reverted, the error names the key and why
    for bad, why in (("600, 0, x, 0, 600, 240, 0, 0, 1", "'x'"), ("1, 2, 3", "9 numbers")):
        k.value = bad
        assert panel.params.K[0] == 600.0 and k.value.startswith("600.0, ")
        assert "K" in panel.problem and why in panel.problem
        assert len(seen) == 1
    topic.value = "/cam/left/image_raw"
    assert panel.params.image_topic == "/cam/left/image_raw" and panel.problem is None
    assert len(seen) == 2


def test_panel_rejects_unknown_keys_and_other_inputs():
    with pytest.raises(ParamsError, match="did you mean 'debug'"):
        ParamPanel(ClusteringParams(), unused={"debgu": "typo"})
    with pytest.raises(ParamsError, match="NodeParams"):
        ParamPanel({"step": 30})
    panel = ParamPanel(ClusteringParams(), names=["step", "OBB"])
    assert list(panel.widgets) == ["OBB", "step"]
    panel.set_params(replace(panel.params, step=12))
    assert panel.widgets["step"].value == 12


def test_panel_shows_schema_warnings():
    panel = ParamPanel(ClusteringParams())
    assert panel.warning.value == ""
    panel.widgets["step"].value = 31  # valid, but odd steps hit a defect of the deployed node
    assert panel.params.step == 31 and "odd step" in panel.warning.value


def test_projection_node_panel_has_its_list_keys():
    """K (9 floats) and D (5 floats) of projection_node as validated text boxes."""
    if not hasattr(wparams, "ProjectionParams"):
        pytest.skip("workbench.params.ProjectionParams not there yet (projection_node schema)")
    p = wparams.ProjectionParams()
    panel = ParamPanel(p)
    k, d = panel.widgets["K"], panel.widgets["D"]
    assert isinstance(k, w.Text) and isinstance(d, w.Text)
    assert [float(v) for v in k.value.split(",")] == [float(v) for v in p.K]
    assert [float(v) for v in d.value.split(",")] == [float(v) for v in p.D]
    new_d = [0.1, -0.05, 0.001, 0.002, 0.0]
    d.value = ", ".join(map(str, new_d))
    assert [float(v) for v in panel.params.D] == new_d and panel.problem is None
    k.value = ", ".join(map(str, list(p.K)[:8]))  # 8 numbers: the schema says 9
    assert list(panel.params.K) == list(p.K) and "K" in panel.problem


def test_list_text_is_parsed_by_item_type():
    from workbench.params import ParamSpec
    from workbench.ui.widgets import format_list, parse_list

    def spec(item):
        return ParamSpec("xs", list, (), None, None, "", "a list", item_type=item)

    assert parse_list(spec(float), "[1, 2.5e-3  -4]") == [1.0, 0.0025, -4.0]
    assert parse_list(spec(int), "1, 2, 3", like=(0,)) == (1, 2, 3)
    assert parse_list(spec(bool), "true, False, 1") == [True, False, True]
    assert parse_list(spec(str), "'map', odom , base_link") == ["map", "odom", "base_link"]
    assert format_list((True, 0.1, 2)) == "true, 0.1, 2"
    with pytest.raises(ParamsError, match=r"xs: expected integers .* got '2.5'"):
        parse_list(spec(int), "1, 2.5")


# --- the deployed view: clustering tuned on what the deployed clustering node receives ------


@pytest.fixture(scope="module")
def mapped(tmp_path_factory):
    """Seven clouds of a standing sensor with the room's map (walls only) and fixed poses."""
    out = tmp_path_factory.mktemp("mapped")
    simulate(out, frames=7, seed=3, lidar="mid70", progress=False, write_map=True,
             map_furniture=False)
    return Recording.open(out)


@pytest.fixture(scope="module")
def deployed_tuner(mapped):
    return LidarTuner(mapped)


def _agg_frames(tuner):
    return [a.frames for a in tuner.last[0].aggregates]


def test_deployed_view_runs_on_the_aggregates(deployed_tuner, mapped):
    from workbench.pipeline import cluster_and_fit

    t = deployed_tuner
    assert t.deployed and t.frame.description == "aggregate"
    assert t.pre.mapCrop and t.pre.enableAgg and t.pre.agg_window == 2e8  # the sample file's
    # clouds 0.1 s apart from stamp 0, window start 0: cloud 3 is the first with
    # diff > 2e8, publishes [0, 1, 2] and is dropped; cloud 6 publishes [4, 5]
    assert _agg_frames(t) == [[0, 1, 2], [4, 5]] and t.frame.max == 1
    assert "<b>aggregate 0</b>" in t.metrics.value and "7 clouds → 2 aggregates" in t.metrics.value
    result, agg, ev = t.last
    assert agg.cloud.frame == "map" and all(b.frame == "map" for b in agg.boxes)
    # the map frame: the standing sensor is at the truth's mount, the points are in the room
    T = np.array(mapped.meta["sensor_pose"]["T_room_lidar"])
    assert np.allclose(mapped.poses.T_map_lidar, T)
    pts = agg.cloud.points
    room = mapped.scene()["room"]
    assert (pts[:, 0] > 0).all() and (pts[:, 0] < room["length"]).all()
    assert (np.abs(pts[:, 1]) < room["width"] / 2).all()
    # the params file's rolling costmap window (15 m) around the robot: nothing beyond it
    assert (np.abs(pts[:, :2] - T[:2, 3]) <= 7.5 + 0.05).all()
    # a clustering key re-clusters the same aggregates (the sequence is not re-run)
    runs = len(t._seq_cache)
    clouds = [a.cloud for a in result.aggregates]
    t.clu_widgets["min_cluster_size"].value = 25
    assert len(t._seq_cache) == runs
    assert [a.cloud for a in t.last[0].aggregates] == clouds
    want = cluster_and_fit(t.last[1].cloud, t.clu)
    assert [len(c) for c in t.last[1].clusters.clusters] == [len(c) for c in want.clusters]
    assert all(len(c) >= 25 for c in t.last[1].clusters.clusters)
    assert "min_cluster_size 10 → 25" in t.metrics.value
    t.clu_widgets["min_cluster_size"].value = 10
    t.frame.value = 1
    assert t.shown[0] == 1 and "<b>aggregate 1</b>" in t.metrics.value
    t.frame.value = 0


def test_deployed_view_map_and_aggregation_keys_change_what_is_clustered(deployed_tuner):
    t = deployed_tuner
    for key in ("mapCrop", "mapTreshold", "enableAgg", "agg_window"):
        assert not t.pre_widgets[key].disabled, key
    # a 0.4 s window: clouds 0..4 (diff <= 4e8), cloud 5 closes it, cloud 6 never published
    t.pre_widgets["agg_window"].value = 4e8
    assert _agg_frames(t) == [[0, 1, 2, 3, 4]] and t.frame.max == 0
    assert "agg_window 200000000.0 → 400000000.0" in t.metrics.value
    t.pre_widgets["agg_window"].value = 2e8
    # enableAgg off: every published cloud clustered alone; agg_window no longer used
    t.pre_widgets["enableAgg"].value = False
    assert _agg_frames(t) == [[k] for k in range(7)]
    assert t.pre_widgets["agg_window"].disabled
    assert "enableAgg is off" in t.pre_panel.notes["agg_window"].value
    t.pre_widgets["enableAgg"].value = True
    # without the rolling window and without the crop box, the map crop removes the walls;
    # a threshold of 254 keeps the lethal wall cells' points (cost > threshold dropped)
    t.whole_map.value = True
    t.pre_widgets["crop"].value = False
    walls = t.last[0].points_removed_by_mapcrop
    assert walls > 0
    t.pre_widgets["mapTreshold"].value = 254
    assert t.last[0].points_removed_by_mapcrop < walls
    t.pre_widgets["mapCrop"].value = False
    assert t.last[0].points_removed_by_mapcrop == 0
    assert t.pre_widgets["mapTreshold"].disabled
    assert "mapCrop is off" in t.pre_panel.notes["mapTreshold"].value
    t.pre_widgets["mapCrop"].value = True
    t.pre_widgets["mapTreshold"].value = 200
    t.pre_widgets["crop"].value = True
    t.whole_map.value = False
    assert "nothing" in t.metrics.value


def test_deployed_view_box_fits_and_export(deployed_tuner, tmp_path):
    t = deployed_tuner
    table = t.box_fit_table(fits=("step:30", "pca", "lshape:closeness"))
    assert table["fit"] == ["step:30", "pca", "lshape:closeness"]
    n_clusters = sum(len(a.boxes) for a in t.last[0].aggregates)
    assert len(set(table["pairs"])) == 1 and 0 < table["pairs"][0] <= n_clusters
    assert all(0 <= v <= 1 for v in table["mean_iou"] + table["f1"])
    t.fits_button.click()
    assert t.last_box_fits["fit"][0] == "step:1"  # the button runs every fit
    t.pre_widgets["agg_window"].value = 3e8
    t.clu_widgets["cluster_tolerance"].value = 0.25
    out = t.export(tmp_path / "tuned.yaml")
    pre, clu = (ParamsFile.load(out).node_params(n)
                for n in ("pcl_preprocessing_node", "clustering_node"))
    assert pre.agg_window == 3e8 and clu.cluster_tolerance == 0.25 and pre.mapCrop
    t.pre_widgets["agg_window"].value = 2e8
    t.clu_widgets["cluster_tolerance"].value = 0.3


def test_deployed_view_needs_poses(recording):
    from workbench.errors import DataMissingError

    with pytest.raises(DataMissingError, match="poses.csv"):
        LidarTuner(recording, deployed=True)
    assert not LidarTuner(recording).deployed  # no poses: the single-frame view


def test_show_export_names_the_files_or_the_failure(tmp_path):
    from workbench.ui.widgets import show_export

    status = w.HTML()
    show_export(status, lambda: {"a": tmp_path / "a&b.yaml", "b": tmp_path / "c.yaml"},
                lambda out: "read back 3")
    assert status.value == (f"wrote <code>{tmp_path}/a&amp;b.yaml</code>, "
                            f"<code>{tmp_path}/c.yaml</code>: read back 3")

    def fails():
        raise ParamsError("clustering_node.step: expected an int, got 'x'")

    show_export(status, fails)
    assert "export failed" in status.value and "expected an int, got &#x27;x&#x27;" in status.value
