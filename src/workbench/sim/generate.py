"""Write a simulated recording in the deployed writer node's layout, with ground truth.

With a camera (``simulate(..., camera="plumb_bob")``, ``workbench sim --camera``) the
recording also holds, beside the LiDAR files (which stay byte-identical to a run
without a camera)::

    DIR/image/frame000000.jpg ...   the camera image of each LiDAR frame (JPEG, BGR)
    DIR/image/timestamps.csv        "<sec>.<nanosec>, <n>": the cloud's stamp + image_delay
    DIR/camera_info.yaml            the TRUE camera (ROS camera_info / ost.yaml)
    DIR/gt/instances000000.png      16-bit PNG instance ids: track_id + 1, 0 = background

and ``ground_truth.json`` gains a top-level ``"camera"`` entry::

    "camera": {"camera_info": "camera_info.yaml", "model": "plumb_bob",
               "T_cam_lidar": 4x4, "image_delay_s": 0.0,
               "supersample": 3, "noise_sigma": 1.5, "blur_sigma": 0.8,
               "box_2d": "[x_min, y_min, x_max, y_max] inclusive pixel indices",
               "instances": "16-bit PNG, track_id + 1, 0 = background"}

and, per frame entry, the keys::

    "image": "image/frame000000.jpg", "image_stamp": {"sec": s, "nanosec": ns},
    "instances": "gt/instances000000.png",
    "boxes_2d": [{"track_id": id, "class": str, "box": [x_min, y_min, x_max, y_max] | null,
                  "n_pixels": n}, ...]     # aligned with "boxes"

The image of frame ``k`` shows the scene at ``k / rate_hz + image_delay`` seconds and is
stamped with that time: by default (``image_delay = 0``) the image and the cloud show
the same instant and have equal stamps. ``box`` is the bounding box of the object's
visible pixels in the instance image (occlusion-aware; null when it covers no pixel
centre), ``n_pixels`` their number.

A scene with lane markings (:func:`workbench.sim.lanes.make_road_scene`, ``workbench sim
--road``) adds a top-level ``"road"`` entry (:func:`workbench.sim.lanes.road_truth`): each
painted line's name, colour, width, dash pattern and centre polyline ``[[x, y, z], ...]``
on the floor in the LiDAR frame, with its arc length ``"s"`` along the lane.

With a sensor path (``simulate(..., path=SensorPath(...))``, ``workbench sim --path``,
:mod:`workbench.sim.path`) the sensor drives through the room, and the recording also
holds (files of a run without a path are unchanged)::

    DIR/poses.csv        the true T_map_lidar of every cloud (workbench.io.poses)
    DIR/map/map.yaml     the room's nav2 map (map_saver layout; map frame = room frame)
    DIR/map/map.pgm

``ground_truth.json`` gains ``"sensor_path"`` (the path), ``"map"`` (``{"yaml":
"map/map.yaml", "frame": "map", "furniture": bool, ...}``) and ``"poses": "poses.csv"``;
``"sensor_pose"`` is the start pose. Each frame entry gains ``"boxes_map"``: the same boxes
in the map frame (aligned with ``"boxes"``, each with ``"class"``, ``"n_points"`` and
``"on_map"``, true for a static crate drawn on the map).

A sensor standing still (no path) writes the same map and poses with ``write_map=True``
(``workbench sim --map``): every row of ``poses.csv`` is the fixed mount pose and
``"sensor_path"`` is absent; the clouds, images and their truth are those of a run without
it (the scene is scanned from the same mount).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..camera.models import CameraModel
from ..errors import WorkbenchError
from ..geometry import check_transform
from ..io.recording import RecordingWriter, image_name
from .path import SensorPath, check_path_clear
from .scene import CLASSES, Scene, SceneConfig, make_scene
from .sensors import get_lidar, scan_with_labels

__all__ = ["simulate", "frame_rng", "frame_stamp", "image_rng"]


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """Noise generator of frame ``index``: independent of how many frames are simulated."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 1, int(index)]))


def image_rng(seed: int, index: int) -> np.random.Generator:
    """Image noise generator of frame ``index`` (a stream apart from the LiDAR's)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 2, int(index)]))


def frame_stamp(index: int, rate_hz: float, start: tuple[int, int] = (0, 0)) -> tuple[int, int]:
    """``(sec, nanosec)`` of frame ``index`` at ``rate_hz``, exact in integer nanoseconds."""
    ns = start[0] * 1_000_000_000 + start[1] + round(index * 1e9 / rate_hz)
    return ns // 1_000_000_000, ns % 1_000_000_000


def simulate(
    out_dir: str | os.PathLike,
    frames: int,
    seed: int,
    lidar: str = "mid70",
    rate_hz: float = 10.0,
    progress: bool = True,
    *,
    scene: Scene | None = None,
    config: SceneConfig | None = None,
    overwrite: bool = False,
    start_stamp: tuple[int, int] = (0, 0),
    camera: str | CameraModel | None = None,
    T_cam_lidar: np.ndarray | None = None,
    image_delay: float = 0.0,
    supersample: int = 3,
    jpeg_quality: int = 95,
    path: SensorPath | None = None,
    map_resolution: float = 0.05,
    map_furniture: bool = True,
    write_map: bool = False,
) -> Path:
    """Simulate ``frames`` LiDAR frames and write them as a recording folder.

    Frame ``k`` is at scene time ``k / rate_hz`` and stamped ``start_stamp`` plus
    that time. A rosette sensor integrates ``1 / rate_hz`` seconds per frame
    (10k points at 10 Hz); a spinning sensor gives one revolution. The output
    (see :mod:`workbench.io.recording`): ``pcl/pclNNNNNN.pcd`` (ASCII, the
    sensor's fields), ``pcl/timestamps.csv``, ``gt/labelsNNNNNN.npy``,
    ``ground_truth.json`` (boxes in the sensor frame) and ``scene.json``; with a
    ``camera``, the images and their ground truth (module docstring). The folder
    appears only when complete; the same seed gives byte-identical files.

    Parameters
    ----------
    out_dir : path-like
        Destination folder (must not exist or be empty unless ``overwrite``).
    frames : int
        Number of frames, >= 1.
    seed : int
        Seed of the scene (unless ``scene`` is given) and of the sensor noise.
    lidar : {"mid70", "vlp16", "hdl64"}
        Simulated sensor, a key of :data:`~workbench.sim.sensors.LIDARS`.
    rate_hz : float
        Frame rate, Hz.
    progress : bool
        Show a tqdm progress bar.
    scene : Scene, optional
        Use this scene instead of ``make_scene(seed, config)``.
    config : SceneConfig, optional
        Scene generation parameters.
    overwrite : bool
        Replace an existing ``out_dir`` once the new recording is complete.
    start_stamp : (int, int)
        ``(sec, nanosec)`` of the first frame.
    camera : {"plumb_bob", "equidistant"} or CameraModel, optional
        Add a camera image per frame (:func:`~workbench.sim.camera.default_camera` for
        a name). None (default): LiDAR only.
    T_cam_lidar : (4, 4) array_like, optional
        The camera's mounting (default :func:`~workbench.sim.camera.camera_T_cam_lidar`).
    image_delay : float
        Seconds between a cloud's instant and its image's (>= 0; the image shows the
        scene at that later time and is stamped with it).
    supersample : int
        Sub-pixel rays per pixel and axis (odd).
    jpeg_quality : int
        JPEG quality of the images.
    path : SensorPath, optional
        Drive the sensor along this path (module docstring): frame ``k`` is scanned from
        ``path.mount(k / rate_hz)``. Without ``scene``, the objects are placed in view of
        the path's start pose (``config.mount`` is replaced by it); when a crate of the
        seed's scene stands on the path, the objects are placed again with the crates
        keeping clear of it (``SceneConfig.keep_clear``). The path must keep 0.3 m from the
        walls, and from the crates of a given ``scene``. Writes ``poses.csv`` and ``map/``.
    map_resolution : float
        With ``path``: metres per cell of the written map.
    map_furniture : bool
        With ``path`` or ``write_map``: draw the static crates on the map (walls always are).
    write_map : bool
        Without ``path``: also write ``map/`` and ``poses.csv`` (the fixed pose of the
        standing sensor at every stamp), for the deployed map crop (module docstring).

    Returns
    -------
    Path
        ``out_dir``.
    """
    if int(frames) < 1:
        raise WorkbenchError(f"simulate: frames must be >= 1, got {frames}")
    if not rate_hz > 0:
        raise WorkbenchError(f"simulate: rate_hz must be > 0, got {rate_hz}")
    sensor = get_lidar(lidar)
    cam = T_cl = None
    if camera is not None:
        from .camera import camera_T_cam_lidar, default_camera

        cam = default_camera(camera) if isinstance(camera, str) else camera
        if not isinstance(cam, CameraModel):
            raise WorkbenchError(
                f"simulate: camera must be 'plumb_bob', 'equidistant' or a CameraModel, "
                f"got {type(camera).__name__}")
        T_cl = (camera_T_cam_lidar() if T_cam_lidar is None
                else check_transform(T_cam_lidar, "T_cam_lidar"))
        if not 0 <= image_delay < 1.0 / rate_hz:
            raise WorkbenchError(
                f"simulate: image_delay must be in [0, {1.0 / rate_hz}) s, got {image_delay}")
    if path is not None and not isinstance(path, SensorPath):
        raise WorkbenchError(f"simulate: path must be a SensorPath, got {type(path).__name__}")
    if scene is not None:
        scn = scene
    elif path is not None:
        cfg = replace(config or SceneConfig(), mount=path.mount(0.0))
        scn = make_scene(seed, cfg)
        if cfg.keep_clear is None:
            try:
                check_path_clear(path, scn)
            except WorkbenchError as blocked:
                # a crate of this seed's scene stands on the path: place the objects again,
                # the crates keeping clear of it (a scene the path already passes is kept, so
                # a recording made before this existed is made again the same)
                try:
                    scn = make_scene(seed, replace(cfg, keep_clear=path.waypoints))
                except WorkbenchError:
                    raise blocked from None
    else:
        scn = make_scene(seed, config)
    if path is not None:
        check_path_clear(path, scn)
        scn = replace(scn, mount=path.mount(0.0))
    mount = scn.mount
    meta = {
        "lidar": sensor.name,
        "seed": int(seed),
        "rate_hz": float(rate_hz),
        "sensor_pose": {
            "frame": "room",
            "xyz": list(mount.xyz),
            "yaw": mount.yaw,
            "T_room_lidar": (mount.T_room_lidar + 0.0).tolist(),  # no -0.0
        },
        "classes": list(CLASSES),
    }
    if scn.road is not None:  # lane markings: the lines' polylines (LiDAR frame, on the floor)
        from .lanes import road_truth

        meta["road"] = road_truth(scn)
    if cam is not None:
        meta["camera"] = {
            "camera_info": "camera_info.yaml",
            "model": cam.distortion_model,
            "T_cam_lidar": (T_cl + 0.0).tolist(),
            "image_delay_s": float(image_delay),
            "supersample": int(supersample),
            "noise_sigma": _NOISE_SIGMA,
            "blur_sigma": _BLUR_SIGMA,
            "box_2d": "[x_min, y_min, x_max, y_max] inclusive pixel indices",
            "instances": "16-bit PNG, track_id + 1, 0 = background",
        }
    moving = (_Moving(scn, path, map_furniture) if path is not None or write_map
              else None)
    if moving is not None:
        meta.update(moving.meta(map_resolution))
    desc = f"sim {sensor.name}" + ("" if cam is None else f" + {cam.distortion_model} camera")
    with RecordingWriter(out_dir, overwrite=overwrite) as writer:
        writer.write_json("scene.json", scn.to_dict())
        if moving is not None:
            moving.write_map(writer, map_resolution)
        if cam is not None:
            from ..io.calibration import camera_info_text

            writer.write_file("camera_info.yaml", camera_info_text(cam).encode())
        for k in tqdm(range(int(frames)), desc=desc, unit="frame", disable=not progress):
            t = k / rate_hz
            scn_t = scn if moving is None else moving.at(t)
            cloud, labels = scan_with_labels(
                scn_t, t, sensor, frame_rng(seed, k), duration=1.0 / rate_hz
            )
            boxes = scn_t.boxes(t, frame="lidar")
            counts = np.bincount(
                labels[labels >= 0], minlength=max((b.track_id for b in boxes), default=-1) + 1
            )
            n_points = [int(counts[b.track_id]) for b in boxes]
            extra = None
            if cam is not None:
                scn_image = scn if moving is None else moving.at(t + image_delay)
                extra = _camera_frame(writer, scn_image, k, t, rate_hz, start_stamp, cam, T_cl,
                                      seed, image_delay, supersample, jpeg_quality, boxes)
            stamp = frame_stamp(k, rate_hz, start_stamp)
            if moving is not None:
                extra = {**(extra or {}), **moving.frame_truth(t, stamp, n_points)}
            writer.add(
                cloud,
                stamp,
                boxes=boxes,
                n_points=n_points,
                labels=labels,
                extra=extra,
            )
        if moving is not None:
            moving.write_poses(writer)
        return writer.finish(meta)


class _Moving:
    """The moving sensor's part of :func:`simulate`: scene per instant, map, poses, truth.

    ``path=None``: a sensor standing still at ``scene.mount`` (the scene is not replaced).
    """

    def __init__(self, scene: Scene, path: SensorPath | None, furniture: bool) -> None:
        self.scene, self.path, self.furniture = scene, path, bool(furniture)
        self.static = {o.track_id for o in scene.objects if not o.moving}
        self.stamps: list[tuple[int, int]] = []
        self.poses: list[np.ndarray] = []

    def at(self, t: float) -> Scene:
        if self.path is None:
            return self.scene
        return replace(self.scene, mount=self.path.mount(t))

    def meta(self, resolution: float) -> dict:
        from ..io.poses import POSES_FILE

        path = {} if self.path is None else {"sensor_path": self.path.to_dict()}
        return {**path, "poses": POSES_FILE,
                "map": {"yaml": "map/map.yaml", "frame": "map", "T_map_room": np.eye(4).tolist(),
                        "resolution": float(resolution), "furniture": self.furniture,
                        "occupied": "walls" + (" and static crates" if self.furniture else ""),
                        "free": "the floor inside the walls", "unknown": "outside the walls"}}

    def write_map(self, writer: RecordingWriter, resolution: float) -> None:
        from ..io.maps import nav2_map_files
        from .path import room_map

        grid = room_map(self.scene, resolution=resolution, furniture=self.furniture)
        text, image, data = nav2_map_files(grid, "map")
        writer.write_file(f"map/{image}", data)
        writer.write_file("map/map.yaml", text.encode())

    def frame_truth(self, t: float, stamp: tuple[int, int], n_points: list[int]) -> dict:
        self.stamps.append(stamp)
        self.poses.append(self.scene.mount.T_room_lidar if self.path is None
                          else self.path.T_map_lidar(t))
        out = []
        for b, n in zip(self.scene.boxes(t, frame="room"), n_points, strict=True):
            d = {**b.to_dict(), "frame": "map", "class": b.label, "n_points": int(n),
                 "on_map": self.furniture and b.track_id in self.static}
            out.append(d)
        return {"boxes_map": out}

    def write_poses(self, writer: RecordingWriter) -> None:
        from ..io.poses import POSES_FILE, Poses, format_poses

        poses = Poses(self.stamps, np.stack(self.poses), frame="map", child_frame="lidar")
        writer.write_file(POSES_FILE, format_poses(poses).encode())


_NOISE_SIGMA = 1.5
_BLUR_SIGMA = 0.8


def _camera_frame(writer, scn, k, t, rate_hz, start_stamp, cam, T_cl, seed, image_delay,
                  supersample, jpeg_quality, boxes) -> dict:
    """Render, write the image and the instance PNG of frame ``k``; its ground-truth keys."""
    from .camera import render_camera, visible_boxes

    frame = render_camera(scn, t + image_delay, cam, T_cl, image_rng(seed, k),
                          supersample=supersample, noise_sigma=_NOISE_SIGMA,
                          blur_sigma=_BLUR_SIGMA)
    base = frame_stamp(k, rate_hz, start_stamp)
    ns = base[0] * 1_000_000_000 + base[1] + round(image_delay * 1e9)
    stamp = (ns // 1_000_000_000, ns % 1_000_000_000)
    n = writer.add_image(frame.image, stamp, quality=jpeg_quality)
    inst_rel = f"gt/instances{n:06d}.png"
    writer.write_file(inst_rel, frame.instance_png())
    boxes_2d, n_pix = visible_boxes(frame.instance, [b.track_id for b in boxes])
    return {
        "image": f"image/{image_name(n)}",
        "image_stamp": {"sec": int(stamp[0]), "nanosec": int(stamp[1])},
        "instances": inst_rel,
        "boxes_2d": [
            {"track_id": int(b.track_id), "class": b.label, "box": bx, "n_pixels": int(c)}
            for b, bx, c in zip(boxes, boxes_2d, n_pix, strict=True)
        ],
    }
