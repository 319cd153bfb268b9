"""OC-SORT: row for row against the ``ocsort`` package on the 11 MOT15 detection files and on
random sequences, ORU, OCM, OCR and BYTE on hand-built sequences, and bad input.

How the package is run (``ocsort`` 0.0.2, the authors' ``noahcao/OC_SORT`` packaged):

* Its ``update(dets, _)`` calls ``.numpy()`` on column slices (it expects a torch tensor);
  the detections are given as an ndarray subclass with that method.
* Its ORU calls ``float()`` on a one-element array, which numpy >= 2 rejects
  (``TypeError``); the test shadows ``float`` in ``ocsort.kalmanfilter`` by a function
  returning its argument, so that division stays numpy's float64 division (the same
  value; the authors' later code flattens the array instead).
* It multiplies the OCM cost by the *last* column of its detection array, which in the
  package is the class id (the authors' code has no class column there, so it is the
  score). It is given ``x1, y1, x2, y2, score, score``: its "class" is then the score,
  its OCM the authors', and its output's class column the score of the detection that
  updated the track, which is what our ``score`` column holds. Its ``conf`` column is
  the track's birth score (not compared).
* Assignment: ``lap`` is not installed, so the package's ``linear_assignment`` takes its
  ``scipy.optimize.linear_sum_assignment`` path, the solver used here (same matrices,
  same tie-breaking).
* Ids: its class-level counter is reset by each ``OCSort()``; one package tracker runs at
  a time, so its ids count from 1 per sequence as ours do. Ids are compared up to a
  consistent relabelling (they come out identical).

MOT15 scores: the ``det.txt`` files in ``../shared/data/mot/det`` (SORT's public
detections) have confidences in ``[0.500, 0.9998]``, already in ``[0, 1]``; both trackers
get them unchanged (:func:`mot15_frames` checks the range).

Compared per frame: the same number of rows in the same order, boxes within 1e-6 px,
ids up to a relabelling, our ``score`` equal to the package's class column, and our
``det_index`` naming the detection that updated the track: its box is the output box
(exactly), except on a track's birth frame (the Kalman box of the detection, within
1e-6 px) and when the detection's ``x1 + y1 + x2 + y2 + score`` is negative (the
authors' "no observation" test then outputs the Kalman box; the random sequences have
such boxes). Over the 11 files: 28205 rows with the defaults, 27888 with
``det_thresh=0.8, use_byte=True, asso_func="giou"``; no row differs (the boxes are
bit-identical, the ids identical).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.bench import mot_det_frames
from workbench.errors import ShapeError, WorkbenchError
from workbench.track.ocsort import ASSO_FUNCS, BYTE_LOW, COLUMNS, OCSort
from workbench.track.sort import Sort

ID, SCORE, CLS, DET = (COLUMNS.index(c) for c in ("track_id", "score", "class_id", "det_index"))

#: The 11 MOT15 sequences of ../shared/data/mot/det.
MOT15 = ["ADL-Rundle-6", "ADL-Rundle-8", "ETH-Bahnhof", "ETH-Pedcross2", "ETH-Sunnyday",
         "KITTI-13", "KITTI-17", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte",
         "Venice-2"]  # fmt: skip


class _Tensor(np.ndarray):
    """An ndarray with torch's ``.numpy()``, which the package calls on its input."""

    def numpy(self):
        return np.asarray(self)


@pytest.fixture
def reference(monkeypatch):
    """The package's ``OCSort`` class, patched for numpy >= 2 (see the module docstring)."""
    ocsort = pytest.importorskip("ocsort.ocsort", reason="the ocsort package is not installed")
    import ocsort.kalmanfilter as kalmanfilter

    monkeypatch.setattr(kalmanfilter, "float", lambda v: v, raising=False)
    return ocsort.OCSort


def reference_update(tracker, dets: np.ndarray) -> np.ndarray:
    """The package's rows for ``(N, 5)`` detections (given the score as class, see above)."""
    d = np.asarray(dets, dtype=np.float64).reshape(-1, 5)
    return tracker.update(np.column_stack([d, d[:, 4]]).view(_Tensor), None)


def mot15_frames(path) -> list:
    """The frames of a MOT15 det.txt; the confidences must already lie in [0, 1] (used as is)."""
    frames = mot_det_frames(path)
    conf = np.concatenate([f[:, 4] for f in frames])
    assert conf.min() >= 0.0 and conf.max() <= 1.0, (conf.min(), conf.max())
    return frames


def assert_same(frames, kw: dict, reference) -> int:
    """Run both trackers over ``frames`` with settings ``kw``; assert the rules of the module
    docstring frame by frame; return the number of rows compared."""
    ours, ref = OCSort(**kw), reference(**kw)
    a_all, b_all, d_all, new_all = [], [], [], []
    for k, dets in enumerate(frames):
        first_new_id = ours._next_id
        a, b = ours.update(dets), reference_update(ref, dets)
        assert a.shape == (len(b), 8), (k, a.shape, b.shape)
        a_all.append(a)
        b_all.append(b)
        d_all.append(np.asarray(dets, dtype=np.float64).reshape(-1, 5)[a[:, DET].astype(int)])
        new_all.append(a[:, ID] >= first_new_id)  # started this frame
    a, b, d, born = (np.concatenate(x) for x in (a_all, b_all, d_all, new_all))
    np.testing.assert_allclose(a[:, :4], b[:, :4], rtol=0, atol=1e-6)
    relabel = dict(zip(a[:, ID].tolist(), b[:, 4].tolist(), strict=True))
    assert len(set(relabel.values())) == len(relabel)  # one-to-one and consistent:
    np.testing.assert_array_equal([relabel[i] for i in a[:, ID].tolist()], b[:, 4])
    np.testing.assert_array_equal(a[:, SCORE], b[:, 5])
    assert (a[:, CLS] == 0).all()
    # the output box is the last observation, except the Kalman box for a track started this
    # frame and for one whose observation sums (x1 + y1 + x2 + y2 + score) below 0
    obs = ~born & (d[:, :5].sum(axis=1) >= 0)
    np.testing.assert_array_equal(a[obs, :4], d[obs, :4])
    np.testing.assert_allclose(a[born, :4], d[born, :4], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(a[:, SCORE], d[:, 4])
    return len(a)


@pytest.mark.parametrize("seq", MOT15)
@pytest.mark.parametrize("kw", [{}, {"det_thresh": 0.8, "use_byte": True, "asso_func": "giou"}],
                         ids=["defaults", "byte-giou"])  # fmt: skip
def test_mot15_same_rows_as_package(seq, kw, shared_file, reference):
    frames = mot15_frames(shared_file(f"mot/det/{seq}/det.txt"))
    assert assert_same(frames, kw, reference) > 0


@pytest.mark.parametrize("kw", [
    {"asso_func": "diou", "delta_t": 1, "min_hits": 1},
    {"asso_func": "ciou", "max_age": 5, "det_thresh": 0.6},
    {"asso_func": "ct_dist", "iou_threshold": 0.2, "use_byte": True, "det_thresh": 0.9},
    {"min_hits": 0, "max_age": 0, "inertia": 1.0, "delta_t": 5},
], ids=["diou", "ciou", "ct_dist-byte", "no-hits"])  # fmt: skip
def test_mot15_other_settings(kw, shared_file, reference):
    for seq in ("TUD-Campus", "KITTI-17", "TUD-Stadtmitte"):
        frames = mot15_frames(shared_file(f"mot/det/{seq}/det.txt"))
        assert assert_same(frames, kw, reference) > 0


def random_frames(seed: int, n_frames: int = 80) -> list:
    """Objects on random walks (some around negative coordinates, where the authors' "no
    observation" test fires), missed at random, plus clutter; scores uniform in [0, 1]
    with some exactly at 0.1 and 0.5; some empty frames."""
    rng = np.random.default_rng(seed)
    n = 8
    pos = rng.uniform(-80, 400, (n, 2))
    pos[:2] = rng.uniform(-90, -40, (2, 2))
    vel = rng.normal(0, 4, (n, 2))
    size = rng.uniform(20, 90, (n, 2))
    frames = []
    for _ in range(n_frames):
        vel += rng.normal(0, 1, (n, 2))
        pos += vel
        seen = rng.random(n) < 0.75
        c = pos[seen] + rng.normal(0, 1.5, (seen.sum(), 2))
        wh = size[seen] * rng.uniform(0.9, 1.1, (seen.sum(), 2))
        clutter = rng.uniform(-50, 450, (rng.integers(0, 3), 2))
        c = np.concatenate([c, clutter])
        wh = np.concatenate([wh, rng.uniform(20, 60, (len(clutter), 2))])
        s = rng.uniform(0, 1, len(c))
        s[rng.random(len(c)) < 0.1] = BYTE_LOW
        s[rng.random(len(c)) < 0.1] = 0.5
        d = np.column_stack([c - wh / 2, c + wh / 2, s])
        frames.append(d[rng.permutation(len(d))] if rng.random() > 0.05 else np.zeros((0, 5)))
    return frames


@pytest.mark.parametrize("asso_func", sorted(ASSO_FUNCS))
@pytest.mark.parametrize("use_byte", [False, True])
def test_random_sequences_same_rows_as_package(asso_func, use_byte, reference):
    for seed in range(3):
        kw = {"det_thresh": 0.5, "asso_func": asso_func, "use_byte": use_byte, "min_hits": 2,
              "max_age": 6, "delta_t": 1 + seed}  # fmt: skip
        assert_same(random_frames(seed), kw, reference)


def box(cx, cy, w=120.0, h=240.0, score=0.9):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, score]


@pytest.mark.parametrize("scenario", ["turn", "stop"])
def test_oru_after_occlusion_beats_sort_coasting(scenario):
    """An object moving right at 6 px/frame is occluded for frames 11-13 while it turns down
    (or stops); at its reappearance (frame 14) OC-SORT's re-updated filter is closer to the
    truth than SORT's coasting filter, both at that frame and predicted for the next."""
    truth, x, y = [], 300.0, 300.0
    for f in range(16):
        truth.append((x, y))
        if f < 11:
            x += 6.0
        elif scenario == "turn":
            y += 6.0
    errors = {}
    for name, t in (("ocsort", OCSort(min_hits=1)), ("sort", Sort(max_age=5, min_hits=1))):
        for f, (cx, cy) in enumerate(truth[:15]):
            out = t.update(None if f in (11, 12, 13) else np.array([box(cx, cy)]))
        assert out[:, ID].tolist() == [1.0]  # re-associated, same track
        st = t._kf.x[0]
        (cx, cy), (nx, ny) = truth[14], truth[15]
        errors[name] = (np.hypot(st[0] - cx, st[1] - cy),
                        np.hypot(st[0] + st[4] - nx, st[1] + st[5] - ny))  # fmt: skip
    assert errors["ocsort"][0] < 0.6 * errors["sort"][0]
    assert errors["ocsort"][1] < errors["sort"][1]


def test_oru_runs_along_the_virtual_trajectory():
    """With a 3-frame gap, ORU restores the filter saved at the first unobserved frame and
    applies update, predict, ... along the line from the last observation to the new one."""
    t = OCSort(min_hits=1)
    for f in range(6):
        t.update(np.array([box(300.0 + 6 * f, 300.0)]))
    saved = None
    for _ in range(3):
        t.update(None)
        saved = t._t["frozen"][0].copy() if saved is None else saved
    np.testing.assert_array_equal(t._t["frozen"][0], saved)
    assert t._t["anchor_frame"][0] == 6
    out = t.update(np.array([box(300.0 + 6 * 9, 330.0)]))
    assert out[:, ID].tolist() == [1.0]
    assert t._t["observed"][0]
    # the anchor is the last virtual measurement, which is the new box's
    np.testing.assert_allclose(t._t["anchor"][0], [354.0, 330.0, 120 * 240, 120 / 240], rtol=1e-6)


def test_ocm_keeps_identities_in_a_crossing():
    """Two objects cross (one moving right-down, one right-up); IoU alone (inertia 0) swaps
    their ids at the crossing, the direction-consistency term (inertia 0.2) does not."""

    def run(inertia):
        t = OCSort(min_hits=1, inertia=inertia)
        ids = {0: set(), 1: set()}
        for f in range(14):
            k = f - 7
            dets = np.array([box(100 + 5 * k, 100 + 6 * k, 60, 120),
                             box(100 + 5 * k, 100 - 6 * k, 60, 120)])  # fmt: skip
            for row in t.update(dets):
                ids[int(row[DET])].add(int(row[ID]))
        return ids

    assert run(0.2) == {0: {1}, 1: {2}}
    assert run(0.0) == {0: {1, 2}, 1: {1, 2}}


def test_ocr_recovers_a_track_whose_prediction_overshoots():
    """A fast object stops: its prediction runs past it (IoU below the threshold) but its
    last observation still overlaps the detection, so OCR keeps its id; SORT starts a new one."""
    xs = np.cumsum([100.0, 10, 20, 30, 40, 50, 60, 60, 60, 0, 0, 0])
    dets = [np.array([box(x, 200.0, 80, 160)]) for x in xs]
    oc, so = OCSort(min_hits=1), Sort(min_hits=1)
    oc_ids = {int(i) for d in dets for i in oc.update(d)[:, ID]}
    so_ids = {int(i) for d in dets for i in so.update(d)[:, ID]}
    assert oc_ids == {1}
    assert len(so_ids) > 1


def test_byte_continues_a_track_through_low_scores():
    dets = [np.array([box(200.0 + 3 * f, 200.0, score=0.9 if f < 6 or f > 8 else 0.3)])
            for f in range(12)]  # fmt: skip
    for use_byte, want in ((True, [1] * 12), (False, [1] * 9)):
        t = OCSort(det_thresh=0.6, min_hits=1, use_byte=use_byte)
        got = [int(i) for d in dets for i in t.update(d)[:, ID]]
        assert got == want


def test_score_bands():
    """``score > det_thresh``: starts tracks; ``0.1 < score < det_thresh``: BYTE only;
    ``score == det_thresh`` and ``score <= 0.1``: ignored."""
    t = OCSort(det_thresh=0.5, min_hits=0)
    out = t.update(np.array([box(100, 100, score=0.51), box(400, 100, score=0.5),
                             box(700, 100, score=0.1), box(1000, 100, score=0.3)]))  # fmt: skip
    assert out[:, DET].tolist() == [0.0]
    assert len(t) == 1


def test_empty_frames():
    t = OCSort(min_hits=0, max_age=2)
    for dets in (None, np.zeros((0, 5)), np.zeros((0, 6)), [], np.zeros((0, 4))):
        assert t.update(dets).shape == (0, 8)
    out = t.update(np.array([box(100, 100)]))
    assert out.shape == (1, 8) and out[0, ID] == 1 and out[0, DET] == 0
    for _ in range(3):
        assert t.update(None).shape == (0, 8)  # coasting tracks are not output
    assert len(t) == 0  # deleted after max_age unmatched frames
    with pytest.raises(ShapeError, match=r"\(N, 4\|5\|6\)"):
        t.update(np.zeros((3, 3)))


def test_output_rows_and_rules():
    t = OCSort(min_hits=3)
    rows = [t.update(np.array([box(100 + 2 * f, 100, score=0.8), box(600, 300)])) for f in range(5)]
    # every matched track is output during the first min_hits frames, in reverse creation order
    assert [r[:, ID].tolist() for r in rows[:3]] == [[2.0, 1.0]] * 3
    # frame 4 onwards: hit streaks 3 and 4 (the birth detection is not an update)
    assert rows[3].shape == (2, 8) and rows[4].shape == (2, 8)
    np.testing.assert_array_equal(rows[4][1, :4], box(108, 100)[:4])  # the last observation
    assert rows[4][1, SCORE] == 0.8 and rows[4][:, CLS].tolist() == [0.0, 0.0]
    t2 = OCSort(min_hits=0)
    out = t2.update(np.array([box(50, 50) + [7]]))
    assert out[0, CLS] == 7 and out[0, ID] == 1  # ids per instance, from 1


def test_nan_rows_skipped():
    t = OCSort(min_hits=0)
    dets = np.array([box(100, 100), [np.nan, 0, 10, 10, 0.9], box(400, 100), box(700, 100)])
    dets[3, 4] = np.inf
    out = t.update(dets)
    assert sorted(out[:, DET].tolist()) == [0.0, 2.0]
    assert t.skipped_nan == 2


@pytest.mark.parametrize("score", [1.5, -0.1])
def test_score_out_of_range_raises(score):
    t = OCSort()
    with pytest.raises(WorkbenchError, match=rf"row 1 has score {score}"):
        t.update(np.array([box(100, 100), box(300, 100, score=score)]))
    assert t.frame_count == 0


@pytest.mark.parametrize("name, value", [
    ("det_thresh", 1.2), ("det_thresh", -0.1), ("max_age", -1), ("min_hits", -1),
    ("min_hits", 2.5), ("iou_threshold", 1.5), ("delta_t", 0), ("asso_func", "cosine"),
    ("inertia", -0.5), ("inertia", float("inf")), ("use_byte", "yes"), ("det_thresh", "x"),
])  # fmt: skip
def test_bad_parameter_raises(name, value):
    with pytest.raises(WorkbenchError, match=name):
        OCSort(**{name: value})
