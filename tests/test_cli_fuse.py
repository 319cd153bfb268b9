"""`workbench fuse`: JSON shape, truth counts, detections from files, KITTI, exit codes."""

import json

import pytest

from workbench.cli import main


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    from workbench.sim import simulate

    return simulate(tmp_path_factory.mktemp("fuse") / "rec", frames=3, seed=7, lidar="mid70",
                    camera="plumb_bob", progress=False)


def _run(capsys, *argv):
    rc = main(["fuse", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_json_per_frame_boxes_and_scores(rec, capsys):
    rc, out, _ = _run(capsys, "--data", rec, "--json")
    assert rc == 0
    doc = json.loads(out)
    assert doc["detector"] == "simulated" and doc["matcher"] == "deployed"
    assert doc["tresh"] == 0.2 and doc["only_match"] is False  # the sample params' values
    assert [f["frame"] for f in doc["frames"]] == [0, 1, 2]
    gt = json.loads((rec / "ground_truth.json").read_text())
    classes = set(gt["classes"])
    for f, g in zip(doc["frames"], gt["frames"], strict=True):
        assert len(f["boxes"]) == f["n_clusters"] and f["skipped"] is None
        for b in f["boxes"]:
            assert set(b) >= {"center", "size", "yaw", "label", "score", "status", "truth"}
            assert b["label"] in classes | {"Unknown"}
            assert b["truth"] in classes | {"background"}
        s = f["scores"]
        st = [b["status"] for b in f["boxes"]]
        assert s["tp"] == st.count("tp")
        assert s["tp"] == sum(b["label"] == b["truth"] for b in f["boxes"] if b["status"] == "tp")
        # every TP is one truth object seen in the image
        seen = sum(1 for b in g["boxes_2d"] if b["box"] is not None)
        assert s["tp"] + s["fn"] <= seen
    summ = doc["summary"]
    assert summ["tp"] == sum(f["scores"]["tp"] for f in doc["frames"])
    assert summ["n_visible"] == sum(1 for g in gt["frames"] for b in g["boxes_2d"]
                                    if b["box"] is not None)


def test_frames_matcher_tresh_and_only_match(rec, capsys):
    rc, out, _ = _run(capsys, "--data", rec, "--frames", "1-2", "--matcher", "hungarian",
                      "--tresh", "0.05", "--only-match", "--json")
    doc = json.loads(out)
    assert rc == 0 and [f["frame"] for f in doc["frames"]] == [1, 2]
    assert doc["matcher"] == "hungarian" and doc["tresh"] == 0.05 and doc["only_match"]
    for f in doc["frames"]:
        assert all(b["label"] != "Unknown" for b in f["boxes"])
        assert len(f["boxes"]) <= f["n_detections"]  # one-to-one
    rc, out, _ = _run(capsys, "--data", rec, "--frames", "0", "--hsv")
    assert rc == 0 and "hsv" in out and "label transfer over 1 frames" in out


def test_detections_from_demo_files(rec, tmp_path, capsys):
    """Detection2DArray JSON as the demo writes it gives the same labels as --hsv."""
    from workbench.detect import to_detection_msgs
    from workbench.io.recording import Recording
    from workbench.pipeline import run_camera_chain, sample_color_config

    frames = run_camera_chain(Recording.open(rec), color_config=sample_color_config())
    folder = tmp_path / "dets"
    folder.mkdir()
    for f in frames:
        msg = to_detection_msgs(f.detections["hsv"], frame_id="camera")
        msg.update(frame=f.index, source="hsv")
        (folder / f"frame{f.index:06d}.json").write_text(json.dumps(msg))
    _, a, _ = _run(capsys, "--data", rec, "--detections", folder, "--json")
    _, b, _ = _run(capsys, "--data", rec, "--hsv", "--json")
    la = [[x["label"] for x in f["boxes"]] for f in json.loads(a)["frames"]]
    lb = [[x["label"] for x in f["boxes"]] for f in json.loads(b)["frames"]]
    assert la == lb


@pytest.mark.parametrize("argv, words", [
    (["--data", "{missing}"], ["does not exist"]),
    (["--data", "{rec}", "--frames", "7"], ["--frames", "out of range"]),
    (["--data", "{rec}", "--frames", "a-b"], ["--frames", "0,2,5-9"]),
    (["--data", "{rec}", "--tresh", "1.5"], ["--tresh", "[0, 1]"]),
    (["--data", "{rec}", "--params", "{bad}"], ["clustering_node.step", "expected int"]),
    (["--data", "{rec}", "--model", "{bad}"], ["bad.yaml"]),
    (["--data", "{rec}", "--detections", "{missing}"], ["no such detections"]),
    (["--kitti", "{missing}", "--simulated"], ["--kitti", "--model or --detections"]),
    (["--kitti", "{missing}", "--model", "{bad}"], ["no velodyne/"]),
])
def test_bad_input_exits_2_with_one_line(rec, tmp_path, capsys, argv, words):
    from workbench.sample import sample_params_path

    bad = tmp_path / "bad.yaml"
    bad.write_text(sample_params_path().read_text().replace("step: 30", "step: 30.5"))
    fill = {"missing": tmp_path / "nope", "rec": rec, "bad": bad}
    rc, _, err = _run(capsys, *[a.format(**fill) for a in argv])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    for w in words:
        assert w in lines[0]


def test_argparse_errors_exit_2(capsys):
    assert main(["fuse", "--matcher", "greedy", "--data", "x"]) == 2
    assert main(["fuse"]) == 2  # --data or --kitti required
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("workbench fuse: error:") for line in err)


def test_kitti_with_yolox(shared_file, capsys):
    model = shared_file("detectors/yolox_nano.onnx")
    names = shared_file("detectors/coco.names")
    root = shared_file("kitti/training")
    rc, out, _ = _run(capsys, "--kitti", root, "--model", model, "--names", names, "--json")
    assert rc == 0
    doc = json.loads(out)
    assert [f["frame"] for f in doc["frames"]] == [0, 1, 2]
    s = doc["summary"]
    # the KITTI cars / pedestrians with >= 50 velodyne points (test_fusion_eval counts 2)
    assert s["n_visible"] >= 2 and s["tp"] == s["n_visible"]
    assert {b["label"] for f in doc["frames"] for b in f["boxes"]} >= {"car", "person"}
