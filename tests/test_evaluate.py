"""Detection metrics on hand-built frames with known answers."""

import pytest

from workbench import Box3D
from workbench.evaluate import evaluate_frame, match_boxes, summarize


def box(x, y, dx=1.0, dy=1.0):
    return Box3D([x, y, 0.5], [dx, dy, 1.0])


def test_perfect_frame():
    gt = [box(0, 0), box(5, 0)]
    ev = evaluate_frame([box(5, 0), box(0, 0)], gt)
    assert (ev.tp, ev.fp, ev.fn) == (2, 0, 0)
    s = summarize([ev])
    assert s["precision"] == s["recall"] == s["f1"] == s["mean_iou"] == 1.0


def test_counts_and_threshold():
    gt = [box(0, 0), box(5, 0), box(10, 0)]
    # 0.5 m offset on a 1 m box: IoU 1/3; 0.8 m offset: IoU 0.2/1.8
    pred = [box(0.5, 0), box(5.8, 0), box(20, 0)]
    ev = evaluate_frame(pred, gt, iou_threshold=0.3)
    assert (ev.tp, ev.fp, ev.fn) == (1, 2, 2)
    assert ev.pred_status() == ["tp", "fp", "fp"]
    assert ev.gt_status() == ["tp", "fn", "fn"]
    s = summarize([ev, evaluate_frame([], [box(0, 0)])])
    assert s["precision"] == pytest.approx(1 / 3)
    assert s["recall"] == pytest.approx(1 / 4)
    assert s["f1"] == pytest.approx(2 * (1 / 3) * (1 / 4) / (1 / 3 + 1 / 4))
    assert s["mean_iou"] == pytest.approx(1 / 3)


def test_one_to_one_assignment_beats_greedy():
    # greedy would give the big overlap to pred 0 and leave pred 1 unmatched
    gt = [box(0, 0), box(0.6, 0)]
    pred = [box(0.3, 0), box(-0.3, 0)]
    m = match_boxes(pred, gt, iou_threshold=0.1)
    assert sorted((p, g) for p, g, _ in m) == [(0, 1), (1, 0)]


def test_ignored_ground_truth_is_neither_hit_nor_miss():
    gt = [box(0, 0), box(5, 0)]
    ev = evaluate_frame([box(5, 0)], gt, ignore_gt=[True, False])
    assert (ev.tp, ev.fp, ev.fn) == (1, 0, 0)
    ev = evaluate_frame([box(0, 0)], gt, ignore_gt=[True, False])
    assert (ev.tp, ev.fp, ev.fn) == (0, 0, 1)
    assert ev.pred_status() == ["ignored"]


def test_empty_frames():
    s = summarize([evaluate_frame([], [])])
    assert s == {"tp": 0, "fp": 0, "fn": 0, "precision": 0.0, "recall": 0.0, "f1": 0.0,
                 "mean_iou": 0.0}
