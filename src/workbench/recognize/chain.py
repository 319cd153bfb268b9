"""The tabletop segmentation chain of the RoboND perception seed, on XYZRGB clouds.

In the seed's order, each stage one of the LiDAR stages (same operation, same PCL
semantics):

1. statistical outlier filter (:func:`~workbench.lidar.statistical_outlier_removal`,
   ``mean_k`` neighbours, ``std_mul``),
2. voxel grid (:func:`~workbench.lidar.voxel_grid`, colours averaged per channel),
3. passthrough on z, then on y (:func:`~workbench.lidar.passthrough`, inclusive),
4. RANSAC table plane (:func:`~workbench.lidar.segment_plane`); its inliers are the table,
5. Euclidean clusters of the rest (:func:`~workbench.lidar.euclidean_clusters`).

The defaults are the seed write-up's, for a cloud in the robot's world frame (z up, metres:
the table top near z = 0.62, the camera above and behind it). A cloud in a camera's optical
frame (z forward, y down), such as PCL's ``table_scene_mug_stereo_textured.pcd``, needs
passthrough limits of its own (``replace(TabletopParams(), passthrough_z_max=1.5, ...)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import WorkbenchError
from ..params.schema import Issue, NodeParams, _min_max_issue, param
from ..types import Cloud

__all__ = [
    "COLOUR_FIELDS",
    "TabletopError",
    "TabletopParams",
    "TabletopSegmentation",
    "colour_field",
    "prepare_view",
    "segment_tabletop",
]

#: Names of the packed colour field of an XYZRGB cloud, in the order they are looked for.
COLOUR_FIELDS = ("rgb", "rgba")


class TabletopError(WorkbenchError):
    """A cloud, model or pick list the tabletop recognition cannot work with."""


@dataclass(frozen=True)
class TabletopParams(NodeParams):
    """Parameters of the tabletop chain, features and classifier (the seed's defaults).

    Not a deployed node: a schema with the same per-key checks and widgets
    (:class:`~workbench.ui.ParamPanel`), so a notebook tunes it like a node.
    """

    node_name: ClassVar[str] = ""

    outlier_mean_k: int = param(25, min=0, step=1, help="Neighbours of the statistical "
                                "outlier filter (0 skips the filter).")
    outlier_std_mul: float = param(0.05, min=0.0, step=0.01, help="A point is an outlier when "
                                   "its mean neighbour distance > mean + std_mul * stddev.")
    leaf_size: float = param(0.004, unit="m", min=0.0, step=0.001, help="Voxel grid leaf "
                             "(0 skips the voxel grid).")
    passthrough_z_min: float = param(0.61, unit="m", step=0.01,
                                     help="Keep z >= this (inclusive); the table top's height.")
    passthrough_z_max: float = param(1.2, unit="m", step=0.01, help="Keep z <= this.")
    passthrough_y_min: float = param(-0.55, unit="m", step=0.01,
                                     help="Keep y >= this (drops the dropbox edges).")
    passthrough_y_max: float = param(0.5, unit="m", step=0.01, help="Keep y <= this.")
    plane_distance: float = param(0.01, unit="m", min=0.0, exclusive_min=True, step=0.001,
                                  help="RANSAC inlier distance of the table plane.")
    plane_max_iterations: int = param(100, min=1, step=10,
                                      help="RANSAC iterations of the table plane.")
    cluster_tolerance: float = param(0.01, unit="m", min=0.0, exclusive_min=True, step=0.001,
                                     help="Euclidean cluster tolerance (neighbour distance).")
    cluster_min_size: int = param(200, min=1, step=10, help="Smallest object cluster (points).")
    cluster_max_size: int = param(4500, min=1, step=100, help="Largest object cluster (points).")
    using_hsv: bool = param(True, help="Colour histograms in HSV (else RGB).")
    bins: int = param(32, min=2, max=256, step=1,
                      help="Histogram bins per channel and per normal component.")
    normal_radius: float = param(0.015, unit="m", min=0.0, exclusive_min=True, step=0.001,
                                 help="Search radius of the normal estimation "
                                      "(Open3D's hybrid search).")

    @classmethod
    def _cross_checks(cls, values) -> list[Issue]:
        out = []
        for lo, hi in (("passthrough_z_min", "passthrough_z_max"),
                       ("passthrough_y_min", "passthrough_y_max"),
                       ("cluster_min_size", "cluster_max_size")):
            issue = _min_max_issue(values, lo, hi)
            if issue is not None:
                out.append(issue)
        return out


def colour_field(cloud: Cloud) -> str:
    """Name of the packed colour field of ``cloud`` (``rgb`` or ``rgba``).

    Raises
    ------
    TabletopError
        The cloud has no colour (an XYZ cloud).
    """
    if not isinstance(cloud, Cloud):
        raise TabletopError(f"expected a Cloud, got {type(cloud).__name__}")
    for name in COLOUR_FIELDS:
        if name in cloud.fields:
            return name
    raise TabletopError(
        f"cloud has no colour: expected an 'rgb' or 'rgba' field (an XYZRGB cloud), got "
        f"fields {sorted(cloud.fields) or 'none'} beside x y z")


@dataclass(frozen=True, eq=False)
class TabletopSegmentation:
    """What the chain found, every stage's point count, and the clusters.

    Attributes
    ----------
    filtered : Cloud
        The cloud after the outlier filter, voxel grid and passthroughs (where the plane
        was searched), with its colour field.
    plane : (4,) ndarray
        The table plane ``a x + b y + c z + d = 0`` (unit normal).
    table_mask : (M,) ndarray of bool
        Plane inliers among ``filtered``.
    clusters : list of (n_i,) ndarray of int64
        Indices into ``objects`` of each kept cluster, largest first.
    counts : dict of str to int
        Points after each stage (``input``, ``finite``, ``outliers``, ``voxel``,
        ``passthrough_z``, ``passthrough_y``, ``table``, ``objects``, ``clustered``).
    """

    filtered: Cloud
    plane: np.ndarray
    table_mask: np.ndarray
    clusters: list[np.ndarray]
    counts: dict[str, int] = field(default_factory=dict)
    dense: Cloud | None = None
    tolerance: float = 0.01

    @property
    def table(self) -> Cloud:
        """The plane inliers (the table top)."""
        return self.filtered.select(self.table_mask)

    @property
    def objects(self) -> Cloud:
        """Everything above the passthroughs that is not the table."""
        return self.filtered.select(~self.table_mask)

    def cluster_clouds(self) -> list[Cloud]:
        """One cloud per cluster (with colours), largest first."""
        objects = self.objects
        return [objects.select(idx) for idx in self.clusters]

    def dense_clusters(self, min_height: float = 0.004) -> list[np.ndarray]:
        """Each cluster's points at full resolution: indices into :attr:`dense`.

        :attr:`dense` is the finite input cloud within the passthroughs (one point per
        pixel of an RGB-D frame; the outlier filter, which thins sparse surfaces seen at a
        slant, is not applied to it). Its points more than ``min_height`` above the table
        plane (a lower cut than the plane's inlier distance, so an object keeps most of its
        bottom centimetre) are clustered with the chain's tolerance; a dense cluster belongs
        to the chain's cluster that most of its points have a clustered voxel point within
        the tolerance of (dense clusters near none are dropped). Their mean weighs the
        surface like the camera's pixels do, which is what a pick position measured from the
        image (the visible centroid) is, and it keeps the faces the outlier filter thinned.

        Returns
        -------
        list of (n_i,) ndarray of int64
            Same order as :attr:`clusters`.
        """
        from scipy.spatial import cKDTree

        from ..lidar import euclidean_cluster_labels

        k = len(self.clusters)
        if self.dense is None or not k:
            return [np.zeros(0, dtype=np.int64) for _ in self.clusters]
        objects = self.objects.points.astype(np.float64)
        idx = np.concatenate(self.clusters)
        owner = np.concatenate([np.full(len(c), i) for i, c in enumerate(self.clusters)])
        pts = self.dense.points.astype(np.float64)
        n, d = self.plane[:3], self.plane[3]
        sign = 1.0 if np.median(objects[idx] @ n + d) >= 0 else -1.0
        cand = np.flatnonzero(sign * (pts @ n + d) > min_height)
        n_comp, comp = euclidean_cluster_labels(pts[cand], self.tolerance)
        dist, nearest = cKDTree(objects[idx]).query(pts[cand], k=1,
                                                    distance_upper_bound=self.tolerance)
        seeded = np.isfinite(dist) & (comp >= 0)
        votes = np.bincount(comp[seeded] * k + owner[nearest[seeded]],
                            minlength=n_comp * k).reshape(n_comp, k)
        comp_owner = np.where(votes.max(axis=1) > 0, votes.argmax(axis=1), -1)
        lab = np.where(comp >= 0, comp_owner[np.maximum(comp, 0)], -1)
        keep = lab >= 0
        cand, lab = cand[keep], lab[keep]
        order = np.argsort(lab, kind="stable")
        splits = np.searchsorted(lab[order], np.arange(1, k))
        return [np.sort(part) for part in np.split(cand[order], splits)]

    def cluster_labels(self) -> np.ndarray:
        """``(M,)`` int cluster index of every point of ``objects`` (-1: in no kept cluster)."""
        labels = np.full(int(np.count_nonzero(~self.table_mask)), -1, dtype=np.int64)
        for i, idx in enumerate(self.clusters):
            labels[idx] = i
        return labels


def _empty(stage: str, detail: str) -> TabletopError:
    return TabletopError(f"the tabletop chain has no points left after {stage}: {detail}")


def _span(values: np.ndarray) -> str:
    if len(values) == 0:
        return "no points"
    return f"the points span {float(np.min(values)):.3f}..{float(np.max(values)):.3f} m"


def segment_tabletop(cloud: Cloud, params: TabletopParams | None = None) -> TabletopSegmentation:
    """Run the tabletop chain on an XYZRGB cloud (organized or not).

    Parameters
    ----------
    cloud : Cloud
        XYZRGB points (``rgb`` or ``rgba`` field); NaN points of an organized cloud are
        dropped first. Frame: the one ``params`` are written for (default: the robot's world
        frame, z up).
    params : TabletopParams, optional
        Default: the seed's values.

    Returns
    -------
    TabletopSegmentation

    Raises
    ------
    TabletopError
        A cloud without colour, or no points (fewer than 3 for the plane) left after a
        stage; the message names the stage, its limits and where the points were.
    """
    from ..lidar import (
        euclidean_clusters,
        passthrough,
        segment_plane,
        statistical_outlier_removal,
        voxel_grid,
    )

    p = params or TabletopParams()
    cname = colour_field(cloud)
    counts = {"input": len(cloud)}
    c = cloud.finite()
    counts["finite"] = len(c)
    if len(c) == 0:
        raise _empty("dropping non-finite points", f"all {len(cloud)} points are NaN or inf")
    dense = c
    if p.outlier_mean_k > 0:
        c = c.select(statistical_outlier_removal(c.points, p.outlier_mean_k, p.outlier_std_mul))
    counts["outliers"] = len(c)
    if p.leaf_size > 0:
        pts, extra = voxel_grid(c.points, p.leaf_size, {cname: c.fields[cname]})
        c = Cloud(points=pts, fields=extra, viewpoint=c.viewpoint, frame=c.frame)
    counts["voxel"] = len(c)
    for axis in "zy":
        lo, hi = getattr(p, f"passthrough_{axis}_min"), getattr(p, f"passthrough_{axis}_max")
        before = c
        c = c.select(passthrough(c.points, axis, lo, hi))
        counts[f"passthrough_{axis}"] = len(c)
        if len(c) == 0:
            col = before.points[:, "xyz".index(axis)]
            raise _empty(f"passthrough {axis} [{lo}, {hi}]",
                         f"{_span(col)} along {axis} (is the cloud in the frame these limits "
                         f"are for? frame {cloud.frame!r})")
    if len(c) < 3:
        raise _empty("the passthroughs", f"{len(c)} points, the table plane needs at least 3")
    keep = np.ones(len(dense), dtype=bool)
    for axis in "zy":
        keep &= passthrough(dense.points, axis, getattr(p, f"passthrough_{axis}_min"),
                            getattr(p, f"passthrough_{axis}_max"))
    dense = dense.select(keep)
    plane, table = segment_plane(c.points, p.plane_distance, p.plane_max_iterations)
    counts["table"] = int(np.count_nonzero(table))
    counts["objects"] = len(c) - counts["table"]
    objects = c.points[~table]
    clusters = euclidean_clusters(objects, p.cluster_tolerance, p.cluster_min_size,
                                  p.cluster_max_size) if len(objects) else []
    counts["clustered"] = int(sum(len(i) for i in clusters))
    return TabletopSegmentation(filtered=c, plane=np.asarray(plane, dtype=np.float64),
                                table_mask=table, clusters=clusters, counts=counts,
                                dense=dense, tolerance=p.cluster_tolerance)


def prepare_view(cloud: Cloud, params: TabletopParams | None = None, *,
                 outliers: bool = False) -> Cloud:
    """One isolated object's view as the chain leaves a cluster: voxel grid (and outliers).

    Training views (one object alone, :func:`workbench.sim.tabletop.capture_views`) go
    through the same voxel grid as the scene's clusters so their histograms compare; the
    outlier filter, whose statistics are the whole scene's in the chain, only with
    ``outliers``.

    Raises
    ------
    TabletopError
        A cloud without colour, or without finite points.
    """
    from ..lidar import statistical_outlier_removal, voxel_grid

    p = params or TabletopParams()
    cname = colour_field(cloud)
    c = cloud.finite()
    if len(c) == 0:
        raise _empty("dropping non-finite points", f"the view's {len(cloud)} points are NaN")
    if outliers and p.outlier_mean_k > 0:
        c = c.select(statistical_outlier_removal(c.points, p.outlier_mean_k, p.outlier_std_mul))
    if p.leaf_size > 0:
        pts, extra = voxel_grid(c.points, p.leaf_size, {cname: c.fields[cname]})
        c = Cloud(points=pts, fields=extra, viewpoint=c.viewpoint, frame=c.frame)
    return c
