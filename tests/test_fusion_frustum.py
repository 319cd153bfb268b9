"""Frustum association (all_seaing's bbox_project_pcloud) and the merge of several cameras.

Hand-built cases use a pinhole camera without distortion looking along the LiDAR's x
axis, so that every expected pixel is computed here by the pinhole formula
``u = cx + f * (-y / x)``, ``v = cy + f * (-z / x)`` (independently of the code under
test). The generated recordings are scored against their own ground truth.
"""

from __future__ import annotations

import importlib.resources as ir
import math
import time

import numpy as np
import pytest

from workbench.camera import CameraModel
from workbench.errors import ParamsError, ShapeError
from workbench.evaluate import evaluate_frame, summarize, truth_from_boxes_2d
from workbench.fusion.frustum import (
    frustum_associate,
    frustum_association,
    merge_cameras,
    transform_box,
)
from workbench.geometry import iou_bev, make_transform, rot_z
from workbench.types import Box3D, Cloud, Detections2D

F, CX, CY, W, H = 500.0, 320.0, 240.0, 640, 480
CAM = CameraModel(K=[F, 0, CX, 0, F, CY, 0, 0, 1], D=[], width=W, height=H)
# optical frame (X, Y, Z) = (-y, -z, x) of the LiDAR frame, camera at the LiDAR origin
T_CL = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
RANGES = {"person": [100, 120, 70, 255, 30, 255], "box": [8, 22, 90, 255, 40, 255]}
BLUE, ORANGE, GREY = (200, 60, 20), (20, 120, 230), (128, 128, 128)  # BGR


def block(x0, y0, z0, nx, ny, nz, step=0.1):
    g = np.mgrid[0:nx, 0:ny, 0:nz].reshape(3, -1).T * step
    return g + [x0, y0, z0]


def pixel_box(points, pad=2.0):
    """Detections2D xyxy around the pinhole pixels of ``points`` (pixel u covers [u, u+1))."""
    u = CX + F * (-points[:, 1] / points[:, 0]) + 0.5
    v = CY + F * (-points[:, 2] / points[:, 0]) + 0.5
    return [u.min() - pad, v.min() - pad, u.max() + pad, v.max() + pad]


def dets(boxes, names=("person",), ids=None, scores=None, masks=None):
    n = len(boxes)
    return Detections2D(np.asarray(boxes, float).reshape(-1, 4),
                        np.full(n, 0.9) if scores is None else scores,
                        np.zeros(n, int) if ids is None else ids, names, masks)


# --------------------------------------------------------------------------- hand-built


@pytest.fixture(scope="module")
def scene():
    obj = block(5.0, -0.15, -0.15, 4, 4, 4)              # 64 points, 5 m ahead
    wall = block(9.0, -1.0, -1.0, 1, 41, 41, 0.05)       # 1681 points, 9 m ahead
    pts = np.vstack([obj, wall])
    return pts, np.arange(len(obj)), np.arange(len(obj), len(pts)), pixel_box(obj)


def test_nearest_picks_the_object_largest_the_background(scene):
    pts, obj, wall, box = scene
    a = frustum_association(pts, dets([box]), CAM, T_CL, choose="nearest")
    assert np.array_equal(np.sort(a.chosen[0]), obj)       # exactly the object's points
    (b,) = a.boxes
    assert b.label == "person" and b.score == 0.9 and b.frame == "lidar"
    np.testing.assert_allclose(b.center, [5.15, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(b.size, [0.3, 0.3, 0.3], atol=1e-9)
    in_wall = set(a.frustum[0].tolist()) & set(wall.tolist())
    assert len(in_wall) > len(obj)                           # the wall is in the frustum ...
    big = frustum_association(pts, dets([box]), CAM, T_CL, choose="largest")
    assert set(big.chosen[0].tolist()) <= set(wall.tolist())  # ... and is the largest cluster
    np.testing.assert_allclose(big.boxes[0].center[0], 9.0)


def test_frustum_points_are_those_projecting_into_the_box(scene):
    pts, _, _, box = scene
    a = frustum_association(pts, dets([box]), CAM, T_CL)
    u = CX + F * (-pts[:, 1] / pts[:, 0]) + 0.5
    v = CY + F * (-pts[:, 2] / pts[:, 0]) + 0.5
    want = np.flatnonzero((u >= box[0]) & (u < box[2]) & (v >= box[1]) & (v < box[3]))
    assert np.array_equal(np.sort(a.frustum[0]), want)


def test_most_central_picks_the_cluster_at_the_box_centre():
    a_pts = block(5.0, -0.15, -0.15, 4, 4, 4)              # centred, 64 points
    c_pts = block(5.0, 0.5, -0.15, 4, 4, 6)                # left of it, 96 points
    pts = np.vstack([a_pts, c_pts])
    half = F * 0.85 / 5.0                                  # box symmetric about the centre
    box = [CX + 0.5 - half, CY + 0.5 - 60, CX + 0.5 + half, CY + 0.5 + 60]
    central = frustum_association(pts, dets([box]), CAM, T_CL, choose="most_central")
    assert np.array_equal(np.sort(central.chosen[0]), np.arange(64))
    largest = frustum_association(pts, dets([box]), CAM, T_CL, choose="largest")
    assert np.array_equal(np.sort(largest.chosen[0]), np.arange(64, 160))
    assert central.n_clusters[0] == 2


def test_oriented_box_of_the_chosen_cluster():
    g = block(0.0, 0.0, 0.0, 10, 3, 3)                    # 0.9 x 0.2 x 0.2 m slab
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    pts = g @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + [6.0, -0.3, -0.1]
    (b,) = frustum_associate(pts, dets([pixel_box(pts)]), CAM, T_CL, obb=True, step=5)
    np.testing.assert_allclose(np.sort(b.size[:2]), [0.2, 0.9], atol=1e-9)
    centre = np.array([0.45, 0.1, 0.1]) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    true = Box3D(centre + [6.0, -0.3, -0.1], [0.9, 0.2, 0.2], math.radians(30))  # the slab
    assert iou_bev(b, true) > 1 - 1e-6
    (a,) = frustum_associate(pts, dets([pixel_box(pts)]), CAM, T_CL)
    assert a.yaw == 0.0 and a.size[0] * a.size[1] > b.size[0] * b.size[1] + 0.1


def test_points_behind_the_camera_and_nan_points_are_ignored(scene):
    pts, obj, _, box = scene
    behind = pts[obj] * [-1, 1, 1]   # mirrored: a naive x/z division lands them in the box
    nan = np.full((5, 3), np.nan)
    pts2 = np.vstack([pts, behind, nan])
    a = frustum_association(Cloud(pts2), dets([box]), CAM, T_CL)
    assert a.frustum[0].max() < len(pts)
    ref = frustum_association(pts, dets([box]), CAM, T_CL)
    assert np.array_equal(a.chosen[0], ref.chosen[0])
    np.testing.assert_allclose(a.boxes[0].center, ref.boxes[0].center)


def test_empty_detections_and_empty_cloud():
    pts = block(5.0, -0.15, -0.15, 4, 4, 4)
    assert frustum_associate(pts, Detections2D.empty(("person",)), CAM, T_CL) == []
    box = pixel_box(pts)
    assert frustum_associate(np.zeros((0, 3)), dets([box]), CAM, T_CL) == []
    a = frustum_association(np.zeros((0, 3)), dets([box]), CAM, T_CL)
    assert len(a.chosen) == 1 and len(a.chosen[0]) == 0


def test_masks_select_points_that_boxes_do_not():
    a_pts = block(5.0, -0.35, -0.15, 4, 4, 4)   # right object
    b_pts = block(5.0, 0.1, -0.15, 4, 4, 4)     # left object, 0.15 m gap (one cluster at 0.3)
    pts = np.vstack([a_pts, b_pts])
    box = pixel_box(pts)
    mask = np.zeros((1, H, W), bool)
    x1, y1, x2, y2 = (int(math.floor(c)) for c in pixel_box(a_pts, pad=1.0))
    mask[0, y1:y2 + 1, x1:x2 + 1] = True
    with_mask = frustum_association(pts, dets([box], masks=mask), CAM, T_CL)
    assert np.array_equal(np.sort(with_mask.frustum[0]), np.arange(64))
    no_mask = frustum_association(pts, dets([box], masks=mask), CAM, T_CL, use_masks=False)
    assert np.array_equal(np.sort(no_mask.frustum[0]), np.arange(128))
    assert len(no_mask.chosen[0]) == 128                  # touching objects: one cluster


def paint(image, points, colour):
    x1, y1, x2, y2 = (int(math.floor(c)) for c in pixel_box(points, pad=1.0))
    image[max(y1, 0):y2 + 1, max(x1, 0):x2 + 1] = colour


def test_colour_refinement_removes_points_of_another_colour():
    person = block(5.0, -0.35, -0.15, 4, 4, 4)
    crate = block(5.0, 0.1, -0.15, 4, 4, 4)      # within the cluster tolerance of the person
    pts = np.vstack([person, crate])
    img = np.full((H, W, 3), GREY, np.uint8)
    paint(img, person, BLUE)
    paint(img, crate, ORANGE)
    d = dets([pixel_box(pts)], names=("person", "box"))
    plain = frustum_association(pts, d, CAM, T_CL)
    assert len(plain.chosen[0]) == 128
    ref = frustum_association(pts, d, CAM, T_CL, color_ranges=RANGES, image=img)
    assert np.array_equal(np.sort(ref.refined[0]), np.arange(64))
    assert np.array_equal(np.sort(ref.chosen[0]), np.arange(64))
    np.testing.assert_allclose(ref.boxes[0].center[1], -0.2)
    # the crate's detection keeps the orange points only
    d2 = dets([pixel_box(pts)], names=("person", "box"), ids=[1])
    ref2 = frustum_association(pts, d2, CAM, T_CL, color_ranges=RANGES, image=img)
    assert np.array_equal(np.sort(ref2.chosen[0]), np.arange(64, 128))
    # a class without colour range is not refined; class_colors maps a class to a colour
    d3 = dets([pixel_box(pts)], names=("cyclist",))
    assert len(frustum_association(pts, d3, CAM, T_CL, color_ranges=RANGES,
                                   image=img).chosen[0]) == 128
    mapped = frustum_association(pts, d3, CAM, T_CL, color_ranges=RANGES, image=img,
                                 class_colors={"cyclist": "person"})
    assert np.array_equal(np.sort(mapped.chosen[0]), np.arange(64))


def test_shared_points_rule():
    a_pts = block(5.0, -0.35, -0.15, 4, 4, 4)
    b_pts = block(5.0, 0.1, -0.15, 4, 4, 4)
    pts = np.vstack([a_pts, b_pts])
    whole = pixel_box(pts)
    box_a = pixel_box(a_pts)
    box_a[0] = whole[0] - 10                  # wider than object a, so it reaches into b ...
    box_a[2] = CX + 0.5 + F * 0.2 / 5.0       # ... up to y = -0.2 + 0.4: b's first 2 columns
    d = dets([box_a, whole])
    a = frustum_association(pts, d, CAM, T_CL, shared="all")
    both = set(a.frustum[0].tolist()) & set(a.frustum[1].tolist())
    assert both and set(a.frustum[1].tolist()) == set(range(128))   # the node: both get them
    n = frustum_association(pts, d, CAM, T_CL, shared="nearest_center")
    assert not set(n.frustum[0].tolist()) & set(n.frustum[1].tolist())
    assert set(n.frustum[0].tolist()) | set(n.frustum[1].tolist()) == set(range(128))
    # the box centre of box_a is at pixel (u0, ...); each point goes to the nearer centre
    u = CX + F * (-pts[:, 1] / pts[:, 0]) + 0.5
    v = CY + F * (-pts[:, 2] / pts[:, 0]) + 0.5
    ca = np.array([(box_a[0] + box_a[2]) / 2, (box_a[1] + box_a[3]) / 2])
    cw = np.array([(whole[0] + whole[2]) / 2, (whole[1] + whole[3]) / 2])
    in_a = (u >= box_a[0]) & (u < box_a[2]) & (v >= box_a[1]) & (v < box_a[3])
    to_a = in_a & (np.hypot(u - ca[0], v - ca[1]) <= np.hypot(u - cw[0], v - cw[1]))
    assert set(n.frustum[0].tolist()) == set(np.flatnonzero(to_a).tolist())


def test_bad_input_is_named(scene):
    pts, _, _, box = scene
    with pytest.raises(ParamsError, match="choose"):
        frustum_associate(pts, dets([box]), CAM, T_CL, choose="closest")
    with pytest.raises(ParamsError, match="shared"):
        frustum_associate(pts, dets([box]), CAM, T_CL, shared="first")
    with pytest.raises(ParamsError, match="image"):
        frustum_associate(pts, dets([box]), CAM, T_CL, color_ranges=RANGES)
    with pytest.raises(ShapeError, match="image"):
        frustum_associate(pts, dets([box]), CAM, T_CL, color_ranges=RANGES,
                          image=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ShapeError, match="masks"):
        frustum_associate(pts, dets([box], masks=np.zeros((1, 10, 10), bool)), CAM, T_CL)
    with pytest.raises(ShapeError, match="cloud"):
        frustum_associate(np.zeros((3, 2)), dets([box]), CAM, T_CL)
    with pytest.raises(ShapeError, match="T_cam_lidar"):
        frustum_associate(pts, dets([box]), CAM, np.eye(3))


def test_speed_against_a_per_point_loop(scene):
    """Median time of the vectorised association beside a per-point Python loop (printed)."""
    rng = np.random.default_rng(0)
    pts = np.vstack([scene[0], rng.uniform([2, -6, -2], [20, 6, 2], (20000, 3))])
    boxes = [[x, 200, x + 40, 300] for x in range(20, 600, 60)]
    d = dets(boxes)

    def loop():
        out = [[] for _ in boxes]
        for i, p in enumerate(pts):
            if p[0] <= 0:
                continue
            u, v = CX + F * (-p[1] / p[0]) + 0.5, CY + F * (-p[2] / p[0]) + 0.5
            for k, b in enumerate(boxes):
                if b[0] <= u < b[2] and b[1] <= v < b[3]:
                    out[k].append(i)
        return out

    t_all, t_sel, t_loop = [], [], []
    for _ in range(5):
        t0 = time.perf_counter()
        frustum_association(pts, d, CAM, T_CL)
        t_all.append(time.perf_counter() - t0)
        t0 = time.perf_counter()  # frustum points only: no detection has enough for a cluster
        a = frustum_association(pts, d, CAM, T_CL, min_points=10**9, max_points=10**9)
        t_sel.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = loop()
        t_loop.append(time.perf_counter() - t0)
    for k in range(len(boxes)):
        assert np.array_equal(np.sort(a.frustum[k]), ref[k])
    print(f"\nfrustum association, {len(pts)} points, {len(boxes)} boxes, median of 5: "
          f"frustum points {np.median(t_sel) * 1e3:.2f} ms vs per-point Python loop "
          f"{np.median(t_loop) * 1e3:.1f} ms; with clustering and boxes "
          f"{np.median(t_all) * 1e3:.1f} ms")


# ------------------------------------------------------------------------- merge cameras


def test_merge_cameras_hand_built():
    T = make_transform(rot_z(0.3), [0.4, 0.0, 0.6])
    a = Box3D([5.0, 0.0, 0.0], [0.4, 0.6, 1.0], 0.0, "person", 0.8)
    a2 = Box3D([5.1, 0.05, 0.0], [0.4, 0.6, 1.0], 0.0, "person", 0.9)   # same object, cam 2
    far = Box3D([8.0, 2.0, 0.0], [0.4, 0.6, 1.0], 0.0, "person", 0.7)
    other = Box3D([5.05, 0.0, 0.0], [0.4, 0.6, 1.0], 0.0, "box", 0.6)   # other class
    twin = Box3D([5.0, 0.1, 0.0], [0.4, 0.6, 1.0], 0.0, "person", 0.5)  # same camera as a
    out = merge_cameras([[a, far, twin], [a2, other]], T)
    assert len(out) == 4 and all(b.frame == "robot" for b in out)
    top = out[0]
    assert top.label == "person" and top.score == 0.9 and top.track_id == 2
    # union in the best member's axes: x from 4.8 to 5.3, y from -0.3 to 0.35 (LiDAR frame)
    want = transform_box(Box3D([5.05, 0.025, 0.0], [0.5, 0.65, 1.0]), T)
    np.testing.assert_allclose(top.center, want.center, atol=1e-9)
    np.testing.assert_allclose(top.size, [0.5, 0.65, 1.0], atol=1e-9)
    assert math.isclose(top.yaw, 0.3)
    best = merge_cameras([[a], [a2]], T, combine="best")
    np.testing.assert_allclose(best[0].center, transform_box(a2, T).center)
    assert merge_cameras([[], []]) == []
    with pytest.raises(ShapeError, match="T_robot_from"):
        merge_cameras([[a], [a2]], np.zeros((3, 4, 4)))
    with pytest.raises(ParamsError, match="overlap_threshold"):
        merge_cameras([[a]], overlap_threshold=0)
    with pytest.raises(ParamsError, match="overlap"):
        merge_cameras([[a]], overlap="giou")
    # a sliver inside another camera's box: tiny IoU, but inside the smaller footprint
    sliver = Box3D([5.0, 0.0, 0.0], [0.02, 0.05, 0.1], 0.0, "person", 0.4)
    assert iou_bev(a, sliver) < 0.01
    assert len(merge_cameras([[a], [sliver]])) == 1
    assert len(merge_cameras([[a], [sliver]], overlap="iou", grow=0.0)) == 2


def test_transform_box_against_corners():
    from workbench.geometry import box_corners_3d, transform_points

    T = make_transform(rot_z(-1.1), [1.0, -2.0, 0.5])
    b = Box3D([3.0, 1.0, 0.2], [2.0, 1.0, 0.5], 0.4, "box")
    np.testing.assert_allclose(np.sort(box_corners_3d(transform_box(b, T)), axis=0),
                               np.sort(transform_points(T, box_corners_3d(b)), axis=0),
                               atol=1e-9)


# ------------------------------------------------------------------- generated recordings

MIN_POINTS_GT = 20


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    from workbench.sim import camera_T_cam_lidar, simulate
    from workbench.sim.camera import DEFAULT_CAMERA_OFFSET

    root = tmp_path_factory.mktemp("frustum")
    left = camera_T_cam_lidar(DEFAULT_CAMERA_OFFSET, (0.0, 0.0, 25.0))
    a = simulate(root / "front", 3, 0, camera="plumb_bob", progress=False)
    b = simulate(root / "left", 3, 0, camera="plumb_bob", T_cam_lidar=left, progress=False)
    return a, b


def _ranges():
    from workbench.detect.color import read_color_config

    res = ir.files("workbench") / "resources"
    return read_color_config(res / "sample_color_ranges.yaml", res / "sample_color_labels.yaml")


def _run(path, colour, choose="largest"):
    """Per frame: obstacles, truth, ignore flags and the truth track id of each box."""
    from workbench.io.calibration import read_camera_info
    from workbench.io.recording import Recording
    from workbench.lidar import remove_floor

    rec = Recording.open(path)
    cam = read_camera_info(rec.camera_path)
    T = np.array(rec.meta["camera"]["T_cam_lidar"])
    out = []
    for i in range(len(rec)):
        cloud, entry = rec.cloud(i), rec.gt_entry(i)
        keep, _ = remove_floor(cloud.points, 0.1, seed=0)
        gt, n_pts = rec.ground_truth(i), rec.gt_points(i)
        enough = {b.track_id for b, n in zip(gt, n_pts, strict=True) if n >= MIN_POINTS_GT}
        b2d = [b for b in entry["boxes_2d"] if b["box"] is not None and b["track_id"] in enough]
        d, _ = truth_from_boxes_2d(b2d, rec.meta["classes"])
        a = frustum_association(cloud.select(keep), d, cam, T, color_ranges=colour, choose=choose,
                                image=rec.image(i) if colour is not None else None)
        seen = {b["track_id"] for b in b2d}
        ignore = [b.track_id not in seen for b in gt]
        tids = [b2d[k]["track_id"] for k in a.box_det]
        out.append((a.boxes, gt, ignore, tids, cloud.points))
    return out


def _score(frames):
    evs, err = [], []
    for boxes, gt, ignore, _, _ in frames:
        ev = evaluate_frame(boxes, gt, 0.1, ignore)
        evs.append(ev)
        err += [float(np.linalg.norm(boxes[p].center[:2] - gt[g].center[:2]))
                for p, g, _ in ev.matches]
    return summarize(evs), np.array(err)


@pytest.mark.parametrize("choose", ["largest", "nearest", "most_central"])
@pytest.mark.parametrize("colour", [False, True], ids=["plain", "colour"])
def test_generated_recording_obstacles_match_truth(recordings, colour, choose):
    frames = _run(recordings[0], _ranges() if colour else None, choose)
    s, err = _score(frames)
    print(f"\n{'colour-refined' if colour else 'plain'} {choose}, 3 frames, objects "
          f">= {MIN_POINTS_GT} points: recall {s['recall']:.3f} precision {s['precision']:.3f} "
          f"(tp {s['tp']} fp {s['fp']} fn {s['fn']}), BEV IoU mean {s['mean_iou']:.2f}, centre "
          f"error median {np.median(err):.3f} m max {err.max():.3f} m")
    assert s["tp"] + s["fn"] >= 10
    # plain "nearest" takes the edge of an occluder in front of a far object
    bound = 0.9 if colour else 0.6 if choose == "nearest" else 0.75
    assert s["recall"] >= bound and s["precision"] >= bound
    assert np.median(err) < 0.3
    for boxes, _, _, _, _ in frames:
        assert all(b.frame == "lidar" and b.score == 1.0 for b in boxes)


def test_two_cameras_merge_to_one_obstacle_per_object(recordings):
    colour = _ranges()
    front, left = _run(recordings[0], colour), _run(recordings[1], colour)
    T_robot_lidar = make_transform(rot_z(0.1), [0.4, 0.0, 0.6])
    both_total = evs = 0
    evs = []
    for (bf, gt, ign_f, tf, pf), (bl, _, ign_l, tl, pl) in zip(front, left, strict=True):
        np.testing.assert_array_equal(pf, pl)     # same seed: the same LiDAR frames
        merged = merge_cameras([bf, bl], T_robot_lidar)
        objects = set(tf) | set(tl)
        both = set(tf) & set(tl)
        both_total += len(both)
        assert len(merged) == len(objects)        # one obstacle per object
        gt_robot = [transform_box(b, T_robot_lidar, "robot") for b in gt]
        ignore = [a and b for a, b in zip(ign_f, ign_l, strict=True)]
        ev = evaluate_frame(merged, gt_robot, 0.1, ignore)
        evs.append(ev)
        for p, g, _ in ev.matches:                # seen by both cameras <=> merged from two
            assert merged[p].track_id == (2 if gt[g].track_id in both else 1)
    s = summarize(evs)
    print(f"\ntwo cameras (front, left 25 deg), 3 frames: {both_total} object-frames seen by "
          f"both; merged recall {s['recall']:.3f} precision {s['precision']:.3f} "
          f"(tp {s['tp']} fp {s['fp']} fn {s['fn']})")
    assert both_total >= 3
    assert s["recall"] >= 0.9 and s["precision"] >= 0.9


def test_merged_obstacles_overlap_their_single_camera_boxes(recordings):
    colour = _ranges()
    front, left = _run(recordings[0], colour), _run(recordings[1], colour)
    bf, _, _, tf, _ = front[0]
    bl, _, _, tl, _ = left[0]
    merged = merge_cameras([bf, bl], None, frame="lidar")
    for tid in set(tf) & set(tl):
        a, b = bf[tf.index(tid)], bl[tl.index(tid)]
        m = [x for x in merged if x.track_id == 2 and iou_bev(x, a) > 0 and iou_bev(x, b) > 0]
        assert len(m) == 1


def test_simulated_detector_colour_refinement_drops_background_boxes(recordings):
    """Noisy 2D detections (misses, jitter, false positives): the colour keeps precision.

    Objects the detector missed, or with fewer than 20 LiDAR points, are ignored: this
    scores the association, not the detector.
    """
    from workbench.detect.simulated import DetectorNoise, SimulatedDetector
    from workbench.io.calibration import read_camera_info
    from workbench.io.recording import Recording
    from workbench.lidar import remove_floor

    rec = Recording.open(recordings[0])
    cam = read_camera_info(rec.camera_path)
    T = np.array(rec.meta["camera"]["T_cam_lidar"])
    det = SimulatedDetector(DetectorNoise(fp_rate=2.0), seed=3)
    result = {}
    for name, colour in (("plain", None), ("colour", _ranges())):
        evs, n_fp_dets = [], 0
        for i in range(len(rec)):
            cloud = rec.cloud(i)
            keep, _ = remove_floor(cloud.points, 0.1, seed=0)
            sim = det.recording(rec, i)
            n_fp_dets += int(sim.is_fp.sum())
            boxes = frustum_associate(cloud.select(keep), sim.detections, cam, T,
                                      color_ranges=colour, image=rec.image(i))
            gt, n_pts = rec.ground_truth(i), rec.gt_points(i)
            ignore = [n < MIN_POINTS_GT or not d for n, d in
                      zip(n_pts, sim.detected, strict=True)]
            evs.append(evaluate_frame(boxes, gt, 0.1, ignore))
        result[name] = summarize(evs)
        s = result[name]
        print(f"\nsimulated detector ({n_fp_dets} false-positive 2D boxes), {name}: recall "
              f"{s['recall']:.3f} precision {s['precision']:.3f} (tp {s['tp']} fp {s['fp']} "
              f"fn {s['fn']})")
    assert n_fp_dets >= 3
    assert result["colour"]["fp"] < result["plain"]["fp"]
    assert result["colour"]["recall"] >= 0.8
