"""projection_node reproduced (SEMANTICS.md) against OpenCV, and the corrected projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.camera import CameraModel
from workbench.errors import WorkbenchError
from workbench.fusion import T_OPTICAL_BODY, Projections2D, project_boxes, project_boxes_deployed
from workbench.geometry import make_transform, rpy_to_matrix
from workbench.params import ProjectionParams, camera_from_projection_params
from workbench.types import Box3D

# the deployed K and D (SEMANTICS.md), as OpenCV takes them
K_DEP = np.array([[531.7944, 0, 296.3159], [0, 530.179, 255.4285], [0, 0, 1]])
D_DEP = np.array([-0.4512, 0.7176, -0.0014, 0.0017, -1.2896])


def deployed_camera() -> CameraModel:
    return camera_from_projection_params(ProjectionParams(), 640, 480)


def pinhole(fx=100.0, cx=320.0, cy=240.0) -> CameraModel:
    return CameraModel([fx, 0, cx, 0, fx, cy, 0, 0, 1], [0, 0, 0, 0, 0], 640, 480)


def T_image_cloud(t, pitch=0.0) -> np.ndarray:
    """The node's static transform cloud -> image in body frames (x fwd, y left, z up)."""
    return make_transform(rpy_to_matrix(0.0, pitch, 0.0), t)


def node_by_hand(box: Box3D, T_img_cloud: np.ndarray):
    """The node's steps written out: centre moved in body frames, size added there, the
    body -> optical swap (X, Y, Z) = (-y, -z, x), cv2.projectPoints, cv2.boundingRect."""
    c = T_img_cloud[:3, :3] @ box.center + T_img_cloud[:3, 3]
    dx, dy, dz = box.size / 2
    body = np.array([[c[0] + sx * dx, c[1] + sy * dy, c[2] + sz * dz]
                     for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    opt = np.column_stack([-body[:, 1], -body[:, 2], body[:, 0]])
    c_opt = np.array([[-c[1], -c[2], c[0]]])
    uv, _ = cv2.projectPoints(opt, np.zeros(3), np.zeros(3), K_DEP, D_DEP)
    uvc, _ = cv2.projectPoints(c_opt, np.zeros(3), np.zeros(3), K_DEP, D_DEP)
    x, y, w, h = cv2.boundingRect(uv.reshape(-1, 2).astype(np.float32))
    return np.array([x, y, x + w, y + h], float), uvc.reshape(2), opt


@pytest.mark.parametrize("t,pitch", [((-0.05, 0.09, 0.0), 0.0),
                                     ((-0.030, 0.045, 0.0), np.radians(-5.0))])
def test_deployed_projection_is_the_node_written_out_with_opencv(t, pitch):
    T_ic = T_image_cloud(t, pitch)
    T_cam_lidar = T_OPTICAL_BODY @ T_ic
    boxes = [Box3D([6.0, 0.7, 0.2], [1.8, 0.7, 1.6], yaw=0.9),
             Box3D([9.3, -1.2, 0.5], [4.1, 1.9, 1.5], yaw=-0.3),
             Box3D([3.2, 0.1, -0.1], [0.5, 0.6, 1.7], yaw=2.0)]
    p = project_boxes_deployed(boxes, deployed_camera(), T_cam_lidar)
    assert p.kind == "deployed" and p.box_index.tolist() == [0, 1, 2] and p.valid.all()
    for i, b in enumerate(boxes):
        rect, centre, _ = node_by_hand(b, T_ic)
        np.testing.assert_array_equal(p.xyxy[i], rect)
        np.testing.assert_allclose(p.centre[i], centre, atol=1e-6)
    assert not p.behind.any()


def test_width_is_floor_max_minus_floor_min_plus_one_and_centre_is_the_projected_centre():
    # optical X in [0.125, 0.375], Y in [-0.125, 0.125], Z = 10 (dx = 0): with fx = fy = 80,
    # cx = 0.5, cy = 0.25: u in [1.5, 3.5], v in [-0.75, 1.25] (exact in binary)
    cam = CameraModel([80, 0, 0.5, 0, 80, 0.25, 0, 0, 1], [0] * 5, 640, 480)
    box = Box3D([10.0, -0.25, 0.0], [0.0, 0.25, 0.25], yaw=1.0)
    p = project_boxes_deployed([box], cam, T_OPTICAL_BODY)
    # floor(1.5) = 1, width = floor(3.5) - 1 + 1 = 3; floor(-0.75) = -1, height = 1 + 1 + 1 = 3
    assert p.xyxy.tolist() == [[1.0, -1.0, 4.0, 2.0]]
    assert p.wh.tolist() == [[3.0, 3.0]]
    assert p.centre.tolist() == [[2.5, 0.25]]  # not the rectangle's centre (2.5, 0.5)
    assert p.message_xyxy().tolist() == [[1.0, -1.25, 4.0, 1.75]]


def test_size_goes_along_the_image_axes_and_yaw_is_ignored():
    cam = pinhole()
    a = project_boxes_deployed([Box3D([10, 0, 0], [4, 1, 1], yaw=0.0)], cam, T_OPTICAL_BODY)
    b = project_boxes_deployed([Box3D([10, 0, 0], [4, 1, 1], yaw=np.pi / 2)], cam,
                               T_OPTICAL_BODY)
    np.testing.assert_array_equal(a.xyxy, b.xyxy)
    # dy = 1 along optical X: the nearest corners at Z = 8 give u = 320 +- 100 * 0.5 / 8
    assert a.xyxy[0].tolist() == [np.floor(320 - 6.25), np.floor(240 - 6.25),
                                  np.floor(320 + 6.25) + 1, np.floor(240 + 6.25) + 1]
    # the corrected projection keeps the yaw: footprint y in [-2, 2] at x in [9.5, 10.5]
    c = project_boxes([Box3D([10, 0, 0], [4, 1, 1], yaw=np.pi / 2)], cam, T_OPTICAL_BODY)
    np.testing.assert_allclose(c.xyxy[0], [320 - 200 / 9.5, 240 - 50 / 9.5,
                                           320 + 200 / 9.5, 240 + 50 / 9.5])


def test_boxes_behind_the_camera_are_flagged_and_kept_with_the_formula():
    T_ic = T_image_cloud((-0.05, 0.09, 0.0))
    boxes = [Box3D([8.0, 0.0, 0.0], [1, 1, 1]), Box3D([-6.0, 0.5, 0.2], [1.0, 1.2, 1.5]),
             Box3D([0.3, 0.0, 0.0], [1.0, 1.0, 1.0])]  # the last straddles the camera
    p = project_boxes_deployed(boxes, deployed_camera(), T_OPTICAL_BODY @ T_ic)
    assert p.behind.tolist() == [False, True, True]
    assert len(p) == 3 and p.valid.all()  # nothing dropped
    rect, centre, _ = node_by_hand(boxes[1], T_ic)  # cv2.projectPoints does not check Z either
    np.testing.assert_array_equal(p.xyxy[1], rect)
    np.testing.assert_allclose(p.centre[1], centre, atol=1e-6)
    c = project_boxes(boxes, deployed_camera(), T_OPTICAL_BODY @ T_ic)
    assert c.box_index.tolist() == [0, 2]  # wholly behind: dropped; straddling: clipped
    assert c.behind.tolist() == [False, True]


def test_nan_boxes_are_named_or_flagged():
    boxes = [Box3D([8, 0, 0], [1, 1, 1]), Box3D([np.nan, 0, 0], [1, 1, 1])]
    with pytest.raises(WorkbenchError, match=r"boxes\[1\]: not finite"):
        project_boxes_deployed(boxes, pinhole(), T_OPTICAL_BODY)
    with pytest.raises(WorkbenchError, match=r"boxes\[1\]"):
        project_boxes(boxes, pinhole(), T_OPTICAL_BODY)
    p = project_boxes_deployed(boxes, pinhole(), T_OPTICAL_BODY, on_nan="flag")
    assert p.valid.tolist() == [True, False] and np.isnan(p.xyxy[1]).all()
    c = project_boxes(boxes, pinhole(), T_OPTICAL_BODY, on_nan="flag")
    assert c.box_index.tolist() == [0] and c.n_boxes == 2


def test_empty_and_bad_input():
    p = project_boxes_deployed([], pinhole(), T_OPTICAL_BODY)
    assert p.xyxy.shape == (0, 4) and p.centre.shape == (0, 2) and p.n_boxes == 0
    assert len(project_boxes([], pinhole(), T_OPTICAL_BODY)) == 0
    with pytest.raises(WorkbenchError, match="T_cam_lidar"):
        project_boxes_deployed([Box3D([1, 0, 0], [1, 1, 1])], pinhole(), np.eye(3))
    with pytest.raises(WorkbenchError, match="clip"):
        project_boxes([], pinhole(), T_OPTICAL_BODY, clip="cut")
    with pytest.raises(WorkbenchError, match="near"):
        project_boxes([], pinhole(), T_OPTICAL_BODY, near=0.0)
    with pytest.raises(WorkbenchError, match=r"boxes\[0\]"):
        project_boxes_deployed([(1, 2, 3)], pinhole(), T_OPTICAL_BODY)
    with pytest.raises(WorkbenchError, match="Projections2D.valid"):
        Projections2D(np.zeros((2, 4)), np.zeros((2, 2)), [True], [False, False], [0, 1])


def test_corrected_projection_clips_at_the_near_plane():
    # body x in [-1, 3] -> optical Z in [-1, 3]; clipped at Z = 0.5 where |X|, |Y| <= 0.5
    cam = pinhole()
    p = project_boxes([Box3D([1.0, 0.0, 0.0], [4.0, 1.0, 1.0])], cam, T_OPTICAL_BODY, near=0.5)
    np.testing.assert_allclose(p.xyxy, [[220.0, 140.0, 420.0, 340.0]])
    assert p.behind.tolist() == [True]
    np.testing.assert_allclose(p.centre, [[320.0, 240.0]])  # the centre (Z = 1) projects
    # nearer plane: wider rectangle, clipped to the image with clip="clip", not with "drop"
    q = project_boxes([Box3D([1.0, 0.0, 0.0], [4.0, 1.0, 1.0])], cam, T_OPTICAL_BODY, near=0.1)
    np.testing.assert_allclose(q.xyxy, [[0.0, 0.0, 640.0, 480.0]])
    r = project_boxes([Box3D([1.0, 0.0, 0.0], [4.0, 1.0, 1.0])], cam, T_OPTICAL_BODY, near=0.1,
                      clip="drop")
    np.testing.assert_allclose(r.xyxy, [[-180.0, -260.0, 820.0, 740.0]])


def test_corrected_projection_drops_boxes_outside_the_image_and_matches_opencv():
    cam = deployed_camera()
    boxes = [Box3D([10, 30, 0], [1, 1, 1]), Box3D([7.0, 1.0, 0.3], [2.0, 1.0, 1.5], yaw=0.4)]
    p = project_boxes(boxes, cam, T_OPTICAL_BODY)
    assert p.box_index.tolist() == [1] and p.kind == "corrected" and p.n_boxes == 2
    # oriented corners written out by hand, projected by OpenCV
    c, s = np.cos(0.4), np.sin(0.4)
    pts = []
    for lx, ly in ((1, 0.5), (-1, 0.5), (-1, -0.5), (1, -0.5)):
        for z in (0.3 - 0.75, 0.3 + 0.75):
            x, y = 7.0 + lx * c - ly * s, 1.0 + lx * s + ly * c
            pts.append([-y, -z, x])
    uv, _ = cv2.projectPoints(np.array(pts), np.zeros(3), np.zeros(3), K_DEP, D_DEP)
    uv = uv.reshape(-1, 2)
    np.testing.assert_allclose(p.xyxy[0], [*uv.min(0), *uv.max(0)], atol=1e-6)


@pytest.mark.parametrize("frame", ["000000", "000001", "000002"])
def test_kitti_label_boxes_land_on_the_kitti_2d_labels(shared_file, frame):
    from workbench.fusion import iou_matrix
    from workbench.io.kitti import read_kitti_frame

    root = shared_file(f"kitti/training/label_2/{frame}.txt").parents[1]
    f = read_kitti_frame(root, frame)
    objs = [o for o in f.objects if o.box3d is not None]
    truth = np.array([o.box2d for o in objs], float)
    c = project_boxes([o.box3d for o in objs], f.camera, f.T_cam_lidar)
    assert c.box_index.tolist() == list(range(len(objs)))  # all labelled objects are in view
    iou = np.diag(iou_matrix(c.xyxy, truth))
    d = project_boxes_deployed([o.box3d for o in objs], f.camera, f.T_cam_lidar)
    iou_dep = np.diag(iou_matrix(d.xyxy, truth))
    print(f"KITTI {frame}: corrected mean IoU {iou.mean():.3f}, deployed {iou_dep.mean():.3f}")
    assert iou.min() > 0.85  # KITTI's 2D labels are the image extents of the 3D boxes
    assert iou.mean() >= iou_dep.mean()
