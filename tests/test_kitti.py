"""KITTI reader (workbench.io.kitti) against KITTI's own matrices and labels.

Every reference number here is computed in the test from the text of the KITTI files
(parsed independently with plain numpy), never from the workbench's own output.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import DataMissingError, WorkbenchError
from workbench.geometry import box_corners_3d, transform_points
from workbench.io.kitti import (
    KittiError,
    kitti_frame_id,
    read_kitti_calib,
    read_kitti_frame,
    read_kitti_labels,
    read_kitti_velodyne,
)
from workbench.types import Box3D

FRAMES = ["000000", "000001", "000002"]


def _plain_calib(path) -> dict[str, np.ndarray]:
    """The calib file as plain numpy: KEY -> values, padded to 4x4 where KITTI pads them."""
    out = {}
    for line in open(path, encoding="utf-8"):
        if ":" in line:
            key, values = line.split(":", 1)
            out[key.strip()] = np.array([float(v) for v in values.split()])
    P2 = out["P2"].reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = out["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3, :] = out["Tr_velo_to_cam"].reshape(3, 4)
    return {"P2": P2, "R0": R0, "Tr": Tr}


@pytest.fixture(scope="module")
def kitti_dir():
    from workbench.io.shared import shared_data_dir

    root = shared_data_dir() / "kitti" / "training"
    return root


@pytest.fixture(scope="module")
def frames(kitti_dir):
    if not all((kitti_dir / "calib" / f"{f}.txt").exists() for f in FRAMES):
        return None
    return {f: read_kitti_frame(kitti_dir, f) for f in FRAMES}


@pytest.fixture
def kitti(shared_file, frames):
    for f in FRAMES:
        for sub, ext in (("calib", "txt"), ("velodyne", "bin"), ("image_2", "png"),
                         ("label_2", "txt")):
            shared_file(f"kitti/training/{sub}/{f}.{ext}")
    return frames


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union


def _inside(points: np.ndarray, box: Box3D) -> np.ndarray:
    d = points - box.center
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    return np.all(np.abs(local) <= box.size / 2, axis=1)


# -- the frame as a whole -----------------------------------------------------------------------


@pytest.mark.parametrize("fid", FRAMES)
def test_frame_contents(kitti, shared_file, fid):
    frame = kitti[fid]
    size = shared_file(f"kitti/training/velodyne/{fid}.bin").stat().st_size
    assert frame.frame_id == fid
    assert len(frame.cloud) == size // 16
    assert frame.cloud.points.dtype == np.float32
    assert set(frame.cloud.fields) == {"intensity"}
    raw = np.fromfile(shared_file(f"kitti/training/velodyne/{fid}.bin"), np.float32).reshape(-1, 4)
    np.testing.assert_array_equal(frame.cloud.points, raw[:, :3])
    np.testing.assert_array_equal(frame.cloud.fields["intensity"], raw[:, 3])
    import cv2

    image = cv2.imread(str(shared_file(f"kitti/training/image_2/{fid}.png")))
    assert frame.image.dtype == np.uint8 and frame.image.shape == image.shape
    np.testing.assert_array_equal(frame.image, image)
    assert frame.camera.size == (image.shape[1], image.shape[0])
    np.testing.assert_array_equal(frame.camera.D, np.zeros(5))
    plain = _plain_calib(shared_file(f"kitti/training/calib/{fid}.txt"))
    np.testing.assert_array_equal(frame.camera.K, plain["P2"][:, :3])
    np.testing.assert_array_equal(frame.calib.P2, plain["P2"])
    n_rows = sum(1 for line in open(shared_file(f"kitti/training/label_2/{fid}.txt")) if line.split())
    assert len(frame.objects) == n_rows


@pytest.mark.parametrize("fid", FRAMES)
def test_projection_equals_kitti_matrices(kitti, shared_file, fid):
    """camera.project(T_cam_lidar @ X) == P2 @ R0_rect @ Tr_velo_to_cam @ X to 1e-6 px."""
    frame = kitti[fid]
    plain = _plain_calib(shared_file(f"kitti/training/calib/{fid}.txt"))
    X = frame.cloud.points.astype(np.float64)
    Xh = np.hstack([X, np.ones((len(X), 1))])
    proj = (plain["P2"] @ plain["R0"] @ plain["Tr"] @ Xh.T).T
    front = proj[:, 2] > 1.0  # at least 1 m in front of the camera
    assert front.sum() > 10_000
    uv_ref = proj[front, :2] / proj[front, 2:]
    uv, valid = frame.camera.project(transform_points(frame.T_cam_lidar, X[front]))
    assert valid.all()
    err = np.abs(uv - uv_ref).max()
    assert err < 1e-6, err
    # points behind the camera are flagged, not drawn
    behind = proj[:, 2] < -1.0
    assert behind.any()
    _, valid_b = frame.camera.project(transform_points(frame.T_cam_lidar, X[behind]))
    assert not valid_b.any()


# -- labels -------------------------------------------------------------------------------------


@pytest.mark.parametrize("fid", FRAMES)
def test_box_corners_match_the_kitti_box(kitti, shared_file, fid):
    """The LiDAR-frame Box3D's corners, taken back to the rectified camera frame, are KITTI's.

    KITTI's corners are built here from the raw label numbers (R_y(ry) about the camera's y
    axis, bottom centre). The Box3D is z-rotated in the LiDAR frame, so it differs from the
    KITTI box only by the tilt between the LiDAR z axis and the camera's -y axis.
    """
    frame = kitti[fid]
    plain = _plain_calib(shared_file(f"kitti/training/calib/{fid}.txt"))
    T_rect_lidar = plain["R0"] @ plain["Tr"]
    z_lidar_in_rect = T_rect_lidar[:3, 2] / np.linalg.norm(T_rect_lidar[:3, 2])
    tilt = np.arccos(np.clip(-z_lidar_in_rect[1], -1, 1))
    assert 0 < tilt < np.radians(1.5)
    rows = [line.split() for line in open(shared_file(f"kitti/training/label_2/{fid}.txt"))]
    rows = [r for r in rows if r]
    assert len(rows) == len(frame.objects)
    for row, obj in zip(rows, frame.objects, strict=True):
        assert obj.type == row[0]
        assert obj.box2d == tuple(float(v) for v in row[4:8])
        if row[0] == "DontCare":
            assert obj.box3d is None and obj.is_dontcare
            continue
        h, w, length, x, y, z, ry = (float(v) for v in row[8:15])
        c, s = np.cos(ry), np.sin(ry)
        R_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        local = np.array([[a * length / 2, -b, e * w / 2]  # x: length, y: down (0 bottom), z: width
                          for b in (0.0, h) for a, e in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        kitti_corners = local @ R_y.T + [x, y, z]
        box = obj.box3d
        assert box.frame == "lidar" and box.label == row[0]
        np.testing.assert_allclose(box.size, [length, w, h])
        ours = transform_points(T_rect_lidar, box_corners_3d(box))
        radius = 0.5 * np.sqrt(length**2 + w * w + h * h)
        err = np.linalg.norm(ours - kitti_corners, axis=1).max()
        assert err <= 1.05 * tilt * radius + 1e-6, (obj.type, err, tilt * radius)
        # the geometric centre is half a height above KITTI's bottom centre
        centre_rect = transform_points(T_rect_lidar, box.center[None])[0]
        np.testing.assert_allclose(centre_rect, [x, y - h / 2, z], atol=1e-9)
        # KITTI's mounting (cam z = lidar x, cam x = -lidar y): yaw = -ry - pi/2 up to the tilt
        dyaw = np.angle(np.exp(1j * (box.yaw - (-ry - np.pi / 2))))
        assert abs(dyaw) < 2 * tilt
        # the raw camera-frame values are kept
        np.testing.assert_array_equal(obj.dimensions_hwl, [h, w, length])
        np.testing.assert_array_equal(obj.location_cam, [x, y, z])
        assert obj.rotation_y == ry
        np.testing.assert_allclose(obj.corners_rect(), kitti_corners, atol=1e-12)


def test_projected_3d_boxes_overlap_2d_labels(kitti):
    """The 8 projected corners' bounding rectangle (clipped) overlaps the 2D label.

    KITTI's 2D boxes are the image extents of the same objects, annotated on the image: an
    object fully in view (truncated < 0.3) has its projected 3D box nearly coincide with it.
    """
    ious, strict = [], []
    for frame in kitti.values():
        w, h = frame.camera.size
        for obj in frame.objects:
            if obj.is_dontcare:
                continue
            uv, valid = frame.camera.project(
                transform_points(frame.T_cam_lidar, box_corners_3d(obj.box3d)))
            assert valid.all()
            rect = (max(uv[:, 0].min(), 0.0), max(uv[:, 1].min(), 0.0),
                    min(uv[:, 0].max(), w - 1.0), min(uv[:, 1].max(), h - 1.0))
            iou = _iou(rect, obj.box2d)
            ious.append(iou)
            inside = (uv[:, 0].min() >= 0 and uv[:, 1].min() >= 0
                      and uv[:, 0].max() <= w - 1 and uv[:, 1].max() <= h - 1)
            if obj.truncated < 0.3 and inside:
                strict.append(iou)
    mean = float(np.mean(ious))
    print(f"KITTI 000000-000002: mean IoU of projected 3D boxes vs 2D labels = {mean:.4f} "
          f"over {len(ious)} objects (min {min(ious):.4f}); untruncated in-image: "
          f"{np.mean(strict):.4f} over {len(strict)}")
    assert len(ious) == 6
    assert len(strict) >= 5
    assert np.mean(strict) > 0.7 and min(strict) > 0.5


def test_lidar_points_fall_inside_labelled_boxes(kitti):
    """KITTI boxes hold their object's points: an independent check of the frame conversion.

    Each labelled object contains LiDAR points, and those points project inside the object's
    own 2D label (the image annotation), which a wrong centre, yaw or axis would break.
    """
    counts = {}
    for frame in kitti.values():
        pts = frame.cloud.points.astype(np.float64)
        for obj in frame.objects:
            if obj.is_dontcare:
                continue
            inside = _inside(pts, obj.box3d)
            n = int(inside.sum())
            counts[(frame.frame_id, obj.type)] = n
            assert n >= 5, (frame.frame_id, obj.type, n)
            uv, valid = frame.camera.project(transform_points(frame.T_cam_lidar, pts[inside]))
            x1, y1, x2, y2 = obj.box2d
            in2d = valid & (uv[:, 0] >= x1 - 3) & (uv[:, 0] <= x2 + 3) & (uv[:, 1] >= y1 - 3) & (
                uv[:, 1] <= y2 + 3)
            assert in2d.mean() > 0.9, (frame.frame_id, obj.type, in2d.mean())
            # a box at the wrong place (moved by one length along its heading) is nearly empty
            shifted = Box3D(center=obj.box3d.center + obj.box3d.size[0] * np.array(
                [np.cos(obj.box3d.yaw), np.sin(obj.box3d.yaw), 0.0]), size=obj.box3d.size,
                yaw=obj.box3d.yaw)
            if obj.type == "Car":
                assert _inside(pts, shifted).sum() < n / 3
    cars = [n for (_, kind), n in counts.items() if kind == "Car"]
    print("points inside each labelled box:", counts)
    assert len(cars) == 2


# -- bad files ----------------------------------------------------------------------------------

GOOD_CALIB = {
    "P0": "7.0e+02 0 6.0e+02 0 0 7.0e+02 1.8e+02 0 0 0 1 0",
    "P1": "7.0e+02 0 6.0e+02 -3.8e+02 0 7.0e+02 1.8e+02 0 0 0 1 0",
    "P2": "7.0e+02 0 6.0e+02 4.5e+01 0 7.0e+02 1.8e+02 -0.3 0 0 1 0.005",
    "P3": "7.0e+02 0 6.0e+02 -3.3e+02 0 7.0e+02 1.8e+02 2.3 0 0 1 0.003",
    "R0_rect": "1 0 0 0 1 0 0 0 1",
    "Tr_velo_to_cam": "0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27",
    "Tr_imu_to_velo": "1 0 0 -0.8 0 1 0 0.3 0 0 1 -0.8",
}


def _write_calib(path, **changes):
    lines = []
    for key, val in {**GOOD_CALIB, **changes}.items():
        if val is not None:
            lines.append(f"{key}: {val}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_hand_made_calib_reads(tmp_path):
    calib = read_kitti_calib(_write_calib(tmp_path / "c.txt"))
    assert calib.P2.shape == (3, 4) and calib.R0_rect.shape == (3, 3)
    assert calib.Tr_imu_to_velo.shape == (3, 4)
    # lidar x forward -> camera z forward; the P2 baseline goes into T_cam_lidar
    T = calib.T_cam_lidar()
    p = transform_points(T, np.array([[10.0, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(p, [0.0 + 45 / 700 - 0.005 * 600 / 700, -0.08 + (-0.3 - 0.005 * 180)
                                   / 700, 9.73 + 0.005], atol=1e-12)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"Tr_velo_to_cam": None}, r"c\.txt.*missing key.*Tr_velo_to_cam"),
        ({"P2": "1 2 3"}, r"c\.txt:3 \(P2\): expected 12 values"),
        ({"R0_rect": "1 0 0 0 1 0 0 0 x"}, r"c\.txt:5 \(R0_rect\): values are not all numbers"),
        ({"P0": "0 0 6.0e+02 0 0 7.0e+02 1.8e+02 0 0 0 1 0"}, r"c\.txt:1 \(P0\).*camera matrix"),
        ({"R0_rect": "1 0 0 0 1 0 0 0 nan"}, r"c\.txt:5 \(R0_rect\): values must be finite"),
    ],
)
def test_bad_calib_names_file_line_and_key(tmp_path, changes, pattern):
    with pytest.raises(KittiError, match=pattern):
        read_kitti_calib(_write_calib(tmp_path / "c.txt", **changes))


def test_bad_calib_lines(tmp_path):
    path = _write_calib(tmp_path / "c.txt")
    path.write_text(path.read_text() + "garbage without colon\n")
    with pytest.raises(KittiError, match=r"c\.txt:8: expected 'KEY: numbers'"):
        read_kitti_calib(path)
    path = _write_calib(tmp_path / "c.txt")
    path.write_text(path.read_text() + f"P2: {GOOD_CALIB['P2']}\n")
    with pytest.raises(KittiError, match=r"c\.txt:8 \(P2\): appears twice"):
        read_kitti_calib(path)
    with pytest.raises(DataMissingError, match="calibration file missing"):
        read_kitti_calib(tmp_path / "nope.txt")
    assert issubclass(KittiError, WorkbenchError)


def test_velodyne_size_must_be_a_multiple_of_16(tmp_path):
    pts = np.arange(20, dtype=np.float32).reshape(5, 4)
    path = tmp_path / "v.bin"
    path.write_bytes(pts.tobytes())
    cloud = read_kitti_velodyne(path)
    np.testing.assert_array_equal(cloud.points, pts[:, :3])
    np.testing.assert_array_equal(cloud.fields["intensity"], pts[:, 3])
    path.write_bytes(pts.tobytes()[:-4])
    with pytest.raises(KittiError, match=r"v\.bin: size 76 bytes is not a multiple of 16"):
        read_kitti_velodyne(path)
    path.write_bytes(b"")
    assert len(read_kitti_velodyne(path)) == 0
    with pytest.raises(DataMissingError):
        read_kitti_velodyne(tmp_path / "none.bin")


def test_bad_labels(tmp_path):
    calib = read_kitti_calib(_write_calib(tmp_path / "c.txt"))
    path = tmp_path / "l.txt"
    path.write_text("Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n"
                    "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n")
    objs = read_kitti_labels(path, calib)
    assert [o.type for o in objs] == ["Car", "DontCare"]
    assert objs[1].box3d is None and objs[0].score is None and objs[1].line == 2
    assert [o.type for o in read_kitti_labels(path, calib, dontcare=False)] == ["Car"]
    path.write_text(path.read_text() + "Car 0.00 0 1.85 387.63 181.54 423.81\n")
    with pytest.raises(KittiError, match=r"l\.txt:3: expected 15 columns"):
        read_kitti_labels(path, calib)
    path.write_text("Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 wide 3.69 -16.53 2.39 58.49 1.57\n")
    with pytest.raises(KittiError, match=r"l\.txt:1 \(w\): 'wide' is not a number"):
        read_kitti_labels(path, calib)
    path.write_text("Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 -1 -16.53 2.39 58.49 1.57\n")
    with pytest.raises(KittiError, match=r"l\.txt:1: .*positive h w l"):
        read_kitti_labels(path, calib)
    path.write_text("Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57 0.93\n")
    assert read_kitti_labels(path, calib)[0].score == pytest.approx(0.93)


def test_frame_errors(tmp_path):
    with pytest.raises(DataMissingError, match="training folder does not exist"):
        read_kitti_frame(tmp_path / "none", 0)
    (tmp_path / "calib").mkdir()
    _write_calib(tmp_path / "calib" / "000007.txt")
    with pytest.raises(DataMissingError, match=r"velodyne.000007\.bin"):
        read_kitti_frame(tmp_path, 7)
    (tmp_path / "velodyne").mkdir()
    (tmp_path / "velodyne" / "000007.bin").write_bytes(np.zeros(8, np.float32).tobytes())
    with pytest.raises(DataMissingError, match=r"image_2.000007\.png"):
        read_kitti_frame(tmp_path, "7")
    (tmp_path / "image_2").mkdir()
    (tmp_path / "image_2" / "000007.png").write_bytes(b"not a png")
    with pytest.raises(KittiError, match="not an image"):
        read_kitti_frame(tmp_path, "000007")
    import cv2

    cv2.imwrite(str(tmp_path / "image_2" / "000007.png"), np.zeros((10, 20, 3), np.uint8))
    frame = read_kitti_frame(tmp_path, 7)  # no label_2: no objects
    assert frame.objects == [] and frame.camera.size == (20, 10) and len(frame.cloud) == 2
    assert kitti_frame_id(12) == "000012"
    for bad in ("abc", "1234567", -1):
        with pytest.raises(WorkbenchError, match="frame id"):
            kitti_frame_id(bad)


LABEL_DONTCARE = "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n"


@pytest.mark.parametrize("occluded", ["nan", "inf", "1.5", "7", "-2", "1e308"])
def test_label_occluded_must_be_a_small_integer(tmp_path, occluded):
    """A DontCare row with NaN ``occluded`` gave a bare ValueError from int(nan)."""
    calib = read_kitti_calib(_write_calib(tmp_path / "c.txt"))
    path = tmp_path / "l.txt"
    path.write_text(LABEL_DONTCARE + LABEL_DONTCARE.replace("-1 -1 -10", f"-1 {occluded} -10"))
    with pytest.raises(KittiError, match=rf"l\.txt:2 \(occluded\): expected an integer -1\.\.3"
                                         rf".*got '{occluded}'"):
        read_kitti_labels(path, calib)


def test_labels_and_calib_that_are_not_utf8_name_the_line(tmp_path):
    calib_path = _write_calib(tmp_path / "c.txt")
    calib = read_kitti_calib(calib_path)
    path = tmp_path / "l.txt"
    path.write_bytes(LABEL_DONTCARE.encode() + b"Car\xe9 0.00 0 1.85 387.63 181.54 423.81 203.12 "
                     b"1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n")
    with pytest.raises(KittiError, match=r"l\.txt:2: not UTF-8 text \(byte 0xe9\)"):
        read_kitti_labels(path, calib)
    calib_path.write_bytes(calib_path.read_bytes().replace(b"R0_rect", b"R0_r\xffct"))
    with pytest.raises(KittiError, match=r"c\.txt:5: not UTF-8 text"):
        read_kitti_calib(calib_path)
