"""AABB and the deployed OBB step search on shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from workbench.errors import ParamsError, ShapeError
from workbench.geometry import rot_z
from workbench.lidar import aabb, fit_boxes, obb_angles, obb_step_search


def rectangle(dx=2.0, dy=1.0, yaw_deg=0.0, center=(0.0, 0.0), z=(0.0, 1.5), n=41):
    """A dense rectangle of points (edges and interior), rotated by ``yaw_deg`` about its centre."""
    u, v = np.meshgrid(np.linspace(-dx / 2, dx / 2, n), np.linspace(-dy / 2, dy / 2, n))
    pts = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)]) @ rot_z(np.radians(yaw_deg)).T
    pts[:, :2] += center
    pts[:, 2] = np.where(np.arange(len(pts)) % 2 == 0, z[0], z[1])
    return pts


def deg(box):
    return float(np.degrees(box.yaw))


def test_aabb_center_size_and_deployed_defect():
    pts = np.array([[1.0, -2.0, 0.5], [3.0, 1.0, 2.0], [2.0, 0.0, 1.0]])
    box = aabb(pts)
    assert box.center.tolist() == [2.0, -0.5, 1.25]
    assert box.size.tolist() == [2.0, 3.0, 1.5]
    assert box.yaw == 0.0
    assert aabb(pts, deployed_size=True).size.tolist() == [3.0, 1.0, 2.0]  # the max corner
    with pytest.raises(ShapeError):
        aabb(np.zeros((0, 3)))


def test_rectangle_rotated_minus_30_with_step_30():
    box = obb_step_search(rectangle(yaw_deg=-30.0, center=(4.0, -1.0)), 30)
    assert deg(box) == pytest.approx(-30.0)
    assert np.allclose(box.size, [2.0, 1.0, 1.5])
    assert np.allclose(box.center, [4.0, -1.0, 0.75])


def test_rectangle_rotated_plus_30_picks_60_with_swapped_size():
    # angles 60 (size 1 x 2) and 150 (2 x 1) both align it: strict improvement keeps 60
    box = obb_step_search(rectangle(yaw_deg=30.0), 30)
    assert deg(box) == pytest.approx(-60.0)
    assert np.allclose(box.size, [1.0, 2.0, 1.5])


@pytest.mark.parametrize(
    ("yaw", "expected_deg", "size"),
    [
        (-45.0, -45.0, (2.0, 1.0)),
        (45.0, -45.0, (1.0, 2.0)),
        (0.0, 0.0, (2.0, 1.0)),
        (90.0, 0.0, (1.0, 2.0)),
    ],
)
def test_step_45(yaw, expected_deg, size):
    box = obb_step_search(rectangle(yaw_deg=yaw), 45)
    assert deg(box) == pytest.approx(expected_deg)
    assert np.allclose(box.size[:2], size)


def test_center_is_the_original_aabb_center():
    # an L-shaped cluster: the box of the rotated cluster is not centred where the AABB is
    leg1 = rectangle(2.0, 0.2, 0.0, center=(1.0, 0.1), n=21)
    leg2 = rectangle(0.2, 1.0, 0.0, center=(0.1, 0.5), n=21)
    pts = np.vstack([leg1, leg2]) @ rot_z(np.radians(-30)).T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    box = obb_step_search(pts, 30)
    assert deg(box) == pytest.approx(-30.0)
    assert np.allclose(box.center, (lo + hi) / 2)
    rot = obb_step_search(pts, 30, rotated_center=True)
    assert not np.allclose(rot.center[:2], box.center[:2])
    # the rotated-centre box contains the cluster exactly: its corners are the L's corners
    local = (pts[:, :2] - rot.center[:2]) @ rot_z(rot.yaw)[:2, :2]
    assert np.allclose(local.min(axis=0), -rot.size[:2] / 2) and np.allclose(
        local.max(axis=0), rot.size[:2] / 2
    )


def test_ties_keep_the_earlier_angle():
    square = rectangle(1.0, 1.0)
    for step in (30, 45, 90, 10):
        box = obb_step_search(square, step)
        assert box.yaw == 0.0 and np.allclose(box.size[:2], [1.0, 1.0])


def test_angles_tested_while_k_step_below_180():
    assert obb_angles(90)[0].tolist() == [0, 90]
    assert obb_angles(179)[0].tolist() == [0, 179]
    assert obb_angles(30)[0].tolist() == [0, 30, 60, 90, 120, 150]
    assert obb_angles(180)[0].tolist() == [0]
    # step 90 cannot align a rectangle at -30 degrees: angle 0 or 90 only
    assert deg(obb_step_search(rectangle(yaw_deg=-30.0), 90)) in (0.0, -90.0)
    # step 179: rotating by 179 degrees brings a rectangle at -1 degree... to 178, axis-aligned
    box = obb_step_search(rectangle(yaw_deg=1.0), 179)
    assert deg(box) == pytest.approx(-179.0) and np.allclose(box.size[:2], [2.0, 1.0])
    with pytest.raises(ParamsError):
        obb_angles(0)
    with pytest.raises(ParamsError):
        obb_angles(2.5)


def test_odd_step_defect_mode():
    reported, applied = obb_angles(31, deployed_odd_step=True)
    assert reported.tolist() == [0, 31, 62, 93, 124, 155]
    assert applied.tolist() == [0, 30, 60, 90, 120, 150]
    assert np.array_equal(*obb_angles(30, deployed_odd_step=True))  # even steps are unaffected
    # a rectangle at -30 degrees is aligned by the applied 30, reported as 31
    box = obb_step_search(rectangle(yaw_deg=-30.0), 31, deployed_odd_step=True)
    assert deg(box) == pytest.approx(-31.0) and np.allclose(box.size[:2], [2.0, 1.0])
    right = obb_step_search(rectangle(yaw_deg=-31.0), 31)
    assert deg(right) == pytest.approx(-31.0) and np.allclose(right.size[:2], [2.0, 1.0])


def test_fit_boxes_labels_ids_and_modes():
    pts = np.vstack([rectangle(yaw_deg=-30.0), rectangle(center=(10.0, 0.0))])
    n = len(pts) // 2
    clusters = [np.arange(n), np.arange(n, 2 * n)]
    boxes = fit_boxes(pts, clusters, True, 30, frame="map")
    assert [b.track_id for b in boxes] == [0, 1]
    assert all(b.label == "Unknown" and b.frame == "map" for b in boxes)
    assert deg(boxes[0]) == pytest.approx(-30.0)
    flat = fit_boxes(pts, clusters, False, 30, deployed_size=True)
    assert flat[1].yaw == 0.0 and np.allclose(flat[1].size, pts[n:].max(axis=0))
    assert fit_boxes(pts, [], True, 30) == []


@settings(max_examples=80, deadline=None)
@given(
    arrays(np.float64, st.tuples(st.integers(1, 60), st.just(3)), elements=st.floats(-10, 10)),
    st.sampled_from([1, 7, 10, 30, 45, 60, 90, 179]),
)
def test_chosen_area_is_the_minimum_over_tested_angles(pts, step):
    box = obb_step_search(pts, step)
    _, applied = obb_angles(step)
    c = (pts.min(axis=0) + pts.max(axis=0)) / 2
    areas = []
    for a in np.radians(applied):
        xy = (pts[:, :2] - c[:2]) @ rot_z(a)[:2, :2].T
        ext = xy.max(axis=0) - xy.min(axis=0)
        areas.append(ext[0] * ext[1])
    chosen = box.size[0] * box.size[1]
    assert chosen <= areas[0] * (1 + 1e-9) + 1e-12
    assert chosen == pytest.approx(min(areas), rel=1e-6, abs=1e-9)
    assert box.size[2] == pytest.approx(pts[:, 2].max() - pts[:, 2].min())
    assert np.allclose(box.center, c)
