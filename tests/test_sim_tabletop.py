"""The tabletop scene generator: frames, geometry, noise, truth, pick lists and files.

Reference values come from the scene's own construction (the table height, the objects'
solids and poses), from the seed project's YAML files (pick lists, drop boxes), from
OpenCV (bounding rectangles, PNG decoding) and from PCL (pcl_convert_pcd_ascii_binary).
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from workbench.errors import DataMissingError, WorkbenchError
from workbench.sim.tabletop import (
    MIN_GAP,
    OBJECT_NAMES,
    OBJECTS,
    PLACE_REGION,
    TABLE_TOP_Z,
    capture_views,
    dropbox_yaml,
    make_tabletop_scene,
    pick_list,
    pick_list_yaml,
    read_tabletop_scene,
    tabletop_camera,
    write_tabletop_scene,
)

# the seed project's pr2_robot/config/pick_list_{1,2,3}.yaml and dropbox.yaml, as published
SEED_PICK_LISTS = {
    1: [("biscuits", "green"), ("soap", "green"), ("soap2", "red")],
    2: [("biscuits", "green"), ("soap", "green"), ("book", "red"), ("soap2", "red"),
        ("glue", "red")],
    3: [("sticky_notes", "red"), ("book", "red"), ("snacks", "green"), ("biscuits", "green"),
        ("eraser", "red"), ("soap2", "green"), ("soap", "green"), ("glue", "red")],
}
SEED_DROPBOX = {"dropbox": [{"name": "left", "group": "red", "position": [0, 0.71, 0.605]},
                            {"name": "right", "group": "green", "position": [0, -0.71, 0.605]}]}


@pytest.fixture(scope="module")
def scene():
    return make_tabletop_scene(0, pick_list=3)


@pytest.fixture(scope="module")
def folder(scene, tmp_path_factory):
    return write_tabletop_scene(scene, tmp_path_factory.mktemp("tabletop") / "scene")


def _unpack_bgr(rgb: np.ndarray) -> np.ndarray:
    rgb = rgb.astype(np.uint32)
    return np.stack([rgb & 255, (rgb >> 8) & 255, (rgb >> 16) & 255], axis=1).astype(np.uint8)


def test_scene_layout(scene):
    cam = scene.camera
    assert (cam.width, cam.height) == (640, 480)
    assert scene.image.shape == (480, 640, 3) and scene.image.dtype == np.uint8
    assert scene.depth.shape == (480, 640) and scene.depth.dtype == np.uint16
    c = scene.cloud
    assert (c.width, c.height, c.frame) == (640, 480, "world")
    assert c.points.dtype == np.float32 and c.fields["rgb"].dtype == np.uint32
    assert scene.truth.instance.shape == (480, 640)
    assert scene.truth.point_ids.shape == (640 * 480,)
    assert scene.truth.labels == [n for n, _ in SEED_PICK_LISTS[3]]
    # the camera looks down at the table: every pixel has a return (table or floor)
    assert (scene.depth > 0).mean() > 0.99
    # the PCD viewpoint is the camera's pose (position; orientation of T_world_cam)
    assert np.allclose(c.viewpoint[:3], scene.T_world_cam[:3, 3])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_pick_list_scenes(n):
    s = make_tabletop_scene(5, pick_list=n)
    assert s.truth.labels == [name for name, _ in SEED_PICK_LISTS[n]]
    assert s.test_scene_num == n
    assert [(o["name"], o["group"]) for o in s.pick_list] == SEED_PICK_LISTS[n]


def test_seeded(scene):
    again = make_tabletop_scene(0, pick_list=3)
    assert np.array_equal(again.image, scene.image)
    assert np.array_equal(again.depth, scene.depth)
    other = make_tabletop_scene(1, pick_list=3)
    assert not np.allclose(other.truth.objects[0].T_world_object,
                           scene.truth.objects[0].T_world_object)


def test_cloud_is_the_depth_image_back_projected(scene):
    """Pinhole formula x = (u - cx) z / fx, y = (v - cy) z / fy, then T_world_cam."""
    cam = scene.camera
    assert not np.any(cam.D)
    v, u = np.mgrid[0:480, 0:640]
    z = scene.depth.astype(np.float64) / 1000.0
    p_cam = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], -1).reshape(-1, 3)
    p_world = p_cam @ scene.T_world_cam[:3, :3].T + scene.T_world_cam[:3, 3]
    valid = scene.depth.reshape(-1) > 0
    assert np.allclose(scene.cloud.points[valid], p_world[valid], atol=2e-6)
    assert np.isnan(scene.cloud.points[~valid]).all()
    # the colour of each point is the image's pixel
    assert np.array_equal(_unpack_bgr(scene.cloud.fields["rgb"]), scene.image.reshape(-1, 3))


def test_table_plane_and_depth_noise(scene):
    """Table points lie at TABLE_TOP_Z with the Kinect model's axial noise."""
    pts = scene.cloud.points.astype(np.float64)
    ids = scene.truth.point_ids
    z_cam = scene.depth.reshape(-1) / 1000.0
    on_top = (ids == -1) & (np.abs(pts[:, 2] - TABLE_TOP_Z) < 0.02)
    on_top &= (pts[:, 0] > 0.4) & (pts[:, 0] < 1.0) & (np.abs(pts[:, 1]) < 0.5)
    assert on_top.sum() > 50_000
    dz = pts[on_top, 2] - TABLE_TOP_Z
    assert abs(np.median(dz)) < 3e-4
    # axial noise sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 along the ray; its vertical part is
    # sigma * |d_z| / d_cam_z (plus the 1 mm quantisation, sd 0.29 mm, scaled the same way)
    ray = pts[on_top] - scene.T_world_cam[:3, 3]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    cos_axis = ray @ scene.T_world_cam[:3, 2]
    zc = z_cam[on_top]
    sigma = np.hypot(0.0012 + 0.0019 * (zc - 0.4) ** 2, 0.001 / np.sqrt(12))
    scaled = dz / (sigma * np.abs(ray[:, 2]) / cos_axis)
    assert 0.9 < np.std(scaled) < 1.1


def test_objects_on_the_table_apart_and_in_the_passthrough(scene):
    (x0, x1), (y0, y1) = PLACE_REGION
    rims = []
    for o in scene.truth.objects:
        obj = OBJECTS[o.name]
        c = o.center
        assert x0 <= c[0] <= x1 and y0 <= c[1] <= y1
        assert c[2] - o.size[2] / 2 == pytest.approx(TABLE_TOP_Z)
        assert np.allclose(o.T_world_object[:3, 2], [0, 0, 1])  # upright
        # footprint boundary sampled every 0.5 mm (the true rectangle or circle)
        if obj.shape == "box":
            hx, hy = obj.size[0] / 2, obj.size[1] / 2
            s = np.linspace(-1, 1, 400)
            loc = np.vstack([np.c_[s * hx, np.full_like(s, hy)], np.c_[s * hx, np.full_like(s, -hy)],
                             np.c_[np.full_like(s, hx), s * hy], np.c_[np.full_like(s, -hx), s * hy]])
        else:
            a = np.linspace(0, 2 * np.pi, 800, endpoint=False)
            loc = obj.size[0] / 2 * np.c_[np.cos(a), np.sin(a)]
        R = o.T_world_object[:2, :2]
        rims.append(loc @ R.T + c[:2])
    for i in range(len(rims)):
        for j in range(i + 1, len(rims)):
            d = np.linalg.norm(rims[i][:, None] - rims[j][None], axis=2).min()
            assert d >= MIN_GAP - 1e-3, (scene.truth.objects[i].name, scene.truth.objects[j].name)
    # inside the seed's passthrough limits (z 0.61-1.2, y -0.55-0.5)
    for o in scene.truth.objects:
        m = scene.truth.point_ids == o.instance_id
        p = scene.cloud.points[m]
        assert (p[:, 2] > 0.61).mean() > 0.9 and (p[:, 2] < 1.2).all()
        assert (p[:, 1] > -0.55).all() and (p[:, 1] < 0.5).all()


def test_object_points_lie_on_their_solids(scene):
    for o in scene.truth.objects:
        obj = OBJECTS[o.name]
        m = scene.truth.point_ids == o.instance_id
        assert m.sum() == o.n_pixels > 1000
        p = scene.cloud.points[m].astype(np.float64)
        T = o.T_world_object
        q = (p - T[:3, 3]) @ T[:3, :3]  # object frame
        h = np.asarray(obj.size) / 2
        if obj.shape == "box":
            inside = np.all(np.abs(q) <= h + 0.006, axis=1)
            # distance to the surface: the largest normalised coordinate reaches the face
            gap = np.min(h - np.abs(q), axis=1)
        else:
            r = np.hypot(q[:, 0], q[:, 1])
            inside = (r <= h[0] + 0.006) & (np.abs(q[:, 2]) <= h[2] + 0.006)
            gap = np.minimum(h[0] - r, h[2] - np.abs(q[:, 2]))
        assert inside.mean() > 0.995, o.name
        assert np.median(np.abs(gap)) < 0.002, o.name


def test_masks_and_2d_boxes(scene):
    for o in scene.truth.objects:
        mask = scene.truth.mask(o.name)
        assert mask.sum() == o.n_pixels
        x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
        assert o.box_2d == [x, y, x + w - 1, y + h - 1]
    with pytest.raises(WorkbenchError, match="no object 'mug'"):
        scene.truth.mask("mug")


def test_surface_centroid_of_boxes_from_their_faces(scene):
    """Box faces turned to the camera: their centres weighted by their areas."""
    eye = scene.T_world_cam[:3, 3]
    for o in scene.truth.objects:
        obj = OBJECTS[o.name]
        if obj.shape != "box":
            continue
        R, c, s = o.T_world_object[:3, :3], o.center, np.asarray(obj.size)
        num, den = np.zeros(3), 0.0
        for ax in range(3):
            area = np.prod(np.delete(s, ax))
            for sign in (1.0, -1.0):
                n = sign * R[:, ax]
                fc = c + n * s[ax] / 2
                if np.dot(eye - fc, n) > 0:
                    num += area * fc
                    den += area
        assert o.visible_area == pytest.approx(den)
        assert np.allclose(o.surface_centroid, num / den, atol=1e-9)


def test_visible_centroid_is_the_mean_under_the_mask(scene):
    for o in scene.truth.objects:
        p = scene.cloud.points[scene.truth.mask(o.name).reshape(-1)].astype(np.float64)
        assert np.linalg.norm(p.mean(axis=0) - o.visible_centroid) < 1e-3


def test_seed_chain_separates_every_object():
    """The seed's passthrough (z 0.61-1.2, y -0.55-0.5), plane 0.01, clusters 0.01 / 200-4500."""
    from workbench.lidar import euclidean_clusters, passthrough, segment_plane, voxel_grid

    s = make_tabletop_scene(3, pick_list=3)
    keep = np.isfinite(s.cloud.points).all(axis=1)
    pts, f = voxel_grid(s.cloud.points[keep], 0.004,
                        {"id": s.truth.point_ids[keep].astype(np.float64)})
    m = passthrough(pts, "z", 0.61, 1.2) & passthrough(pts, "y", -0.55, 0.5)
    pts, ids = pts[m], f["id"][m]
    plane, inliers = segment_plane(pts, 0.01, 100)
    assert abs(plane[3] / plane[2] + TABLE_TOP_Z) < 1e-3
    rest = np.ones(len(pts), bool)
    rest[inliers] = False
    clusters = euclidean_clusters(pts[rest], 0.01, 200, 4500)
    found = sorted(set(np.rint(ids[rest][c]).astype(int).tolist()) for c in clusters)
    assert len(clusters) == 8
    assert all(len(ids_) == 1 for ids_ in found)  # each cluster holds one object only
    assert sorted(i for ids_ in found for i in ids_) == list(range(8))


def test_pick_list_and_dropbox_yaml():
    for n, ref in SEED_PICK_LISTS.items():
        doc = yaml.safe_load(pick_list_yaml(n))
        assert [(o["name"], o["group"]) for o in doc["object_list"]] == ref
        assert [(o["name"], o["group"]) for o in pick_list(n)] == ref
    assert yaml.safe_load(dropbox_yaml()) == SEED_DROPBOX
    for bad in (0, 4, "1", True, 1.0):
        with pytest.raises(WorkbenchError, match="pick_list"):
            make_tabletop_scene(0, pick_list=bad)
    for bad in (-1, 1.5, "3"):
        with pytest.raises(WorkbenchError, match="seed must be an integer"):
            make_tabletop_scene(bad)
        with pytest.raises(WorkbenchError, match="seed must be an integer"):
            capture_views("soap", 1, seed=bad)


def test_write_and_read_back(scene, folder):
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(["cloud.pcd", "image.png", "depth.png", "instance.png",
                            "camera_info.yaml", "truth.json", "pick_list.yaml", "dropbox.yaml"])
    assert np.array_equal(cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED),
                          scene.depth)
    inst = cv2.imread(str(folder / "instance.png"), cv2.IMREAD_UNCHANGED).astype(int) - 1
    assert np.array_equal(inst, scene.truth.instance)
    assert yaml.safe_load((folder / "pick_list.yaml").read_text())["object_list"][0] == {
        "name": "sticky_notes", "group": "red"}
    truth = json.loads((folder / "truth.json").read_text())
    assert truth["frame"] == "world" and len(truth["objects"]) == 8
    back = read_tabletop_scene(folder)
    assert np.array_equal(back.image, scene.image)
    assert np.array_equal(back.depth, scene.depth)
    assert np.array_equal(back.cloud.points, scene.cloud.points, equal_nan=True)
    assert np.array_equal(back.cloud.fields["rgb"], scene.cloud.fields["rgb"])
    assert back.cloud.height == 480 and back.cloud.frame == "world"
    assert np.allclose(back.camera.K, scene.camera.K)
    assert np.allclose(back.T_world_cam, scene.T_world_cam)
    for a, b in zip(back.truth.objects, scene.truth.objects, strict=True):
        assert a.name == b.name and a.box_2d == b.box_2d and a.n_pixels == b.n_pixels
        assert np.allclose(a.T_world_object, b.T_world_object)
        assert np.allclose(a.visible_centroid, b.visible_centroid)
        assert np.allclose(a.surface_centroid, b.surface_centroid)


def test_pcl_reads_the_cloud(folder, tmp_path, pcl_tool):
    from workbench.io.pcd import read_pcd

    out = tmp_path / "ascii.pcd"
    pcl_tool("pcl_convert_pcd_ascii_binary", folder / "cloud.pcd", out, 0)
    ref = read_pcd(folder / "cloud.pcd")
    pcl = read_pcd(out)
    assert (pcl.width, pcl.height) == (640, 480)
    assert np.allclose(pcl.points, ref.points, equal_nan=True, atol=1e-6)
    assert np.array_equal(pcl.fields["rgb"].view(np.uint32), ref.fields["rgb"].view(np.uint32))


def test_write_refuses_and_read_names_the_file(scene, folder, tmp_path):
    with pytest.raises(WorkbenchError, match="not empty"):
        write_tabletop_scene(scene, folder)
    again = write_tabletop_scene(scene, folder, overwrite=True)
    assert again == folder and not [p for p in folder.parent.iterdir() if p.name.startswith(".")]
    broken = tmp_path / "broken"
    write_tabletop_scene(scene, broken)
    (broken / "depth.png").unlink()
    with pytest.raises(DataMissingError, match="depth.png"):
        read_tabletop_scene(broken)
    (broken / "depth.png").write_bytes(b"not a png")
    with pytest.raises(WorkbenchError, match="depth.png"):
        read_tabletop_scene(broken)
    with pytest.raises(DataMissingError):
        read_tabletop_scene(tmp_path / "nothing")


def test_capture_views():
    views = capture_views("soap", n=4, seed=1)
    assert len(views) == 4
    for v in views:
        assert v.frame == "world" and "rgb" in v.fields and not v.is_organized
        assert np.isfinite(v.points).all() and len(v) > 800
        assert v.points[:, 2].min() > TABLE_TOP_Z - 0.005  # on the table, nothing below
        # mostly the soap's blue (hue about 205 degrees = 102 in OpenCV's 0..180)
        hsv = cv2.cvtColor(_unpack_bgr(v.fields["rgb"])[None], cv2.COLOR_BGR2HSV)[0]
        assert 90 < np.median(hsv[:, 0]) < 115
    assert not np.allclose(views[0].points.mean(0), views[1].points.mean(0))
    same = capture_views("soap", n=2, seed=1)
    assert np.array_equal(same[1].points, views[1].points)
    floating = capture_views("snacks", n=3, seed=2, mode="random")
    assert all(len(v) > 500 and v.points[:, 2].min() > TABLE_TOP_Z for v in floating)
    whole = capture_views("glue", n=1, seed=0, isolate=False)[0]
    assert (whole.width, whole.height) == (640, 480)
    with pytest.raises(WorkbenchError, match="unknown object 'mug'"):
        capture_views("mug", 1)
    with pytest.raises(WorkbenchError, match="mode"):
        capture_views("soap", 1, mode="upside")


def test_objects_distinct():
    shapes = {(o.shape, o.size) for o in OBJECTS.values()}
    colors = {o.color for o in OBJECTS.values()}
    assert len(shapes) == len(colors) == len(OBJECT_NAMES) == 8
    assert {o.shape for o in OBJECTS.values()} == {"box", "cylinder"}
    cam = tabletop_camera()
    assert cam.fx == pytest.approx(320 / np.tan(np.radians(30)))


def test_cli_sim_tabletop(tmp_path, capsys):
    from workbench.cli import main

    out = tmp_path / "scene"
    assert main(["sim", "tabletop", "--seed", "4", "--pick-list", "2", "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["test_scene_num"] == 2 and doc["frame"] == "world"
    assert [o["name"] for o in doc["objects"]] == [n for n, _ in SEED_PICK_LISTS[2]]
    back = read_tabletop_scene(out)
    assert back.seed == 4 and back.truth.labels == [o["name"] for o in doc["objects"]]
    assert main(["sim", "tabletop", "--out", str(out)]) == 2  # exists: --overwrite needed
    assert "use --overwrite" in capsys.readouterr().err
    assert main(["sim", "tabletop", "--out", str(out), "--overwrite"]) == 0
    assert "8 objects" in capsys.readouterr().out


def test_region_of_interest_render_equals_the_full_cast(scene):
    """Casting only near the objects (the rest from the cached empty table) changes nothing."""
    from workbench.sim.tabletop import _cast, _object_part, _render_objects, _static_parts

    objs = [(OBJECTS[o.name], o.T_world_object) for o in scene.truth.objects]
    fast = _render_objects(objs, scene.camera, scene.T_world_cam)
    parts = _static_parts() + [_object_part(ob, T, k) for k, (ob, T) in enumerate(objs)]
    full = _cast(parts, scene.camera, scene.T_world_cam)
    assert np.array_equal(fast.instance, full.instance)
    assert np.array_equal(fast.z, full.z)
    assert np.array_equal(fast.rgb, full.rgb)
