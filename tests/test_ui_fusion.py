"""FusionPanel: tresh moves the matches, the extrinsic slider the F1, the export reads back."""

import numpy as np
import pytest

from workbench.errors import WorkbenchError


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    from workbench.io.recording import Recording
    from workbench.params.rosyaml import ParamsFile
    from workbench.pipeline import run_fusion_chain
    from workbench.sample import sample_params_path
    from workbench.sim import simulate

    path = simulate(tmp_path_factory.mktemp("ui_fusion") / "rec", frames=3, seed=7,
                    lidar="mid70", camera="plumb_bob", progress=False)
    rec = Recording.open(path)
    pf = ParamsFile.load(sample_params_path())
    return rec, run_fusion_chain(rec, pf.node_params("pcl_preprocessing_node"),
                                 pf.node_params("clustering_node"))


@pytest.fixture
def panel(fused):
    from workbench.ui import FusionPanel

    rec, ff = fused
    return FusionPanel(ff, "simulated", image_root=rec.root)


def test_tresh_changes_matches_and_scores(panel):
    from workbench.fusion import match_deployed

    assert panel.params.tresh == 0.2  # the sample params file's
    assert panel.image_view.value[:4] == b"\x89PNG" and panel.curve_view.value[:4] == b"\x89PNG"
    before = panel.matches.det_index.copy()
    panel.params_panel.widgets["tresh"].value = 0.9
    c = panel.cases[0]
    # the same as the matcher run directly at that tresh
    assert np.array_equal(panel.matches.det_index, match_deployed(c.proj, c.dets, 0.9).det_index)
    assert (panel.matches.det_index >= 0).sum() < (before >= 0).sum()
    k = panel.sweep["deployed"]["tresh"].index(0.9)
    assert panel.result["f1"] == pytest.approx(panel.sweep["deployed"]["f1"][k])
    assert panel.params_panel.widgets["tresh"].max == 1.0  # the schema's range


def test_matcher_toggle_gives_one_to_one(panel):
    panel.params_panel.widgets["tresh"].value = 0.0
    panel.matcher.value = "hungarian"
    for k in range(len(panel.cases)):
        panel.frame.value = k
        used = panel.matches.det_index[panel.matches.det_index >= 0]
        assert len(used) == len(set(used.tolist()))
    k = panel.sweep["hungarian"]["tresh"].index(0.0)
    assert panel.result["f1"] == pytest.approx(panel.sweep["hungarian"]["f1"][k])


def test_extrinsic_slider_moves_projections_and_lowers_f1(panel):
    f1_0 = panel.result["f1"]
    xyxy0 = panel.cases[0].proj.xyxy.copy()
    panel.rotation.value = 4.0
    # 4 deg about the camera's y axis shifts a box at depth Z by about fx * tan(4 deg) px
    shift = panel.cases[0].proj.xyxy[:, 0] - xyxy0[:, 0]
    fx = panel.cases[0].camera.fx
    assert np.median(np.abs(shift)) == pytest.approx(fx * np.tan(np.deg2rad(4.0)), rel=0.25)
    assert panel.result["f1"] < f1_0 - 0.2
    panel.rotation.value = 0.0
    assert panel.result["f1"] == pytest.approx(f1_0)
    assert np.array_equal(panel.cases[0].proj.xyxy, xyxy0)


def test_export_reads_back(panel, tmp_path):
    from workbench.params.rosyaml import ParamsFile
    from workbench.params.schema import DetectionMatcherParams
    from workbench.sample import sample_params_path

    panel.params_panel.widgets["tresh"].value = 0.07
    panel.params_panel.widgets["only_match"].value = True
    panel.export_path.value = str(tmp_path / "tuned.yaml")
    panel._on_export()
    assert "read back tresh 0.07" in panel.export_status.value
    pf = ParamsFile.load(tmp_path / "tuned.yaml")
    orig = ParamsFile.load(sample_params_path())
    for ns in pf.namespaces_with("detection_matcher_node"):
        p = pf.node_params(DetectionMatcherParams, ns)
        assert p.tresh == 0.07 and p.only_match is True
        assert p.queue_size == orig.node_params(DetectionMatcherParams, ns).queue_size
    assert pf.node_params("clustering_node") == orig.node_params("clustering_node")


def test_bad_arguments(fused):
    from workbench.ui import FusionPanel

    rec, ff = fused
    with pytest.raises(WorkbenchError, match="no frames"):
        FusionPanel([], image_root=rec.root)
    with pytest.raises(WorkbenchError, match="not among"):
        FusionPanel(ff, "yolo", image_root=rec.root)
