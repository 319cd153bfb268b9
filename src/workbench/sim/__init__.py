"""Synthetic scenes with ground truth: a room, crates, walking people, simulated LiDARs.

``make_scene(seed)`` builds a :class:`Scene`; ``scan(scene, t, lidar, rng)``
simulates one LiDAR frame (Open3D ray casting) and ``simulate(out_dir, frames,
seed)`` writes a whole recording in the deployed writer node's layout (see
:mod:`workbench.io.recording`) with per-frame ground truth.
"""

from .generate import simulate
from .scene import (
    BACKGROUND,
    CLASSES,
    Mount,
    Room,
    Scene,
    SceneConfig,
    SceneObject,
    make_scene,
)
from .sensors import LIDARS, RosetteLidar, SpinningLidar, get_lidar, scan, scan_with_labels

__all__ = [
    "BACKGROUND",
    "CLASSES",
    "LIDARS",
    "Mount",
    "Room",
    "RosetteLidar",
    "Scene",
    "SceneConfig",
    "SceneObject",
    "SpinningLidar",
    "get_lidar",
    "make_scene",
    "scan",
    "scan_with_labels",
    "simulate",
]
