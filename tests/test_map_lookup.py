"""map_lookup_node reproduced (SEMANTICS.md): 5x5 footprint samples, mean against 100 * 0.2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_maps_io import maps_dir

from workbench.errors import WorkbenchError
from workbench.fusion import footprint_samples, map_lookup, unknown_obstacles
from workbench.io.maps import OccupancyMap, read_nav2_map
from workbench.params import MAP_LOOKUP_THRESHOLD
from workbench.types import Box3D


@pytest.fixture
def half_map() -> OccupancyMap:
    """10 x 10 cells of 1 m from (0, 0): x < 5 occupied, x >= 5 free, row y = 9 unknown."""
    data = np.zeros((10, 10), int)
    data[:, :5] = 100
    data[9, 5:] = -1
    return OccupancyMap(data, 1.0, [0.0, 0.0, 0.0])


def test_threshold_is_the_nodes():
    assert MAP_LOOKUP_THRESHOLD == 0.2


def test_samples_are_corners_and_quarter_points():
    s = footprint_samples([Box3D([10.0, -2.0, 1.0], [4.0, 8.0, 1.0], yaw=0.7)])
    xs = sorted(set(s[0, :, 0].tolist()))
    ys = sorted(set(s[0, :, 1].tolist()))
    assert xs == [8.0, 9.0, 10.0, 11.0, 12.0] and ys == [-6.0, -4.0, -2.0, 0.0, 2.0]
    assert s.shape == (1, 25, 2)
    # the node ignores the yaw; rotate=True turns the grid by 90 degrees here
    r = footprint_samples([Box3D([0, 0, 0], [4.0, 2.0, 1.0], yaw=np.pi / 2)], rotate=True)
    np.testing.assert_allclose(sorted(set(np.round(r[0, :, 1], 9).tolist())),
                               [-2.0, -1.0, 0.0, 1.0, 2.0], atol=1e-9)


def test_free_occupied_and_the_boundary_mean(half_map):
    boxes = [Box3D([7.5, 5.0, 0], [2, 2, 1]),    # all free: mean 0 -> kept
             Box3D([2.5, 5.0, 0], [2, 2, 1]),    # all occupied: mean 100 -> not
             Box3D([5.0, 5.0, 0], [2, 2, 1]),    # x 4, 4.5 occupied: 10 of 25 -> 40 -> not
             Box3D([6.0, 5.0, 0], [4, 2, 1]),    # x = 4 occupied: 5 of 25 -> 20 <= 20 kept
             Box3D([5.5, 5.0, 0], [4, 2, 1]),    # x 3.5, 4.5 occupied: 10 of 25 -> 40 -> not
             Box3D([50.0, 50.0, 0], [2, 2, 1]),  # off the map: -1 everywhere -> kept
             Box3D([7.0, 9.5, 0], [2, 1, 1])]    # y 9..10: unknown row and off the map
    res = map_lookup(boxes, half_map)
    np.testing.assert_allclose(res.mean[:6], [0, 100, 40, 20, 40, -1])
    # row y = 9 is unknown (-1) and y = 10 is off the map (-1): every sample is -1
    assert res.mean[6] == -1.0
    assert res.keep.tolist() == [True, False, False, True, False, True, True]
    assert [b.center[0] for b in unknown_obstacles(boxes, half_map)] == [7.5, 6.0, 50.0, 7.0]
    # a stricter threshold drops the boundary box; outside=100 makes the far box occupied
    assert not map_lookup(boxes[3:4], half_map, threshold=0.19).keep[0]
    assert not map_lookup(boxes[5:6], half_map, outside=100).keep[0]


def test_yaw_is_ignored_by_the_node_and_kept_with_rotate(half_map):
    # a thin box along y at x = 5.5 rotated by 90 degrees: its real footprint reaches x = 3.5
    box = Box3D([5.5, 5.0, 0], [0.2, 4.0, 1.0], yaw=np.pi / 2)
    assert map_lookup([box], half_map).keep.tolist() == [True]          # x 5.4..5.6: free
    assert map_lookup([box], half_map, rotate=True).keep.tolist() == [False]  # x 3.5..7.5


def test_empty_and_bad_input(half_map):
    assert len(map_lookup([], half_map)) == 0
    with pytest.raises(WorkbenchError, match=r"boxes\[0\]: not finite"):
        map_lookup([Box3D([np.nan, 0, 0], [1, 1, 1])], half_map)
    with pytest.raises(WorkbenchError, match="occupancy"):
        map_lookup([], np.zeros((3, 3)))
    with pytest.raises(WorkbenchError, match="threshold"):
        map_lookup([], half_map, threshold=2.0)


def test_on_the_real_testbed_map():
    m = read_nav2_map(Path(maps_dir()) / "small_testbed_ceitec_map_10cmpx.yaml")
    # find a free cell and an occupied cell of the map by scanning its grid (not via
    # the lookup), and put boxes there
    free = np.argwhere(m.data == 0)
    occ = np.argwhere(m.data == 100)
    iy, ix = free[len(free) // 2]
    centre_free = m.origin[:2] + (np.array([ix, iy]) + 0.5) * m.resolution
    oy, ox = occ[len(occ) // 2]
    centre_occ = m.origin[:2] + (np.array([ox, oy]) + 0.5) * m.resolution
    res = map_lookup([Box3D([*centre_free, 0], [0.05, 0.05, 1]),
                      Box3D([*centre_occ, 0], [0.05, 0.05, 1])], m)
    assert res.values[0].tolist() == [0] * 25 and res.values[1].tolist() == [100] * 25
    assert res.keep.tolist() == [True, False]
