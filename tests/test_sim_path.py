"""The sensor driving along a path, the room's nav2 map, and write_nav2_map.

Independent references: the path's poses computed by hand from its waypoints; the room's
own geometry (walls at x = 0, x = L, y = +-W/2, floor z = 0, ceiling z = H; crate boxes of
scene.json) that every background point must lie on once moved to the map frame with the
written pose; nav2 map_saver's pixel rules (map_io.cpp, written out by hand); OpenCV's
PGM/PNG reader.
"""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest

from workbench.cli import main
from workbench.errors import DataMissingError, WorkbenchError
from workbench.geometry import transform_points
from workbench.io.maps import OccupancyMap, map_image, read_nav2_map, write_nav2_map
from workbench.io.poses import read_poses
from workbench.io.recording import Recording
from workbench.sim import Scene, SceneObject, simulate
from workbench.sim.path import SensorPath, check_path_clear, parse_waypoints, room_map
from workbench.sim.scene import Room, SceneConfig, make_scene

RATE = 10.0
FRAMES = 8


# -- write_nav2_map -----------------------------------------------------------------------

CELLS = np.array([[0, 19, 20, 21, 64], [65, 100, -1, 50, 1]], dtype=np.int8)


def test_map_saver_pixels_by_hand():
    g = OccupancyMap(CELLS, 0.1, [0.0, 0.0, 0.0], occupied_thresh=0.65, free_thresh=0.196)
    # free = rint(19.6) = 20, occupied = rint(65.0) = 65; the image's top row is data's last
    assert map_image(g, "trinary").tolist() == [[0, 0, 205, 205, 254],
                                                 [254, 254, 254, 205, 205]]
    assert map_image(g, "raw").tolist() == [[65, 100, 255, 50, 1], [0, 19, 20, 21, 64]]
    sc = map_image(g, "scale")
    assert sc[..., 1].tolist() == [[255, 255, 0, 255, 255], [255] * 5]
    assert sc[0, :2, 0].tolist() == [round(0.35 * 255), 0]


@pytest.mark.parametrize("mode", ["trinary", "raw", "scale"])
def test_write_then_read_back(tmp_path, mode):
    g = OccupancyMap(CELLS, 0.05, [-3.25, 1.5, 0.0], occupied_thresh=0.65, free_thresh=0.196)
    path = write_nav2_map(tmp_path / "room.yaml", g, mode=mode)
    img_name = "room.png" if mode == "scale" else "room.pgm"
    assert (tmp_path / img_name).is_file()
    back = read_nav2_map(path)
    assert back.resolution == 0.05 and back.origin.tolist() == [-3.25, 1.5, 0.0]
    assert back.mode == mode
    want = {
        # trinary: in-between cells are written unknown (205) as map_saver does
        "trinary": [[0, 0, 0, -1, -1], [100, 100, -1, -1, 0]],
        "raw": CELLS.tolist(),
    }
    if mode == "scale":
        # scale: occ = cell/100 (to 1/255), then nav2's (occ - free) / (occ_t - free) * 100
        occ = np.where(CELLS < 0, np.nan, np.rint((100 - CELLS.astype(float)) / 100 * 255))
        occ = 1 - occ / 255
        exp = np.where(occ > 0.65, 100, np.where(occ < 0.196, 0,
                                                 np.rint((occ - 0.196) / (0.65 - 0.196) * 100)))
        exp = np.where(np.isnan(occ), -1, exp)
        assert back.data.tolist() == exp.astype(int).tolist()
    else:
        assert back.data.tolist() == want[mode]
    if mode != "scale":  # OpenCV reads the same pixels
        img = cv2.imread(str(tmp_path / img_name), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(img, map_image(g, mode))


def test_write_refuses_what_would_not_read_back(tmp_path):
    g = OccupancyMap(CELLS, 0.05, [0.0, 0.0, 0.0], free_thresh=0.25)
    with pytest.raises(WorkbenchError, match="free_thresh 0.25 .* would not read back"):
        write_nav2_map(tmp_path / "m.yaml", g)
    g = OccupancyMap(CELLS, 0.05, [0.0, 0.0, 0.0])
    with pytest.raises(WorkbenchError, match="'scale' needs an image with alpha"):
        write_nav2_map(tmp_path / "m.yaml", g, mode="scale", image="m.pgm")
    with pytest.raises(WorkbenchError, match="expected a .pgm or .png"):
        write_nav2_map(tmp_path / "m.yaml", g, image="m.bmp")
    with pytest.raises(WorkbenchError, match="file name beside"):
        write_nav2_map(tmp_path / "m.yaml", g, image="../m.pgm")
    assert not list(tmp_path.iterdir())  # nothing half-written


# -- the path -------------------------------------------------------------------------------

def test_path_poses_by_hand():
    p = SensorPath(((1.0, 0.0), (3.0, 0.0), (3.0, -2.0)), speed=0.5, z=0.7)
    assert p.length == 4.0 and p.duration == 8.0
    m = p.mount(2.0)
    assert m.xyz == (2.0, 0.0, 0.7) and m.yaw == 0.0
    m = p.mount(6.0)
    assert np.allclose(m.xyz, (3.0, -1.0, 0.7)) and math.isclose(m.yaw, -math.pi / 2)
    assert p.mount(99.0).xyz == (3.0, -2.0, 0.7)  # stands at the end
    assert p.mount(-1.0).xyz == (1.0, 0.0, 0.7)
    T = p.T_map_lidar(6.0)
    assert np.allclose(T[:3, 3], [3.0, -1.0, 0.7]) and np.allclose(T[:3, 0], [0, -1, 0])
    f = SensorPath(((1.0, 0.0), (1.0, 2.0)), heading="fixed", yaw=0.25)
    assert f.mount(1.0).yaw == 0.25
    assert SensorPath.from_dict(json.loads(json.dumps(p.to_dict()))) == p


@pytest.mark.parametrize("kwargs, match", [
    ({"waypoints": ((0, 0),)}, "at least 2"),
    ({"waypoints": ((0, 0), (0, 0))}, "coincide"),
    ({"waypoints": ((0, 0), (1, 0)), "speed": 0}, "speed"),
    ({"waypoints": ((0, 0), (1, 0)), "heading": "north"}, "heading"),
    ({"waypoints": ((0, 0), (float("nan"), 0))}, "finite"),
])
def test_bad_paths(kwargs, match):
    with pytest.raises(WorkbenchError, match=match):
        SensorPath(**kwargs)


def test_parse_waypoints():
    assert parse_waypoints("0.5,0; 2.5,-1;") == ((0.5, 0.0), (2.5, -1.0))
    for bad, match in (("1,2", "at least 2"), ("1,2;3", "waypoint 2 '3'"),
                       ("1,2;a,b", "waypoint 2"), ("1,2;inf,0", "not finite")):
        with pytest.raises(WorkbenchError, match=match):
            parse_waypoints(bad)


def _crate_scene() -> Scene:
    crate = SceneObject(track_id=0, label="box", size=(1.0, 0.6, 0.8),
                        waypoints=((5.0, 1.0),), yaw=math.pi / 6)
    person = SceneObject(track_id=1, label="person", size=(0.3, 0.5, 1.7), shape="capsule",
                         waypoints=((6.0, -2.0), (8.0, -2.0), (8.0, -4.0)), speed=1.0)
    return Scene(room=Room(length=12.0, width=10.0), objects=(crate, person))


def test_path_clearance():
    scene = _crate_scene()
    check_path_clear(SensorPath(((1.0, 0.0), (4.0, 0.0))), scene)
    with pytest.raises(WorkbenchError, match="from crate 0"):
        check_path_clear(SensorPath(((1.0, 1.0), (6.0, 1.0))), scene)
    with pytest.raises(WorkbenchError, match="inside the room"):
        check_path_clear(SensorPath(((1.0, 0.0), (1.0, 4.9))), scene)
    # people are not obstacles of the path
    check_path_clear(SensorPath(((7.0, 0.0), (7.0, -3.5))), scene)


def test_room_map_cells():
    scene = _crate_scene()
    m = room_map(scene, resolution=0.05, margin=1.0)
    assert m.origin.tolist() == [-1.0, -6.0, 0.0]
    assert (m.width, m.height) == (280, 240)
    v = m.values_at
    # free floor, walls (the cell each face passes through, its inner neighbour, 0.1 m behind)
    assert v([[3.0, 0.0], [0.08, 0.0], [11.92, 4.0]]).tolist() == [0, 0, 0]
    assert v([[0.01, 0.0], [0.04, 2.0], [-0.07, 0.0], [12.02, 0.0], [3.0, 4.99],
              [3.0, -5.04]]).tolist() == [100] * 6
    # unknown outside
    assert v([[-0.5, 0.0], [3.0, 5.5], [13.0, 0.0], [-5.0, 0.0]]).tolist() == [-1, -1, -1, -1]
    # the crate (rotated 30 degrees): its corners are covered, a point 0.2 m off its side is not
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    corners = np.array([[0.5, 0.3], [-0.5, 0.3], [-0.5, -0.3], [0.5, -0.3]]) * 0.98
    world = corners @ np.array([[c, s], [-s, c]]) + [5.0, 1.0]
    assert (v(world) == 100).all()
    off = np.array([[0.0, 0.5]]) @ np.array([[c, s], [-s, c]]) + [5.0, 1.0]
    assert v(off).tolist() == [0]
    # the walking person is not on the map; without furniture the crate is not either
    assert v([[6.0, -2.0]]).tolist() == [0]
    assert room_map(scene, furniture=False).values_at([[5.0, 1.0]]).tolist() == [0]


# -- a simulated recording along a path -----------------------------------------------------

PATH = SensorPath(((0.5, -0.5), (1.5, -0.5), (2.0, 0.5)), speed=1.5, z=0.6)


@pytest.fixture(scope="module")
def moving(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "rec"
    simulate(out, frames=FRAMES, seed=3, rate_hz=RATE, path=PATH, progress=False)
    return Recording.open(out)


def _hand_pose(t: float) -> tuple[np.ndarray, float]:
    s = min(1.5 * t, 1.0 + math.hypot(0.5, 1.0))
    if s <= 1.0:
        return np.array([0.5 + s, -0.5, 0.6]), 0.0
    u = (s - 1.0) / math.hypot(0.5, 1.0)
    return np.array([1.5 + 0.5 * u, -0.5 + u, 0.6]), math.atan2(1.0, 0.5)


def test_poses_file_holds_the_true_path(moving):
    poses = moving.poses
    assert poses is not None and len(poses) == FRAMES
    assert poses.stamps == moving.timestamps
    assert read_poses(moving.root / "poses.csv").stamps == moving.timestamps
    for k in range(FRAMES):
        xyz, yaw = _hand_pose(k / RATE)
        T = poses.T_map_lidar[k]
        assert np.allclose(T[:3, 3], xyz, atol=1e-12)
        assert math.isclose(math.atan2(T[1, 0], T[0, 0]), yaw, abs_tol=1e-12)
    # the sensor turned: frames after the corner face up the second segment
    assert poses.xyz[-1, 1] > -0.5


def test_clouds_sit_on_the_room_in_the_map_frame(moving):
    """Every background point, moved with its frame's written pose, lies on a room surface."""
    room = Room(**moving.scene()["room"])
    P = moving.poses.lookup(moving.timestamps)
    tol = 0.1  # range noise is ~2 cm at most a few sigma; the floor is hit at a slant
    for k in range(FRAMES):
        pm = transform_points(P[k], moving.cloud(k).points.astype(np.float64))
        bg = pm[moving.labels(k) < 0]
        d = np.min(np.abs(np.c_[bg[:, 2], bg[:, 2] - room.wall_height, bg[:, 0],
                                bg[:, 0] - room.length, np.abs(bg[:, 1]) - room.width / 2]),
                   axis=1)
        assert np.quantile(d, 0.999) < tol, k
    # a wrong pose (the start pose for the last frame) puts the wall points off the walls
    pm = transform_points(P[0], moving.cloud(FRAMES - 1).points.astype(np.float64))
    bg = pm[moving.labels(FRAMES - 1) < 0]
    bg = bg[(bg[:, 2] > 0.2) & (bg[:, 2] < room.wall_height - 0.2)]
    d = np.min(np.abs(np.c_[bg[:, 0], bg[:, 0] - room.length, np.abs(bg[:, 1]) - room.width / 2]),
               axis=1)
    assert len(bg) > 500 and np.quantile(d, 0.5) > tol


def test_truth_boxes_in_both_frames(moving):
    scene = moving.scene()
    crates = {o["track_id"]: o for o in scene["objects"] if o["speed"] == 0}
    P = moving.poses.T_map_lidar
    for k in (0, FRAMES - 1):
        lidar = moving.ground_truth(k)
        mapped = moving.ground_truth(k, frame="map")
        raw = moving.gt_entry(k)["boxes_map"]
        assert [b.track_id for b in lidar] == [b.track_id for b in mapped]
        for bl, bm, d in zip(lidar, mapped, raw, strict=True):
            assert bm.frame == "map" and bl.frame == "lidar"
            assert np.allclose(P[k, :3, :3] @ bl.center + P[k, :3, 3], bm.center, atol=1e-9)
            dyaw = math.atan2(P[k, 1, 0], P[k, 0, 0])
            assert math.isclose(math.cos(bl.yaw + dyaw - bm.yaw), 1.0, abs_tol=1e-9)
            assert d["on_map"] == (bm.track_id in crates)
            if bm.track_id in crates:  # a crate stays where scene.json puts it
                assert np.allclose(bm.center[:2], crates[bm.track_id]["waypoints"][0])
        assert moving.gt_points(k) == [d["n_points"] for d in raw]


def test_written_map_matches_the_clouds(moving):
    assert moving.map_path == moving.root / "map" / "map.yaml"
    m = read_nav2_map(moving.map_path)
    assert moving.meta["map"]["yaml"] == "map/map.yaml" and moving.meta["map"]["furniture"]
    P = moving.poses.T_map_lidar
    scene = moving.scene()
    crates = {o["track_id"] for o in scene["objects"] if o["speed"] == 0}
    people = {o["track_id"] for o in scene["objects"] if o["speed"] > 0}
    room = Room(**scene["room"])
    from scipy.ndimage import maximum_filter

    near = m.__class__(np.where(maximum_filter(m.data == 100, size=3), 100, 0), m.resolution,
                       m.origin)  # one cell around the occupied ones: the range noise
    walls, crate_v, person_v, crate_near = [], [], [], []
    for k in range(FRAMES):
        pm = transform_points(P[k], moving.cloud(k).points.astype(np.float64))
        lab = moving.labels(k)
        v = m.values_at(pm[:, :2])
        on_wall = (lab < 0) & (pm[:, 2] > 0.2) & (pm[:, 2] < room.wall_height - 0.2)
        walls.append(v[on_wall])
        crate_v.append(v[np.isin(lab, list(crates))])
        crate_near.append(near.values_at(pm[np.isin(lab, list(crates)), :2]))
        person_v.append(v[np.isin(lab, list(people))])
    walls, crate_v, person_v, crate_near = map(np.concatenate,
                                               (walls, crate_v, person_v, crate_near))
    assert len(walls) > 1000 and np.mean(walls == 100) > 0.99
    assert len(crate_v) > 100 and np.mean(crate_v == 100) > 0.9
    assert np.mean(crate_near == 100) > 0.999
    assert len(person_v) > 100 and np.mean(person_v == 0) > 0.99


def test_a_recording_without_a_path_has_no_poses(tmp_path):
    out = simulate(tmp_path / "still", frames=1, seed=0, progress=False)
    rec = Recording.open(out)
    assert rec.poses is None and rec.map_path is None
    assert "boxes_map" not in rec.gt_entry(0)
    with pytest.raises(DataMissingError, match="no boxes_map"):
        rec.ground_truth(0, frame="map")
    with pytest.raises(WorkbenchError, match="'lidar' or 'map'"):
        rec.ground_truth(0, frame="room")


def test_path_into_a_crate_is_refused(tmp_path):
    scene = _crate_scene()
    with pytest.raises(WorkbenchError, match="from crate 0"):
        simulate(tmp_path / "x", frames=1, seed=0, scene=scene, progress=False,
                 path=SensorPath(((1.0, 1.0), (6.0, 1.0))))
    assert not (tmp_path / "x").exists()


DRIVE = "1,0;3,1.2;5,-1.2;7,1.2;9,-1.2;11,0"  # the weave of a calibration drive


def _gap_to_crates(scene: Scene, path: SensorPath) -> float:
    """Smallest distance (m) from the path (sampled every 1 cm) to a static crate's footprint,
    by OpenCV's signed distance to the footprint polygon (its four turned corners)."""
    wps = np.array(path.waypoints)
    pts = np.concatenate([np.linspace(a, b, int(np.hypot(*(b - a)) / 0.01) + 2)
                          for a, b in zip(wps[:-1], wps[1:], strict=True)])
    gaps = []
    for o in scene.objects:
        if o.moving:
            continue
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        dx, dy = o.size[0] / 2, o.size[1] / 2
        corners = np.array([[dx, dy], [-dx, dy], [-dx, -dy], [dx, -dy]]) @ np.array(
            [[c, -s], [s, c]]).T + o.waypoints[0]
        poly = corners.astype(np.float32).reshape(-1, 1, 2)
        gaps += [-cv2.pointPolygonTest(poly, (float(x), float(y)), True) for x, y in pts]
    return float(min(gaps))


def test_crates_make_way_for_the_path(tmp_path):
    """A seed whose crates stand on the path is placed again with the crates clear of it; a
    seed whose scene the path already passes is written exactly as before."""
    path = SensorPath(parse_waypoints(DRIVE), speed=0.6, heading="fixed")
    blocked = clear = None
    for seed in range(12):
        gap = _gap_to_crates(make_scene(seed, SceneConfig(mount=path.mount(0.0))), path)
        if gap < 0.3 and blocked is None:
            blocked = seed
        if gap > 0.3 and clear is None:
            clear = seed
    assert blocked is not None and clear is not None
    for seed in (blocked, clear):
        out = simulate(tmp_path / str(seed), frames=1, seed=seed, path=path, progress=False)
        written = Scene.from_dict(Recording.open(out).scene())
        assert _gap_to_crates(written, path) >= 0.3 - 1e-6
        if seed == clear:
            assert written == make_scene(seed, SceneConfig(mount=path.mount(0.0)))
    # a path the walls refuse is still refused, naming the wall
    with pytest.raises(WorkbenchError, match="inside the room"):
        simulate(tmp_path / "wall", frames=1, seed=blocked, progress=False,
                 path=SensorPath(((1.0, 0.0), (30.0, 0.0))))
    assert not (tmp_path / "wall").exists()


def test_cli_sim_path(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["sim", "--frames", "3", "--path", "forward", "--speed", "1.0",
                 "--no-map-furniture", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "poses.csv" in text and "map.yaml" in text
    rec = Recording.open(out)
    assert np.allclose(rec.poses.xyz[:, 0], [0.5, 0.6, 0.7])
    assert rec.meta["map"]["furniture"] is False
    for argv, match in ((["--path", "1,0;q"], "waypoint 2"), (["--speed", "2"], "--speed needs"),
                        (["--path", "forward", "--road"], "cannot be combined"),
                        (["--path", "0.5,0;40,0"], "inside the room")):
        assert main(["sim", "--frames", "1", "--quiet", "--out", str(tmp_path / "bad"),
                     *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and re.search(match, err[0]), err
