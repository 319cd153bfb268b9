"""`workbench demo`: generates the scenario when missing, scores the chain, writes results."""

import json

import pytest

from workbench.cli import main
from workbench.sample import SAMPLE_SCENARIO, sample_params_path


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    data, out = root / "scene", root / "out"
    rc = main(["demo", "--data", str(data), "--out", str(out), "--no-progress"])
    return rc, data, out


def test_demo_writes_every_result(demo_run, capsys):
    rc, data, out = demo_run
    assert rc == 0
    assert (data / "pcl" / "pcl000000.pcd").exists()  # generated because it was missing
    summary = json.loads((out / "summary.json").read_text())
    for key in ("frames", "precision", "recall", "f1", "mean_iou", "ms"):
        assert key in summary
    assert summary["frames"] == SAMPLE_SCENARIO["frames"]
    assert set(summary["ms"]) == {"crop", "floor", "voxel", "cluster", "boxes"}
    assert (out / "params.yaml").read_bytes() == sample_params_path().read_bytes()
    assert len(list((out / "detections").glob("frame*.json"))) == SAMPLE_SCENARIO["frames"]
    assert (out / "bev.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_counts_agree_with_the_ground_truth_file(demo_run):
    _, data, out = demo_run
    gt = json.loads((data / "ground_truth.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    # every object hit by >= 10 points is either found or missed, never both or neither
    visible = sum(1 for f in gt["frames"] for b in f["boxes"] if b["n_points"] >= 10)
    assert summary["tp"] + summary["fn"] == visible
    n_boxes = sum(len(json.loads(p.read_text())["boxes"])
                  for p in (out / "detections").glob("frame*.json"))
    ignored = sum(1 for p in (out / "detections").glob("frame*.json")
                  for b in json.loads(p.read_text())["boxes"] if b["status"] == "ignored")
    assert summary["tp"] + summary["fp"] + ignored == n_boxes
    p, r = summary["precision"], summary["recall"]
    assert summary["f1"] == pytest.approx(2 * p * r / (p + r))


def test_demo_camera_part_against_the_2d_truth(demo_run):
    _, data, out = demo_run
    gt = json.loads((data / "ground_truth.json").read_text())
    cam = json.loads((out / "summary.json").read_text())["camera"]
    assert set(cam) == {"hsv", "simulated"}
    assert cam["simulated"]["source"] == "simulated" and "SIMULATED" in cam["simulated"]["note"]
    assert cam["hsv"]["source"] == "hsv"
    visible = sum(1 for f in gt["frames"] for b in f["boxes_2d"] if b["box"] is not None)
    classes = {b["class"] for f in gt["frames"] for b in f["boxes_2d"]}
    for name, s in cam.items():
        # every visible true box is found or missed; every kept detection is a TP or an FP
        assert s["tp"] + s["fn"] == visible == s["n_gt"]
        files = sorted((out / "detections_2d" / name).glob("frame*.json"))
        assert len(files) == SAMPLE_SCENARIO["frames"]
        docs = [json.loads(p.read_text()) for p in files]
        dets = [d for doc in docs for d in doc["detections"]]
        assert len(dets) == s["n_pred"] == s["tp"] + s["fp"]
        status = [st for doc in docs for st in doc["status"]]
        assert status.count("tp") == s["tp"] and status.count("fp") == s["fp"]
        assert all(doc["source"] == s["source"] for doc in docs)
        assert {d["results"][0]["hypothesis"]["class_id"] for d in dets} <= classes
        assert all(d["results"][0]["hypothesis"]["score"] > s["conf"] for d in dets)
        rows = (out / s["mot"]).read_text().splitlines()
        assert len(rows) == s["n_pred"]
        assert {int(r.split(",")[0]) for r in rows} <= set(range(1, len(files) + 1))
        assert s["precision"] == pytest.approx(s["tp"] / (s["tp"] + s["fp"]))
        assert set(s["per_class"]) == classes
        assert sum(c["tp"] for c in s["per_class"].values()) == s["tp"]
    assert "simulated" in cam["simulated"]["mot"]
    side = json.loads((out / "det_simulated.json").read_text())
    assert side["source"] == "simulated" and len(side["track_ids"]) == cam["simulated"]["n_pred"]
    # the persons stand apart in the sample's images: colour segmentation finds each one
    assert cam["hsv"]["per_class"]["person"]["recall"] > 0.9
    assert cam["simulated"]["recall"] > 0.8 and cam["simulated"]["precision"] > 0.9
    assert (out / "camera.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_fusion_part_against_the_truth(demo_run):
    """Projection + matching: labelled obstacles scored against the truth classes."""
    _, data, out = demo_run
    gt = json.loads((data / "ground_truth.json").read_text())
    fus = json.loads((out / "summary.json").read_text())["fusion"]
    assert fus["matcher"] == "deployed" and fus["tresh"] == 0.2  # the sample params' tresh
    classes = set(gt["classes"])
    visible = sum(1 for f in gt["frames"] for b in f["boxes_2d"] if b["box"] is not None)
    files = sorted((out / "fused").glob("frame*.json"))
    assert len(files) == SAMPLE_SCENARIO["frames"]
    docs = [json.loads(p.read_text()) for p in files]
    n_clusters = [len(json.loads((out / "detections" / p.name).read_text())["boxes"])
                  for p in files]
    for name in ("simulated", "hsv"):
        s = fus[name]
        assert s["source"] == name and s["n_visible"] == visible
        boxes = [b for doc in docs for b in doc["labelled"][name]]
        assert [len(doc["labelled"][name]) for doc in docs] == n_clusters
        assert {b["label"] for b in boxes} <= classes | {"Unknown"}
        st = [b["status"] for b in boxes]
        assert st.count("tp") == s["tp"] and s["tp"] + s["fn"] <= visible
        # a TP is a cluster whose label is the class of the truth object it matches
        assert all(b["label"] == b["truth"] in classes for b in boxes if b["status"] == "tp")
        assert s["counts"] == {c: sum(b["label"] == c for b in boxes if b["status"] != "ignored")
                               for c in sorted({b["label"] for b in boxes} - {"Unknown"})}
        assert sum(map(sum, s["confusion"]["counts"])) == sum(n_clusters)
        p, r = s["precision"], s["recall"]
        assert s["f1"] == pytest.approx(2 * p * r / (p + r))
        assert len(docs[0]["projections"]) == n_clusters[0]
    # the full chain with the simulated detector: label-transfer F1 above 0.9 at the best tresh
    for m in ("deployed", "hungarian"):
        assert fus["simulated"]["best"][m]["f1"] > 0.9
    for name in ("fusion.png", "bev_labelled.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_with_a_bad_params_file_fails_cleanly(tmp_path, demo_run, capsys):
    _, data, _ = demo_run
    bad = tmp_path / "bad.yaml"
    bad.write_text(sample_params_path().read_text().replace("step: 30", "step: 30.5"))
    out = tmp_path / "out"
    rc = main(["demo", "--data", str(data), "--params", str(bad), "--out", str(out),
               "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "clustering_node.step" in err[0] and "expected int" in err[0]
    assert not out.exists()


def test_sample_is_never_generated_over_a_foreign_folder(tmp_path):
    from workbench import WorkbenchError
    from workbench.sample import ensure_sample

    mine = tmp_path / "my_data"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(WorkbenchError, match="not the sample scenario"):
        ensure_sample(mine, progress=False)
    assert (mine / "notes.txt").read_text() == "keep me"


def test_demo_scores_an_existing_recording_as_it_is(tmp_path, capsys):
    from workbench.sim import simulate

    rec = simulate(tmp_path / "rec", frames=2, seed=11, lidar="mid70", progress=False)
    before = sorted(p.name for p in (rec / "pcl").iterdir())
    assert main(["demo", "--data", str(rec), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["frames"] == 2
    assert sorted(p.name for p in (rec / "pcl").iterdir()) == before
