"""``workbench track --tracker deepsort``: TUD-Campus scored against SORT, appearance from an
image folder (colour histograms or an ONNX encoder), and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.io.mot import read_mot
from workbench.track.metrics import mot_metrics

cv2 = pytest.importorskip("cv2")


def run_json(capsys, *args):
    code = main(["track", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_deepsort_tud_campus_beats_sort_on_idf1(shared_file, tmp_path, capsys):
    det, gt = shared_file("mot/det/TUD-Campus/det.txt"), shared_file("mot/gt/TUD-Campus/gt.txt")
    gt = read_mot(gt)
    scores = {}
    for tracker in ("sort", "deepsort"):
        out = tmp_path / f"{tracker}.txt"
        summary = run_json(capsys, "--det", det, "--tracker", tracker, "--out", out)
        assert summary["frames"] == 71 and summary["tracker"] == tracker
        assert {"tracks", "rows", "ms", "skipped_nan"} <= set(summary)
        res = read_mot(out)
        assert len(res) == summary["rows"]
        scores[tracker] = mot_metrics(gt, res, iou_threshold=0.5)
    # the deployed tracker_2d_node settings (the deepsort defaults) against SORT's
    assert scores["deepsort"].idf1 > scores["sort"].idf1
    assert summary["skipped_degenerate"] == 0


def _mot_row(frame, x, y, w, h, conf=0.9):
    return f"{frame},-1,{x},{y},{w},{h},{conf},-1,-1,-1\n"


@pytest.fixture
def swap_sequence(tmp_path):
    """Two people (red, blue) side by side, hidden in frames 7-9, back with places swapped
    in frames 10-13; frame 12's image is missing."""
    img_dir = tmp_path / "img1"
    img_dir.mkdir()
    rows = []
    for f in range(1, 14):
        img = np.full((220, 300, 3), 40, np.uint8)
        left, right = ((0, 0, 255), (255, 0, 0)) if f <= 6 else ((255, 0, 0), (0, 0, 255))
        img[30:190, 100:124] = left
        img[30:190, 130:154] = right
        if f != 12:
            cv2.imwrite(str(img_dir / f"{f:06d}.jpg"), img)
        if not 7 <= f <= 9:
            rows += [_mot_row(f, 100, 30, 24, 160), _mot_row(f, 130, 30, 24, 160)]
    det = tmp_path / "det.txt"
    det.write_text("".join(rows))
    return det, img_dir


def _ids_per_row(res):
    # {frame: [id of the left detection, id of the right one]}
    out = {}
    for f in np.unique(res.frames):
        sel = res.select(res.frames == f)
        out[int(f)] = sel.ids[np.argsort(sel.tlwh[:, 0])].tolist()
    return out


def test_deepsort_with_colour_histograms_from_images(swap_sequence, tmp_path, capsys):
    det, img_dir = swap_sequence
    out = tmp_path / "res.txt"
    summary = run_json(capsys, "--det", det, "--tracker", "deepsort", "--images", img_dir,
                       "--metric", "cosine", "--n-init", "2", "--out", out)  # fmt: skip
    assert summary["frames"] == 13 and summary["missing_images"] == 1
    ids = _ids_per_row(read_mot(out))
    first = ids[6]
    assert ids[10] == first[::-1] and ids[13] == first[::-1]  # the ids followed the people
    # motion only: the ids stay with the places
    out2 = tmp_path / "motion.txt"
    run_json(capsys, "--det", det, "--tracker", "deepsort", "--n-init", "2", "--out", out2)
    assert _ids_per_row(read_mot(out2))[10] == first


def test_deepsort_with_an_onnx_encoder(swap_sequence, tmp_path, capsys):
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("crops", TensorProto.FLOAT, ["N", 3, 16, 8])
    y = helper.make_tensor_value_info("emb", TensorProto.FLOAT, ["N", 3])
    nodes = [helper.make_node("GlobalAveragePool", ["crops"], ["p"]),
             helper.make_node("Flatten", ["p"], ["emb"], axis=1)]  # fmt: skip
    model = helper.make_model(helper.make_graph(nodes, "mean", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 13)])  # fmt: skip
    model.ir_version = 8
    enc = tmp_path / "enc.onnx"
    enc.write_bytes(model.SerializeToString())
    det, img_dir = swap_sequence
    out = tmp_path / "res.txt"
    # mean colours (0..255) as features: red vs blue far apart in cosine distance
    run_json(capsys, "--det", det, "--tracker", "deepsort", "--images", img_dir, "--encoder", enc,
             "--metric", "cosine", "--n-init", "2", "--out", out)  # fmt: skip
    ids = _ids_per_row(read_mot(out))
    assert ids[10] == ids[6][::-1]


def test_degenerate_boxes_and_empty_file(tmp_path, capsys):
    det = tmp_path / "det.txt"
    det.write_text(_mot_row(1, 10, 10, 20, 40) + _mot_row(1, 50, 10, 0, 40) + _mot_row(3, 10, 10, 20, 40))
    s = run_json(capsys, "--det", det, "--tracker", "deepsort", "--out", tmp_path / "r.txt")
    assert s["frames"] == 3 and s["skipped_degenerate"] == 1
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    s = run_json(capsys, "--det", empty, "--tracker", "deepsort", "--out", tmp_path / "e.txt")
    assert s["frames"] == 0 and s["rows"] == 0
    assert read_mot(tmp_path / "e.txt").frames.shape == (0,)


@pytest.mark.parametrize("args, message", [
    (["--tracker", "deepsort", "--min-hits", "3"], "--min-hits: not an option of --tracker deepsort"),
    (["--tracker", "sort", "--n-init", "2"], "--n-init: not an option of --tracker sort"),
    (["--tracker", "deepsort", "--max-iou-distance", "1.5"], "argument --max-iou-distance: expected a value in [0, 1]"),
    (["--tracker", "deepsort", "--budget", "0"], "argument --budget: expected an integer >= 1"),
    (["--tracker", "deepsort", "--n-init", "0"], "argument --n-init: expected an integer >= 1"),
    (["--tracker", "deepsort", "--matching-threshold", "-0.1"], "argument --matching-threshold: expected a number >= 0"),
    (["--tracker", "deepsort", "--encoder", "m.onnx"], "--encoder needs --images"),
    (["--tracker", "deepsort", "--motion-weight", "2"], "argument --motion-weight: expected a value in [0, 1]"),
    (["--tracker", "sort", "--images", "."], "--tracker deepsort only"),
    (["--tracker", "deepsort", "--images", "no_such_dir"], "images folder not found"),
])  # fmt: skip
def test_bad_arguments_exit_2(tmp_path, capsys, args, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    det = tmp_path / "det.txt"
    det.write_text(_mot_row(1, 10, 10, 20, 40))
    out = tmp_path / "res.txt"
    assert main(["track", "--det", str(det), "--out", str(out), *args]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_bad_rows_named(tmp_path, capsys):
    det = tmp_path / "det.txt"
    out = tmp_path / "res.txt"
    det.write_text(_mot_row(1, 10, 10, 20, 40) + "2,-1,10,nan,20,40,0.9,-1,-1,-1\n")
    assert main(["track", "--det", str(det), "--tracker", "deepsort", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "det.txt:2" in err and "non-finite" in err
    det.write_text(_mot_row(1, 10, 10, 20, 40) + "2,-1,10,10\n")
    assert main(["track", "--det", str(det), "--tracker", "deepsort", "--out", str(out)]) == 2
    assert "det.txt:2" in capsys.readouterr().err
    assert not out.exists()
