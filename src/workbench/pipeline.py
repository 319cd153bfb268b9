"""The deployed LiDAR obstacle chain, composed from the stages in :mod:`workbench.lidar`.

``pcl_preprocessing_node`` then ``clustering_node`` on one cloud:

1. NaN/inf points are removed at the input (and counted),
2. ``crop``: :func:`~workbench.lidar.crop_box` with the ``filter_*`` bounds,
3. ``detectFloor``: :func:`~workbench.lidar.remove_floor` (RANSAC, 0.1 m),
4. ``downSample``: :func:`~workbench.lidar.voxel_grid` with the
   ``voxel_grid_*_res`` leaf,
5. ``mapCrop`` needs the robot pose and the costmap and ``enableAgg`` spans
   several frames; neither runs per frame here (both are noted),
6. clustering: :func:`~workbench.lidar.euclidean_clusters`, then one box per
   cluster with :func:`~workbench.lidar.fit_boxes` (``OBB``, ``step``).

:func:`preprocess` and :func:`cluster_and_fit` are separate so that a
notebook recomputes only what a changed parameter affects; every stage's
compute time is measured with ``time.perf_counter`` (milliseconds).

The camera half (:func:`run_camera_chain`) runs 2D detection on a recording's images:
the all_seaing colour segmentation (:class:`~workbench.detect.ColorSegmenter`, real
detections on the images) and, on a generated recording, the simulated detector
(:class:`~workbench.detect.SimulatedDetector`, the truth through a noise model; its
output is labelled ``"simulated"`` everywhere).

Examples
--------
>>> import numpy as np
>>> from workbench.types import Cloud
>>> from workbench.params import PclPreprocessingParams, ClusteringParams
>>> rng = np.random.default_rng(0)
>>> box = rng.uniform([2, -0.5, 0], [3, 0.5, 1], (500, 3)).astype(np.float32)
>>> result = run_lidar_chain(Cloud(box), PclPreprocessingParams(), ClusteringParams())
>>> result.pre.stages["input"], len(result.clusters.boxes)
(500, 1)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .lidar.boxes import fit_boxes
from .lidar.cluster import euclidean_clusters
from .lidar.filters import crop_box, voxel_grid
from .lidar.ground import remove_floor
from .types import Box3D, Cloud, Detections2D

__all__ = [
    "CameraFrame",
    "ClusterResult",
    "LidarResult",
    "PreprocessResult",
    "cluster_and_fit",
    "preprocess",
    "run_camera_chain",
    "run_lidar_chain",
    "sample_color_config",
]

#: The floor distance threshold the deployed node fixes in code (metres).
FLOOR_DISTANCE = 0.1


@dataclass
class PreprocessResult:
    """What :func:`preprocess` did to one cloud.

    Attributes
    ----------
    cloud : Cloud
        The cloud after the last stage that ran (the clustering input).
    stages : dict of str to int
        Point counts: ``input`` (as given, NaN included) and each stage that
        ran (``crop``, ``floor``, ``voxel``), in order.
    ms : dict of str to float
        Compute time of each stage that ran, milliseconds.
    clouds : dict of str to Cloud
        The cloud after each stage (``input`` is the finite input), for display.
    notes : list of str
        What was skipped or changed, one line each.
    n_nan : int
        Points dropped at the input for a non-finite coordinate.
    floor_plane : (4,) ndarray or None
        The removed floor plane ``(a, b, c, d)`` when ``detectFloor`` ran.
    """

    cloud: Cloud
    stages: dict[str, int]
    ms: dict[str, float]
    clouds: dict[str, Cloud]
    notes: list[str] = field(default_factory=list)
    n_nan: int = 0
    floor_plane: np.ndarray | None = None


@dataclass
class ClusterResult:
    """Clusters and boxes of one cloud (:func:`cluster_and_fit`).

    Attributes
    ----------
    clusters : list of (n_i,) ndarray of int64
        Point indices into the clustered cloud, largest cluster first.
    boxes : list of Box3D
        One box per cluster (same order), label "Unknown", frame of the cloud.
    ms : dict of str to float
        ``cluster`` and ``boxes`` compute times, milliseconds.
    """

    clusters: list[np.ndarray]
    boxes: list[Box3D]
    ms: dict[str, float]


@dataclass
class LidarResult:
    """Both halves of the chain on one cloud (:func:`run_lidar_chain`)."""

    pre: PreprocessResult
    clusters: ClusterResult

    def to_json(self) -> dict:
        """The ``workbench lidar --json`` document.

        Returns
        -------
        dict
            ``{"stages": {...}, "clusters": [{"n_points", "center", "size",
            "yaw"}, ...], "ms": {...}}`` with clusters largest first and the
            compute time of each stage that ran.
        """
        clusters = [
            {
                "n_points": int(len(idx)),
                "center": [float(v) for v in box.center],
                "size": [float(v) for v in box.size],
                "yaw": float(box.yaw),
            }
            for idx, box in zip(self.clusters.clusters, self.clusters.boxes, strict=True)
        ]
        ms = {k: round(float(v), 3) for k, v in {**self.pre.ms, **self.clusters.ms}.items()}
        return {
            "stages": {k: int(v) for k, v in self.pre.stages.items()},
            "clusters": clusters,
            "ms": ms,
        }


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def preprocess(cloud: Cloud, pre, *, floor_seed: int | None = 0) -> PreprocessResult:
    """Run the per-frame stages of ``pcl_preprocessing_node`` on one cloud.

    Parameters
    ----------
    cloud : Cloud
        A raw cloud in the sensor frame (x forward), as the node receives it.
    pre : PclPreprocessingParams
        The node's parameters (``crop``, ``filter_*``, ``detectFloor``,
        ``downSample``, ``voxel_grid_*_res``, ``mapCrop``, ``enableAgg``).
    floor_seed : int or None
        Seed of the floor RANSAC (PCL uses ``rand()``; fixed here for
        reproducibility).

    Returns
    -------
    PreprocessResult
        An empty cloud when every point was removed (no error).
    """
    notes: list[str] = []
    stages = {"input": len(cloud)}
    ms: dict[str, float] = {}
    current = cloud.finite()
    n_nan = len(cloud) - len(current)
    if n_nan:
        notes.append(f"{n_nan} points with a NaN or infinite coordinate removed at the input")
    clouds = {"input": current}
    if pre.crop:
        t0 = time.perf_counter()
        mask = crop_box(
            current.points,
            (pre.filter_x_min, pre.filter_y_min, pre.filter_z_min),
            (pre.filter_x_max, pre.filter_y_max, pre.filter_z_max),
        )
        current = current.select(mask)
        ms["crop"] = _ms(t0)
        stages["crop"] = len(current)
        clouds["crop"] = current
    plane = None
    if pre.detectFloor:
        t0 = time.perf_counter()
        keep, plane = remove_floor(current.points, FLOOR_DISTANCE, seed=floor_seed)
        current = current.select(keep)
        ms["floor"] = _ms(t0)
        stages["floor"] = len(current)
        clouds["floor"] = current
        if not np.isfinite(plane).all():
            notes.append("detectFloor: fewer than 3 points, no plane removed")
            plane = None
    if pre.downSample:
        t0 = time.perf_counter()
        leaf = (pre.voxel_grid_x_res, pre.voxel_grid_y_res, pre.voxel_grid_z_res)
        centroids, extra = voxel_grid(current.points, leaf, current.fields)
        current = Cloud(centroids, extra, viewpoint=current.viewpoint, frame=current.frame)
        ms["voxel"] = _ms(t0)
        stages["voxel"] = len(current)
        clouds["voxel"] = current
    if pre.mapCrop:
        notes.append("mapCrop skipped: no costmap given (needs the robot pose and the costmap)")
    if pre.enableAgg:
        notes.append(
            f"enableAgg not applied: aggregation concatenates frames over agg_window "
            f"{pre.agg_window:g} ns, a multi-frame stage; this result is one frame"
        )
    return PreprocessResult(current, stages, ms, clouds, notes, n_nan, plane)


def cluster_and_fit(
    cloud: Cloud,
    clu,
    *,
    deployed_size: bool = False,
    deployed_odd_step: bool = False,
) -> ClusterResult:
    """Run ``clustering_node`` on one (preprocessed) cloud.

    Parameters
    ----------
    cloud : Cloud
        The clustering input, e.g. :attr:`PreprocessResult.cloud`.
    clu : ClusteringParams
        ``cluster_tolerance``, ``min_cluster_size``, ``max_cluster_size``,
        ``OBB`` and ``step``.
    deployed_size, deployed_odd_step : bool
        Reproduce the node's box defects (see :mod:`workbench.lidar.boxes`);
        by default the boxes are the correct ones.

    Returns
    -------
    ClusterResult
        No clusters (and no error) for an empty cloud.
    """
    t0 = time.perf_counter()
    finite = cloud.finite() if not np.isfinite(cloud.points).all() else cloud
    clusters = euclidean_clusters(
        finite.points, clu.cluster_tolerance, clu.min_cluster_size, clu.max_cluster_size
    )
    if finite is not cloud:  # map back to indices of the given cloud
        where = np.flatnonzero(np.isfinite(cloud.points).all(axis=1))
        clusters = [where[c] for c in clusters]
    ms = {"cluster": _ms(t0)}
    t0 = time.perf_counter()
    boxes = fit_boxes(
        cloud.points,
        clusters,
        bool(clu.OBB),
        int(clu.step),
        frame=cloud.frame,
        deployed_size=deployed_size,
        deployed_odd_step=deployed_odd_step,
    )
    ms["boxes"] = _ms(t0)
    return ClusterResult(clusters, boxes, ms)


def run_lidar_chain(cloud: Cloud, pre, clu, *, floor_seed: int | None = 0) -> LidarResult:
    """Preprocess one cloud and cluster it: the whole per-frame LiDAR chain.

    Parameters
    ----------
    cloud : Cloud
        Raw cloud in the sensor frame.
    pre : PclPreprocessingParams
    clu : ClusteringParams
    floor_seed : int or None
        Seed of the floor RANSAC.

    Returns
    -------
    LidarResult
        ``.pre``, ``.clusters`` and :meth:`LidarResult.to_json`.
    """
    pre_result = preprocess(cloud, pre, floor_seed=floor_seed)
    return LidarResult(pre_result, cluster_and_fit(pre_result.cloud, clu))


# --- the camera half ------------------------------------------------------------------


def sample_color_config():
    """The colour ranges (and label ids) of the sample scenario's classes ``box`` and ``person``.

    ``resources/sample_color_ranges.yaml`` and ``sample_color_labels.yaml`` (all_seaing's
    two config files), measured on the rendered images of the generated scene.
    """
    from importlib import resources

    from .detect.color import read_color_config

    root = resources.files("workbench") / "resources"
    return read_color_config(str(root / "sample_color_ranges.yaml"),
                             str(root / "sample_color_labels.yaml"))


@dataclass
class CameraFrame:
    """2D detections of one recorded frame's image.

    Attributes
    ----------
    index : int
        Frame index (the cloud's; its ground-truth entry names the image).
    image : str
        The image file, relative to the recording.
    detections : dict of str to Detections2D
        Per detector name (``"hsv"``, ``"simulated"``, a model file name).
    simulated : SimulatedFrame or None
        The simulated detector's link to the truth (track ids of its detections).
    ms : dict of str to float
        Compute time per detector (image reading excluded), milliseconds.
    """

    index: int
    image: str
    detections: dict[str, Detections2D]
    simulated: object = None
    ms: dict[str, float] = field(default_factory=dict)


def _image_of(recording, i: int) -> tuple[np.ndarray, str]:
    """The image paired with frame ``i`` (its ground-truth entry's ``image``, else image ``i``)."""
    from .detect.onnx_runner import read_image

    entry = recording.gt_entry(i) if recording.has_ground_truth else {}
    rel = entry.get("image")
    if rel:
        return read_image(recording.root / rel), str(rel)
    path = recording.image_path(i)
    return read_image(path), str(path.relative_to(recording.root))


def run_camera_chain(
    recording,
    *,
    color_config=None,
    simulated=None,
    detector=None,
    frames=None,
    progress: bool = False,
) -> list[CameraFrame]:
    """Run 2D detectors on every image of a recording.

    Parameters
    ----------
    recording : workbench.io.recording.Recording
        With ``image/`` (and ``ground_truth.json`` ``"boxes_2d"`` for the simulated detector).
    color_config : ColorConfig or ColorSegmenter, optional
        Run the colour segmentation (``"hsv"``) with these ranges.
    simulated : SimulatedDetector, optional
        Run the simulated detector (``"simulated"``) on the frames' truth.
    detector : Detector, optional
        Run an ONNX detector (named by its model file).
    frames : sequence of int, optional
        Frame indices (default: every frame).
    progress : bool
        Show a progress bar.

    Returns
    -------
    list of CameraFrame
    """
    from tqdm.auto import tqdm

    from .detect.color import ColorSegmenter

    seg = None
    if color_config is not None:
        seg = color_config if isinstance(color_config, ColorSegmenter) else \
            ColorSegmenter(color_config, masks=False)
    idx = list(range(len(recording))) if frames is None else list(frames)
    out = []
    for i in tqdm(idx, desc="camera detectors", disable=not progress, unit="frame"):
        image, rel = _image_of(recording, i)
        dets: dict[str, Detections2D] = {}
        ms: dict[str, float] = {}
        sim = None
        if seg is not None:
            t0 = time.perf_counter()
            dets["hsv"] = seg.segment(image)
            ms["hsv"] = _ms(t0)
        if detector is not None:
            t0 = time.perf_counter()
            d = detector.detect(image)
            dets[d.source or "model"] = d
            ms[d.source or "model"] = _ms(t0)
        if simulated is not None:
            t0 = time.perf_counter()
            sim = simulated.recording(recording, i)
            dets["simulated"] = sim.detections
            ms["simulated"] = _ms(t0)
        out.append(CameraFrame(i, rel, dets, sim, ms))
    return out
