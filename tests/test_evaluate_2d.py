"""2D detection metrics against hand-computed cases (IoUs, counts, curves and APs by hand)."""

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.evaluate import (
    average_precision,
    evaluate_2d,
    evaluate_frame_2d,
    match_boxes_2d,
    pr_curve_2d,
    truth_from_boxes_2d,
)
from workbench.types import Detections2D

NAMES = ("a", "b")
# truth: g0, g1 of class a, g2 of class b (10 x 10 px each)
GT = Detections2D([[0, 0, 10, 10], [20, 0, 30, 10], [0, 20, 10, 30]], [1, 1, 1], [0, 0, 1], NAMES)
# p0 = g0 (IoU 1), p1 shifted 1 px from g1 (IoU 90 / 110), p2 far away, p3 on g2 but class a,
# p4 the top half of g0 (IoU 0.5, but g0 is taken by p0)
PRED = Detections2D(
    [[0, 0, 10, 10], [21, 0, 31, 10], [50, 50, 60, 60], [0, 20, 10, 30], [0, 0, 10, 5]],
    [0.9, 0.8, 0.7, 0.6, 0.5], [0, 0, 0, 0, 0], NAMES, source="test")


def test_frame_counts_class_aware_and_agnostic():
    ev = evaluate_frame_2d(PRED, GT, 0.5)
    assert (ev.tp, ev.fp, ev.fn) == (2, 3, 1)
    assert sorted((p, g) for p, g, _ in ev.matches) == [(0, 0), (1, 1)]
    assert ev.matches[[p for p, _, _ in ev.matches].index(1)][2] == pytest.approx(90 / 110)
    assert ev.pred_status() == ["tp", "tp", "fp", "fp", "fp"]
    assert ev.gt_status() == ["tp", "tp", "fn"]
    ag = evaluate_frame_2d(PRED, GT, 0.5, class_aware=False)
    assert (ag.tp, ag.fp, ag.fn) == (3, 2, 0)


def test_evaluate_2d_operating_point_per_class_and_ap():
    res = evaluate_2d([PRED], [GT], 0.5)
    s = res.summary
    assert (s["tp"], s["fp"], s["fn"], s["n_pred"], s["n_gt"]) == (2, 3, 1, 5, 3)
    assert s["precision"] == pytest.approx(0.4) and s["recall"] == pytest.approx(2 / 3)
    assert s["f1"] == pytest.approx(2 * 0.4 * (2 / 3) / (0.4 + 2 / 3))
    # curve by hand: thresholds .9 .. .5 -> tp 1 2 2 2 2, fp 0 0 1 2 3
    c = res.curve
    np.testing.assert_allclose(c["thresholds"], [0.9, 0.8, 0.7, 0.6, 0.5])
    np.testing.assert_array_equal(c["tp"], [1, 2, 2, 2, 2])
    np.testing.assert_array_equal(c["fp"], [0, 0, 1, 2, 3])
    np.testing.assert_allclose(c["precision"], [1, 1, 2 / 3, 0.5, 0.4])
    np.testing.assert_allclose(c["recall"], [1 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3])
    assert s["ap"] == pytest.approx(2 / 3)  # 1/3 x 1 + 1/3 x 1, nothing beyond recall 2/3
    a, b = res.per_class["a"], res.per_class["b"]
    assert (a["tp"], a["fp"], a["fn"], a["n_gt"]) == (2, 3, 0, 2) and a["ap"] == pytest.approx(1)
    assert (b["tp"], b["fp"], b["fn"], b["n_gt"]) == (0, 0, 1, 1) and b["ap"] == 0.0
    # the operating point at conf 0.65 keeps p0..p2: tp 2, fp 1
    hi = evaluate_2d([PRED], [GT], 0.5, conf=0.65).summary
    assert (hi["tp"], hi["fp"], hi["fn"]) == (2, 1, 1)
    # class-agnostic: p3 finds g2; curve .9..5 -> tp 1 2 2 3 3, fp 0 0 1 1 2
    ag = evaluate_2d([PRED], [GT], 0.5, class_aware=False)
    np.testing.assert_array_equal(ag.curve["tp"], [1, 2, 2, 3, 3])
    np.testing.assert_array_equal(ag.curve["fp"], [0, 0, 1, 1, 2])
    assert ag.summary["ap"] == pytest.approx(1 / 3 + 1 / 3 + 1 / 3 * 0.75)


def test_curve_sums_frames_at_each_threshold():
    # frame 2: one true box, one detection on it at 0.75 and a false one at 0.95
    g2 = Detections2D([[100, 100, 120, 120]], [1], [0], NAMES)
    p2 = Detections2D([[100, 100, 120, 120], [0, 0, 5, 5]], [0.75, 0.95], [0, 0], NAMES)
    c = pr_curve_2d([PRED, p2], [GT, g2], 0.5)
    np.testing.assert_allclose(c["thresholds"], [0.95, 0.9, 0.8, 0.75, 0.7, 0.6, 0.5])
    np.testing.assert_array_equal(c["tp"], [0, 1, 2, 3, 3, 3, 3])
    np.testing.assert_array_equal(c["fp"], [1, 1, 1, 1, 2, 3, 4])
    assert c["n_gt"] == 4
    # precision 0 1/2 2/3 3/4 3/5 1/2 3/7 at recall 0 1/4 2/4 3/4 3/4 3/4 3/4: the envelope
    # is 3/4 up to recall 3/4 -> AP = 3/4 x 3/4
    assert c["ap"] == pytest.approx(0.75 * 0.75)


def test_hungarian_beats_greedy_where_a_box_overlaps_two_truths():
    # boxes 10 px high on y 0..10; g0 x 0..10, g1 x 10..20
    g = Detections2D([[0, 0, 10, 10], [10, 0, 20, 10]], [1, 1], [0, 0], NAMES)
    # p x 6..16: IoU 4/16 with g0, 6/14 with g1; q x 11..21: IoU 9/11 with g1
    p = Detections2D([[6, 0, 16, 10], [11, 0, 21, 10]], [0.9, 0.8], [0, 0], NAMES)
    m = match_boxes_2d(p.xyxy, g.xyxy, 0.2)
    assert sorted((a, b) for a, b, _ in m) == [(0, 0), (1, 1)]  # greedy by score: 1 match
    assert sorted(v for _, _, v in m) == pytest.approx([4 / 16, 9 / 11])
    assert evaluate_frame_2d(p, g, 0.2).tp == 2


def test_ignored_truth_and_dontcare_regions():
    ev = evaluate_frame_2d(PRED, GT, 0.5, ignore_gt=[False, True, False])
    # p1 matched the ignored g1: neither TP nor FP; g1 neither found nor missed
    assert (ev.tp, ev.fp, ev.fn) == (1, 3, 1)
    assert ev.pred_status()[1] == "ignored" and ev.gt_status()[1] == "ignored"
    # p2 (50..60) lies inside the region: not a false positive any more
    ev = evaluate_frame_2d(PRED, GT, 0.5, ignore_regions=np.array([[45, 45, 70, 70]]))
    assert (ev.tp, ev.fp, ev.fn) == (2, 2, 1) and ev.pred_status()[2] == "ignored"
    c = pr_curve_2d([PRED], [GT], 0.5, ignore_regions=[np.array([[45, 45, 70, 70]])])
    np.testing.assert_array_equal(c["fp"], [0, 0, 0, 1, 2])


def test_average_precision_all_point():
    # VOC-style example: recall .5 .5 1 with precision 1 .5 2/3 -> .5 x 1 + .5 x 2/3
    assert average_precision([0.5, 0.5, 1.0], [1.0, 0.5, 2 / 3]) == pytest.approx(0.5 + 1 / 3)
    assert average_precision([], []) == 0.0


def test_truth_from_boxes_2d_inclusive_indices_and_empty():
    t, npx = truth_from_boxes_2d([
        {"track_id": 3, "class": "box", "box": [10, 20, 59, 79], "n_pixels": 3000},
        {"track_id": 4, "class": "person", "box": None, "n_pixels": 0},
        {"track_id": 5, "class": "person", "box": [0, 0, 0, 0], "n_pixels": 1}], ("box", "person"))
    np.testing.assert_array_equal(t.xyxy, [[10, 20, 60, 80], [0, 0, 1, 1]])
    assert t.labels == ["box", "person"] and npx.tolist() == [3000, 1] and t.source == "truth"
    empty = evaluate_2d([Detections2D.empty(NAMES)], [Detections2D.empty(NAMES)])
    assert empty.summary["tp"] == 0 and empty.summary["ap"] == 0.0
    with pytest.raises(WorkbenchError, match="boxes_2d\\[0\\].box"):
        truth_from_boxes_2d([{"class": "box", "box": [5, 5, 1, 1]}])
    with pytest.raises(WorkbenchError, match="2 frames of detections but 1 of truth"):
        evaluate_2d([PRED, PRED], [GT])
