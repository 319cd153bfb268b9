"""Colour and normal histograms on clouds of known colours and shapes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from matplotlib.colors import rgb_to_hsv as mpl_rgb_to_hsv

from workbench.camera.depth import pack_rgb
from workbench.recognize import (
    TabletopError,
    TabletopParams,
    cloud_rgb,
    compute_color_histograms,
    compute_normal_histograms,
    estimate_normals,
    estimate_normals_many,
    extract_features,
    extract_features_many,
    rgb_to_hsv,
)
from workbench.types import Cloud


def _cloud(points, rgb, field="rgb", as_float=False):
    packed = pack_rgb(np.asarray(rgb, np.uint8)[:, ::-1].copy())
    if as_float:
        packed = packed.view(np.float32)
    return Cloud(np.asarray(points, float), {field: packed})


def test_unpack_rgb_uint_float_and_rgba():
    rgb = np.array([[255, 0, 0], [1, 2, 3], [0, 128, 255]], np.uint8)
    pts = np.zeros((3, 3))
    for field in ("rgb", "rgba"):
        for as_float in (False, True):
            np.testing.assert_array_equal(cloud_rgb(_cloud(pts, rgb, field, as_float)), rgb)


def test_hsv_matches_matplotlib_and_opencv():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5000, 3)).astype(np.uint8)
    rgb[:50] = rgb[:50, [0]]  # greys
    rgb[50:100, 1] = rgb[50:100, 2]  # ties between channels
    ours = rgb_to_hsv(rgb)
    np.testing.assert_allclose(ours, mpl_rgb_to_hsv(rgb / 255.0), atol=1e-12)
    cv = cv2.cvtColor((rgb / 255.0).astype(np.float32)[None], cv2.COLOR_RGB2HSV)[0]
    np.testing.assert_allclose(ours[:, 1:], cv[:, 1:], atol=1e-5)
    hue_deg = ours[:, 0] * 360.0
    diff = np.abs(hue_deg - cv[:, 0])
    assert np.all(np.minimum(diff, 360 - diff) < 1e-2)


def test_rgb_histogram_of_known_colours():
    # half the points (250, 10, 10), half (10, 250, 130): bins 250 // 8 = 31, 10 // 8 = 1,
    # 130 // 8 = 16
    rgb = np.array([[250, 10, 10]] * 6 + [[10, 250, 130]] * 6, np.uint8)
    h = compute_color_histograms(_cloud(np.zeros((12, 3)), rgb), using_hsv=False, bins=32)
    r, g, b = h.reshape(3, 32)
    assert h.sum() == pytest.approx(1.0)
    assert r[31] == g[1] == b[1] == pytest.approx(1 / 6)
    assert r[1] == g[31] == b[16] == pytest.approx(1 / 6)
    assert np.count_nonzero(h) == 6


def test_hsv_histogram_of_pure_red_and_blue():
    rgb = np.array([[255, 0, 0]] * 3 + [[0, 0, 255]] * 3, np.uint8)
    h, s, v = compute_color_histograms(rgb, using_hsv=True, bins=32).reshape(3, 32)
    # hue 0 -> bin 0; blue hue 2/3 * 255 = 170 -> bin 21; s = v = 255 -> bin 31
    assert h[0] == h[21] == pytest.approx(1 / 6)
    assert s[31] == v[31] == pytest.approx(1 / 3)


def test_normals_of_a_plane_and_histogram():
    # a tilted plane with unit normal (0.48, 0.6, 0.64): in 32 bins over (-1, 1) the
    # components fall in bins floor((c + 1) * 16) = 23, 25, 26
    normal = np.array([0.48, 0.6, 0.64])
    e1 = np.cross(normal, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    uv = np.stack(np.meshgrid(np.arange(0, 0.2, 0.005), np.arange(0, 0.2, 0.005)), -1)
    uv = uv.reshape(-1, 2)
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2 + [0.1, 0.2, 0.7]
    n = estimate_normals(pts, 0.02, viewpoint=pts.mean(axis=0) + normal)
    np.testing.assert_allclose(n, np.tile(normal, (len(pts), 1)), atol=1e-6)
    hx, hy, hz = compute_normal_histograms(n, bins=32).reshape(3, 32)
    assert hx[23] == hy[25] == hz[26] == pytest.approx(1 / 3)
    # seen from the other side, the normals flip
    flipped = estimate_normals(pts, 0.02, viewpoint=pts.mean(axis=0) - normal)
    np.testing.assert_allclose(flipped, -n, atol=1e-6)


def test_normals_of_a_sphere_are_radial_and_z_is_uniform():
    # Fibonacci sphere, radius 0.1: the normal is the radial direction; on a sphere the z
    # component of a uniform direction is uniform on [-1, 1] (Archimedes)
    k = np.arange(6000) + 0.5
    z = 1 - 2 * k / 6000
    phi = np.pi * (1 + 5**0.5) * k
    dirs = np.column_stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z])
    pts = 0.1 * dirs + [0.3, 0.0, 0.8]
    n = estimate_normals(pts, 0.02, viewpoint=[0.3, 0.0, 0.8])  # from the centre: inward
    dots = np.einsum("ij,ij->i", n, -dirs)
    assert np.percentile(dots, 1) > 0.99
    hz = compute_normal_histograms(n, bins=8).reshape(3, 8)[2]
    np.testing.assert_allclose(hz, np.full(8, 1 / 24), atol=0.15 / 24)


def test_feature_vector_is_192_values_two_normalised_halves():
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 0.03, (500, 3))
    c = _cloud(pts, rng.integers(0, 256, (500, 3)))
    f = extract_features(c, normal_radius=0.02)
    assert f.shape == (192,)
    assert f[:96].sum() == pytest.approx(1) and f[96:].sum() == pytest.approx(1)


def test_features_need_colour():
    with pytest.raises(TabletopError, match="no colour"):
        extract_features(Cloud(np.zeros((5, 3))))


def _open3d_normals(pts, radius, max_nn, viewpoint):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(pts, np.float64)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius, max_nn))
    pc.orient_normals_towards_camera_location(np.asarray(viewpoint, np.float64))
    return np.asarray(pc.normals)


def test_normals_are_open3ds_on_tabletop_objects():
    # the reference is Open3D's own hybrid search: the same normals within 1 degree, the
    # same orientation, on every object of a generated scene (and all the clouds at once)
    from workbench.recognize import segment_tabletop
    from workbench.sim.tabletop import make_tabletop_scene

    p = TabletopParams()
    scene = make_tabletop_scene(3, 2)
    clouds = segment_tabletop(scene.cloud, p).cluster_clouds()
    vp = scene.cloud.viewpoint[:3]
    ours = estimate_normals_many([c.points for c in clouds], p.normal_radius, viewpoint=vp)
    assert len(ours) == len(clouds) == 5
    for c, n in zip(clouds, ours, strict=True):
        ref = _open3d_normals(c.points, p.normal_radius, 30, vp)
        dots = np.einsum("ij,ij->i", n, ref)
        assert np.mean(dots > np.cos(np.radians(1.0))) > 0.999, c.points.shape
        np.testing.assert_array_equal(estimate_normals(c.points, p.normal_radius, viewpoint=vp), n)
    feats = extract_features_many(clouds, normal_radius=p.normal_radius)
    assert feats.shape == (5, 192)
    for c, f in zip(clouds, feats, strict=True):
        np.testing.assert_array_equal(extract_features(c, normal_radius=p.normal_radius), f)


def test_normals_where_few_neighbours_are_open3ds_default():
    # fewer than 3 points within the radius: Open3D gives (0, 0, 1); so do we. A NaN point
    # is nobody's neighbour and has a NaN normal
    pts = np.array([[0, 0, 0], [0.001, 0, 0], [1, 1, 1], [1.001, 1, 1], [1, 1.001, 1],
                    [5, 5, 5], [np.nan, 0, 0]], float)
    n = estimate_normals(pts, 0.01, viewpoint=[0, 0, 10])
    ref = _open3d_normals(pts[:6], 0.01, 30, [0, 0, 10])
    np.testing.assert_allclose(n[[0, 1, 5]], ref[[0, 1, 5]])
    np.testing.assert_allclose(n[[0, 1, 5]], [[0, 0, 1]] * 3)
    assert np.all(np.abs(np.einsum("ij,ij->i", n[2:5], ref[2:5])) > 0.9999)
    assert np.isnan(n[6]).all()
    assert estimate_normals(np.zeros((0, 3)), 0.01).shape == (0, 3)
    with pytest.raises(TabletopError, match="normal_radius"):
        estimate_normals(pts[:3], 0.0)
    with pytest.raises(TabletopError, match="max_nn"):
        estimate_normals(pts[:3], 0.01, max_nn=0)


@pytest.mark.parametrize("max_nn", [3, 30, 200])
def test_normals_cap_is_open3ds_on_a_kitti_frame(shared_file, max_nn):
    # a real LiDAR frame, 0.5 m: most points have more than max_nn within the radius
    from workbench.io.kitti import read_kitti_velodyne

    pts = read_kitti_velodyne(shared_file("kitti/training/velodyne/000001.bin")).points[::3]
    pts = pts[np.isfinite(pts).all(axis=1)]
    n = estimate_normals(pts, 0.5, max_nn=max_nn)
    ref = _open3d_normals(pts, 0.5, max_nn, [0, 0, 0])
    share = np.mean(np.einsum("ij,ij->i", n, ref) > np.cos(np.radians(1.0)))
    assert share > (0.99 if max_nn == 3 else 0.999)
