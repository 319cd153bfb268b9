"""Training on captured views and recognition of generated tabletop scenes (truth: the
generator's labels and visible centroids), the pick list answered in the seed's YAML."""

from __future__ import annotations

import numpy as np
import pytest
from ruamel.yaml import YAML

from workbench.recognize import (
    Dropbox,
    PickItem,
    TabletopError,
    TabletopParams,
    answer_pick_list,
    feature_settings,
    pick_answer_yaml,
    read_dropbox,
    read_pick_list,
    recognize_objects,
    score_recognition,
    train_classifier,
    training_features,
)
from workbench.sim.tabletop import (
    OBJECT_NAMES,
    capture_views,
    dropbox_yaml,
    make_tabletop_scene,
    pick_list_yaml,
)

PARAMS = TabletopParams()


@pytest.fixture(scope="module")
def trained():
    views = {name: capture_views(name, 20, seed=100) for name in OBJECT_NAMES}
    X, y = training_features(views, PARAMS)
    model, report = train_classifier(X, y, kernel="linear",
                                     feature_settings=feature_settings(PARAMS))
    return X, y, model, report


@pytest.fixture(scope="module")
def scenes(trained):
    model = trained[2]
    out = []
    for seed in (0, 1):
        for n in (1, 2, 3):
            scene = make_tabletop_scene(seed, n)
            out.append((scene, recognize_objects(scene.cloud, model, PARAMS)))
    return out


def test_cross_validated_accuracy_over_the_eight_objects(trained):
    X, y, _, report = trained
    assert X.shape == (160, 192)
    assert report.classes == tuple(sorted(OBJECT_NAMES))
    assert report.accuracy >= 0.95
    assert report.confusion.sum() == 160
    print("5-fold CV accuracy, linear:", report.accuracy)
    _, rbf = train_classifier(X, y, kernel="rbf")
    print("5-fold CV accuracy, rbf:", rbf.accuracy)


def test_every_pick_list_object_recognised_within_1cm(scenes):
    worst = 0.0
    for scene, rec in scenes:
        score = score_recognition(rec, scene.truth.objects)
        wanted = {item["name"] for item in scene.pick_list}
        rows = {r["name"]: r for r in score["objects"]}
        assert wanted <= set(rows)
        for name in wanted:
            assert rows[name]["label"] == name, (scene.seed, scene.test_scene_num, rows[name])
            assert rows[name]["error"] < 0.01, (scene.seed, scene.test_scene_num, rows[name])
        assert score["extra"] == 0
        worst = max(worst, score["max_error"])
    print(f"worst pick position error over {len(scenes)} scenes: {worst * 1000:.1f} mm")


def test_pick_list_answered_in_the_seeds_yaml(scenes, trained, tmp_path):
    scene, rec = scenes[1]  # pick list 2
    (tmp_path / "pick_list_2.yaml").write_text(pick_list_yaml(2))
    (tmp_path / "dropbox.yaml").write_text(dropbox_yaml())
    items = read_pick_list(tmp_path / "pick_list_2.yaml")
    boxes = read_dropbox(tmp_path / "dropbox.yaml")
    assert [i.name for i in items] == [d["name"] for d in scene.pick_list]
    answer = answer_pick_list(rec, items, boxes, test_scene_num=2, known=trained[2].classes)
    assert answer.missing == []
    doc = YAML(typ="safe").load(pick_answer_yaml(answer))
    entries = doc["object_list"]
    assert [e["object_name"] for e in entries] == [i.name for i in items]
    by_group = {b.group: b for b in boxes}
    for e, item in zip(entries, items, strict=True):
        assert set(e) == {"test_scene_num", "arm_name", "object_name", "pick_pose", "place_pose"}
        assert e["test_scene_num"] == 2
        assert e["arm_name"] == by_group[item.group].name
        place = e["place_pose"]["position"]
        assert [place["x"], place["y"], place["z"]] == list(by_group[item.group].position)
        pick = e["pick_pose"]["position"]
        truth = scene.truth.get(item.name).visible_centroid
        assert np.linalg.norm([pick["x"] - truth[0], pick["y"] - truth[1],
                               pick["z"] - truth[2]]) < 0.01
        q = e["pick_pose"]["orientation"]
        assert q["w"] ** 2 + q["z"] ** 2 == pytest.approx(1.0)


def test_pick_list_naming_an_unknown_object(scenes, trained):
    _, rec = scenes[0]
    boxes = [Dropbox("left", "red", (0, 0.71, 0.605)), Dropbox("right", "green", (0, -0.71, 0.605))]
    with pytest.raises(TabletopError, match=r"unknown object 'teapot'.*biscuits"):
        answer_pick_list(rec, [PickItem("teapot", "red")], boxes, known=trained[2].classes)
    with pytest.raises(TabletopError, match="no dropbox for group 'blue'"):
        answer_pick_list(rec, [PickItem("soap", "blue")], boxes, known=trained[2].classes)


def test_pick_list_files_checked(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("object_list:\n  - name: soap\n")
    with pytest.raises(TabletopError, match=r"object_list\[0\]: expected keys name, group"):
        read_pick_list(bad)
    bad.write_text("dropbox:\n  - {name: left, group: red, position: [0, 1]}\n")
    with pytest.raises(TabletopError, match=r"position: expected \[x, y, z\]"):
        read_dropbox(bad)
    with pytest.raises(TabletopError, match="no such pick list"):
        read_pick_list(tmp_path / "missing.yaml")


def test_figures(scenes, trained):
    import matplotlib

    matplotlib.use("Agg")
    from workbench.viz.tabletop import plot_confusion, plot_recognition

    scene, rec = scenes[2]
    ax = plot_recognition(rec, truth=scene.truth.objects)
    assert len(ax.patches) == len(rec.objects)
    assert sorted(t.get_text() for t in ax.texts) == sorted(rec.labels)
    ax = plot_confusion(trained[3])
    assert "5-fold accuracy" in ax.get_title()
    assert len(ax.texts) == np.count_nonzero(trained[3].confusion)


def test_duplicate_keys_in_pick_list_and_dropbox_name_both_lines(tmp_path):
    """ruamel's DuplicateKeyError escaped load_yaml's handling as a bare 'not valid YAML'
    naming only the mapping's start; now both lines are named."""
    path = tmp_path / "pick_list.yaml"
    path.write_text("object_list:\n  - name: soap\n    group: red\n    name: glue\n")
    with pytest.raises(TabletopError,
                       match=r"pick_list\.yaml:4: duplicate key 'name' \(first at line 2\)"):
        read_pick_list(path)
    path = tmp_path / "dropbox.yaml"
    path.write_text("dropbox:\n  - name: left\n    group: red\n    position: [0, 0.7, 0.6]\n"
                    "dropbox: []\n")
    with pytest.raises(TabletopError,
                       match=r"dropbox\.yaml:5: duplicate key 'dropbox' \(first at line 1\)"):
        read_dropbox(path)


def test_pick_list_that_is_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "pick_list.yaml"
    path.write_bytes(b"object_list:\n  - name: s\xe9ap\n    group: red\n")
    with pytest.raises(TabletopError, match=r"pick_list\.yaml:2: cannot read the pick list "
                                            r"file: not UTF-8 text \(byte 0xe9"):
        read_pick_list(path)
