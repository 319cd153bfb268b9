"""Tests of the scene generator and simulated LiDARs (workbench.sim).

The checks are independent of the simulator's internals where they can be:
geometry from the written files (points, boxes, scene.json), the room's walls
computed analytically, box overlap with workbench.geometry.iou_bev, line of
sight with a slab test written here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.geometry import iou_bev
from workbench.io.recording import Recording
from workbench.sim import (
    LIDARS,
    Mount,
    Room,
    Scene,
    SceneConfig,
    make_scene,
    scan,
    scan_with_labels,
    simulate,
)

MID70_HALF_ANGLE = 35.2
NOISE = 0.02  # range sigma of the sensors (m)
TOL = 6 * NOISE  # tolerance for a point against a surface


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _local(points: np.ndarray, box) -> np.ndarray:
    """Points in the box's own frame (centre at the origin, x along the box's yaw)."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    d = np.asarray(points, dtype=np.float64) - box.center
    return np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]]


def _ray_hits_box(target: np.ndarray, box, pad: float) -> bool:
    """Does the segment from the sensor origin to ``target`` cross the (padded) box?"""
    o = _local(np.zeros((1, 3)), box)[0]
    e = _local(target[None], box)[0]
    d = e - o
    half = box.size / 2 + pad
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if abs(o[k]) > half[k]:
                return False
            continue
        a, b = (-half[k] - o[k]) / d[k], (half[k] - o[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


@pytest.fixture(scope="module")
def mid70_rec(tmp_path_factory) -> Recording:
    out = tmp_path_factory.mktemp("sim") / "mid70"
    return Recording.open(simulate(out, frames=4, seed=7, lidar="mid70", progress=False))


@pytest.fixture(scope="module")
def hdl64_rec(tmp_path_factory) -> Recording:
    out = tmp_path_factory.mktemp("sim") / "hdl64"
    return Recording.open(simulate(out, frames=1, seed=7, lidar="hdl64", progress=False))


# -- determinism ----------------------------------------------------------------------------


def test_same_seed_gives_identical_files(tmp_path):
    a = simulate(tmp_path / "a", frames=2, seed=11, progress=False)
    b = simulate(tmp_path / "b", frames=2, seed=11, progress=False)
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    assert {"pcl/pcl000000.pcd", "pcl/pcl000001.pcd", "pcl/timestamps.csv", "ground_truth.json",
            "scene.json", "gt/labels000000.npy", "gt/labels000001.npy"} <= set(fa)  # fmt: skip
    for name in fa:
        assert fa[name] == fb[name], name
    c = simulate(tmp_path / "c", frames=2, seed=12, progress=False)
    fc = _files(c)
    assert fc["scene.json"] != fa["scene.json"]
    assert fc["pcl/pcl000000.pcd"] != fa["pcl/pcl000000.pcd"]
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no staging left


def test_different_seeds_give_different_scenes():
    s1, s2 = make_scene(1), make_scene(2)
    assert s1.to_dict() != s2.to_dict()
    assert make_scene(1).to_dict() == s1.to_dict()
    c1 = [o.waypoints[0] for o in s1.objects]
    c2 = [o.waypoints[0] for o in s2.objects]
    assert not np.allclose(c1, c2)


def test_scene_json_round_trip(mid70_rec):
    d = mid70_rec.scene()
    scene = Scene.from_dict(d)
    assert scene.to_dict() == d
    assert d == make_scene(7).to_dict()


def test_a_frame_does_not_depend_on_how_many_frames_are_written(tmp_path):
    one = simulate(tmp_path / "one", frames=1, seed=3, lidar="vlp16", progress=False)
    two = simulate(tmp_path / "two", frames=2, seed=3, lidar="vlp16", progress=False)
    name = "pcl/pcl000000.pcd"
    assert (one / name).read_bytes() == (two / name).read_bytes()


# -- MID-70 -----------------------------------------------------------------------------------


def _angles_deg(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    return np.degrees(np.arccos(np.clip(p[:, 0] / np.linalg.norm(p, axis=1), -1, 1)))


def test_mid70_points_inside_circular_fov(mid70_rec):
    for i in range(len(mid70_rec)):
        cloud = mid70_rec.cloud(i)
        assert list(cloud.fields) == ["intensity", "tag", "line"]
        assert cloud.fields["intensity"].dtype == np.float32
        assert cloud.fields["tag"].dtype == np.uint8 and cloud.fields["line"].dtype == np.uint8
        ang = _angles_deg(cloud.points)
        assert ang.max() <= MID70_HALF_ANGLE + 1e-3
        assert ang.max() > MID70_HALF_ANGLE - 0.5  # the pattern reaches the edge
        inten = cloud.fields["intensity"]
        assert inten.min() >= 0 and inten.max() <= 255 and inten.std() > 1


def _room_hit_count(dirs: np.ndarray, room: Room, mount: Mount) -> int:
    """Rays (sensor frame, mount yaw 0) that end on the floor or a wall of a room without a ceiling."""
    o = np.array(mount.xyz)
    hit = dirs[:, 2] <= 0  # downwards: floor or wall, always
    up = ~hit
    d = dirs[up]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(
            d[:, 0] > 0,
            (room.length - o[0]) / d[:, 0],
            np.where(d[:, 0] < 0, -o[0] / d[:, 0], np.inf),
        )
        ty = np.where(
            d[:, 1] > 0,
            (room.width / 2 - o[1]) / d[:, 1],
            np.where(d[:, 1] < 0, (-room.width / 2 - o[1]) / d[:, 1], np.inf),
        )
    t_wall = np.minimum(tx, ty)
    hit[up] = o[2] + t_wall * d[:, 2] <= room.wall_height
    return int(hit.sum())


def test_mid70_point_count():
    lidar = LIDARS["mid70"]
    closed = make_scene(4)
    assert closed.room.ceiling  # rooms are closed by default
    scene = Scene(
        room=Room(ceiling=False), mount=closed.mount, objects=closed.objects, seed=closed.seed
    )
    rng = np.random.default_rng(0)
    n_closed = len(scan(closed, 0.3, "mid70", rng))
    assert 9_000 <= n_closed <= 10_000  # 100k pts/s * 0.1 s, a few weak returns lost
    # without a ceiling, rays leaving over the walls are lost; compare with the room's geometry
    n_open = len(scan(scene, 0.3, "mid70", rng))
    expected = _room_hit_count(lidar.directions(0.3), scene.room, scene.mount)
    assert abs(n_open - expected) <= 0.1 * expected
    assert n_open < n_closed


def _direction_cells(points: np.ndarray, cell_deg: float = 1.0) -> set[tuple[int, int]]:
    p = np.asarray(points, dtype=np.float64)
    a = _angles_deg(p)
    phi = np.arctan2(p[:, 2], p[:, 1])
    u, v = a * np.cos(phi), a * np.sin(phi)
    return set(
        zip(
            np.floor(u / cell_deg).astype(int).tolist(),
            np.floor(v / cell_deg).astype(int).tolist(),
            strict=True,
        )
    )


def test_mid70_pattern_moves_and_coverage_grows():
    scene = make_scene(4)
    closed = Scene(room=Room(ceiling=True), mount=scene.mount, objects=scene.objects)
    rng = np.random.default_rng(1)
    cells = [_direction_cells(scan(closed, 0.1 * k, "mid70", rng).points) for k in range(10)]
    g = np.arange(-36, 36)
    total = sum(1 for i in g for j in g if np.hypot(i + 0.5, j + 0.5) < MID70_HALF_ANGLE - 1)
    single = len(cells[0]) / total
    union = len(set().union(*cells)) / total
    assert single < 0.6  # one 0.1 s frame leaves gaps, like the real sensor (~20-40 %)
    assert union > 0.9 and union > 1.8 * single
    for a, b in zip(cells, cells[1:], strict=False):
        jaccard = len(a & b) / len(a | b)
        assert jaccard < 0.6  # successive frames look in different directions


# -- spinning ---------------------------------------------------------------------------------


def _elevations_deg(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    return np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))


def test_vlp16_elevations_are_the_16_beams():
    cloud = scan(make_scene(2), 0.0, "vlp16", np.random.default_rng(0))
    beams = np.arange(-15.0, 15.01, 2.0)
    el = _elevations_deg(cloud.points)
    nearest = np.abs(el[:, None] - beams[None]).argmin(axis=1)
    assert np.abs(el - beams[nearest]).max() < 0.01
    assert set(nearest.tolist()) == set(range(16))
    assert cloud.fields["ring"].dtype == np.uint16
    np.testing.assert_array_equal(cloud.fields["ring"], nearest)  # ring 0 = lowest beam
    az = np.degrees(np.arctan2(cloud.points[:, 1], cloud.points[:, 0]))
    assert az.min() < -179 and az.max() > 179  # 360 degrees
    assert 20_000 < len(cloud) <= 16 * 1800


def test_hdl64_has_64_beams_and_about_130k_points(hdl64_rec):
    cloud = hdl64_rec.cloud(0)
    assert list(cloud.fields) == ["intensity", "ring"]
    el = np.sort(_elevations_deg(cloud.points))
    clusters = np.split(el, np.nonzero(np.diff(el) > 0.05)[0] + 1)
    assert len(clusters) == 64
    assert max(c.max() - c.min() for c in clusters) < 0.01  # each beam at one exact angle
    assert abs(clusters[0].mean() + 24.9) < 0.01 and abs(clusters[-1].mean() - 2.0) < 0.01
    # 64 beams x 2083 azimuths = 133,312 rays; all but a few hit the closed-sided room
    assert 125_000 < len(cloud) <= 133_312


# -- ground truth ---------------------------------------------------------------------------------


@pytest.mark.parametrize("rec_name", ["mid70_rec", "hdl64_rec"])
def test_labelled_points_lie_in_their_boxes(rec_name, request):
    rec = request.getfixturevalue(rec_name)
    for i in range(len(rec)):
        cloud, labels, boxes = rec.cloud(i), rec.labels(i), rec.ground_truth(i)
        assert labels.dtype == np.int32 and labels.shape == (len(cloud),)
        counts = dict(zip((b.track_id for b in boxes), rec.gt_points(i), strict=True))
        ids = {b.track_id for b in boxes}
        assert set(np.unique(labels[labels >= 0]).tolist()) <= ids
        for b in boxes:
            pts = cloud.points[labels == b.track_id]
            assert len(pts) == counts[b.track_id]
            if len(pts):
                loc = np.abs(_local(pts, b))
                assert (loc <= b.size / 2 + TOL).all(), (b.label, b.track_id)
        # background points are not inside any box
        bg = cloud.points[labels == -1]
        for b in boxes:
            loc = np.abs(_local(bg, b))
            inside = (loc <= b.size / 2 - TOL).all(axis=1)
            assert not inside.any()


def test_every_object_in_line_of_sight_has_points(hdl64_rec):
    boxes = hdl64_rec.ground_truth(0)
    counts = dict(zip((b.track_id for b in boxes), hdl64_rec.gt_points(0), strict=True))
    checked = 0
    for b in boxes:
        z0, z1 = b.center[2] - b.size[2] / 2, b.center[2] + b.size[2] / 2
        target = np.array([b.center[0], b.center[1], np.clip(0.0, z0 + 0.05, z1 - 0.05)])
        el = np.degrees(np.arctan2(target[2], np.hypot(*target[:2])))
        if not -24.0 < el < 1.8:
            continue
        if any(_ray_hits_box(target, o, 0.15) for o in boxes if o.track_id != b.track_id):
            continue
        checked += 1
        assert counts[b.track_id] > 0, (b.label, b.track_id)
    assert checked >= len(boxes) // 2


def test_objects_inside_view_and_room_without_overlap(mid70_rec):
    meta = mid70_rec.meta
    T = np.array(meta["sensor_pose"]["T_room_lidar"])
    room = mid70_rec.scene()["room"]
    for i in range(len(mid70_rec)):
        boxes = mid70_rec.ground_truth(i)
        assert {b.label for b in boxes} == {"box", "person"}
        for k, a in enumerate(boxes):
            corners = a.corners_bev()
            az = np.degrees(np.arctan2(corners[:, 1], corners[:, 0]))
            assert (corners[:, 0] > 0).all() and (np.abs(az) < MID70_HALF_ANGLE).all()
            room_xy = corners @ T[:2, :2].T + T[:2, 3]
            assert (room_xy[:, 0] > 0).all() and (room_xy[:, 0] < room["length"]).all()
            assert (np.abs(room_xy[:, 1]) < room["width"] / 2).all()
            bottom = a.center[2] - a.size[2] / 2
            assert abs(bottom + meta["sensor_pose"]["xyz"][2]) < 1e-9  # stands on the floor
            for b in boxes[k + 1 :]:
                assert iou_bev(a, b) == 0.0, (a.track_id, b.track_id)


def test_people_move_at_their_speed_and_face_their_heading(tmp_path):
    rate = 10.0
    rec = Recording.open(
        simulate(tmp_path / "walk", frames=8, seed=5, lidar="mid70", rate_hz=rate, progress=False)
    )
    speeds = {o["track_id"]: o["speed"] for o in rec.scene()["objects"]}
    labels = {o["track_id"]: o["label"] for o in rec.scene()["objects"]}
    tracks: dict[int, list] = {}
    for i in range(len(rec)):
        for b in rec.ground_truth(i):
            tracks.setdefault(b.track_id, []).append(b)
    straight = 0
    for tid, bs in tracks.items():
        c = np.array([b.center for b in bs])
        step = np.linalg.norm(np.diff(c, axis=0), axis=1)
        if labels[tid] == "box":
            assert np.all(step == 0) and len({b.yaw for b in bs}) == 1
            continue
        v = speeds[tid]
        assert 0.5 <= v <= 1.5
        assert (step <= v / rate + 1e-9).all()  # never faster than the speed (corners cut)
        on_segment = np.abs(step - v / rate) < 1e-9
        assert on_segment.mean() >= 0.5
        d = np.diff(c, axis=0)[on_segment]
        heading = np.arctan2(d[:, 1], d[:, 0])
        yaw = np.array([b.yaw for b in bs[1:]])[on_segment]
        assert np.abs(np.angle(np.exp(1j * (heading - yaw)))).max() < 1e-6
        straight += int(on_segment.sum())
    assert straight > 0


def test_floor_points_are_at_minus_mount_height(mid70_rec):
    meta = mid70_rec.meta
    T = np.array(meta["sensor_pose"]["T_room_lidar"])
    height = meta["sensor_pose"]["xyz"][2]
    room = mid70_rec.scene()["room"]
    cloud, labels = mid70_rec.cloud(0), mid70_rec.labels(0)
    p = cloud.points[labels == -1].astype(np.float64)
    xy = p[:, :2] @ T[:2, :2].T + T[:2, 3]
    interior = (
        (xy[:, 0] > 0.3)
        & (xy[:, 0] < room["length"] - 0.3)
        & (np.abs(xy[:, 1]) < room["width"] / 2 - 0.3)
    )
    below_ceiling = p[:, 2] < room["wall_height"] - height - 0.3
    interior &= below_ceiling
    assert interior.sum() > 1000
    assert np.abs(p[interior, 2] + height).max() < TOL  # inside the walls, below it: the floor


def test_custom_mount_pose():
    mount = Mount(xyz=(12.0, -7.0, 1.0), yaw=np.pi / 2)  # near the -y wall, looking across
    cfg = SceneConfig(mount=mount, n_boxes=3, n_persons=1, max_distance=14.0)
    scene = make_scene(0, cfg)
    cloud, labels = scan_with_labels(scene, 0.0, "mid70", np.random.default_rng(0))
    p = cloud.points
    room_x, room_y = 12.0 - p[:, 1], -7.0 + p[:, 0]  # yaw 90 deg: sensor x = room y
    interior = (room_x > 0.3) & (room_x < 23.7) & (np.abs(room_y) < 7.7)
    floor = p[(labels == -1) & interior & (p[:, 2] < 3.0 - 1.0 - 0.3)]  # below the ceiling
    assert len(floor) > 100 and np.abs(floor[:, 2] + 1.0).max() < TOL
    # the far wall (room y = +8) is 15 m ahead along the sensor's x axis
    far = cloud.points[(labels == -1) & (cloud.points[:, 2] > -0.9)]
    assert abs(far[:, 0].max() - 15.0) < TOL
    for b in scene.boxes(0.0):
        pts = cloud.points[labels == b.track_id]
        if len(pts):
            assert (np.abs(_local(pts, b)) <= b.size / 2 + TOL).all()


def test_scan_matches_scan_with_labels_and_spec_fields():
    scene = make_scene(0)
    c1 = scan(scene, 0.5, "vlp16", np.random.default_rng(3))
    c2, lab = scan_with_labels(scene, 0.5, "vlp16", np.random.default_rng(3))
    np.testing.assert_array_equal(c1.points, c2.points)
    assert c1.frame == "lidar" and c1.points.dtype == np.float32 and len(lab) == len(c1)


def test_too_many_objects_is_a_clear_error():
    with pytest.raises(WorkbenchError, match="could not place"):
        make_scene(0, SceneConfig(n_boxes=200))


def test_unknown_lidar_is_a_clear_error(tmp_path):
    with pytest.raises(WorkbenchError, match="unknown lidar"):
        simulate(tmp_path / "x", frames=1, seed=0, lidar="ouster", progress=False)
    assert not (tmp_path / "x").exists()


def test_cli_sim_writes_and_summarises(tmp_path, capsys):
    from workbench.cli import main

    out = tmp_path / "cli"
    args = ["sim", "--frames", "2", "--seed", "1", "--lidar", "vlp16", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 vlp16 frames" in text and "points per frame" in text and "objects" in text
    gt = json.loads((out / "ground_truth.json").read_text())
    assert gt["lidar"] == "vlp16" and len(gt["frames"]) == 2
    # a second run into the same folder refuses, with one line and exit code 2
    assert main(["sim", "--frames", "1", "--out", str(out), "--quiet"]) == 2
    assert "use --overwrite" in capsys.readouterr().err
    assert len(list((out / "pcl").glob("*.pcd"))) == 2


def test_cli_no_ceiling_opens_the_room(tmp_path, capsys):
    from workbench.cli import main

    for name, extra in (("closed", []), ("open", ["--no-ceiling"])):
        args = ["sim", "--frames", "1", "--seed", "2", "--quiet", "--out", str(tmp_path / name)]
        assert main(args + extra) == 0
    closed = Recording.open(tmp_path / "closed")
    opened = Recording.open(tmp_path / "open")
    assert closed.scene()["room"]["ceiling"] and not opened.scene()["room"]["ceiling"]
    # a closed room returns (nearly) every one of the 10k rays; the open one loses those
    # that leave over the walls, all of them upward
    assert len(closed.cloud(0)) > 9000 > len(opened.cloud(0))
    top = 3.0 - 0.6  # wall top / ceiling height in the sensor frame (mounted 0.6 m up)
    p = closed.cloud(0).points
    inside = (p[:, 0] < 23.5 - 0.3) & (np.abs(p[:, 1]) < 8.0 - 0.3)
    assert (inside & (np.abs(p[:, 2] - top) < 0.1)).sum() > 1000  # the ceiling
    assert (opened.cloud(0).points[:, 2] < top + 0.1).all()  # nothing above the walls
