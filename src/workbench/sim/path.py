"""A sensor that drives along a path through the room, and the room's nav2 map.

:class:`SensorPath` moves the LiDAR along a polyline of room-frame waypoints at a constant
speed, at a constant height, facing along the segment it is on (``heading="path"``) or
keeping one yaw (``heading="fixed"``, a holonomic base or a sensor that looks ahead
while the robot strafes). At a waypoint the heading turns at once (the pose of each
frame is exact; only between frames does the turn happen). After the last waypoint the
sensor stands still there.

:func:`room_map` is the nav2 map of the room as a SLAM run would save it: the walls (and,
by default, the static crates) occupied, the floor free, everything outside the walls
unknown. The map frame is the room frame (``T_map_room`` is the identity), so a
frame's ``T_map_lidar`` is the sensor's :attr:`~workbench.sim.scene.Mount.T_room_lidar`.
People walk, so they are not on the map.

Examples
--------
>>> path = SensorPath(((0.5, 0.0), (2.5, 0.0), (2.5, 2.0)), speed=1.0, z=0.6)
>>> m = path.mount(3.0)
>>> m.xyz, round(m.yaw, 6)
((2.5, 1.0, 0.6), 1.570796)
>>> path.length, path.duration
(4.0, 4.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import WorkbenchError
from ..io.maps import OccupancyMap
from ..types import Box3D
from .scene import Mount, Scene, footprint_gap, polyline_samples

__all__ = ["HEADINGS", "SensorPath", "parse_waypoints", "room_map", "check_path_clear"]

#: How the sensor's yaw follows a :class:`SensorPath`.
HEADINGS = ("path", "fixed")


@dataclass(frozen=True)
class SensorPath:
    """The sensor driving along room-frame waypoints.

    Parameters
    ----------
    waypoints : tuple of (x, y)
        Room-frame points, at least two, consecutive ones distinct; the sensor starts at
        the first.
    speed : float
        Metres per second along the path (> 0).
    z : float
        Height of the sensor origin above the floor, metres.
    heading : {"path", "fixed"}
        ``"path"``: the sensor's x axis along the current segment; ``"fixed"``: ``yaw``.
    yaw : float
        Yaw in radians for ``heading="fixed"``.
    """

    waypoints: tuple[tuple[float, float], ...]
    speed: float = 0.5
    z: float = 0.6
    heading: str = "path"
    yaw: float = 0.0
    _cum: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            wps = tuple((float(x), float(y)) for x, y in self.waypoints)
        except (TypeError, ValueError):
            raise WorkbenchError(f"SensorPath.waypoints: expected (x, y) pairs, got "
                                 f"{self.waypoints!r}") from None
        if len(wps) < 2:
            raise WorkbenchError(f"SensorPath.waypoints: need at least 2 points, got {len(wps)}")
        if not all(math.isfinite(v) for w in wps for v in w):
            raise WorkbenchError("SensorPath.waypoints: coordinates must be finite")
        seg = np.hypot(*np.diff(np.array(wps), axis=0).T)
        if (seg < 1e-6).any():
            k = int(np.flatnonzero(seg < 1e-6)[0])
            raise WorkbenchError(f"SensorPath.waypoints: points {k} and {k + 1} coincide "
                                 f"({wps[k]})")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise WorkbenchError(f"SensorPath.speed: expected > 0 m/s, got {self.speed!r}")
        if self.heading not in HEADINGS:
            raise WorkbenchError(f"SensorPath.heading: expected one of {', '.join(HEADINGS)}, "
                                 f"got {self.heading!r}")
        if not (math.isfinite(self.z) and math.isfinite(self.yaw)):
            raise WorkbenchError("SensorPath: z and yaw must be finite")
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "speed", float(self.speed))
        object.__setattr__(self, "z", float(self.z))
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        """Length of the polyline, metres."""
        return float(self._cum[-1])

    @property
    def duration(self) -> float:
        """Seconds to the last waypoint."""
        return self.length / self.speed

    def mount(self, t: float) -> Mount:
        """The sensor's :class:`~workbench.sim.scene.Mount` (room frame) at time ``t`` seconds.

        Before ``t = 0`` the sensor is at the first waypoint, after :attr:`duration` at the
        last; on a waypoint it already faces the next segment.
        """
        pts = np.array(self.waypoints)
        s = min(max(self.speed * float(t), 0.0), self.length)
        k = int(np.searchsorted(self._cum, s, side="right") - 1)
        k = min(max(k, 0), len(pts) - 2)
        d = pts[k + 1] - pts[k]
        xy = pts[k] + d * ((s - self._cum[k]) / (self._cum[k + 1] - self._cum[k]))
        yaw = float(math.atan2(d[1], d[0])) if self.heading == "path" else self.yaw
        return Mount(xyz=(float(xy[0]), float(xy[1]), self.z), yaw=yaw)

    def T_map_lidar(self, t: float) -> np.ndarray:
        """``(4, 4)`` pose of the LiDAR in the map (= room) frame at time ``t``."""
        return self.mount(t).T_room_lidar

    def to_dict(self) -> dict:
        """JSON-ready representation (inverse of :meth:`from_dict`)."""
        return {"waypoints": [list(w) for w in self.waypoints], "speed": self.speed,
                "z": self.z, "heading": self.heading, "yaw": self.yaw}

    @classmethod
    def from_dict(cls, d: dict) -> SensorPath:
        """Build a path from :meth:`to_dict` output."""
        try:
            return cls(waypoints=tuple(tuple(w) for w in d["waypoints"]),
                       speed=float(d.get("speed", 0.5)), z=float(d.get("z", 0.6)),
                       heading=str(d.get("heading", "path")), yaw=float(d.get("yaw", 0.0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise WorkbenchError(f"sensor path: malformed description ({exc!r})") from exc


def parse_waypoints(text: str) -> tuple[tuple[float, float], ...]:
    """Waypoints from ``"x,y;x,y;..."`` (metres, room frame), e.g. ``"0.5,0;2.5,0"``."""
    out = []
    for k, part in enumerate(p for p in str(text).split(";") if p.strip()):
        xy = part.split(",")
        try:
            if len(xy) != 2:
                raise ValueError
            x, y = float(xy[0]), float(xy[1])
        except ValueError:
            raise WorkbenchError(f"path: waypoint {k + 1} {part.strip()!r} is not 'x,y' "
                                 "(metres, room frame; waypoints separated by ';')") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise WorkbenchError(f"path: waypoint {k + 1} {part.strip()!r} is not finite")
        out.append((x, y))
    if len(out) < 2:
        raise WorkbenchError(f"path: need at least 2 waypoints 'x,y;x,y', got {text!r}")
    return tuple(out)


def _static_boxes(scene: Scene) -> list[Box3D]:
    return [b for b, o in zip(scene.boxes(0.0, frame="room"), scene.objects, strict=True)
            if not o.moving]


def check_path_clear(path: SensorPath, scene: Scene, clearance: float = 0.3,
                     step: float = 0.05) -> None:
    """Raise :class:`WorkbenchError` when the path leaves the room or runs into a crate.

    The polyline is sampled every ``step`` metres; each sample must be ``clearance``
    inside the walls and ``clearance`` away from every static object's footprint.
    Walking people are not checked (they may pass the sensor).
    """
    pts = polyline_samples(path.waypoints, step)
    inside = scene.room.contains_xy(pts, clearance)
    if not inside.all():
        p = pts[int(np.flatnonzero(~inside)[0])]
        raise WorkbenchError(
            f"path: point ({p[0]:.2f}, {p[1]:.2f}) is less than {clearance} m inside the room "
            f"(x 0..{scene.room.length}, y +-{scene.room.width / 2})")
    if not scene.room.wall_height > path.z > 0:
        raise WorkbenchError(f"path: z {path.z} m must be between the floor and the walls' "
                             f"height {scene.room.wall_height} m")
    for b in _static_boxes(scene):
        gap = footprint_gap(pts, b.center, b.size[:2], b.yaw)
        if (gap < clearance).any():
            p = pts[int(np.argmin(gap))]
            raise WorkbenchError(
                f"path: passes ({p[0]:.2f}, {p[1]:.2f}), {gap.min():.2f} m from crate "
                f"{b.track_id} at ({b.center[0]:.2f}, {b.center[1]:.2f}) (clearance "
                f"{clearance} m)")


def room_map(scene: Scene, resolution: float = 0.05, margin: float = 1.0,
             wall_thickness: float = 0.1, furniture: bool = True) -> OccupancyMap:
    """The room's nav2 occupancy map (map frame = room frame).

    Cells (``OccupancyMap`` convention: 100 occupied, 0 free, -1 unknown):

    * a wall occupies every cell whose centre lies from ``wall_thickness`` behind the wall's
      inner face to one cell in front of it (the cell the face passes through and its
      neighbour inside, as a SLAM map of a wall reads);
    * with ``furniture``, a static crate occupies every cell whose centre is inside its
      footprint grown by half a cell diagonal along its axes (so every cell the footprint
      touches, and a few beside its corners);
    * the floor inside the walls is free, everything else unknown.

    Parameters
    ----------
    scene : Scene
    resolution : float
        Metres per cell.
    margin : float
        Unknown border around the room, metres (rounded up to whole cells).
    wall_thickness : float
        Metres of wall behind the inner face.
    furniture : bool
        Put the static crates on the map.

    Returns
    -------
    OccupancyMap
        ``origin = (-margin, -width/2 - margin, 0)``, trinary, thresholds 0.65 / 0.196.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise WorkbenchError(f"room_map: resolution must be > 0 m, got {resolution!r}")
    if not (margin >= wall_thickness >= 0):
        raise WorkbenchError(f"room_map: need margin >= wall_thickness >= 0, got {margin}, "
                             f"{wall_thickness}")
    room = scene.room
    m_cells = int(math.ceil(margin / resolution - 1e-9))
    m = m_cells * resolution
    L, hw = room.length, room.width / 2
    nx = int(math.ceil((L + 2 * m) / resolution - 1e-9))
    ny = int(math.ceil((2 * hw + 2 * m) / resolution - 1e-9))
    ox, oy = -m, -hw - m
    cx = ox + (np.arange(nx) + 0.5) * resolution
    cy = oy + (np.arange(ny) + 0.5) * resolution
    X, Y = np.meshgrid(cx, cy)  # (ny, nx): row iy = y
    # signed distance in front of each wall's inner face (positive inside the room)
    d = np.minimum.reduce([X, L - X, Y + hw, hw - Y])
    grid = np.full(X.shape, -1, dtype=np.int8)
    grid[d > resolution] = 0
    inner = (X >= -wall_thickness) & (X <= L + wall_thickness) & \
            (np.abs(Y) <= hw + wall_thickness)
    grid[inner & (d >= -wall_thickness) & (d <= resolution)] = 100
    if furniture:
        for b in _static_boxes(scene):
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            dx, dy = X - b.center[0], Y - b.center[1]
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            half = b.size[:2] / 2 + resolution * math.sqrt(0.5)
            grid[(np.abs(lx) <= half[0]) & (np.abs(ly) <= half[1])] = 100
    return OccupancyMap(grid, float(resolution), np.array([ox, oy, 0.0]), 0.65, 0.196, False,
                        "trinary")
