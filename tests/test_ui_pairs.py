"""The point-pair picker of notebook 04 (PointPairsPanel), driven as a user drives it.

On a generated recording with a camera (known ``T_cam_lidar``): pairs are picked by typing
into the text boxes and clicking the add buttons, the pixel of each pair being the true
projection of a LiDAR point of the scan rounded to a whole pixel (the resolution of a click on
a 1:1 view), the point that LiDAR point. A wrong pair shows a large residual and is removed;
the solve is checked against the truth; the pairs file reads back with
``read_correspondences``; a second save or export without "overwrite" is refused in the panel.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import perturbed_guess
from matplotlib.backend_bases import MouseEvent

from workbench.camera.extrinsics import MIN_POINT_PAIRS, transform_error
from workbench.io.extrinsics import read_correspondences
from workbench.ui import PointPairsPanel
from workbench.ui.pairs_panel import PointPair, pairs_csv_text

#: Tolerance of the solve from the 11 pairs (depths 1.9 to 23.7 m, two frames) with pixels
#: rounded to whole pixels (uniform error of +-0.5 px per axis, sigma 0.29 px). Measured over 300
#: random uniform +-0.5 px errors on these pairs: rotation error median 0.031 deg, max 0.088;
#: translation median 0.22 cm, max 0.59 cm (this rounding: 0.027 deg, 0.25 cm). The bounds are
#: 2.3 and 2.5 times those maxima.
ROT_TOL_DEG, TRANS_TOL_M = 0.2, 0.015


@pytest.fixture(scope="module")
def scene(camera_scene):
    """The generated recording with a camera: frames, camera, true T_cam_lidar."""
    return camera_scene


def _features(points, camera, T, grid):
    """LiDAR points near the given image positions (fractions of the image), their true
    pixels rounded to whole pixels: the pairs a careful user would click. Points within the
    camera's field of view only (normalised radius < 1: no distortion fold-back)."""
    pc = points @ T[:3, :3].T + T[:3, 3]
    uv, ok = camera.project(pc)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok &= camera.in_image(uv) & (np.hypot(pc[:, 0], pc[:, 1]) < pc[:, 2])
    idx = np.flatnonzero(ok)
    chosen = []
    for fu, fv in grid:
        c = np.array([fu * camera.width, fv * camera.height])
        d = np.linalg.norm(uv[idx] - c, axis=1)
        d[np.isin(idx, chosen)] = np.inf
        chosen.append(int(idx[np.argmin(d)]))
    return [(np.round(uv[i]), points[i], i) for i in chosen]


GRID_0 = [(0.1, 0.25), (0.4, 0.45), (0.7, 0.3), (0.9, 0.55), (0.15, 0.85), (0.5, 0.7),
          (0.85, 0.9), (0.3, 0.6)]
GRID_1 = [(0.25, 0.35), (0.75, 0.5), (0.5, 0.9)]


def _add(panel, uv, xyz):
    panel.u.value, panel.v.value = float(uv[0]), float(uv[1])
    panel.add_pixel_button.click()
    panel.x.value, panel.y.value, panel.z.value = (float(c) for c in xyz)
    panel.add_point_button.click()


@pytest.fixture(scope="module")
def picked(scene):
    """A panel with 8 pairs in frame 0, one wrong pair, 3 pairs in frame 1, solved once with
    the wrong pair, then with it removed. Returns the panel and what was seen on the way."""
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera, perturbed_guess(T), truth=T, max_depth=12)
    seen = {}
    f0 = _features(frames[0][1].points, camera, T, GRID_0)
    for uv, xyz, _ in f0[:3]:
        _add(panel, uv, xyz)
    panel.solve_button.click()  # too few pairs: the function's message, not a traceback
    seen["few"] = (panel.status.value, panel.result)
    for uv, xyz, _ in f0[3:]:
        _add(panel, uv, xyz)
    # a wrong pair: the pixel of one feature with the LiDAR point of another
    _add(panel, f0[0][0], f0[3][1])
    seen["wrong_index"] = len(panel.pairs) - 1
    panel.frame.value = "1"
    for uv, xyz, _ in _features(frames[1][1].points, camera, T, GRID_1):
        _add(panel, uv, xyz)
    seen["n_with_wrong"] = len(panel.pairs)
    panel.solve_button.click()
    seen["first"] = (panel.result, panel.residuals(), panel.status.value,
                     [label for label, _ in panel.pair_list.options])
    panel.pair_list.value = seen["wrong_index"]
    panel.remove_button.click()
    panel.solve_button.click()
    seen["f0"] = f0
    return panel, seen


def test_a_pair_is_made_of_a_pixel_and_a_point(scene):
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera, perturbed_guess(T))
    (uv, xyz, i), = _features(frames[0][1].points, camera, T, [(0.5, 0.5)])
    img, lidar = panel.image_view.value, panel.lidar_view_widget.value
    panel.u.value, panel.v.value = float(uv[0]), float(uv[1])
    panel.add_pixel_button.click()
    assert panel.pending_pixel == (uv[0], uv[1]) and not panel.pairs
    # the half pair is drawn in its view; the other view is not redrawn
    assert panel.image_view.value != img and panel.lidar_view_widget.value == lidar
    assert "now pick its LiDAR point" in panel.pending.value
    panel.index.value = i  # the point by its index this time
    panel.add_index_button.click()
    assert panel.pairs == [PointPair("0", (uv[0], uv[1]), tuple(xyz), i)]
    assert panel.pending_pixel is None and panel.pending_point is None
    assert len(panel.pair_list.options) == 1 and panel.pair_list.value == 0
    # the point first, then the pixel, works the same way
    panel.pick_point(xyz + 0.001)  # the nearest cloud point to a position
    assert panel.pending_point[1] == i and "m from the position given" in panel.pending.value
    panel.pick_pixel(*uv)
    assert len(panel.pairs) == 2 and panel.pairs[1].index == i
    # a half pair does not survive a change of frame
    panel.pick_pixel(10, 10)
    panel.frame.value = "1"
    assert panel.pending_pixel is None and "dropped" in panel.pending.value


def test_bad_picks_are_shown_in_the_panel(scene):
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera)  # no guess: no overlay, the whole LiDAR circle
    assert panel.overlay_T is None
    panel.index.max = 10 ** 9  # a value the box would clip: the method still refuses it
    panel.index.value = len(frames[0][1].points)
    panel.add_index_button.click()
    assert "cloud has" in panel.status.value and panel.pending_point is None
    panel.pick_pixel(5, 5)
    panel.remove_button.click()  # nothing selected
    assert "no pair selected" in panel.status.value
    with pytest.raises(Exception, match="outside the 640x480 image"):
        panel.pick_pixel(camera.width + 3, 5)
    panel.save_button.click()
    assert "no pairs to save" in panel.save_status.value
    panel.export_button.click()
    assert "solve first" in panel.export_status.value


def test_too_few_pairs_give_the_solve_message(picked):
    _, seen = picked
    status, result = seen["few"]
    assert result is None
    assert f"need at least {MIN_POINT_PAIRS} correspondences, got 3" in status
    assert "Traceback" not in status


def test_the_wrong_pair_stands_out_and_is_removed(picked):
    panel, seen = picked
    res, resid, status, labels = seen["first"]
    k = seen["wrong_index"]
    assert status == ""
    assert res.details["n_pairs"] == seen["n_with_wrong"] == 12
    assert not res.details["inliers"][k] and res.details["inliers"].sum() == 11
    assert resid[k] > 30  # pixels of two features far apart
    good = np.delete(resid, k)
    assert good.max() < 1.5, good  # the rest: the 0.5 px rounding
    assert labels[k].endswith("(!)") and f"residual {resid[k]:.2f} px" in labels[k]
    assert sum(label.endswith("(!)") for label in labels) == 1
    assert len(panel.pairs) == 11
    assert all(p.uv != tuple(seen["f0"][0][0]) or p.xyz != tuple(seen["f0"][3][1])
               for p in panel.pairs)


def test_the_solution_matches_the_truth(picked, scene):
    panel, _ = picked
    _, _, T = scene
    res = panel.result
    assert res.method == "points" and res.frames == ["0", "1"]
    assert res.details["n_pairs"] == 11 and res.details["inliers"].all()
    rot, trans, _ = transform_error(res.T_cam_lidar, T)
    assert rot < ROT_TOL_DEG and trans < TRANS_TOL_M, (rot, trans)
    g_rot, g_trans, _ = transform_error(perturbed_guess(T), T)
    assert g_rot > 1.0 and g_trans > 0.04  # the guide was well off: the solve moved
    assert res.residual < 0.6  # RMS of the rounding (0.41 px expected for 2D uniform +-0.5)
    assert np.all(panel.residuals() < 1.5)
    assert "error to the truth" in panel.metrics.value and "stale" not in panel.metrics.value
    assert panel.overlay_mode.value == "solution"
    np.testing.assert_allclose(panel.overlay_T, res.T_cam_lidar)
    assert panel.image_view.value[:3] == b"\xff\xd8\xff"  # a JPEG


def test_save_pairs_reads_back_and_is_not_replaced_without_overwrite(picked, tmp_path):
    panel, _ = picked
    path = tmp_path / "pairs.csv"
    panel.pairs_path.value = str(path)
    panel.overwrite.value = False
    panel.save_button.click()
    assert "wrote 11 pairs" in panel.save_status.value
    uv, xyz = read_correspondences(path)
    np.testing.assert_array_equal(uv, [p.uv for p in panel.pairs])  # exact: repr floats
    np.testing.assert_array_equal(xyz, [p.xyz for p in panel.pairs])
    before = path.read_bytes()
    removed = panel.remove(0)
    panel.save_button.click()
    assert "not saved" in panel.save_status.value and "exists" in panel.save_status.value
    assert "tick the overwrite box" in panel.save_status.value
    assert path.read_bytes() == before
    panel.overwrite.value = True
    panel.save_button.click()
    assert "wrote 10 pairs" in panel.save_status.value
    assert len(read_correspondences(path)[0]) == 10
    panel.pairs.insert(0, removed)
    panel.overwrite.value = False


def test_export_writes_the_solution_once_without_overwrite(picked, tmp_path):
    panel, _ = picked
    out = tmp_path / "calibration"
    panel.export_dir.value = str(out)
    panel.overwrite.value = False
    panel.export_button.click()
    assert "wrote" in panel.export_status.value
    doc = yaml.safe_load((out / "lidar_camera.yaml").read_text())
    np.testing.assert_allclose(doc["T_cam_lidar"], panel.result.T_cam_lidar, atol=1e-12)
    assert doc["method"] == "points"
    before = (out / "lidar_camera.yaml").read_bytes()
    panel.export_button.click()
    assert "export failed" in panel.export_status.value
    assert "exists" in panel.export_status.value and "tick the overwrite box" in \
        panel.export_status.value
    assert (out / "lidar_camera.yaml").read_bytes() == before


def _click(panel, fig, ax, xy):
    """A left click at data position ``xy`` of an axes, through the figure's event system."""
    fig.canvas.draw()
    x, y = ax.transData.transform(xy)
    fig.canvas.callbacks.process("button_press_event",
                                 MouseEvent("button_press_event", fig.canvas, x, y, button=1))


def test_clicks_on_the_views_pick_through_the_same_methods(scene):
    """What an interactive backend (ipympl) delivers: button_press_events on the figures."""
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera, perturbed_guess(T))
    assert not panel.interactive  # headless: JPEG views, the handlers are connected anyway
    (uv, xyz, i), = _features(frames[0][1].points, camera, T, [(0.3, 0.4)])
    _click(panel, panel.image_figure, panel._ax_img, uv)
    assert panel.pending_pixel == pytest.approx(tuple(uv), abs=0.05)
    coords, idx = panel._lidar_coords()
    _click(panel, panel.lidar_figure, panel._ax_lidar, coords[np.flatnonzero(idx == i)[0]])
    assert len(panel.pairs) == 1 and panel.pairs[0].index == i
    assert panel.pairs[0].xyz == tuple(xyz)
    # a right click does nothing
    fig = panel.image_figure
    x, y = panel._ax_img.transData.transform(uv)
    fig.canvas.callbacks.process("button_press_event",
                                 MouseEvent("button_press_event", fig.canvas, x, y, button=3))
    assert panel.pending_pixel is None


def test_the_bird_s_eye_view_picks_the_nearest_point_in_x_y(scene):
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera, perturbed_guess(T), lidar_view="bev")
    coords, idx = panel._lidar_coords()
    pts = frames[0][1].points
    np.testing.assert_array_equal(coords, pts[idx][:, [1, 0]])
    j = len(idx) // 2
    panel.pick_view(*coords[j])
    got = panel.pending_point[1]
    assert np.allclose(pts[got, :2], pts[idx[j], :2])


def test_pairs_csv_text_round_trip(tmp_path):
    pairs = [PointPair("a,b", (0.1, 1 / 3), (1e-9, -2.5, 7.125), None),
             PointPair("0", (639.25, 0.0), (3.0, 2.0, 1.0), 12)]
    path = tmp_path / "p.csv"
    path.write_text(pairs_csv_text(pairs, "two\nlines"))
    uv, xyz = read_correspondences(path)
    np.testing.assert_array_equal(uv, [p.uv for p in pairs])
    np.testing.assert_array_equal(xyz, [p.xyz for p in pairs])
    assert path.read_text().startswith("# two\n# lines\nu,v,x,y,z,frame,index\n")


def test_a_point_typed_as_a_position_of_the_range_view(scene):
    """Without clicks: the azimuth and elevation read off the range view's axes."""
    frames, camera, T = scene
    panel = PointPairsPanel(frames, camera, perturbed_guess(T))
    (uv, xyz, i), = _features(frames[0][1].points, camera, T, [(0.6, 0.35)])
    az = np.degrees(np.arctan2(xyz[1], xyz[0]))
    el = np.degrees(np.arctan2(xyz[2], np.hypot(xyz[0], xyz[1])))
    assert panel.view_a.description == "azimuth" and panel.view_b.description == "elevation"
    panel.view_a.value, panel.view_b.value = float(az), float(el)
    panel.add_view_button.click()
    assert panel.pending_point[1] == i and panel.status.value == ""
    panel.u.value, panel.v.value = float(uv[0]), float(uv[1])
    panel.add_pixel_button.click()
    assert len(panel.pairs) == 1 and panel.pairs[0].xyz == tuple(xyz)
