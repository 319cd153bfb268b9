"""MOT metrics: py-motmetrics' published TUD-Campus figures and hand-computed cases."""

import json

import numpy as np
import pytest
from conftest import _missing

from workbench.cli import main
from workbench.io.mot import MotTable, read_mot, write_mot
from workbench.track.metrics import MotFrame, hota, hota_from_similarity, mot_metrics, score_frames

NAN = np.nan


def frame(gt, hyp, dist):
    return MotFrame(np.asarray(gt), np.asarray(hyp), np.asarray(dist, dtype=float).reshape(len(gt), len(hyp)))


def test_tud_campus_matches_py_motmetrics(shared_file):
    gt = shared_file("mot/gt/TUD-Campus/gt.txt")
    res = shared_file("mot/gt/TUD-Campus/test.txt")
    s = mot_metrics(read_mot(gt), read_mot(res), iou_threshold=0.5)
    # ../shared/data/README.md: py-motmetrics' test on these files
    assert s.idf1 == pytest.approx(0.557659, abs=1e-3)
    assert s.mota == pytest.approx(0.526462, abs=1e-3)
    assert s.motp == pytest.approx(0.277201, abs=1e-3)
    assert (s.fp, s.fn, s.idsw) == (13, 150, 7)
    assert s.gt == 359  # the rows of gt.txt, all with conf 1


def test_keep_previous_match_switch_miss_fragment():
    # o1 over 5 frames; hypotheses a (id 10) and b (id 20)
    frames = [
        frame([1], [10, 20], [0.2, 0.1]),  # Hungarian: b (0.1); a is FP
        frame([1], [10, 20], [0.1, 0.4]),  # b kept (still finite) although a is closer; a FP
        frame([1], [10], [0.3]),           # a: ID switch
        frame([1], [], []),                # miss
        frame([1], [10], [0.2]),           # a again: no switch
    ]
    s = score_frames(frames)
    assert (s.gt, s.frames, s.matches, s.fn, s.fp, s.idsw) == (5, 5, 4, 1, 2, 1)
    assert s.mota == pytest.approx(1 - (1 + 2 + 1) / 5)
    assert s.motp == pytest.approx((0.1 + 0.4 + 0.3 + 0.2) / 4)
    assert s.frag == 1  # tracked, tracked, tracked, missed, tracked
    assert (s.mt, s.pt, s.ml) == (1, 0, 0)  # 4 / 5 = 0.8 is mostly tracked
    # identity: o1-a within the threshold in 4 frames, o1-b in 2 -> o1 <-> a, IDTP 4
    # gt rows 5, hypothesis rows 4 (a) + 2 (b) = 6
    assert (s.idtp, s.idfn, s.idfp) == (4, 1, 2)
    assert s.idf1 == pytest.approx(8 / 11)
    assert s.idp == pytest.approx(4 / 6)
    assert s.idr == pytest.approx(4 / 5)


def test_assignment_maximises_matches_then_minimises_cost():
    # greedy o1-h1 (0.1) would leave o2 alone; the assignment matches both
    s = score_frames([frame([1, 2], [1, 2], [[0.1, 0.2], [0.15, NAN]])])
    assert (s.matches, s.fn, s.fp) == (2, 0, 0)
    assert s.motp == pytest.approx((0.2 + 0.15) / 2)
    # with both pairs allowed, the cheaper total wins: 0.1 + 0.1 < 0.2 + 0.15
    s = score_frames([frame([1, 2], [1, 2], [[0.1, 0.2], [0.15, 0.1]])])
    assert s.motp == pytest.approx(0.1)


def test_mostly_tracked_partially_lost_and_fragments():
    # 10 frames; object k has hypothesis k when tracked (distance 0), none otherwise
    tracked = {1: set(range(1, 9)), 2: {1, 5}, 3: {7}}  # 8/10, 2/10, 1/10
    frames = []
    for f in range(1, 11):
        hyp = [k for k in (1, 2, 3) if f in tracked[k]]
        dist = [[0.0 if h == k else NAN for h in hyp] for k in (1, 2, 3)]
        frames.append(frame([1, 2, 3], hyp, dist))
    s = score_frames(frames)
    assert (s.mt, s.pt, s.ml) == (1, 1, 1)  # 0.8 -> MT, 0.2 -> PT (ML is < 0.2), 0.1 -> ML
    # object 1: misses after frame 8 are outside its tracked span -> 0; object 2: 1; object 3: 0
    assert s.frag == 1
    assert (s.fn, s.fp, s.idsw) == (30 - 11, 0, 0)
    assert s.mota == pytest.approx(11 / 30)


def _table(rows):
    a = np.asarray(rows, dtype=float).reshape(-1, 7)
    return MotTable(frames=a[:, 0], ids=a[:, 1], tlwh=a[:, 2:6], conf=a[:, 6])


def test_iou_threshold_boundary_and_ignored_rows():
    gt = _table([
        [1, 1, 0, 0, 10, 10, 1],
        [1, 2, 100, 0, 10, 10, 0],   # ignored: conf 0
        [2, 1, 0, 0, 10, 10, 1],
    ])  # fmt: skip
    res = _table([
        [1, 7, 0, 0, 10, 5, -1],      # IoU 50 / 100 = 0.5: a match at 0.5
        [1, 8, 100, 0, 10, 10, -1],   # on the ignored row: the row is dropped, so a FP
        [2, 7, 0, 0, 10, 4, -1],      # IoU 0.4: no match -> miss + FP
        [3, 9, 0, 0, 10, 10, -1],     # a frame without ground truth: FP
    ])  # fmt: skip
    s = mot_metrics(gt, res, iou_threshold=0.5)
    assert (s.gt, s.frames, s.matches, s.fn, s.fp, s.idsw) == (2, 3, 1, 1, 3, 0)
    assert s.motp == pytest.approx(0.5)
    assert s.mota == pytest.approx(1 - (1 + 3) / 2)
    s = mot_metrics(gt, res, iou_threshold=0.4)
    assert (s.matches, s.fn, s.fp) == (2, 0, 2)
    assert s.motp == pytest.approx((0.5 + 0.6) / 2)


def test_empty_sequences():
    s = score_frames([])
    assert s.gt == 0 and s.frames == 0 and np.isnan(s.mota) and np.isnan(s.motp)
    assert s.as_dict()["mota"] is None
    s = score_frames([frame([], [3], np.zeros((0, 1))), frame([1], [], np.zeros((1, 0)))])
    assert (s.fp, s.fn, s.gt, s.ml) == (1, 1, 1, 1)
    assert s.mota == pytest.approx(1 - 2 / 1)


def test_cli_json(shared_file, capsys):
    gt = shared_file("mot/gt/TUD-Campus/gt.txt")
    res = shared_file("mot/gt/TUD-Campus/test.txt")
    assert main(["mot-eval", "--gt", str(gt), "--res", str(res), "--iou", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"mota", "motp", "idf1", "idp", "idr", "hota", "deta", "assa", "loca", "fp", "fn", "idsw", "frag", "mt",
                        "pt", "ml", "gt", "frames"}
    assert out["idf1"] == pytest.approx(0.557659, abs=1e-3)
    assert (out["fp"], out["fn"], out["idsw"], out["gt"]) == (13, 150, 7, 359)


def test_cli_bad_files(tmp_path, capsys):
    good = tmp_path / "good.txt"
    write_mot(good, _table([[1, 1, 0, 0, 10, 10, 1]]))
    bad = tmp_path / "bad.txt"
    bad.write_text("1,1,0,0,10,10,1\n2,x,0,0,10,10,1\n")
    assert main(["mot-eval", "--gt", str(bad), "--res", str(good)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.txt:2" in err[0]
    assert main(["mot-eval", "--gt", str(good), "--res", str(tmp_path / "none.txt")]) == 2
    assert "none.txt" in capsys.readouterr().err
    assert main(["mot-eval", "--gt", str(good), "--res", str(good), "--iou", "1.5"]) == 2
    assert "--iou" in capsys.readouterr().err


def test_hota_one_track_partial_localisation():
    # one object, one track, 2 frames, IoU 0.62: matched at the 12 alphas 0.05..0.60
    s = hota_from_similarity([frame([1], [5], [0.62]), frame([1], [5], [0.62])])
    # matched alphas: DetA 1, AssA 2 * (2 / (2 + 2 - 2)) / 2 = 1; the 7 others: 0
    assert s.deta == pytest.approx(12 / 19)
    assert s.assa == pytest.approx(12 / 19)
    assert s.hota == pytest.approx(12 / 19)
    # LocA is 0.62 where matched and 1 (TrackEval's value without matches) elsewhere
    assert s.loca == pytest.approx((12 * 0.62 + 7) / 19)


def test_hota_id_switch_halves_association():
    # one object over 4 identical-box frames: track 1 in frames 1-2, track 2 in 3-4
    s = hota_from_similarity([frame([1], [1], [1.0]), frame([1], [1], [1.0]),
                              frame([1], [2], [1.0]), frame([1], [2], [1.0])])
    # every alpha: TP 4 -> DetA 1; each pair TPA 2, gt count 4, track count 2:
    # 2 / (4 + 2 - 2) = 0.5 -> AssA 0.5, HOTA sqrt(0.5)
    assert s.deta == pytest.approx(1.0)
    assert s.assa == pytest.approx(0.5)
    assert s.hota == pytest.approx(np.sqrt(0.5))
    assert s.loca == pytest.approx(1.0)


def test_hota_misses_and_false_positives_on_boxes():
    gt = _table([[1, 1, 0, 0, 10, 10, 1], [2, 1, 0, 0, 10, 10, 1], [2, 2, 50, 0, 10, 10, 0]])
    res = _table([[1, 3, 0, 0, 10, 10, -1], [3, 3, 0, 0, 10, 10, -1]])
    s = hota(gt, res)  # gt row 3 ignored; frame 1: TP; frame 2: FN; frame 3: FP
    # DetA 1 / 3 at every alpha; pair TPA 1, gt count 2, track count 2: 1 / 3 -> AssA 1 / 3
    assert s.deta == pytest.approx(1 / 3)
    assert s.assa == pytest.approx(1 / 3)
    assert s.hota == pytest.approx(1 / 3)


def test_tud_campus_matches_trackeval(shared_file):
    """TrackEval itself (``pip install --no-deps trackeval``: its opencv-python clashes) as the reference."""
    try:
        import trackeval  # noqa: F401
    except ImportError:
        _missing("trackeval not installed (tools/setup.sh installs it with --no-deps)")
    from trackeval.datasets._base_dataset import _BaseDataset
    from trackeval.metrics import CLEAR, HOTA, Identity

    gt = read_mot(shared_file("mot/gt/TUD-Campus/gt.txt")).considered()
    res = read_mot(shared_file("mot/gt/TUD-Campus/test.txt"))
    frames = np.union1d(gt.frames, res.frames)
    gu, ru = np.unique(gt.ids), np.unique(res.ids)
    data = {"num_gt_ids": len(gu), "num_tracker_ids": len(ru), "num_gt_dets": len(gt),
            "num_tracker_dets": len(res), "num_timesteps": len(frames), "gt_ids": [],
            "tracker_ids": [], "similarity_scores": []}  # fmt: skip
    for f in frames:
        g, r = gt.frames == f, res.frames == f
        data["gt_ids"].append(np.searchsorted(gu, gt.ids[g]))
        data["tracker_ids"].append(np.searchsorted(ru, res.ids[r]))
        data["similarity_scores"].append(
            _BaseDataset._calculate_box_ious(gt.tlwh[g], res.tlwh[r], box_format="xywh"))
    ref = HOTA().eval_sequence(data)
    ours = hota(gt, res)
    for key, val in (("HOTA", ours.hota), ("DetA", ours.deta), ("AssA", ours.assa),
                     ("LocA", ours.loca)):  # fmt: skip
        assert val == pytest.approx(float(np.mean(ref[key])), abs=1e-3), key
    clear = CLEAR({"PRINT_CONFIG": False}).eval_sequence(data)
    ident = Identity({"PRINT_CONFIG": False}).eval_sequence(data)
    s = mot_metrics(gt, res)
    assert (s.idsw, s.frag, s.mt, s.pt, s.ml) == (clear["IDSW"], clear["Frag"], clear["MT"],
                                                  clear["PT"], clear["ML"])  # fmt: skip
    assert s.mota == pytest.approx(clear["MOTA"], abs=1e-9)
    assert s.idf1 == pytest.approx(ident["IDF1"], abs=1e-9)


def test_cli_rejects_an_id_twice_in_one_frame(tmp_path, capsys):
    """Two boxes of one id in one frame scored better than the tracker's real output."""
    gt = tmp_path / "gt.txt"
    write_mot(gt, _table([[1, 1, 0, 0, 10, 10, 1], [1, 2, 40, 0, 10, 10, 1],
                          [2, 1, 0, 0, 10, 10, 1], [2, 2, 40, 0, 10, 10, 1]]))
    res = tmp_path / "res.txt"
    res.write_text("1,7,0,0,10,10,-1\n1,7,40,0,10,10,-1\n2,7,0,0,10,10,-1\n2,7,40,0,10,10,-1\n")
    assert main(["mot-eval", "--gt", str(gt), "--res", str(res)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "res.txt:2: frame 1: id 7 appears twice (first on line 1)" in err[0]
    assert main(["mot-eval", "--gt", str(res), "--res", str(gt)]) == 2  # in gt too
    assert "res.txt:2: frame 1: id 7" in capsys.readouterr().err


def test_cli_warns_on_id_minus_one(tmp_path, capsys):
    gt = tmp_path / "gt.txt"
    write_mot(gt, _table([[1, 1, 0, 0, 10, 10, 1], [2, 1, 0, 0, 10, 10, 1]]))
    res = tmp_path / "det.txt"
    res.write_text("1,-1,0,0,10,10,0.9\n2,-1,0,0,10,10,0.8\n2,-1,30,0,10,10,0.3\n")
    assert main(["mot-eval", "--gt", str(gt), "--res", str(res), "--json"]) == 0
    captured = capsys.readouterr()
    warnings = captured.err.strip().splitlines()
    assert len(warnings) == 1 and warnings[0].startswith(f"warning: {res}: 3 of 3 rows have id -1")
    assert json.loads(captured.out)["gt"] == 2
    assert main(["mot-eval", "--gt", str(gt), "--res", str(gt)]) == 0
    assert capsys.readouterr().err == ""
