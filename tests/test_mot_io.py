"""MOT challenge txt: the MOT15 files in ../shared/data/mot read, round trips, bad rows."""

from __future__ import annotations

import numpy as np
import pytest

from workbench import Detections2D
from workbench.io.mot import MotError, MotTable, read_mot, write_mot

DET_SEQS = ["ADL-Rundle-6", "ADL-Rundle-8", "ETH-Bahnhof", "ETH-Pedcross2", "ETH-Sunnyday",
            "KITTI-13", "KITTI-17", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte", "Venice-2"]  # fmt: skip


@pytest.mark.parametrize("seq", DET_SEQS)
def test_public_detections_read(shared_file, seq):
    path = shared_file(f"mot/det/{seq}/det.txt")
    t = read_mot(path)
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    assert len(t) == len(lines)
    assert np.all(t.ids == -1) and t.xyz is not None and t.frames.min() >= 1
    # the first row, parsed independently
    first = [float(v) for v in lines[0].split(",")]
    assert t.frames[0] == first[0] and t.tlwh[0].tolist() == first[2:6] and t.conf[0] == first[6]


def test_tud_campus_ground_truth(shared_file):
    path = shared_file("mot/gt/TUD-Campus/gt.txt")
    t = read_mot(path)
    rows = [ln.split(",") for ln in path.read_text().split()]  # parsed independently
    assert len(t) == len(rows)
    assert t.frame_numbers.tolist() == sorted({int(r[0]) for r in rows})
    assert t.tlwh[0].tolist() == [399, 182, 121, 229] and t.ids[0] == 1
    assert len(t.considered()) == int((t.conf != 0).sum())
    f1 = t.frame(1)
    assert sorted(f1.ids.tolist()) == sorted(set(f1.ids.tolist()))
    np.testing.assert_array_equal(f1.xyxy[:, 2:], f1.tlwh[:, :2] + f1.tlwh[:, 2:])
    tr = read_mot(shared_file("mot/gt/TUD-Campus/test.txt"))
    assert np.all(tr.conf == -1) and tr.ids.min() >= 1


def test_round_trip_exact(shared_file, tmp_path):
    for rel in ("mot/det/TUD-Campus/det.txt", "mot/gt/TUD-Campus/gt.txt"):
        src = shared_file(rel)
        t = read_mot(src)
        write_mot(tmp_path / "out.txt", t)
        back = read_mot(tmp_path / "out.txt")
        for key in ("frames", "ids", "tlwh", "conf", "xyz"):
            np.testing.assert_array_equal(getattr(back, key), getattr(t, key))
        # the numbers written are the numbers read
        a = [[float(v) for v in ln.split(",")] for ln in src.read_text().split()]
        b = [[float(v) for v in ln.split(",")] for ln in (tmp_path / "out.txt").read_text().split()]
        assert a == b


def test_mot16_gt_form_and_ignore_rows(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("1,1,10,20,30,40,1,1,1.0\n1,2,50,60,5,5,0,8,0.25\n2,1,11,21,30,40,1,1,0.9\n")
    t = read_mot(p)
    assert t.classes.tolist() == [1, 8, 1] and t.visibility.tolist() == [1.0, 0.25, 0.9]
    assert t.xyz is None
    kept = t.considered()
    assert kept.ids.tolist() == [1, 1] and kept.frames.tolist() == [1, 2]
    write_mot(tmp_path / "back.txt", t)
    assert (tmp_path / "back.txt").read_text() == p.read_text().replace("1.0\n", "1\n")


def test_detections_to_mot_rows(tmp_path):
    d1 = Detections2D([[10, 20, 40, 80]], [0.75], [0], ("person",))
    d2 = Detections2D([[1.5, 2.5, 3.5, 6.5], [0, 0, 2, 2]], [0.5, 0.25], [0, 0], ("person",))
    t = MotTable.from_detections([d1, Detections2D.empty(("person",)), d2])
    assert t.frames.tolist() == [1, 3, 3] and np.all(t.ids == -1)
    np.testing.assert_array_equal(t.tlwh, [[10, 20, 30, 60], [1.5, 2.5, 2, 4], [0, 0, 2, 2]])
    write_mot(tmp_path / "det.txt", t)
    assert (tmp_path / "det.txt").read_text().splitlines()[0] == "1,-1,10,20,30,60,0.75,-1,-1,-1"
    back = read_mot(tmp_path / "det.txt").detections(3)
    np.testing.assert_allclose(back.xyxy, d2.xyxy)
    np.testing.assert_allclose(back.scores, d2.scores)


@pytest.mark.parametrize(
    "text,match",
    [
        ("1,-1,1,2,3,4,0.5,-1,-1,-1\n1,-1,1,2,3,x,0.5,-1,-1,-1\n", r"bad.txt:2: expected comma-separated"),
        ("1,-1,1,2,3,4,0.5,-1,-1,-1\n\n2,-1,1,2,3,4,0.5\n", r"bad.txt:3: expected 10 columns"),
        ("1,-1,1,2,3,4\n", r"bad.txt:1: expected 7, 9 or 10 columns"),
        ("0,-1,1,2,3,4,0.5\n", r"bad.txt:1: frames are 1-based"),
        ("1.5,-1,1,2,3,4,0.5\n", r"bad.txt:1: frame and id must be integers"),
        ("1,-1,1,2,-3,4,0.5\n", r"bad.txt:1: negative width"),
        ("1,-1,1,2,3,nan,0.5\n", r"bad.txt:1: non-finite"),
    ],
)
def test_bad_rows_named_by_line(tmp_path, text, match):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(MotError, match=match):
        read_mot(p)


def test_missing_file_and_empty(tmp_path):
    with pytest.raises(MotError, match="not found"):
        read_mot(tmp_path / "none.txt")
    (tmp_path / "empty.txt").write_text("")
    assert len(read_mot(tmp_path / "empty.txt")) == 0


def test_unique_ids_per_frame(tmp_path):
    path = tmp_path / "res.txt"
    path.write_text("1,3,0,0,10,10,-1\n1,4,20,0,10,10,-1\n2,3,1,0,10,10,-1\n2,3,50,0,10,10,-1\n")
    assert len(read_mot(path)) == 4  # a plain read (detections, anything) keeps every row
    with pytest.raises(MotError, match=r"res\.txt:4: frame 2: id 3 appears twice \(first on "
                                       r"line 3\)"):
        read_mot(path, unique_ids=True)
    # detections: id -1 repeats in every frame, which is not a duplicate
    path.write_text("1,-1,0,0,10,10,0.9\n1,-1,20,0,10,10,0.8\n2,-1,1,0,10,10,0.7\n")
    assert len(read_mot(path, unique_ids=True)) == 3


@pytest.mark.parametrize("row", ["99999999999999999999,1,0,0,10,10,1",
                                 "1,1e300,0,0,10,10,1",
                                 "1,-9223372036854775809,0,0,10,10,1"])
def test_frame_and_id_beyond_int64_are_errors(tmp_path, row):
    """Such values used to wrap silently in astype(int64) (a RuntimeWarning)."""
    path = tmp_path / "big.txt"
    path.write_text(row + "\n")
    with pytest.raises(MotError, match=r"big\.txt:1: frame and id must be integers below 2\*\*53"):
        read_mot(path)
