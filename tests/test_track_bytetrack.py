"""ByteTrack: its rules on hand-built sequences, and against supervision's ByteTrack on MOT15.

The reference is ``supervision==0.25.1``'s ``ByteTrack`` (tools/setup.sh installs it without
its dependencies), driven as its documentation does: ``update_with_detections`` on an
``sv.Detections`` per frame; its output rows are the input rows that received a tracker id.

MOT15 scores: the det files of ../shared/data/mot/det hold confidences in [0.5, 1] (0.50006 to
0.99976, checked below), not raw detector scores, so they are valid ByteTrack scores as they
are. Used as they are every detection is "high" for the default threshold (0.25) and the
low-score association never runs, so the sequences are also run with the scores mapped by
``s -> 2 s - 1`` (monotone, [0.5, 1] onto [0, 1]), the same mapped array given to both
trackers: with the defaults that makes 0.55 < s < 0.625 the low band, and s >= 0.675 the
score that starts a track.

With ``output_rows="supervision"`` (the default) every row equals supervision's: box, score,
class, track id and input row, on all 11 sequences, 3 configurations (about 90,000 rows), and
the tracks' Kalman means and covariances equal supervision's (to the bit here;
asserted to 1e-12). With
``output_rows="updated"`` a track reports the detection that updated it; the only rows that
then differ are extra ones: supervision gives a row to an output track by a second
assignment of the input rows to the tracks' *filtered* boxes (IoU >= 0.5), so a track whose
filtered box lags its detection (on MOT15, 83 track-frames, mostly a sudden change of the
box's aspect ratio, which the filter follows slowly) overlaps no row enough and is left
out; every extra row is such a track, asserted below.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import _missing

from workbench.bench import mot_det_frames
from workbench.errors import ShapeError, WorkbenchError
from workbench.track.bytetrack import COLUMNS, ByteTrack
from workbench.track.sort import iou_matrix

ID, SCORE, CLS, DET = (COLUMNS.index(c) for c in ("track_id", "score", "class_id", "det_index"))

#: The MOT15 sequences of ../shared/data/mot/det (listed, so that a missing one is noticed).
MOT15 = ["ADL-Rundle-6", "ADL-Rundle-8", "ETH-Bahnhof", "ETH-Pedcross2", "ETH-Sunnyday",
         "KITTI-13", "KITTI-17", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte", "Venice-2"]  # fmt: skip


def box(x, y=100.0, w=40.0, h=80.0, score=0.9, cls=0):
    return [x, y, x + w, y + h, score, cls]


def frame(*boxes):
    return np.array(boxes, dtype=np.float64).reshape(-1, 6)


def run(tracker, frames):
    return [tracker.update(f) for f in frames]


def ids(outs):
    return [r[:, ID].astype(int).tolist() for r in outs]


def supervision():
    try:
        import supervision as sv
    except ImportError:
        _missing("supervision not installed (tools/setup.sh installs supervision==0.25.1 "
                 "with --no-deps)")  # fmt: skip
    return sv


def supervision_rows(sv, tracker, dets):
    """supervision's output for one frame as our ``(K, 8)`` rows."""
    d = sv.Detections(xyxy=dets[:, :4].copy(), confidence=dets[:, 4].copy(),
                      class_id=dets[:, 5].astype(int), data={"row": np.arange(len(dets))})  # fmt: skip
    out = tracker.update_with_detections(d)
    if not len(out):
        return np.zeros((0, 8))
    return np.column_stack([out.xyxy, out.tracker_id, out.confidence, out.class_id, out.data["row"]])


# ------------------------------------------------------------------ the rules, hand-built
def test_columns_and_empty_frames():
    assert COLUMNS == ("x1", "y1", "x2", "y2", "track_id", "score", "class_id", "det_index")
    t = ByteTrack()
    for dets in (None, np.zeros((0, 5)), np.zeros((0, 6)), []):
        assert t.update(dets).shape == (0, 8)
    assert t.frame_count == 4
    with pytest.raises(ShapeError, match=r"ByteTrack.update.*\(N, 4\|5\|6\)"):
        t.update(np.zeros((3, 3)))
    # a track coasts through empty frames (lost, not output) and is found again
    t = ByteTrack()
    outs = run(t, [frame(box(10))] * 3 + [None] * 4 + [frame(box(10))])
    assert ids(outs) == [[1], [1], [1], [], [], [], [], [1]]
    assert len(t) == 1
    # (N, 4) rows: score 1, class 0
    out = ByteTrack().update(np.array([[0.0, 0.0, 10.0, 20.0]]))
    assert out.tolist() == [[0.0, 0.0, 10.0, 20.0, 1.0, 1.0, 0.0, 0.0]]


LOW_GAP = [frame(box(10 + 3 * k)) for k in range(3)]                   # frames 1-3: score 0.9
LOW_GAP += [frame(box(10 + 3 * k, score=0.2)) for k in range(3, 8)]    # frames 4-8: score 0.2
LOW_GAP += [frame(box(10 + 3 * k)) for k in range(8, 11)]              # frames 9-11: score 0.9


def test_low_score_detection_keeps_the_track():
    # ByteTrack's point: the low detections (0.1 < score < 0.25) are matched to the tracks
    # the high ones left over, so the track goes on through frames 4-8 (reported with the
    # low detection's row and score) ...
    outs = run(ByteTrack(lost_track_buffer=2), LOW_GAP)
    assert ids(outs) == [[1]] * 11
    assert [r[0, SCORE] for r in outs[3:8]] == [0.2] * 5
    assert all(r[0, DET] == 0 for r in outs)
    # ... where a single threshold (no low band) loses it: not output in frames 4-8, and the
    # 2-frame buffer gone by frame 9, where a new track starts (confirmed, output, at 10)
    single = run(ByteTrack(lost_track_buffer=2, low_score_threshold=0.25), LOW_GAP)
    assert ids(single) == [[1]] * 3 + [[]] * 6 + [[2], [2]]
    # a low detection alone never starts a track
    t = ByteTrack()
    assert ids(run(t, [frame(box(10, score=0.2))] * 5)) == [[]] * 5
    assert len(t) == 0


BIRTH = [None] + [frame(box(10, score=0.34), box(200, score=0.36))] * 3


def test_birth_threshold_and_first_frame():
    # 0.36 >= 0.25 + 0.1 starts a track (frame 2), confirmed and output when matched again
    # (frame 3); 0.34 is high (> 0.25) but never starts one
    t = ByteTrack()
    outs = run(t, BIRTH)
    assert ids(outs) == [[], [], [1], [1]]
    assert outs[-1][0, DET] == 1 and len(t) == 1
    # on the tracker's first frame a new track is output at once
    assert ids(run(ByteTrack(), BIRTH[1:])) == [[1]] * 3
    # minimum_consecutive_frames=3: born frame 2, matched frames 3, 4, 5 -> output from 5
    # (supervision's rule: tracklet_len counts matches after birth); a track born on the
    # first frame also waits 3 matches for its id
    assert ids(run(ByteTrack(minimum_consecutive_frames=3), [None] + [frame(box(10))] * 5)) == (
        [[], [], [], [], [1], [1]])
    assert ids(run(ByteTrack(minimum_consecutive_frames=3), [frame(box(10))] * 5)) == (
        [[], [], [], [1], [1]])


def test_score_at_the_threshold_is_neither_high_nor_low():
    # supervision: high is score > t, low is 0.1 < score < t; a score equal to t is dropped
    outs = run(ByteTrack(), [frame(box(10))] * 2 + [frame(box(10, score=0.25))] * 2)
    assert ids(outs) == [[1], [1], [], []]


def gap(n_missing, **kw):
    """Ids over 4 frames of a box, ``n_missing`` empty frames, the box again twice."""
    frames = [frame(box(10))] * 4 + [None] * n_missing + [frame(box(10))] * 2
    return ids(run(ByteTrack(**kw), frames))[-2:]


def test_lost_track_buffer():
    # buffer 5 frames: a lost track is marked when unmatched for more than 5 frames and
    # leaves the lost list one frame later (supervision's and ByteTrack's order of
    # updates), so a gap of 6 frames is still bridged and one of 7 is not
    assert gap(6, lost_track_buffer=5) == [[1], [1]]
    assert gap(7, lost_track_buffer=5) == [[], [2]]
    # the buffer is counted at 30 frames/s: 15 frames/s halve it (int(15 / 30 * 5) = 2)
    assert gap(3, lost_track_buffer=5, frame_rate=15) == [[1], [1]]
    assert gap(4, lost_track_buffer=5, frame_rate=15) == [[], [2]]
    t = ByteTrack(lost_track_buffer=5)
    run(t, [frame(box(10))] * 4 + [None] * 7)
    assert len(t) == 0


def test_two_boxes_keep_their_ids_and_input_order():
    frames = [frame(box(10 + 4 * k, cls=2), box(300 - 4 * k, score=0.8, cls=5)) for k in range(6)]
    frames += [frame(box(300 - 4 * k, score=0.8, cls=5), box(10 + 4 * k, cls=2)) for k in range(6, 9)]
    outs = run(ByteTrack(), frames)
    assert ids(outs) == [[1, 2]] * 6 + [[2, 1]] * 3  # rows in input order
    last = outs[-1]
    assert last[:, DET].tolist() == [0, 1] and last[:, CLS].tolist() == [5, 2]
    np.testing.assert_array_equal(last[:, :4], frames[-1][:, :4])  # the detections' own boxes
    assert last[:, SCORE].tolist() == [0.8, 0.9]


#: A box that suddenly widens (40 -> 100 px, same centre): matched (IoU 0.4 x score 0.9 >= 0.2),
#: but the filter follows the aspect ratio slowly, so the filtered box overlaps it by 0.45 only.
WIDEN = [frame(box(100))] * 10 + [frame(box(70, w=100))]


def test_output_rows_supervision_or_updated():
    t = ByteTrack()
    assert ids(run(t, WIDEN))[-1] == []  # supervision: no row overlaps the filtered box by 0.5
    st = t.states()
    assert st["track_id"].tolist() == [1] and st["tracked"].tolist() == [True]
    assert iou_matrix(st["box"], WIDEN[-1][:, :4])[0, 0] < 0.5
    out = run(ByteTrack(output_rows="updated"), WIDEN)[-1]
    assert out[:, [ID, DET]].tolist() == [[1, 0]]  # the detection that updated it


def test_bad_input():
    t = ByteTrack()
    dets = frame(box(10), box(200), box(400))
    dets[0, 0] = np.nan
    dets[2, 4] = np.inf
    out = t.update(dets)
    assert out[:, DET].tolist() == [1] and t.skipped_nan == 2
    for bad, where in ((1.5, "row 1 has score 1.5"), (-0.1, "row 1 has score -0.1")):
        dets = frame(box(10), box(200, score=bad))
        with pytest.raises(WorkbenchError, match=where):
            t.update(dets)
    assert t.frame_count == 1 and t.skipped_nan == 2  # a refused frame changes nothing
    for kw, name in (({"track_activation_threshold": 1.5}, "track_activation_threshold"),
                     ({"track_activation_threshold": -0.1}, "track_activation_threshold"),
                     ({"minimum_matching_threshold": 1.2}, "minimum_matching_threshold"),
                     ({"low_score_threshold": -1}, "low_score_threshold"),
                     ({"lost_track_buffer": -1}, "lost_track_buffer"),
                     ({"lost_track_buffer": 2.5}, "lost_track_buffer"),
                     ({"minimum_consecutive_frames": 0}, "minimum_consecutive_frames"),
                     ({"frame_rate": 0}, "frame_rate"),
                     ({"frame_rate": "fast"}, "frame_rate"),
                     ({"output_rows": "kalman"}, "output_rows")):  # fmt: skip
        with pytest.raises(WorkbenchError, match=name):
            ByteTrack(**kw)


HAND_BUILT = {"low gap": (LOW_GAP, {"lost_track_buffer": 2}), "birth": (BIRTH, {}),
              "widen": (WIDEN, {}), "gap 6": ([frame(box(10))] * 4 + [None] * 6 + [frame(box(10))] * 2,
                                            {"lost_track_buffer": 5}),
              "consecutive": ([frame(box(10))] * 5, {"minimum_consecutive_frames": 3})}  # fmt: skip


@pytest.mark.parametrize("name", list(HAND_BUILT))
def test_hand_built_sequences_as_supervision(name):
    sv = supervision()
    frames, kw = HAND_BUILT[name]
    ours, ref = ByteTrack(**kw), sv.ByteTrack(**kw)
    for f in frames:
        f = np.zeros((0, 6)) if f is None else f
        np.testing.assert_array_equal(ours.update(f), supervision_rows(sv, ref, f))


# ------------------------------------------------------------------ against supervision, MOT15
_LOADED: dict = {}


def mot15(shared_file):
    if not _LOADED:
        for seq in MOT15:
            frames = mot_det_frames(shared_file(f"mot/det/{seq}/det.txt"))
            conf = np.concatenate([f[:, 4] for f in frames])
            assert 0.5 <= conf.min() and conf.max() <= 1.0  # so 2 s - 1 maps them into [0, 1]
            # class ids for the pass-through: 0, 1, 2 by row
            _LOADED[seq] = [np.column_stack([f, np.arange(len(f)) % 3]) for f in frames]
    return _LOADED


def _states_equal(ours, ref):
    st, tracks = ours.states(), ref.tracked_tracks + ref.lost_tracks
    assert st["tracked"].sum() == len(ref.tracked_tracks) and len(st["mean"]) == len(tracks)
    if tracks:
        assert st["track_id"].tolist() == [t.external_track_id for t in tracks]
        # equal to the bit here; a tolerance, so that another BLAS's last bits do not count
        for ours_, theirs in ((st["mean"], [t.mean for t in tracks]),
                              (st["covariance"], [t.covariance for t in tracks])):  # fmt: skip
            np.testing.assert_allclose(ours_, np.stack(theirs), rtol=1e-12, atol=1e-12)


def _check_updated_rows(sup, upd, st, dets):
    """``output_rows="updated"`` against supervision's rows (see the module docstring)."""
    s = {int(r[ID]): r for r in sup}
    extra = [r for r in upd if int(r[ID]) not in s]
    for r in upd:
        if int(r[ID]) in s:
            np.testing.assert_array_equal(r, s[int(r[ID])])
    assert len(upd) == len(sup) + len(extra)
    for r in extra:  # left out by supervision: its filtered box overlaps no input row by 0.5
        k = st["track_id"].tolist().index(int(r[ID]))
        assert st["tracked"][k] and iou_matrix(st["box"][k], dets[:, :4]).max() < 0.5
    return len(extra)


CONFIGS = {
    "defaults, scores as they are": ({}, False),
    "defaults, scores 2s-1": ({}, True),
    "t 0.5, match 0.7, 3 frames to confirm, buffer 10 at 15 fps, scores 2s-1":
        ({"track_activation_threshold": 0.5, "minimum_matching_threshold": 0.7,
          "minimum_consecutive_frames": 3, "lost_track_buffer": 10, "frame_rate": 15}, True),
}  # fmt: skip


@pytest.mark.parametrize("config", list(CONFIGS))
def test_mot15_rows_equal_supervision(shared_file, config):
    sv = supervision()
    kw, mapped = CONFIGS[config]
    deep = config == "defaults, scores 2s-1"  # states to the bit and the "updated" rows here
    rows = extra = 0
    for seq, frames in mot15(shared_file).items():
        ours, ref = ByteTrack(**kw), sv.ByteTrack(**kw)
        upd = ByteTrack(**kw, output_rows="updated")
        for k, dets in enumerate(frames):
            if mapped:
                dets = dets.copy()
                dets[:, 4] = 2 * dets[:, 4] - 1
            got, want = ours.update(dets), supervision_rows(sv, ref, dets)
            if not np.array_equal(got, want):
                pytest.fail(f"{seq} frame {k + 1}: ours\n{got}\nsupervision\n{want}")
            rows += len(got)
            if deep:
                _states_equal(ours, ref)
                extra += _check_updated_rows(got, upd.update(dets), upd.states(), dets)
    assert rows > 25_000
    if deep:
        assert 0 < extra < rows / 100
