"""Geometry: transforms and IoU against closed-form answers and OpenCV."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench import Box3D, ShapeError
from workbench.geometry import (
    check_transform,
    invert_transform,
    iou_3d,
    iou_bev,
    make_transform,
    rot_z,
    rpy_to_matrix,
    transform_points,
)


def box(x, y, dx, dy, yaw=0.0, z=0.0, dz=1.0):
    return Box3D([x, y, z], [dx, dy, dz], yaw)


def test_transform_and_inverse():
    T_b_a = make_transform(rpy_to_matrix(0.1, -0.2, 0.7), [1.0, -2.0, 0.5])
    p = np.random.default_rng(0).normal(size=(10, 3))
    back = transform_points(invert_transform(T_b_a), transform_points(T_b_a, p))
    np.testing.assert_allclose(back, p, atol=1e-12)


def test_rot_z_is_counter_clockwise():
    np.testing.assert_allclose(rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_rpy_matches_ros_convention():
    # pitch of -5 degrees about y tilts x forward upwards (x -> +z component)
    R = rpy_to_matrix(0, math.radians(-5), 0)
    assert (R @ [1, 0, 0])[2] == pytest.approx(math.sin(math.radians(5)))


def test_check_transform_rejects_bad_shapes():
    with pytest.raises(ShapeError, match="4x4"):
        check_transform(np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(ShapeError, match="rotation"):
        check_transform(bad)
    with pytest.raises(ShapeError, match=r"\(N, 3\)"):
        transform_points(np.eye(4), np.zeros((3, 2)))


def test_iou_bev_closed_forms():
    assert iou_bev(box(0, 0, 1, 1), box(0, 0, 1, 1)) == pytest.approx(1.0)
    assert iou_bev(box(0, 0, 1, 1), box(0.5, 0, 1, 1)) == pytest.approx(1 / 3)
    assert iou_bev(box(0, 0, 1, 1), box(2, 0, 1, 1)) == 0.0
    # unit square against itself rotated 45 deg: the overlap is a regular octagon
    octagon = 2 * (math.sqrt(2) - 1)
    expected = octagon / (2 - octagon)
    assert iou_bev(box(0, 0, 1, 1), box(0, 0, 1, 1, math.pi / 4)) == pytest.approx(expected)
    # 90 degrees turns a 2x1 box into a 1x2 box: overlap 1, union 3
    assert iou_bev(box(0, 0, 2, 1), box(0, 0, 2, 1, math.pi / 2)) == pytest.approx(1 / 3)


def test_iou_3d_uses_height_overlap():
    a = box(0, 0, 1, 1, z=0.5, dz=1.0)
    b = box(0, 0, 1, 1, z=1.0, dz=1.0)
    assert iou_3d(a, b) == pytest.approx(0.5 / 1.5)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0.2, 4), st.floats(0.2, 4), st.floats(-3.2, 3.2),
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0.2, 4), st.floats(0.2, 4), st.floats(-3.2, 3.2),
)
def test_iou_bev_matches_opencv(x1, y1, w1, h1, t1, x2, y2, w2, h2, t2):
    a, b = box(x1, y1, w1, h1, t1), box(x2, y2, w2, h2, t2)
    r1 = ((x1, y1), (w1, h1), math.degrees(t1))
    r2 = ((x2, y2), (w2, h2), math.degrees(t2))
    kind, pts = cv2.rotatedRectangleIntersection(r1, r2)
    inter = 0.0 if kind == cv2.INTERSECT_NONE else cv2.contourArea(cv2.convexHull(pts))
    ref = inter / (w1 * h1 + w2 * h2 - inter)
    assert iou_bev(a, b) == pytest.approx(ref, abs=2e-4)
    assert iou_bev(a, b) == pytest.approx(iou_bev(b, a), abs=1e-9)
