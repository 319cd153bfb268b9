"""``map_lookup_node``: keep the 3D boxes the static occupancy map does not explain.

As the node does it (SEMANTICS.md): for each box, a 5 x 5 grid of samples over its
footprint -- ``x`` and ``y`` offsets ``-d/2, -d/4, 0, d/4, d/2`` (the corners, the quarter
points and the centre) of its size ``dx``, ``dy`` around its centre -- is looked up in the
map (0 free, 100 occupied, -1 unknown), and the box is kept as an unknown obstacle when
the *mean* of the 25 values is ``<= 100 * threshold`` with the node's fixed ``threshold =
0.2`` (:data:`~workbench.params.MAP_LOOKUP_THRESHOLD`; in its code, not in the params
file). Unknown cells count as -1 in the mean, so a box over unknown space is kept.

Choices where SEMANTICS.md says nothing, made as the node's data would make them:

* The grid is *not* rotated by the box's yaw (SEMANTICS.md states the offsets in x and y
  only); ``rotate=True`` samples the oriented footprint instead.
* A sample off the map reads -1 (unknown), the value nav2 gives cells it does not know;
  ``outside`` changes it.
* Cells are ``floor((p - origin) / resolution)`` with the origin's yaw ignored, as the
  nav2 costmap's ``worldToMap`` does.

The boxes must be in the map's frame (the deployed clusters are in ``map``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError
from ..io.maps import OccupancyMap
from ..params.schema import MAP_LOOKUP_THRESHOLD
from ..types import Box3D

__all__ = ["MapLookup", "footprint_samples", "map_lookup", "unknown_obstacles"]

_STEPS = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])


def footprint_samples(boxes: Sequence[Box3D], rotate: bool = False) -> np.ndarray:
    """The node's 5 x 5 footprint samples of each box.

    Parameters
    ----------
    boxes : list of Box3D
    rotate : bool
        Rotate the grid by the box's yaw (the node does not).

    Returns
    -------
    (N, 25, 2) ndarray
        Sample ``k = 5 * a + b`` is at ``centre + (steps[a] * dx, steps[b] * dy)`` with
        ``steps = (-1/2, -1/4, 0, 1/4, 1/2)`` (rotated by the yaw with ``rotate``).

    Examples
    --------
    >>> footprint_samples([Box3D([1, 2, 0], [4, 2, 1])])[0, [0, 4, 12, 24]].tolist()
    [[-1.0, 1.0], [-1.0, 3.0], [1.0, 2.0], [3.0, 3.0]]
    """
    boxes = list(boxes)
    for i, b in enumerate(boxes):
        if not isinstance(b, Box3D):
            raise WorkbenchError(f"boxes[{i}]: expected a Box3D, got {type(b).__name__}")
    n = len(boxes)
    c = np.array([b.center[:2] for b in boxes], dtype=np.float64).reshape(n, 2)
    s = np.array([b.size[:2] for b in boxes], dtype=np.float64).reshape(n, 2)
    a, b_ = np.meshgrid(_STEPS, _STEPS, indexing="ij")
    off = np.stack([a.ravel(), b_.ravel()], axis=1)[None] * s[:, None, :]  # (n, 25, 2)
    if rotate:
        yaw = np.array([bx.yaw for bx in boxes], dtype=np.float64).reshape(n, 1)
        cs, sn = np.cos(yaw), np.sin(yaw)
        off = np.stack([off[..., 0] * cs - off[..., 1] * sn,
                        off[..., 0] * sn + off[..., 1] * cs], axis=-1)
    return c[:, None, :] + off


@dataclass(frozen=True, eq=False)
class MapLookup:
    """The lookup of each box.

    Parameters
    ----------
    keep : (N,) bool ndarray
        Kept as an unknown obstacle (mean <= 100 * threshold).
    mean : (N,) float64 ndarray
        Mean of the 25 sampled values.
    samples : (N, 25, 2) float64 ndarray
        Sample positions (map frame).
    values : (N, 25) int64 ndarray
        Sampled cell values (``outside`` off the map).
    threshold : float
    """

    keep: np.ndarray
    mean: np.ndarray
    samples: np.ndarray
    values: np.ndarray
    threshold: float = MAP_LOOKUP_THRESHOLD

    def __len__(self) -> int:
        return len(self.keep)


def map_lookup(
    boxes: Sequence[Box3D], occupancy: OccupancyMap, *, threshold: float = MAP_LOOKUP_THRESHOLD,
    rotate: bool = False, outside: int = -1,
) -> MapLookup:
    """Sample each box's footprint in the map and decide whether it is an unknown obstacle.

    Parameters
    ----------
    boxes : list of Box3D
        Boxes in the map frame.
    occupancy : OccupancyMap
        The static map (:func:`~workbench.io.maps.read_nav2_map`).
    threshold : float
        Keep a box when its mean sampled value is ``<= 100 * threshold`` (the node: 0.2).
    rotate : bool
        Rotate the sample grid by the box's yaw (the node does not).
    outside : int
        Value of a sample off the map (-1, unknown, as the node's map gives).

    Returns
    -------
    MapLookup

    Examples
    --------
    >>> import numpy as np
    >>> m = OccupancyMap(np.array([[100, 100, 0, 0]] * 4), 1.0, [0, 0, 0])
    >>> map_lookup([Box3D([3, 2, 0], [1, 1, 1]), Box3D([1, 2, 0], [1, 1, 1])], m).keep.tolist()
    [True, False]
    """
    if not isinstance(occupancy, OccupancyMap):
        raise WorkbenchError(f"occupancy: expected an OccupancyMap, got "
                             f"{type(occupancy).__name__}")
    threshold = float(threshold)
    if not 0.0 <= threshold <= 1.0:
        raise WorkbenchError(f"threshold: expected a fraction in [0, 1], got {threshold!r}")
    pts = footprint_samples(boxes, rotate)
    n = len(pts)
    values = occupancy.values_at(pts.reshape(-1, 2), outside).reshape(n, 25)
    mean = values.mean(axis=1) if n else np.zeros(0)
    finite = np.isfinite(pts).all(axis=(1, 2)) if n else np.zeros(0, bool)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise WorkbenchError(f"boxes[{bad}]: not finite (center "
                             f"{list(boxes)[bad].center.tolist()}, size "
                             f"{list(boxes)[bad].size.tolist()})")
    return MapLookup(mean <= 100.0 * threshold, mean, pts, values, threshold)


def unknown_obstacles(boxes: Sequence[Box3D], occupancy: OccupancyMap, **kwargs) -> list[Box3D]:
    """The boxes ``map_lookup_node`` publishes as unknown obstacles (keyword arguments of
    :func:`map_lookup`)."""
    boxes = list(boxes)
    res = map_lookup(boxes, occupancy, **kwargs)
    return [b for b, k in zip(boxes, res.keep, strict=True) if k]
