"""ByteTrack and OC-SORT beside SORT and DeepSORT: their schemas, ``workbench track --tracker
bytetrack|ocsort``, one scoring for all four on MOT15, the comparison panel driven as a user
would, and the improved 3D tracker's two stages on generated sequences.

(Row-for-row equality with supervision's ByteTrack and the ocsort package is in
test_track_bytetrack.py and test_track_ocsort.py.)"""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.errors import ParamsError, WorkbenchError
from workbench.io.mot import read_mot
from workbench.params.trackers import ByteTrackParams, OCSortParams
from workbench.track import runs
from workbench.track.bytetrack import ByteTrack
from workbench.track.metrics import mot_metrics
from workbench.track.ocsort import OCSort
from workbench.track.tracker3d import Tracker3D
from workbench.types import Box3D


# ------------------------------------------------------------------------------ schemas
def test_the_schemas_build_the_trackers_and_refuse_what_is_out_of_range():
    b = runs.tracker_2d("bytetrack", ByteTrackParams(track_activation_threshold=0.5,
                                                      lost_track_buffer=10))
    assert isinstance(b, ByteTrack) and b.max_time_lost == 10
    o = runs.tracker_2d("ocsort", OCSortParams(use_byte=True, delta_t=2))
    assert isinstance(o, OCSort) and o.use_byte and o.delta_t == 2
    assert isinstance(runs.tracker_2d("ocsort", inertia=0.0), OCSort)
    for bad in ({"track_activation_threshold": 1.5}, {"lost_track_buffer": -1},
                {"frame_rate": 0.0}):
        with pytest.raises(ParamsError, match=next(iter(bad))):
            ByteTrackParams(**bad)
    with pytest.raises(ParamsError, match="asso_func"):
        OCSortParams(asso_func="cosine")
    with pytest.raises(WorkbenchError, match="ByteTrackParams"):
        runs.tracker_2d("bytetrack", OCSortParams())


# ------------------------------------------------------------------------------ the CLI
def _json(capsys, *args):
    code = main(["track", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_track_cli_writes_mot_txt_scored_like_the_table(shared_file, tmp_path, capsys):
    """The MOT txt of each tracker, scored from the files (``mot_metrics``, checked against
    py-motmetrics' published TUD-Campus figures), gives the comparison table's figures; and
    on TUD-Campus ByteTrack halves SORT's ID switches with a higher IDF1."""
    det, gt_path = (shared_file("mot/det/TUD-Campus/det.txt"),
                    shared_file("mot/gt/TUD-Campus/gt.txt"))
    gt = read_mot(gt_path)
    seq = runs.sequence_from_mot(det, gt_path)
    table = runs.compare_trackers_2d(seq)
    assert set(table) == {"sort", "deepsort", "bytetrack", "ocsort"}
    from_files = {}
    for tracker in ("sort", "bytetrack", "ocsort"):
        out = tmp_path / f"{tracker}.txt"
        summary = _json(capsys, "--det", det, "--tracker", tracker, "--out", out)
        assert summary["frames"] == 71 and summary["tracker"] == tracker
        from_files[tracker] = mot_metrics(gt, read_mot(out), iou_threshold=0.5)
    for tracker, s in from_files.items():
        assert s.mota == pytest.approx(table[tracker]["mota"], abs=1e-9), tracker
        assert s.idf1 == pytest.approx(table[tracker]["idf1"], abs=1e-9), tracker
        assert s.idsw == table[tracker]["idsw"], tracker
    assert table["bytetrack"]["idsw"] < table["sort"]["idsw"]
    assert table["bytetrack"]["idf1"] > table["sort"]["idf1"]


@pytest.mark.parametrize("args, message", [
    (["--tracker", "ocsort", "--param", "det_tresh=0.5"], "did you mean 'det_thresh'"),
    (["--tracker", "ocsort", "--param", "use_byte=maybe"], "expected a bool"),
    (["--tracker", "bytetrack", "--param", "lost_track_buffer=-1"], "lost_track_buffer"),
    (["--tracker", "bytetrack", "--param", "minimum_matching_threshold=2"],
     "minimum_matching_threshold"),
    (["--tracker", "bytetrack", "--max-age", "3"], "not an option of --tracker bytetrack"),
    (["--tracker", "sort", "--param", "inertia=0.1"], "--param: for --tracker bytetrack"),
    (["--tracker", "ocsort", "--param", "novalue"], "expected KEY=VALUE"),
])
def test_track_cli_bad_arguments(tmp_path, capsys, args, message):
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,20,40,0.9,-1,-1,-1\n")
    code = main(["track", "--det", str(det), "--out", str(tmp_path / "res.txt"), *args])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "res.txt").exists()


@pytest.mark.parametrize("tracker", ["bytetrack", "ocsort"])
def test_a_score_outside_0_1_names_its_frame(tmp_path, capsys, tracker):
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,20,40,0.9,-1,-1,-1\n2,-1,11,10,20,40,0.9,-1,-1,-1\n"
                   "3,-1,12,10,20,40,5.0,-1,-1,-1\n")
    code = main(["track", "--det", str(det), "--tracker", tracker, "--out",
                 str(tmp_path / "res.txt")])
    err = capsys.readouterr().err
    assert code == 2 and "frame 3" in err and "5" in err, err
    assert not (tmp_path / "res.txt").exists()


@pytest.mark.parametrize("kind", ["bytetrack", "ocsort"])
def test_nan_boxes_and_empty_frames_are_skipped_not_a_crash(kind):
    t = runs.tracker_2d(kind)
    good = np.array([[10, 10, 50, 90, 0.95], [200, 10, 240, 90, 0.9]])
    nan = good.copy()
    nan[1, 2] = np.nan
    for frame in (good, nan, np.zeros((0, 5)), None, good):
        out = t.update(frame)
        assert out.shape[1] == 8
    assert t.skipped_nan == 1


# ------------------------------------------------------------------------------ the panel
def test_the_comparison_panel_toggles_and_retunes(shared_file):
    from workbench.ui import TrackerComparePanel
    from workbench.ui.tracker_compare_panel import TRACKER_NOTES

    det, gt = shared_file("mot/det/TUD-Campus/det.txt"), shared_file("mot/gt/TUD-Campus/gt.txt")
    seq = runs.sequence_from_mot(det, gt)
    panel = TrackerComparePanel(seq, tracker="sort")
    assert set(panel.scores) == {"sort", "deepsort", "bytetrack", "ocsort"}
    assert "ByteTrack" in panel.table.value and "OC-SORT" in panel.table.value
    first_view = panel.view.value
    panel.choice.value = "ocsort"  # as the user clicks the toggle
    assert panel.params_box.children == (panel.panels["ocsort"].widget,)
    assert "filter is re-updated" in panel.note.value and panel.view.value != first_view
    before = dict(panel.scores["ocsort"])
    panel.panels["ocsort"].widgets["det_thresh"].value = 0.95
    assert panel.params("ocsort").det_thresh == 0.95
    expect = runs.score_tracks_2d(seq, runs.run_2d(runs.tracker_2d(
        "ocsort", OCSortParams(det_thresh=0.95)), seq)[0])
    assert panel.scores["ocsort"]["mota"] == pytest.approx(expect["mota"])
    assert panel.scores["ocsort"]["fn"] != before["fn"]
    assert panel.panels["ocsort"].widgets["det_thresh"].max == 1.0  # the schema's range
    assert set(TRACKER_NOTES) == set(runs.KINDS_2D)


# ------------------------------------------------------------------------------ 3D two stages
def _box(x, y=0.0, score=0.0):
    return Box3D([x, y, 0.5], [0.6, 0.6, 1.6], 0.0, score=score)


def test_two_stage_3d_a_low_box_keeps_a_track_and_starts_none():
    """A person tracked for 4 frames, then seen by a cluster of few points, with a second
    small cluster of noise 5 m away: with two stages the track continues and the noise starts
    nothing; one stage starts a (tentative) track on the noise."""
    one = Tracker3D("bev_centre", n_init=1)
    two = Tracker3D("bev_centre", n_init=1, low_confidence=20)
    for k in range(4):
        for t in (one, two):
            t.update([_box(0.2 * k)], confidence=[80])
    frame = [_box(0.8), _box(5.0, 5.0)]
    a = one.update(frame, confidence=[8, 6])
    b = two.update(frame, confidence=[8, 6])
    assert sorted(a[:, 7].tolist()) == [1.0, 2.0]  # the noise is a new track
    assert b[:, 7].tolist() == [1.0] and b[0, 10] == 0  # the person's track, nothing else
    with pytest.raises(WorkbenchError, match="confidences for 2 boxes"):
        two.update(frame, confidence=[1])


def test_two_stage_3d_on_generated_sequences(tmp_path):
    """On a generated MID-70 room (truth: the objects hit by >= 10 points), two stages with the
    clusters of fewer than 15 points as the low set give fewer false tracks and no more
    identity switches than one stage."""
    from workbench.pipeline.tracks import cluster_sequence_3d
    from workbench.sim import simulate

    rec = simulate(tmp_path / "rec", frames=30, seed=31, lidar="mid70", progress=False)
    seq, counts = cluster_sequence_3d(rec)
    scores = {}
    for low in (None, 15):
        trk = Tracker3D("bev_centre", max_distance=1.0, max_age=3, n_init=3,
                        return_coasting=True, low_confidence=low)
        outs = [trk.update(b, confidence=c) for b, c in zip(seq.dets, counts, strict=True)]
        scores[low] = runs.evaluate_3d(seq, outs, trk.labels, max_distance=1.0)
    assert scores[15]["fp"] < scores[None]["fp"]
    assert scores[15]["idsw"] <= scores[None]["idsw"]


def test_bench_track_times_every_tracker_beside_the_reference(shared_file, capsys):
    shared_file("mot/det/TUD-Campus/det.txt")  # the 11 det files (fails under CI when absent)
    assert main(["bench", "track", "--repeat", "1", "--quiet", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["sequences"] == 11 and r["same_tracks"] is True
    assert set(r["others"]) == {"deepsort", "bytetrack", "ocsort"}
    for v in r["others"].values():
        assert v["fps"] > 0
        assert v["vs_reference"] == pytest.approx(r["reference_fps"] and
                                                  v["fps"] / r["reference_fps"], rel=0.01)
