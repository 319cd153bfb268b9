"""LiDAR stages of the deployed chain: filters, floor removal, clustering, boxes.

Every function here is pure (arrays in, new arrays or small dataclasses out)
and follows PCL 1.13's semantics, which the parity tests check against
Debian's ``pcl-tools``:

* :func:`crop_box` (``pcl::CropBox``, bounds inclusive) and
  :func:`passthrough` (``pcl::PassThrough``),
* :func:`voxel_grid` (``pcl::VoxelGrid``, grid anchored at the origin),
* :func:`segment_plane` / :func:`remove_floor` (``pcl::SACSegmentation``
  RANSAC plane),
* :func:`euclidean_clusters` (``pcl::EuclideanClusterExtraction``),
* :func:`aabb`, :func:`obb_step_search`, :func:`fit_boxes` (the clustering
  node's boxes, with its defects available as options).
"""

from .boxes import aabb, fit_boxes, obb_angles, obb_step_search
from .cluster import euclidean_cluster_labels, euclidean_clusters, neighbour_threshold
from .filters import (
    VoxelGridOverflowWarning,
    crop_box,
    finite_mask,
    passthrough,
    voxel_grid,
    voxel_indices,
)
from .ground import remove_floor, segment_plane

__all__ = [
    "VoxelGridOverflowWarning",
    "aabb",
    "crop_box",
    "euclidean_cluster_labels",
    "euclidean_clusters",
    "finite_mask",
    "fit_boxes",
    "neighbour_threshold",
    "obb_angles",
    "obb_step_search",
    "passthrough",
    "remove_floor",
    "segment_plane",
    "voxel_grid",
    "voxel_indices",
]
