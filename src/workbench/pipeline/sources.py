"""What the node graph runs over: a recording folder, KITTI object frames or a ROS 2 bag.

One small interface for the three (:class:`Source`): clouds and their stamps in player
order, the image paired with each cloud, the camera and the robot poses when the data has
them, and the truth of a generated recording. :func:`open_source` picks the adapter.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataMissingError, WorkbenchError
from ..types import Box3D, Cloud

__all__ = ["BagSource", "KittiSource", "RecordingSource", "Source", "open_source"]


@dataclass
class Source(ABC):
    """The frames a graph runs over (base of the adapters).

    Attributes
    ----------
    kind : {"recording", "kitti", "bag"}
    name : str
        The path it was opened from.
    indices : list of int
        Frame numbers as the data names them (recording index, KITTI frame id, bag index).
    """

    kind: str
    name: str
    indices: list[int] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.indices)

    @property
    def key(self) -> tuple:
        """What identifies the data in the graph's cache."""
        return (self.kind, self.name, tuple(self.indices))

    # the interface, overridden by each adapter
    @abstractmethod
    def cloud(self, k: int) -> Cloud:
        """The ``k``-th cloud fed to the graph."""

    def stamp_ns(self, k: int) -> int:
        return int(k) * 100_000_000

    def image(self, k: int) -> np.ndarray | None:
        return None

    def image_name(self, k: int) -> str | None:
        return None

    def camera(self, k: int = 0):
        return None

    def T_cam_lidar(self, k: int = 0) -> np.ndarray | None:
        """The source's own extrinsic (KITTI's calib, a generated recording's truth)."""
        return None

    @property
    def poses(self):
        return None

    @property
    def occupancy(self):
        return None

    @property
    def has_truth(self) -> bool:
        return False

    def truth(self, k: int) -> list[Box3D] | None:
        return None

    @property
    def timestamps(self) -> list[tuple[int, int]]:
        """``(sec, nanosec)`` per frame, the recording layout's (for the sequence chain)."""
        return [divmod(self.stamp_ns(k), 1_000_000_000) for k in range(len(self))]


class RecordingSource(Source):
    """A recording folder (the writer node's layout, or one ``workbench sim`` generated)."""

    def __init__(self, recording, frames=None) -> None:
        n = len(recording)
        idx = list(range(n)) if frames is None else [int(i) for i in frames]
        bad = [i for i in idx if not 0 <= i < n]
        if bad:
            raise WorkbenchError(f"frames: index {bad[0]} out of range ({recording.root} has "
                                 f"{n} frames)")
        super().__init__("recording", str(recording.root), idx)
        self.recording = recording
        self._occupancy = None

    def cloud(self, k: int) -> Cloud:
        return self.recording.cloud(self.indices[k])

    def stamp_ns(self, k: int) -> int:
        s, ns = self.recording.timestamps[self.indices[k]]
        return int(s) * 1_000_000_000 + int(ns)

    def _gt_image(self, k: int) -> str | None:
        rec = self.recording
        i = self.indices[k]
        if rec.has_ground_truth and rec.gt_entry(i).get("image"):
            return str(rec.gt_entry(i)["image"])
        if rec.n_images > i:
            return str(rec.image_path(i).relative_to(rec.root))
        return None

    def image(self, k: int) -> np.ndarray | None:
        from ..detect.onnx_runner import read_image

        rel = self._gt_image(k)
        return None if rel is None else read_image(self.recording.root / rel)

    def image_name(self, k: int) -> str | None:
        return self._gt_image(k)

    def camera(self, k: int = 0):
        path = self.recording.camera_path
        return None if path is None else _camera_info(path)

    def T_cam_lidar(self, k: int = 0) -> np.ndarray | None:
        meta = self.recording.meta.get("camera") if isinstance(self.recording.meta, dict) \
            else None
        if isinstance(meta, dict) and "T_cam_lidar" in meta:
            return np.asarray(meta["T_cam_lidar"], dtype=np.float64)
        return None

    @property
    def poses(self):
        return self.recording.poses

    @property
    def occupancy(self):
        if self._occupancy is None and self.recording.map_path is not None:
            from ..io.maps import read_nav2_map

            self._occupancy = read_nav2_map(self.recording.map_path)
        return self._occupancy

    @property
    def has_truth(self) -> bool:
        return self.recording.has_ground_truth

    def truth(self, k: int) -> list[Box3D] | None:
        return self.recording.ground_truth(self.indices[k]) if self.has_truth else None


class KittiSource(Source):
    """KITTI object frames (``training/``: velodyne, image_2, calib, label_2).

    Each frame's cloud is cropped to image_2's view, as :func:`~workbench.pipeline.run_kitti_fusion`
    does; the camera and the extrinsic are the frame's calib; no poses (one frame each).
    """

    def __init__(self, training_dir, frames=None) -> None:
        root = Path(training_dir)
        velo = root / "velodyne"
        if not velo.is_dir():
            raise DataMissingError(f"{root}: no velodyne/ folder (a KITTI training/ folder is "
                                   "needed)")
        ids = sorted(int(p.stem) for p in velo.glob("*.bin")) if frames is None else \
            [int(f) for f in frames]
        if not ids:
            raise DataMissingError(f"{velo}: no .bin files")
        super().__init__("kitti", str(root), ids)
        self._frames: dict[int, object] = {}

    def _frame(self, k: int):
        from ..io.kitti import read_kitti_frame

        fid = self.indices[k]
        if fid not in self._frames:
            self._frames = {fid: read_kitti_frame(self.name, fid)}  # keep one frame in memory
        return self._frames[fid]

    def cloud(self, k: int) -> Cloud:
        from .chain import crop_to_camera

        fr = self._frame(k)
        return crop_to_camera(fr.cloud, fr.camera, fr.T_cam_lidar)

    def image(self, k: int) -> np.ndarray:
        return self._frame(k).image

    def image_name(self, k: int) -> str:
        return f"image_2/{self.indices[k]:06d}.png"

    def camera(self, k: int = 0):
        return self._frame(k).camera

    def T_cam_lidar(self, k: int = 0) -> np.ndarray:
        return self._frame(k).T_cam_lidar

    @property
    def has_truth(self) -> bool:
        return (Path(self.name) / "label_2").is_dir()

    def truth(self, k: int) -> list[Box3D] | None:
        if not self.has_truth:
            return None
        return [o.box3d for o in self._frame(k).objects if o.box3d is not None]


class BagSource(Source):
    """A ROS 2 bag (:class:`workbench.io.bag.Bag`): its clouds, the image nearest each cloud,
    its CameraInfo, and ``T_map_lidar`` from its tf when it has them."""

    def __init__(self, bag, frames=None, slop: float = 0.05) -> None:
        n = len(bag)
        idx = list(range(n)) if frames is None else [int(i) for i in frames]
        super().__init__("bag", str(bag.path), idx)
        self.bag = bag
        self._pairs = {}
        if bag.n_images:
            pairing = bag.pair_frames(slop)
            self._pairs = {int(c): int(i) for c, i, _ in pairing.pairs}
        self._poses = None
        self._T = None
        self._occupancy = None

    def cloud(self, k: int) -> Cloud:
        return self.bag.cloud(self.indices[k])

    def stamp_ns(self, k: int) -> int:
        s, ns = self.bag.timestamps[self.indices[k]]
        return int(s) * 1_000_000_000 + int(ns)

    def image(self, k: int) -> np.ndarray | None:
        j = self._pairs.get(self.indices[k])
        return None if j is None else self.bag.image(j)

    def image_name(self, k: int) -> str | None:
        j = self._pairs.get(self.indices[k])
        return None if j is None else f"image {j}"

    def camera(self, k: int = 0):
        try:
            return self.bag.camera()
        except WorkbenchError:
            return None

    @property
    def poses(self):
        if self._poses is None:
            try:
                self._poses = self.bag.poses()
            except WorkbenchError:
                self._poses = False
        return self._poses or None

    def T_cam_lidar(self, k: int = 0) -> np.ndarray | None:
        """Cloud frame -> camera optical frame from the bag's TF (the images' frame, a ROS
        body frame as the projection node's ``output_frame``), None without one."""
        if self._T is None:
            self._T = False
            if self.bag.n_images and self.bag.frame_id:
                from ..fusion.projection import T_OPTICAL_BODY

                try:
                    image = self.bag.message(self.bag.image_topic, 0).header.frame_id
                    T = self.bag.tf.lookup(image.lstrip("/"), self.bag.frame_id,
                                           [self.bag.timestamps[self.indices[k]]])[0]
                    self._T = T_OPTICAL_BODY @ T
                except (WorkbenchError, AttributeError, IndexError):
                    self._T = False
        return None if self._T is False else self._T

    @property
    def occupancy(self):
        """The bag's ``nav_msgs/OccupancyGrid`` (``/map`` first; the last message)."""
        if self._occupancy is None:
            from ..io.rosmsgs import OCCUPANCY_GRID, occupancy_from_grid

            topics = sorted((t != "/map", t) for t, ty in self.bag.topics.items()
                            if ty == OCCUPANCY_GRID)
            self._occupancy = False
            if topics:
                topic = topics[0][1]
                msg = self.bag.message(topic, -1)
                self._occupancy = occupancy_from_grid(msg, f"{self.bag.path.name} {topic}")
        return self._occupancy or None


_CAMERAS: dict[tuple, object] = {}


def _camera_info(path):
    """``camera_info.yaml`` read once per version of the file (a sweep opens the recording's
    source once per trial)."""
    from ..io.calibration import read_camera_info

    st = os.stat(path)
    key = (os.fspath(path), st.st_mtime_ns, st.st_size)
    if key not in _CAMERAS:
        if len(_CAMERAS) > 32:
            _CAMERAS.clear()
        _CAMERAS[key] = read_camera_info(path)
    return _CAMERAS[key]


def open_deployed_bag(graph, path, *, msg_dirs=(), topics=None):
    """A bag opened with the graph's input topics (the preprocessing node's ``input_topic``,
    the detector's ``input_img_topic``) when the bag has them: a bag recorded on the robot
    also holds the nodes' own PointCloud2 outputs, so "the only cloud topic" is ambiguous."""
    from ..io.bag import Bag, bag_topics
    from .publish import resolve_topic

    if hasattr(path, "cloud"):
        return path
    if topics is None:  # the caller may have listed them already
        topics = bag_topics(path, msg_dirs=msg_dirs)
    kw = {}
    pre = graph.params.get("preprocess")
    if pre is not None:
        t = resolve_topic(pre.input_topic, graph.namespace)
        if t in topics:
            kw["cloud_topic"] = t
    det = graph.params.get("detector")
    if det is not None and getattr(det, "input_img_topic", None):
        t = resolve_topic(det.input_img_topic, graph.namespace)
        if t in topics:
            kw["image_topic"] = t
    return Bag.open(os.fspath(path), msg_dirs=msg_dirs, **kw)


def open_source(data=None, *, kitti=None, bag=None, frames=None) -> Source:
    """The :class:`Source` for a recording folder, a KITTI ``training/`` folder or a bag.

    ``data`` may also be an opened :class:`~workbench.io.recording.Recording` or a
    :class:`Source` (returned as it is when ``frames`` is None).
    """
    given = [x is not None for x in (data, kitti, bag)]
    if sum(given) != 1:
        raise WorkbenchError("give exactly one of a recording, a KITTI folder or a bag")
    if isinstance(data, Source):
        if frames is not None:
            raise WorkbenchError("frames: choose the frames when the source is opened")
        return data
    if kitti is not None:
        return KittiSource(kitti, frames)
    if bag is not None:
        from ..io.bag import Bag

        b = bag if hasattr(bag, "cloud") else Bag.open(os.fspath(bag))
        return BagSource(b, frames)
    from ..io.recording import Recording

    rec = data if hasattr(data, "cloud") else Recording.open(os.fspath(data))
    return RecordingSource(rec, frames)
