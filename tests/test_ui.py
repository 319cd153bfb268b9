"""The tuner panel driven like a user: set widget values, click buttons, check files."""

import difflib

import pytest

from workbench.io.recording import Recording
from workbench.params.rosyaml import ParamsFile
from workbench.sample import sample_params_path
from workbench.sim import simulate
from workbench.ui import LidarTuner


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    simulate(out, frames=3, seed=3, lidar="mid70", progress=False)
    return Recording.open(out)


def test_every_tunable_key_has_a_widget(recording):
    tuner = LidarTuner(recording)
    assert {"cluster_tolerance", "min_cluster_size", "max_cluster_size", "OBB", "step"} <= set(
        tuner.clu_widgets)
    assert {"crop", "detectFloor", "downSample", "filter_x_min", "filter_z_max",
            "voxel_grid_x_res", "mapTreshold"} <= set(tuner.pre_widgets)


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


def test_invalid_combination_is_reported_not_applied(recording):
    tuner = LidarTuner(recording)
    tuner.clu_widgets["min_cluster_size"].value = tuner.clu.max_cluster_size + 1
    assert tuner.clu.min_cluster_size <= tuner.clu.max_cluster_size
    assert "min_cluster_size" in tuner.status.value


def test_step_sweep(recording):
    tuner = LidarTuner(recording)
    res = tuner.sweep_step([10, 45, 90], frames=[0], repeat=1)
    assert res["frames"] == [0]
    assert res["value"] == [10, 45, 90]
    assert all(0 <= v <= 1 for v in res["mean_iou"] + res["f1"])
    assert all(t >= 0 for t in res["boxes_ms"])


def test_sweep_button_plots_into_the_panel(recording):
    tuner = LidarTuner(recording)
    tuner.sweep_steps.value = "45, 90"
    tuner.sweep_button.click()
    fig = tuner.last_sweep
    assert fig is not None
    (ax, ax_time) = fig.axes
    assert [ln.get_xdata().tolist() for ln in ax.lines] == [[45, 90], [45, 90]]
    assert ax_time.get_ylabel() == "box fitting (ms/frame)"
