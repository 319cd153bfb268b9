"""Tests of the scene generator's camera (workbench.sim.camera, simulate(camera=...)).

Independent checks: the 2D boxes against OpenCV's boundingRect of the written masks,
the masks against the 3D boxes projected with cv2.projectPoints, occlusion against a
scene with and without the occluder, colours against the class table, the LiDAR files
against a run without a camera, the camera files against a plain YAML loader.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from workbench.geometry import box_corners_3d, invert_transform, transform_points
from workbench.io.recording import Recording
from workbench.sim import (
    CLASS_COLORS,
    Mount,
    Room,
    Scene,
    SceneObject,
    camera_T_cam_lidar,
    default_camera,
    make_scene,
    render_camera,
    simulate,
    visible_boxes,
)

DEPLOYED_K = [531.7944, 0.0, 296.3159, 0.0, 530.179, 255.4285, 0.0, 0.0, 1.0]  # launch_params


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def cam_rec(tmp_path_factory) -> Recording:
    out = tmp_path_factory.mktemp("simcam") / "rec"
    return Recording.open(simulate(out, frames=3, seed=7, camera="plumb_bob", progress=False))


def _cv_project(points_cam: np.ndarray, cam) -> np.ndarray:
    uv, _ = cv2.projectPoints(points_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K,
                              cam.D)
    return uv.reshape(-1, 2)


# -- layout and truth of the camera --------------------------------------------------------


def test_recording_has_images_beside_clouds_with_equal_stamps(cam_rec):
    assert cam_rec.n_images == len(cam_rec) == 3
    lines = (cam_rec.root / "image" / "timestamps.csv").read_text().splitlines()
    assert lines == (cam_rec.root / "pcl" / "timestamps.csv").read_text().splitlines()
    pairing = cam_rec.pair_frames(slop=0.001)
    assert [(c, i) for c, i, _ in pairing.pairs] == [(0, 0), (1, 1), (2, 2)]
    assert pairing.max_abs_dt == 0.0
    img = cam_rec.image(0)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8 and img.std() > 10
    for i in range(3):
        e = cam_rec.gt_entry(i)
        assert e["image"] == f"image/frame{i:06d}.jpg" and (cam_rec.root / e["image"]).is_file()
        assert e["image_stamp"] == e["stamp"]


def test_camera_truth_round_trips_through_a_plain_yaml_loader(cam_rec):
    doc = yaml.safe_load((cam_rec.root / "camera_info.yaml").read_text())
    assert doc["image_width"] == 640 and doc["image_height"] == 480
    assert doc["camera_matrix"]["data"] == DEPLOYED_K  # the deployed projection_node K
    assert doc["distortion_model"] == "plumb_bob"
    D = doc["distortion_coefficients"]["data"]
    assert len(D) == 5 and abs(D[4]) < 0.1 and abs(D[0]) < 0.3  # milder than the deployed D
    cam = default_camera("plumb_bob")
    np.testing.assert_array_equal(np.reshape(doc["camera_matrix"]["data"], (3, 3)), cam.K)
    np.testing.assert_array_equal(D, cam.D)
    meta = cam_rec.meta["camera"]
    assert meta["camera_info"] == "camera_info.yaml" and meta["model"] == "plumb_bob"
    T = np.array(meta["T_cam_lidar"])
    np.testing.assert_allclose(T, camera_T_cam_lidar(), atol=1e-15)
    assert cam_rec.camera_path == cam_rec.root / "camera_info.yaml"


def test_camera_mount_is_the_body_to_optical_change_plus_a_small_rotation():
    T0 = camera_T_cam_lidar((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(T0[:3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=1e-15)
    T = camera_T_cam_lidar()
    centre = invert_transform(T)[:3, 3]  # camera centre in the LiDAR frame
    assert 0.05 <= np.linalg.norm(centre) <= 0.10
    R_small = T[:3, :3] @ T0[:3, :3].T
    angle = np.degrees(np.arccos(np.clip((np.trace(R_small) - 1) / 2, -1, 1)))
    assert 0.5 < angle < 3.0
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.isclose(np.linalg.det(T[:3, :3]), 1)


def test_lidar_files_are_identical_to_a_run_without_camera(cam_rec, tmp_path):
    plain = simulate(tmp_path / "plain", frames=3, seed=7, progress=False)
    with_cam, without = _files(cam_rec.root), _files(plain)
    for name in without:
        if name == "ground_truth.json":
            continue
        assert with_cam[name] == without[name], name
    gt_a = json.loads((cam_rec.root / "ground_truth.json").read_text())
    gt_b = json.loads((plain / "ground_truth.json").read_text())
    assert {k: v for k, v in gt_a.items() if k not in ("camera", "frames")} == {
        k: v for k, v in gt_b.items() if k != "frames"}
    for fa, fb in zip(gt_a["frames"], gt_b["frames"], strict=True):
        assert {k: fa[k] for k in fb} == fb
    assert "camera" not in gt_b and not (plain / "image").exists()
    assert not (plain / "camera_info.yaml").exists()


def test_same_seed_gives_identical_files_with_a_camera(cam_rec, tmp_path):
    again = simulate(tmp_path / "again", frames=3, seed=7, camera="plumb_bob", progress=False)
    assert _files(again) == _files(cam_rec.root)
    other = simulate(tmp_path / "other", frames=1, seed=8, camera="plumb_bob", progress=False)
    assert _files(other)["image/frame000000.jpg"] != _files(cam_rec.root)["image/frame000000.jpg"]


# -- 2D ground truth --------------------------------------------------------------------


def _masks(rec: Recording, i: int) -> np.ndarray:
    png = cv2.imread(str(rec.root / rec.gt_entry(i)["instances"]), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and png.shape == (480, 640)
    return png


def test_2d_boxes_are_the_bounding_boxes_of_the_masks(cam_rec):
    seen = 0
    for i in range(len(cam_rec)):
        png = _masks(cam_rec, i)
        entry = cam_rec.gt_entry(i)
        assert [d["track_id"] for d in entry["boxes_2d"]] == [b["track_id"] for b in entry["boxes"]]
        assert set(np.unique(png).tolist()) <= {0} | {b["track_id"] + 1 for b in entry["boxes"]}
        for d in entry["boxes_2d"]:
            mask = (png == d["track_id"] + 1).astype(np.uint8)
            assert d["n_pixels"] == int(mask.sum())
            if d["box"] is None:
                assert mask.sum() == 0
                continue
            x, y, w, h = cv2.boundingRect(mask)
            assert d["box"] == [x, y, x + w - 1, y + h - 1]
            seen += 1
    assert seen >= 2 * len(cam_rec)


def test_masks_lie_inside_the_projected_3d_boxes(cam_rec):
    cam = default_camera("plumb_bob")
    T = np.array(cam_rec.meta["camera"]["T_cam_lidar"])
    for i in range(len(cam_rec)):
        png = _masks(cam_rec, i)
        for box in cam_rec.ground_truth(i):
            corners = transform_points(T, box_corners_3d(box))
            if (corners[:, 2] <= 0.1).any():
                continue
            uv = _cv_project(corners, cam)  # OpenCV, not our projection
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            ys, xs = np.nonzero(png == box.track_id + 1)
            if len(xs) == 0:
                continue
            # the 8-corner rectangle bounds the object (distortion bends edges by < 1.5 px)
            assert xs.min() >= lo[0] - 1.5 and xs.max() <= hi[0] + 1.5, box.track_id
            assert ys.min() >= lo[1] - 1.5 and ys.max() <= hi[1] + 1.5, box.track_id


def test_objects_are_drawn_in_their_class_colour(cam_rec):
    img = cam_rec.image(0).astype(np.float64)
    png = _masks(cam_rec, 0)
    by_class: dict[str, list] = {"box": [], "person": []}
    for b in cam_rec.ground_truth(0):
        m = png == b.track_id + 1
        if m.sum() > 50:
            by_class[b.label].append(img[m].mean(axis=0))
    for label, means in by_class.items():
        assert means, label
        expected = np.array(CLASS_COLORS[label])
        for bgr in means:  # the dominant channel is the class colour's
            assert np.argmax(bgr) == np.argmax(expected), (label, bgr)
            assert np.argmin(bgr) == np.argmin(expected), (label, bgr)


def test_image_and_cloud_show_the_same_instant(tmp_path):
    # a person walking across: the image's person box moves with the cloud's frame time
    rec = Recording.open(simulate(tmp_path / "walk", frames=2, seed=5, camera="plumb_bob",
                                  rate_hz=2.0, progress=False))
    cam = default_camera("plumb_bob")
    T = np.array(rec.meta["camera"]["T_cam_lidar"])
    checked = 0
    for i in range(2):
        entry = rec.gt_entry(i)
        for box, d in zip(rec.ground_truth(i), entry["boxes_2d"], strict=True):
            if box.label != "person" or d["box"] is None or d["n_pixels"] < 100:
                continue
            corners = transform_points(T, box_corners_3d(box))
            uv = _cv_project(corners, cam)
            centre_3d = (uv.min(axis=0) + uv.max(axis=0)) / 2
            x0, y0, x1, y1 = d["box"]
            # unoccluded people: the visible box's centre is the projected box's (+- a few px)
            if d["n_pixels"] > 0.5 * np.prod(uv.max(axis=0) - uv.min(axis=0)):
                assert abs((x0 + x1) / 2 - centre_3d[0]) < 4, (i, box.track_id)
                checked += 1
    assert checked >= 2


def test_image_delay_shifts_the_stamps(tmp_path):
    rec = Recording.open(simulate(tmp_path / "d", frames=2, seed=1, camera="plumb_bob",
                                  image_delay=0.015, progress=False))
    assert rec.image_stamp(1) - rec.stamp(1) == pytest.approx(0.015, abs=1e-9)
    assert rec.gt_entry(1)["image_stamp"] == {"sec": 0, "nanosec": 115_000_000}
    assert len(rec.pair_frames(slop=0.02)) == 2


# -- occlusion ----------------------------------------------------------------------------


def _person(tid: int, x: float, y: float) -> SceneObject:
    return SceneObject(track_id=tid, label="person", size=(0.35, 0.5, 1.75), shape="capsule",
                       reflectivity=0.3, waypoints=((x, y),))


def _crate(tid: int, x: float, y: float, size) -> SceneObject:
    return SceneObject(track_id=tid, label="box", size=size, reflectivity=0.6, waypoints=((x, y),))


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_an_object_behind_another_gets_a_smaller_or_empty_mask(model):
    cam = default_camera(model)
    T = camera_T_cam_lidar()
    room, mount = Room(length=16, width=10), Mount(xyz=(0.5, 0.0, 0.6))
    person = _person(0, 8.0, 0.0)
    alone = Scene(room=room, mount=mount, objects=(person,))
    low = Scene(room=room, mount=mount, objects=(person, _crate(1, 5.0, 0.0, (0.6, 1.0, 0.9))))
    wall = Scene(room=room, mount=mount, objects=(person, _crate(1, 5.0, 0.0, (0.6, 2.0, 2.4))))
    r_alone, r_low, r_wall = (render_camera(s, 0.0, cam, T, supersample=1) for s in (alone, low, wall))
    (b_alone, b_low, b_wall), _ = zip(*[visible_boxes(r.instance, [0]) for r in (r_alone, r_low, r_wall)],
                                       strict=True)
    n_alone, n_low, n_wall = ((r.instance == 0).sum() for r in (r_alone, r_low, r_wall))
    assert n_alone > 200 and 0 < n_low < 0.8 * n_alone and n_wall == 0
    assert b_wall == [None] and b_alone[0] is not None
    # the part hidden by the low crate is exactly where the crate is drawn instead
    hidden = (r_alone.instance == 0) & (r_low.instance != 0)
    assert hidden.sum() > 0 and (r_low.instance[hidden] == 1).all()
    assert ((r_low.instance == 0) <= (r_alone.instance == 0)).all()
    # the crate hides the legs: the visible box keeps the top, loses the bottom
    assert b_low[0][1] == b_alone[0][1] and b_low[0][3] < b_alone[0][3]


def test_render_errors_are_clear():
    from workbench.errors import WorkbenchError

    cam = default_camera("plumb_bob", width=64, height=48)
    with pytest.raises(WorkbenchError, match="supersample"):
        render_camera(make_scene(0), 0.0, cam, camera_T_cam_lidar(), supersample=2)
    with pytest.raises(WorkbenchError, match="T_cam_lidar"):
        render_camera(make_scene(0), 0.0, cam, np.eye(3))
    with pytest.raises(WorkbenchError, match="camera model"):
        default_camera("pinhole")


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_each_sub_pixel_ray_projects_back_to_its_distorted_pixel(model):
    from workbench.sim.camera import _camera_rays, subpixel_offsets

    cam = default_camera(model)
    rays = _camera_rays(cam, 3).reshape(cam.height, cam.width, 9, 3)
    off = subpixel_offsets(3)
    assert np.allclose(off[4], 0) and len({*off[:, 0].round(9)}) == 9  # centre; N-rooks
    rng = np.random.default_rng(0)
    r, c, k = rng.integers(0, cam.height, 4000), rng.integers(0, cam.width, 4000), rng.integers(0, 9, 4000)
    r[:4], c[:4] = [0, 0, cam.height - 1, cam.height - 1], [0, cam.width - 1, 0, cam.width - 1]
    K, D = cam.K, cam.D
    pts = rays[r, c, k].reshape(-1, 1, 3)
    if model == "equidistant":
        uv = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)[0]
    else:
        uv = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)[0]
    np.testing.assert_allclose(uv.reshape(-1, 2), np.c_[c + off[k, 0], r + off[k, 1]], atol=1e-5)


def test_cli_sim_camera(tmp_path, capsys):
    from workbench.cli import main

    out = tmp_path / "rec"
    assert main(["sim", "--frames", "1", "--seed", "3", "--camera", "--quiet", "--out", str(out)]) == 0
    assert "Camera (plumb_bob) images" in capsys.readouterr().out
    rec = Recording.open(out)
    assert rec.n_images == 1 and rec.meta["camera"]["model"] == "plumb_bob"
    assert (out / "gt" / "instances000000.png").is_file()
    fish = tmp_path / "fish"
    assert main(["sim", "--frames", "1", "--camera", "equidistant", "--image-delay", "0.02",
                 "--quiet", "--out", str(fish)]) == 0
    rec = Recording.open(fish)
    assert rec.meta["camera"]["model"] == "equidistant"
    assert rec.image_stamp(0) == pytest.approx(0.02)
    doc = yaml.safe_load((fish / "camera_info.yaml").read_text())
    assert doc["distortion_model"] == "equidistant"
    assert len(doc["distortion_coefficients"]["data"]) == 4
    boxes = rec.gt_entry(0)["boxes_2d"]  # the wide fisheye sees (nearly) every object
    assert sum(d["box"] is not None for d in boxes) >= len(boxes) - 2
    capsys.readouterr()
    assert main(["sim", "--frames", "1", "--camera", "--image-delay", "0.5", "--quiet",
                 "--out", str(tmp_path / "late")]) == 2  # beyond the 0.1 s frame period
    assert "image_delay" in capsys.readouterr().err and not (tmp_path / "late").exists()
