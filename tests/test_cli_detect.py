"""``workbench detect``: JSON per image, folders, --draw, --mot, exit 2 on bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.io.mot import read_mot

cv2 = pytest.importorskip("cv2")
pytest.importorskip("onnx")
from test_detect_layouts import _v8_output, make_model  # noqa: E402


@pytest.fixture(scope="module")
def v8_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    return make_model(d / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))


@pytest.fixture
def image_dir(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"im{k}.png"), np.full((128, 192, 3), 40 * k, np.uint8))
    (folder / "notes.txt").write_text("not an image, not listed")
    return folder


def test_folder_json_draw_mot(v8_model, image_dir, tmp_path, capsys):
    names = tmp_path / "two.names"
    names.write_text("p\nq\n")
    out = tmp_path / "drawn"
    mot = tmp_path / "det.txt"
    rc = main(["detect", "--model", str(v8_model), "--names", str(names), str(image_dir),
               "--draw", str(out), "--mot", str(mot), "--json"])  # fmt: skip
    cap = capsys.readouterr()
    assert rc == 0
    res = json.loads(cap.out)
    assert [r["image"].rsplit("/", 1)[1] for r in res] == ["im0.png", "im1.png", "im2.png"]
    # the model's constant output: (175, 90, 225, 110) and (40, 180, 80, 220) at r = 2
    for r in res:
        assert [d["class"] for d in r["detections"]] == ["q", "p"]
        np.testing.assert_allclose(r["detections"][0]["xyxy"], [87.5, 45, 112.5, 55], atol=1e-4)
        assert set(r["detections"][0]) == {"class", "score", "xyxy"}
    assert "detect" in cap.err  # the progress bar, on stderr
    for k in range(3):
        img = cv2.imread(str(out / f"im{k}.png"))
        assert img.shape == (128, 192, 3) and (img != 40 * k).any()  # boxes drawn
    t = read_mot(mot)
    assert t.frames.tolist() == [1, 1, 2, 2, 3, 3] and np.all(t.ids == -1)
    np.testing.assert_allclose(t.tlwh[0], [87.5, 45, 25, 10], atol=1e-4)


def test_text_output_and_thresholds(v8_model, image_dir, capsys):
    rc = main(["detect", "--model", str(v8_model), str(image_dir / "im1.png"), "--conf", "0.5"])
    out = capsys.readouterr().out
    assert rc == 0 and "im1.png: 1 detections; 1 0.90" in out


def test_dog_with_yolox(shared_file, capsys):
    rc = main(["detect", "--model", str(shared_file("detectors/yolox_nano.onnx")),
               "--names", str(shared_file("detectors/coco.names")),
               str(shared_file("detectors/dog.jpg")), "--json"])  # fmt: skip
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and len(res) == 1
    labels = {d["class"] for d in res[0]["detections"]}
    assert {"dog", "bicycle"} <= labels and labels & {"car", "truck"}


@pytest.mark.parametrize(
    "args,match",
    [
        (["--model", "{names}", "{img}"], "not an ONNX model"),
        (["--model", "{model}", "{bad}"], "bad.jpg: not an image"),
        (["--model", "{model}", "{missing}"], "no such image file"),
        (["--model", "{model}", "{img}", "--input-size", "big"], "--input-size"),
        (["--model", "{model}", "{img}", "--conf", "2"], "--conf"),
        (["--model", "{model}", "{img}", "--names", "{names3}"], "3 class names"),
    ],
)
def test_bad_files_exit_2_with_one_line(v8_model, image_dir, tmp_path, capsys, args, match):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"junk")
    names3 = tmp_path / "three.names"
    names3.write_text("a\nb\nc\n")
    fill = {"model": v8_model, "img": image_dir / "im0.png", "bad": bad, "names": names3,
            "names3": names3, "missing": tmp_path / "none.png"}  # fmt: skip
    argv = ["detect"] + [a.format(**fill) for a in args]
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("workbench detect: error:") and match in err[0]


def test_bad_layout_choice_exits_2(v8_model, image_dir):
    assert main(["detect", "--model", str(v8_model), str(image_dir), "--layout", "nope"]) == 2


def test_bench_detect_json(shared_file, tmp_path, capsys):
    shared_file("detectors/yolox_nano.onnx")
    out = tmp_path / "bench.json"
    rc = main(["bench", "detect", "--repeat", "2", "--json", "--quiet", "--out", str(out)])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and json.loads(out.read_text()) == res
    t = res["stages"]["total"]
    assert t["ours_ms"] > 0 and t["bare_ms"] > 0 and res["input"] == [416, 416]
    assert res["overhead_pct"] == pytest.approx(100 * (t["ours_ms"] / t["bare_ms"] - 1), abs=0.05)
    assert {"dog", "bicycle"} <= {d["class"] for d in res["detections"]}
