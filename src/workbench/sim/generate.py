"""Write a simulated recording in the deployed writer node's layout, with ground truth."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..errors import WorkbenchError
from ..io.recording import RecordingWriter
from .scene import CLASSES, Scene, SceneConfig, make_scene
from .sensors import get_lidar, scan_with_labels

__all__ = ["simulate", "frame_rng", "frame_stamp"]


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """Noise generator of frame ``index``: independent of how many frames are simulated."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 1, int(index)]))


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
) -> Path:
    """Simulate ``frames`` LiDAR frames and write them as a recording folder.

    Frame ``k`` is at scene time ``k / rate_hz`` and stamped ``start_stamp`` plus
    that time. A rosette sensor integrates ``1 / rate_hz`` seconds per frame
    (10k points at 10 Hz); a spinning sensor gives one revolution. The output
    (see :mod:`workbench.io.recording`): ``pcl/pclNNNNNN.pcd`` (ASCII, the
    sensor's fields), ``pcl/timestamps.csv``, ``gt/labelsNNNNNN.npy``,
    ``ground_truth.json`` (boxes in the sensor frame) and ``scene.json``. The
    folder appears only when complete; the same seed gives byte-identical files.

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
    scn = scene if scene is not None else make_scene(seed, config)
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
    with RecordingWriter(out_dir, overwrite=overwrite) as writer:
        writer.write_json("scene.json", scn.to_dict())
        for k in tqdm(
            range(int(frames)), desc=f"sim {sensor.name}", unit="frame", disable=not progress
        ):
            t = k / rate_hz
            cloud, labels = scan_with_labels(
                scn, t, sensor, frame_rng(seed, k), duration=1.0 / rate_hz
            )
            boxes = scn.boxes(t, frame="lidar")
            counts = np.bincount(
                labels[labels >= 0], minlength=max((b.track_id for b in boxes), default=-1) + 1
            )
            writer.add(
                cloud,
                frame_stamp(k, rate_hz, start_stamp),
                boxes=boxes,
                n_points=[int(counts[b.track_id]) for b in boxes],
                labels=labels,
            )
        return writer.finish(meta)
