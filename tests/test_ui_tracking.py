"""TrackingPanel and workbench.track.runs: the tracker node keys move the tracks and the scores
as the scene's truth says; the export writes only the tuned keys; 2D scoring against
py-motmetrics' path on MOT15."""

import numpy as np
import pytest

from workbench.errors import ParamsError, WorkbenchError
from workbench.track import runs

N_FRAMES = 20
GAP = range(8, 11)  # object 1 is not detected in these frames (hidden)


def _seq2d() -> runs.Sequence2D:
    """Three objects walking left to right at 4 px/frame, 60 px apart; object 1 is missed in
    frames 8-10; detections = truth + 0.5 px noise, class = the object's class."""
    rng = np.random.default_rng(3)
    dets, ids, boxes, classes = [], [], [], []
    cls = np.array([0, 1, 0])
    for k in range(N_FRAMES):
        x = 20 + 4 * k + np.array([0, 60, 120], float)
        truth = np.column_stack([x, np.full(3, 100.0), x + 30, np.full(3, 180.0)])
        ids.append(np.arange(3))
        boxes.append(truth)
        classes.append(cls)
        seen = [i for i in range(3) if not (i == 1 and k in GAP)]
        d = truth[seen] + rng.normal(0, 0.5, (len(seen), 4))
        dets.append(np.column_stack([d, np.full(len(seen), 0.9), cls[seen]]))
    return runs.Sequence2D(dets, ids, boxes, classes, ("box", "person"), name="walkers")


def _seq3d() -> runs.Sequence3D:
    from workbench.sim import make_scene
    from workbench.track import noisy_detections

    scene = make_scene(0)
    truth = [scene.boxes(k * 0.1) for k in range(N_FRAMES)]
    return runs.Sequence3D(noisy_detections(truth, seed=0, dropout=0.1, label_noise=0.2), truth,
                           "scene 0")


@pytest.fixture
def panel():
    from workbench.ui import TrackingPanel

    return TrackingPanel(_seq2d(), _seq3d(), node_3d="tracker_3d_node_matches")


def test_panel_reads_the_node_params_and_scores_against_the_truth(panel):
    # the sample rig's tracker_2d_node: max_age 30, n_init 3; the 3D node: max_age 3
    assert panel.params_2d.max_age == 30 and panel.params_3d.max_age == 3
    assert panel.image_view.value[:4] == b"\x89PNG" and panel.bev_view.value[:4] == b"\x89PNG"
    s = panel.scores["deepsort"]
    # a hidden object is kept through the 3-frame gap by DeepSORT (max_age 30): one id each
    assert s["tracks"] == 3 and s["idsw"] == 0
    assert s["gt"] == 3 * N_FRAMES and s["class_kept"] == 1.0
    # SORT (max_age 1) loses it: a new id after the gap, one identity switch
    assert panel.scores["sort"]["tracks"] == 4 and panel.scores["sort"]["idsw"] == 1
    # the scores are those of the trackers run directly with the panel's values
    direct = runs.score_tracks_2d(panel.seq2d, runs.run_2d(
        runs.tracker_2d("deepsort", panel.params_2d), panel.seq2d)[0])
    assert direct == s
    for name in ("deployed", "improved"):
        assert panel.scores[name]["gt"] == sum(len(t) for t in panel.seq3d.truth)
    # the deployed node labels every track "Distance"; the improved one votes the class
    assert panel.scores["deployed"]["class_kept"] == 0.0
    assert panel.scores["improved"]["class_kept"] > 0.9
    assert "IDF1" in panel.metrics.value and "deepsort" in panel.metrics.value


def test_max_age_widget_reruns_one_side(panel):
    """deep_sort's rule: a track missed for g frames is found again by the matching cascade
    only when max_age > g (the cascade's levels are 1..max_age; the IoU stage takes only
    tracks missed once): here g = 3."""
    before3d = [o.copy() for o in panel.outputs["improved"]]
    panel.panel_2d.widgets["max_age"].value = 1  # shorter than the gap
    s = panel.scores["deepsort"]
    assert s["tracks"] == 4 and s["idsw"] == 1  # the hidden object comes back with a new id
    assert all(np.array_equal(a, b) for a, b in zip(before3d, panel.outputs["improved"],
                                                    strict=True))  # the 3D side did not move
    assert panel.times["total"] > 0
    panel.panel_2d.widgets["max_age"].value = 3  # = the gap: still lost
    assert panel.scores["deepsort"]["idsw"] == 1
    panel.panel_2d.widgets["max_age"].value = 4  # longer than the gap: kept
    assert panel.scores["deepsort"]["tracks"] == 3 and panel.scores["deepsort"]["idsw"] == 0


def test_schema_warnings_and_3d_rerun(panel):
    panel.panel_2d.widgets["max_iou_distance"].value = 1.0  # valid; the schema warns
    assert panel.params_2d.max_iou_distance == 1.0
    assert "max_iou_distance" in panel.panel_2d.warning.value
    dep = panel.scores["deployed"]
    panel.panel_3d.widgets["max_age"].value = 0  # the deployed 3D tracker drops a track at once
    assert panel.params_3d.max_age == 0
    assert panel.scores["deployed"]["tracks"] >= dep["tracks"]
    assert panel.scores["deployed"] != dep


def test_appearance_keys_disabled_without_an_encoder(panel):
    for key in ("metric", "matching_threshold", "budget"):
        assert panel.panel_2d.widgets[key].disabled
        assert panel.panel_3d.widgets[key].disabled
    assert not panel.panel_2d.widgets["max_age"].disabled


def test_export_writes_only_the_tuned_keys(panel, tmp_path):
    from workbench.params.rosyaml import ParamsFile
    from workbench.params.schema import Tracker2DParams, Tracker3DMatchesParams
    from workbench.sample import sample_params_path

    panel.panel_2d.widgets["max_age"].value = 12
    panel.panel_3d.widgets["n_init"].value = 2
    out = panel.export(tmp_path / "tuned.yaml")
    back = ParamsFile.load(out)
    assert back.node_params(Tracker2DParams).max_age == 12
    assert back.node_params(Tracker3DMatchesParams).n_init == 2
    diff = ParamsFile.load(sample_params_path()).diff(back)
    assert sorted(d[0].split(".", 1)[1] for d in diff) == sorted(
        ["tracker_2d_node.max_age", "tracker_3d_node_matches.n_init"] * len(
            back.namespaces_with("tracker_2d_node")))
    panel.export_path.value = str(tmp_path / "button.yaml")
    panel._on_export()
    assert "max_age 12" in panel.export_status.value


def test_panel_errors():
    from workbench.ui import TrackingPanel

    with pytest.raises(WorkbenchError, match="2D or a 3D sequence"):
        TrackingPanel()
    with pytest.raises(WorkbenchError, match="not a 3D tracker node"):
        TrackingPanel(seq3d=_seq3d(), node_3d="tracker_2d_node")
    with pytest.raises(WorkbenchError, match="frames"):
        runs.Sequence2D([np.zeros((0, 6))], [], [], [])
    with pytest.raises(WorkbenchError, match="kind"):
        runs.tracker_2d("strongsort")
    with pytest.raises(ParamsError, match="metric"):
        runs.tracker_2d("deepsort", metric="manhattan")  # the schema's check


def test_sweep_cells_equal_direct_runs_and_heatmap():
    import matplotlib

    matplotlib.use("Agg")
    from workbench.viz import plot_sweep_heatmap

    seq = _seq2d()
    sw = runs.sweep_max_age_n_init(
        lambda a, n: runs.tracker_2d("deepsort", max_age=a, n_init=n),
        lambda t: runs.run_2d(t, seq)[0], lambda o: runs.score_tracks_2d(seq, o),
        [1, 3, 4, 30], [1, 3])
    assert sw["idsw"].shape == (4, 2)
    # max_age up to the 3-frame gap: one switch; above it: none (n_init does not matter here)
    assert sw["idsw"][:, 0].tolist() == [1, 1, 0, 0] and sw["idsw"][:, 1].tolist() == [1, 1, 0, 0]
    direct = runs.score_tracks_2d(seq, runs.run_2d(runs.tracker_2d("deepsort", max_age=3,
                                                                   n_init=3), seq)[0])
    assert sw["idf1"][1, 1] == direct["idf1"]
    ax = plot_sweep_heatmap(sw, "idsw", chosen=(30, 3))
    assert len(ax.texts) == 8 and sum(t.get_text().endswith("*") for t in ax.texts) == 1


def test_score_tracks_2d_equals_mot_metrics_on_tud_campus(shared_file):
    """The sequence / frame scoring path gives py-motmetrics' path (MotTable, mot_metrics)."""
    from workbench.io.mot import MotTable, read_mot
    from workbench.track import mot_metrics

    det, gt = shared_file("mot/det/TUD-Campus/det.txt"), shared_file("mot/gt/TUD-Campus/gt.txt")
    seq = runs.sequence_from_mot(det, gt)
    assert len(seq) == 71 and sum(map(len, seq.dets)) == len(read_mot(det))
    outs, _ = runs.run_2d(runs.tracker_2d("sort"), seq)
    rows = np.concatenate(outs)
    frames = np.concatenate([np.full(len(o), k + 1) for k, o in enumerate(outs)])
    table = MotTable(frames=frames.astype(np.int64), ids=rows[:, 4].astype(np.int64),
                     tlwh=np.column_stack([rows[:, :2], rows[:, 2:4] - rows[:, :2]]),
                     conf=np.full(len(rows), -1.0), xyz=np.full((len(rows), 3), -1.0))
    want = mot_metrics(read_mot(gt), table, 0.5).as_dict()
    got = runs.score_tracks_2d(seq, outs, 0.5)
    assert {k: got[k] for k in want} == want
    assert got["mota"] >= 0.627 - 5e-4  # SORT's published 62.7 on TUD-Campus


def test_viz_tracks_one_colour_per_id():
    import matplotlib

    matplotlib.use("Agg")
    from workbench.viz import plot_tracks_bev, plot_tracks_image, track_color

    seq3 = _seq3d()
    outs, _ = runs.run_3d(runs.tracker_3d("improved"), seq3)
    ax = plot_tracks_bev(outs, seq3.truth)
    ids = {int(i) for o in outs for i in o[:, 7]}
    colours = {tuple(ln.get_color()) for ln in ax.lines if ln.get_linestyle() == "-"
               and len(ln.get_xdata()) > 1 and not isinstance(ln.get_color(), str)}
    assert colours <= {tuple(track_color(i)) for i in ids}
    seq2 = _seq2d()
    o2, _ = runs.run_2d(runs.tracker_2d("deepsort"), seq2)
    ax = plot_tracks_image(np.zeros((240, 320, 3), np.uint8), o2, names=seq2.names)
    assert {t.get_text() for t in ax.texts} == {f"{int(r[4])} {seq2.names[int(r[6])]}"
                                                for r in o2[-1]}
