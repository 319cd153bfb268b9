"""Simulated calibration sessions: a board shown to a camera + LiDAR rig at varied poses.

:func:`simulate_calibration_session` places one calibration board per view (a thin
plate floating in an otherwise empty room, so that its plane and edges stand out in
the cloud), renders the camera image (:func:`~workbench.sim.camera.render_camera`)
and scans it with the LiDAR at the same instant, and writes the truth.

Poses (:func:`sample_board_poses`) are drawn so that a session covers what ROS
``camera_calibration`` measures: the board's position over the whole image (x, y),
its apparent size (distance) and its tilt (skew, up to ``max_tilt_deg``), with every
corner inside the image by at least ``margin_px`` and the printed pattern wholly in it.

Layout of a session folder ``DIR`` (a recording in the writer node's layout)::

    DIR/image/frame000000.jpg ...   board images (JPEG, BGR)
    DIR/image/timestamps.csv        "<sec>.<nanosec>, <n>", the same stamps as the clouds
    DIR/pcl/pcl000000.pcd ...       LiDAR scans of the board (ASCII PCD, the sensor's fields)
    DIR/pcl/timestamps.csv
    DIR/gt/labels000000.npy         per-point instance ids: the board's track_id (0), -1 else
    DIR/ground_truth.json           the recording ground truth (frames without boxes)
    DIR/camera_info.yaml            the TRUE camera (ROS camera_info / ost.yaml)
    DIR/calib_truth.json            the truth of the session (below)

``calib_truth.json``::

    {"format": "workbench.calib_session/1",
     "board": {"spec": "chessboard:9x6", "square": 0.025, "marker": null},
     "camera": <camera_info mapping of the true camera (CameraModel.to_dict)>,
     "camera_model": "plumb_bob", "T_cam_lidar": 4x4, "lidar": "mid70",
     "seed": 0, "scan_seconds": 0.3, "spread": 1.0,
     "views": [{"index": 0, "image": "image/frame000000.jpg", "cloud": "pcl/pcl000000.pcd",
                "labels": "gt/labels000000.npy", "stamp": {"sec": 0, "nanosec": 0},
                "T_cam_board": 4x4, "T_lidar_board": 4x4,
                "corners_px": [[u, v], ...],   # Board.object_points() order, null if not visible
                "board_lidar_points": n}]}

``corners_px`` are the true distorted pixels (``camera.project(T_cam_board @ X)``, pixel
centres at integers) of the board's object points. Each view is a static moment one
second after the previous one (stamp ``index`` seconds); the image and the cloud of a view
have the same stamp and show the same instant.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..camera.boards import Board
from ..camera.models import CameraModel
from ..errors import WorkbenchError
from ..geometry import check_transform, invert_transform, make_transform, transform_points
from ..io.calibration import camera_info_text
from ..io.recording import RecordingWriter, image_name, labels_name, pcd_name
from .camera import camera_T_cam_lidar, default_camera, render_camera
from .generate import frame_rng, frame_stamp
from .scene import BoardPlacement, Mount, Room, Scene
from .sensors import get_lidar, scan_with_labels

__all__ = [
    "CALIB_SESSION_FORMAT",
    "CALIB_TRUTH",
    "SESSION_MOUNT",
    "SESSION_ROOM",
    "board_corners_px",
    "sample_board_poses",
    "simulate_calibration_session",
]

CALIB_SESSION_FORMAT = "workbench.calib_session/1"
CALIB_TRUTH = "calib_truth.json"
#: The room of a session: empty, with space in front of the rig for boards up to ~4 m away.
SESSION_ROOM = Room(length=12.0, width=10.0, wall_height=3.0)
#: The rig's pose in the session room: 2 m from the back wall, 1.2 m up, facing +x.
SESSION_MOUNT = Mount(xyz=(2.0, 0.0, 1.2), yaw=0.0)
BOARD_TRACK_ID = 0
_MAX_TRIES = 200


def board_corners_px(
    camera: CameraModel, board: Board, T_cam_board: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """True distorted pixels of a board's object points and which of them are visible.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    T_cam_board : (4, 4) array_like

    Returns
    -------
    corners : (n_corners, 2) float64
        ``camera.project`` of :meth:`Board.object_points` (NaN where not projectable).
    visible : (n_corners,) bool
        In front of the camera, on the printed face's visible side, inside the image.
    """
    T = check_transform(T_cam_board, "T_cam_board")
    pts = transform_points(T, board.object_points())
    uv, valid = camera.project(pts)
    normal = T[:3, 2]  # board z (into the plate) in the camera frame
    facing = float(normal @ T[:3, 3]) > 0  # the camera is on the printed side
    inside = valid & (uv[:, 0] >= -0.5) & (uv[:, 0] <= camera.width - 0.5) & (
        uv[:, 1] >= -0.5) & (uv[:, 1] <= camera.height - 0.5)
    return uv, inside & facing


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation about the unit ``axis`` by ``angle`` radians."""
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _schedule(n: int, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Relative positions (ax, ay) in [0, 1]^2 that cover the image: a grid cycled in random order."""
    g = max(3, int(np.ceil(np.sqrt(n))))
    grid = [(i / (g - 1), j / (g - 1)) for j in range(g) for i in range(g)]
    out: list[tuple[float, float]] = []
    while len(out) < n:
        out.extend(grid[k] for k in rng.permutation(len(grid)))
    return [(float(np.clip(a + rng.uniform(-0.04, 0.04), 0, 1)),
             float(np.clip(b + rng.uniform(-0.04, 0.04), 0, 1))) for a, b in out[:n]]


def sample_board_poses(
    camera: CameraModel,
    board: Board,
    n: int,
    rng: np.random.Generator,
    *,
    margin_px: float = 20.0,
    max_tilt_deg: float = 45.0,
    size_range: tuple[float, float] = (0.2, 0.7),
    spread: float = 1.0,
    accept=None,
) -> list[np.ndarray]:
    """Board poses ``T_cam_board`` that cover the image, the sizes and the tilts.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    n : int
        Number of poses.
    rng : numpy.random.Generator
    margin_px : float
        Every corner at least this far inside the image (the printed pattern, plus a
        quarter square of white, is inside it too).
    max_tilt_deg : float
        Largest angle between the board's normal and the line of sight to its centre
        (the board turned away from facing the camera squarely), degrees.
    size_range : (float, float)
        Range of the board's apparent size, about ``sqrt(corner-quad area / image area)``
        (camera_calibration's ``size`` measure) for a board facing the camera; shrunk
        where a board does not fit.
    spread : float
        Fraction of the image the board positions span, in (0, 1]: 1 reaches the image's
        edges and corners, 0.5 keeps the boards in its middle (e.g. for extrinsics, so that
        each board is inside a LiDAR's narrower field of view).
    accept : callable, optional
        ``accept(T_cam_board) -> bool``: more constraints (e.g. inside the room).

    Returns
    -------
    list of (4, 4) ndarray
        In view order: positions cycle over a grid covering the image (the smaller
        boards nearer its edges), sizes and tilts are spread over their ranges, rolls
        within 25 degrees of the board's long side along the image's.

    Raises
    ------
    WorkbenchError
        When a pose meeting the constraints cannot be found (board too large for the image).
    """
    n = int(n)
    if n < 1:
        raise WorkbenchError(f"sample_board_poses: n must be >= 1, got {n}")
    if not 0 < spread <= 1:
        raise WorkbenchError(f"sample_board_poses: spread must be in (0, 1], got {spread}")
    W, H = camera.width, camera.height
    pts = board.object_points()
    x0, y0, x1, y1 = pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    ex = np.array(board.extent())
    q = board.square / 4  # the printed pattern plus a little white must be in the image
    outline = np.array([[ex[0] - q, ex[1] - q, 0], [ex[2] + q, ex[1] - q, 0],
                        [ex[2] + q, ex[3] + q, 0], [ex[0] - q, ex[3] + q, 0]], dtype=np.float64)
    side = np.sqrt((x1 - x0) * (y1 - y0))
    # a board taller than wide is turned a quarter turn in a landscape image (and back)
    base_roll = np.pi / 2 if (y1 - y0 > x1 - x0) == (W > H) and (y1 - y0) != (x1 - x0) else 0.0
    f = np.sqrt(camera.fx * camera.fy)
    # the smallest boards go to the image's edges and corners, the largest to its middle
    # (a large board cannot move far), so that the position measures x and y span [0, 1]
    positions = _schedule(n, rng)
    ecc = np.array([max(abs(a - 0.5), abs(b - 0.5)) + 0.1 * np.hypot(a - 0.5, b - 0.5)
                    for a, b in positions])
    sizes = np.empty(n)
    sizes[np.argsort(-ecc, kind="stable")] = (
        np.linspace(size_range[0], size_range[1], n) if n > 1 else [np.mean(size_range)])
    tilts = rng.permutation(np.linspace(0.15, 1.0, n)) * np.deg2rad(max_tilt_deg) if n > 1 else [
        0.5 * np.deg2rad(max_tilt_deg)]
    poses = []
    for k in range(n):
        ax, ay = (0.5 + (c - 0.5) * spread for c in positions[k])
        size, tilt = float(sizes[k]), float(tilts[k])
        for _ in range(_MAX_TRIES):
            phi = rng.uniform(0, 2 * np.pi)
            roll = base_roll + rng.uniform(-np.deg2rad(25), np.deg2rad(25))
            R_board = _rotation(np.array([np.cos(phi), np.sin(phi), 0.0]), tilt) @ _rotation(
                np.array([0.0, 0.0, 1.0]), roll)
            dist = f * side / (size * np.sqrt(W * H))
            T = _place(camera, R_board, centre_b, dist, pts, outline, ax, ay, margin_px)
            if T is not None and (accept is None or accept(T)):
                poses.append(T)
                break
            size *= 0.98  # a smaller board fits more easily
        else:
            raise WorkbenchError(
                f"calibration session: could not place board {board.spec} (square "
                f"{board.square} m) in a {W}x{H} image with {margin_px} px margins; use a "
                "smaller board or fewer constraints")
    return poses


def _align(d: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the optical axis (0, 0, 1) onto the unit vector ``d``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    sin = np.linalg.norm(axis)
    if sin < 1e-12:
        return np.eye(3)
    return _rotation(axis / sin, float(np.arctan2(sin, d @ z)))


def _place(camera, R_board, centre_b, dist, pts, outline, ax, ay, margin):
    """Move the board until it sits at the relative image position ``(ax, ay)``.

    The board faces the camera (its normal along the line of sight to its centre) turned
    by ``R_board``, at ``dist`` metres along that line. ``(ax, ay) = (0, 0)`` puts the
    board against the top-left of the image, ``(1, 1)`` against the bottom-right, the
    printed outline at least 2 px and every corner at least ``margin`` px inside. Returns
    ``T_cam_board`` or None when the board does not fit.
    """
    W, H = camera.width, camera.height
    edge = 2.0
    u, v = W / 2.0, H / 2.0
    for _ in range(12):
        ray = camera.unproject(np.array([[u, v]]))[0]
        R = _align(ray) @ R_board
        T = make_transform(R, ray * dist - R @ centre_b)
        ouv, ovalid = camera.project(transform_points(T, outline))
        uv, valid = camera.project(transform_points(T, pts))
        if not (ovalid.all() and valid.all()):
            return None
        lo = np.minimum(ouv.min(axis=0) - edge, uv.min(axis=0) - margin)
        hi = np.maximum(ouv.max(axis=0) + edge, uv.max(axis=0) + margin)
        span = hi - lo
        if span[0] > W - 1 or span[1] > H - 1:
            return None
        want = np.array([ax * (W - 1 - span[0]), ay * (H - 1 - span[1])])
        delta = want - lo
        if np.abs(delta).max() < 0.25:
            break
        u = float(np.clip(u + delta[0], 0, W - 1))
        v = float(np.clip(v + delta[1], 0, H - 1))
    if lo.min() < -0.5 or hi[0] > W - 0.5 or hi[1] > H - 0.5:
        return None
    return T


def simulate_calibration_session(
    out_dir: str | os.PathLike,
    board: Board,
    views: int,
    seed: int,
    camera_model: str = "plumb_bob",
    *,
    camera: CameraModel | None = None,
    T_cam_lidar: np.ndarray | None = None,
    lidar: str = "mid70",
    scan_seconds: float = 0.3,
    margin_px: float = 20.0,
    max_tilt_deg: float = 45.0,
    spread: float = 1.0,
    supersample: int = 3,
    noise_sigma: float = 1.5,
    blur_sigma: float = 0.8,
    jpeg_quality: int = 95,
    progress: bool = True,
    overwrite: bool = False,
) -> Path:
    """Write a calibration session: board images, LiDAR scans of the board and the truth.

    Parameters
    ----------
    out_dir : path-like
        Destination folder (must not exist or be empty unless ``overwrite``).
    board : Board
        The board shown (chessboard or ChArUco).
    views : int
        Number of views (board poses), >= 1.
    seed : int
        Seed of the poses and of the image and LiDAR noise; the same seed gives
        byte-identical files.
    camera_model : {"plumb_bob", "equidistant"}
        The true camera when ``camera`` is not given (:func:`default_camera`).
    camera : CameraModel, optional
        The true camera.
    T_cam_lidar : (4, 4) array_like, optional
        The true extrinsics (default :func:`camera_T_cam_lidar`).
    lidar : str
        Simulated LiDAR (a key of :data:`~workbench.sim.sensors.LIDARS`).
    scan_seconds : float
        Integration time of a rosette LiDAR's scan of each view (the board is held
        still); a spinning LiDAR gives one revolution.
    margin_px, max_tilt_deg, spread
        See :func:`sample_board_poses`.
    supersample, noise_sigma, blur_sigma
        See :func:`~workbench.sim.camera.render_camera`.
    jpeg_quality : int
        JPEG quality of the images.
    progress : bool
        Show a progress bar over the views.
    overwrite : bool
        Replace an existing ``out_dir`` once the new session is complete.

    Returns
    -------
    Path
        ``out_dir`` (layout in the module docstring).
    """
    if not isinstance(board, Board):
        raise WorkbenchError(f"board: expected a workbench.camera.Board, got {type(board).__name__}")
    if int(views) < 1:
        raise WorkbenchError(f"views must be >= 1, got {views}")
    if not scan_seconds > 0:
        raise WorkbenchError(f"scan_seconds must be > 0, got {scan_seconds}")
    cam = camera if camera is not None else default_camera(camera_model)
    T_cl = camera_T_cam_lidar() if T_cam_lidar is None else check_transform(T_cam_lidar, "T_cam_lidar")
    sensor = get_lidar(lidar)
    room, mount = SESSION_ROOM, SESSION_MOUNT
    T_room_cam = mount.T_room_lidar @ invert_transform(T_cl)
    placement_kw = dict(spec=board.spec, square=board.square, marker=board.marker,
                        track_id=BOARD_TRACK_ID)
    probe = BoardPlacement(T_room_board=np.eye(4), **placement_kw)
    x0, y0, x1, y1 = probe.face_extent()
    plate = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=np.float64)

    def inside_room(T_cam_board: np.ndarray) -> bool:
        q = transform_points(T_room_cam @ T_cam_board, plate)
        return bool(room.contains_xy(q[:, :2], 0.2).all()
                    and (q[:, 2] > 0.05).all() and (q[:, 2] < room.wall_height - 0.05).all())

    pose_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 3]))
    poses = sample_board_poses(cam, board, int(views), pose_rng, margin_px=margin_px,
                               max_tilt_deg=max_tilt_deg, spread=spread, accept=inside_room)
    T_lidar_cam = invert_transform(T_cl)
    view_entries = []
    with RecordingWriter(out_dir, overwrite=overwrite) as writer:
        writer.write_file("camera_info.yaml", camera_info_text(cam).encode())
        for k in tqdm(range(len(poses)), desc=f"calib session {board.spec}", unit="view",
                      disable=not progress):
            T_cam_board = poses[k]
            T_room_board = T_room_cam @ T_cam_board
            scene = Scene(room=room, mount=mount, seed=int(seed),
                          boards=(BoardPlacement(T_room_board=T_room_board, **placement_kw),))
            t = float(k)  # one second between views; the board is still during a view
            stamp = frame_stamp(k, 1.0)
            cloud, labels = scan_with_labels(scene, t, sensor, frame_rng(seed, k),
                                             duration=scan_seconds)
            img_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2, k]))
            frame = render_camera(scene, t, cam, T_cl, img_rng, supersample=supersample,
                                  noise_sigma=noise_sigma, blur_sigma=blur_sigma)
            n_img = writer.add_image(frame.image, stamp, quality=jpeg_quality)
            n_board = int((labels == BOARD_TRACK_ID).sum())
            n = writer.add(cloud, stamp, labels=labels)
            uv, visible = board_corners_px(cam, board, T_cam_board)
            view_entries.append({
                "index": k,
                "image": f"image/{image_name(n_img)}",
                "cloud": f"pcl/{pcd_name(n)}",
                "labels": f"gt/{labels_name(n)}",
                "stamp": {"sec": int(stamp[0]), "nanosec": int(stamp[1])},
                "T_cam_board": (T_cam_board + 0.0).tolist(),
                "T_lidar_board": (T_lidar_cam @ T_cam_board + 0.0).tolist(),
                "corners_px": [[float(a), float(b)] if ok else None
                               for (a, b), ok in zip(uv, visible, strict=True)],
                "board_lidar_points": n_board,
            })
        truth = {
            "format": CALIB_SESSION_FORMAT,
            "board": {"spec": board.spec, "square": float(board.square),
                      "marker": None if board.marker is None else float(board.marker)},
            "camera": cam.to_dict(),
            "camera_model": cam.distortion_model,
            "T_cam_lidar": (T_cl + 0.0).tolist(),
            "lidar": sensor.name,
            "seed": int(seed),
            "scan_seconds": float(scan_seconds),
            "spread": float(spread),
            "views": view_entries,
        }
        writer.write_json(CALIB_TRUTH, truth)
        meta = {
            "lidar": sensor.name,
            "seed": int(seed),
            "sensor_pose": {"frame": "room", "xyz": list(mount.xyz), "yaw": mount.yaw,
                            "T_room_lidar": (mount.T_room_lidar + 0.0).tolist()},
            "classes": ["board"],
            "session": CALIB_TRUTH,
        }
        return writer.finish(meta)
