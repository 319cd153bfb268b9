"""SORT: the box Kalman filter against filterpy, the tracker's rules on hand-built sequences,
against a straightforward SORT on MOT15, scored on TUD-Campus, and ``workbench track``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.bench import ReferenceSort, mot_det_frames
from workbench.cli import main
from workbench.errors import ShapeError
from workbench.io.mot import read_mot
from workbench.track import SORT_COLUMNS, BoxKalmanBank, Sort, sort_box_filter
from workbench.track.metrics import mot_metrics

ID, DET = SORT_COLUMNS.index("track_id"), SORT_COLUMNS.index("det_index")


def box(x, y=100.0, w=40.0, h=80.0, score=0.9, cls=0):
    return [x, y, x + w, y + h, score, cls]


def test_columns_named():
    assert SORT_COLUMNS == ("x1", "y1", "x2", "y2", "track_id", "score", "class_id", "det_index")


def test_bank_matches_filterpy_per_track():
    rng = np.random.default_rng(0)
    starts = rng.uniform(50, 400, (5, 2))
    boxes0 = np.concatenate([starts, starts + rng.uniform(20, 90, (5, 2))], axis=1)
    filters = [sort_box_filter(b) for b in boxes0]
    bank = BoxKalmanBank()
    bank.add(boxes0)
    for step in range(12):
        for f in filters:
            if f.x[6, 0] + f.x[2, 0] <= 0:
                f.x[6] *= 0.0
            f.predict()
        bank.predict()
        idx = np.flatnonzero(rng.random(5) < 0.7)
        meas = boxes0[idx] + step * 3.0 + rng.normal(0, 2, (len(idx), 4))
        for i, m in zip(idx, meas, strict=True):
            w, h = m[2] - m[0], m[3] - m[1]
            filters[i].update(np.array([m[0] + w / 2, m[1] + h / 2, w * h, w / h]).reshape(4, 1))
        bank.update(idx, meas)
        np.testing.assert_allclose(bank.x, np.stack([f.x[:, 0] for f in filters]), rtol=1e-9)
        np.testing.assert_allclose(bank.P, np.stack([f.P for f in filters]), rtol=1e-9, atol=1e-9)


def test_empty_frames_have_the_same_shape():
    t = Sort()
    for dets in (None, np.zeros((0, 5)), np.zeros((0, 6)), []):
        assert t.update(dets).shape == (0, 8)
    with pytest.raises(ShapeError, match=r"\(N, 4\|5\|6\)"):
        t.update(np.zeros((3, 3)))


def test_born_after_min_hits_and_first_frames_rule():
    # SORT: a track is output once its hit streak reaches min_hits, except that every matched
    # track is output while frame_count <= min_hits.
    t = Sort(max_age=1, min_hits=3)
    seen = []
    for k in range(8):
        dets = [box(10 + 2 * k)] + ([box(300 + 2 * k)] if k >= 4 else [])
        seen.append(sorted(t.update(np.array(dets))[:, ID].tolist()))
    # object 1 from frame 1 on; object 2 born frame 5 (streak 0), matched frames 6, 7, 8
    assert seen == [[1], [1], [1], [1], [1], [1], [1], [1, 2]]


def test_deleted_after_max_age_and_coasting_rows():
    t = Sort(max_age=2, min_hits=1, return_coasting=True)
    for k in range(4):
        t.update(np.array([box(10 + 2 * k)]))
    rows = [t.update(None) for _ in range(3)]
    assert [len(r) for r in rows] == [1, 1, 0]  # coasting for max_age frames, then gone
    assert rows[0][0, DET] == -1 and rows[0][0, ID] == 1
    assert len(t) == 0
    assert len(Sort(max_age=2, min_hits=1).update(None)) == 0


def test_id_kept_across_short_occlusion():
    t = Sort(max_age=3, min_hits=1)
    ids = []
    for k in range(12):
        if k in (5, 6):  # two frames without the object
            out = t.update(np.zeros((0, 6)))
            assert out.shape == (0, 8)
            continue
        out = t.update(np.array([box(10 + 5 * k), box(400 - 5 * k, y=300)]))
        ids.append(sorted(out[:, ID].tolist()))
    assert all(i == [1, 2] for i in ids)


def test_class_score_and_index_kept():
    t = Sort(min_hits=1)
    for k in range(3):
        dets = np.array([box(300 + k, score=0.5, cls=7), box(10 + k, score=0.8, cls=3)])
        out = t.update(dets[::-1] if k == 2 else dets)
    by_id = {int(r[ID]): r for r in out}
    assert by_id[1][[5, 6]].tolist() == [0.5, 7] and by_id[1][DET] == 1  # rows swapped
    assert by_id[2][[5, 6]].tolist() == [0.8, 3] and by_id[2][DET] == 0


def test_nan_boxes_skipped_and_counted():
    t = Sort(min_hits=1)
    out = t.update(np.array([box(10), [np.nan, 1, 2, 3, 0.5, 0], box(300, score=np.inf)]))
    assert t.skipped_nan == 2
    assert out[:, DET].tolist() == [0.0]


def test_ids_per_instance():
    a, b = Sort(min_hits=0), Sort(min_hits=0)
    a.update(np.array([box(10), box(200)]))
    assert b.update(np.array([box(10)]))[:, ID].tolist() == [1]


@pytest.fixture
def tud_campus(shared_file):
    return shared_file("mot/det/TUD-Campus/det.txt"), shared_file("mot/gt/TUD-Campus/gt.txt")


def test_same_tracks_as_straightforward_sort(tud_campus, shared_file):
    for path in (tud_campus[0], shared_file("mot/det/ETH-Sunnyday/det.txt")):
        ours, ref = Sort(), ReferenceSort()
        for dets in mot_det_frames(path):
            a, b = ours.update(dets), ref.update(dets)
            assert a[:, ID].tolist() == b[:, 4].tolist()
            np.testing.assert_allclose(a[:, :4], b[:, :4], atol=1e-6)


def test_cli_tud_campus_scored(tud_campus, tmp_path, capsys):
    det, gt = tud_campus
    out = tmp_path / "res.txt"
    assert main(["track", "--det", str(det), "--tracker", "sort", "--max-age", "1", "--min-hits", "3",
                 "--iou-threshold", "0.3", "--out", str(out), "--json"]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) >= {"frames", "tracks", "ms"}
    assert summary["frames"] == 71  # TUD-Campus has 71 frames
    res = read_mot(out)
    assert len(res) == summary["rows"] and len(np.unique(res.ids)) == summary["tracks"]
    s = mot_metrics(read_mot(gt), res, iou_threshold=0.5)
    assert s.mota >= 0.627 - 5e-4  # SORT's published 62.7 (../shared/data/README.md)
    assert s.idsw == 6  # and its 6 ID switches


def test_cli_bad_row(tmp_path, capsys):
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,20,40,0.9,-1,-1,-1\n2,-1,ten,10,20,40,0.9,-1,-1,-1\n")
    out = tmp_path / "res.txt"
    assert main(["track", "--det", str(det), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "det.txt:2" in err and "numbers" in err
    assert not out.exists()
    assert main(["track", "--det", str(det), "--out", str(out), "--iou-threshold", "2"]) == 2
