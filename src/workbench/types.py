"""Plain dataclasses over numpy that travel between the stages.

Points are ``(N, 3)`` float arrays (float32 as read from a PCD file, float64
when computed); extra per-point fields (intensity, rgb, ring, time, normals)
travel beside them in :class:`Cloud`. Functions never mutate these objects;
they return new ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ShapeError

__all__ = ["Cloud", "Box3D", "check_points"]


def check_points(points: object, name: str = "points") -> np.ndarray:
    """Return ``points`` as an ``(N, 3)`` float array or raise :class:`ShapeError`.

    Parameters
    ----------
    points : (N, 3) array_like
        Point coordinates; float32 is kept, other types become float64.
    name : str
        Name used in the error message.
    """
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3), got {arr.shape}")
    if arr.dtype != np.float32 and arr.dtype != np.float64:
        arr = arr.astype(np.float64)
    return arr


@dataclass(frozen=True, eq=False)
class Cloud:
    """A point cloud with optional extra per-point fields.

    Parameters
    ----------
    points : (N, 3) ndarray
        x, y, z in metres, in the frame named by ``frame``.
    fields : dict of str to (N,) or (N, k) ndarray
        Extra per-point fields in file order (``intensity``, ``rgb``, ``normal_x``...).
    width, height : int
        PCL's organisation: ``height > 1`` for an organized cloud (image-like,
        row-major, NaN for missing points); ``height == 1`` otherwise.
    viewpoint : (7,) ndarray
        Sensor pose tx ty tz qw qx qy qz, as in the PCD header.
    frame : str
        Name of the coordinate frame of ``points``.
    """

    points: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    width: int | None = None
    height: int = 1
    viewpoint: np.ndarray = field(
        default_factory=lambda: np.array([0, 0, 0, 1, 0, 0, 0], dtype=np.float64)
    )
    frame: str = "lidar"

    def __post_init__(self) -> None:
        pts = check_points(self.points)
        object.__setattr__(self, "points", pts)
        n = len(pts)
        for key, val in self.fields.items():
            if len(val) != n:
                raise ShapeError(f"field {key!r}: expected {n} values, got {len(val)}")
        if self.width is None:
            object.__setattr__(self, "width", n // max(self.height, 1) if self.height > 1 else n)
        if self.width * self.height != n:
            raise ShapeError(
                f"width*height = {self.width}*{self.height} does not match {n} points"
            )
        vp = np.asarray(self.viewpoint, dtype=np.float64)
        if vp.shape != (7,):
            raise ShapeError(f"viewpoint: expected 7 values, got {vp.shape}")
        object.__setattr__(self, "viewpoint", vp)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def is_organized(self) -> bool:
        """True when the cloud is image-like (``height > 1``)."""
        return self.height > 1

    def select(self, mask_or_index: np.ndarray) -> Cloud:
        """Return the sub-cloud of the given boolean mask or index array (unorganized)."""
        idx = np.asarray(mask_or_index)
        pts = self.points[idx]
        return replace(
            self,
            points=pts,
            fields={k: v[idx] for k, v in self.fields.items()},
            width=len(pts),
            height=1,
        )

    def finite(self) -> Cloud:
        """Return the cloud without points that have a NaN or inf coordinate."""
        mask = np.isfinite(self.points).all(axis=1)
        if mask.all() and not self.is_organized:
            return self
        return self.select(mask)

    def with_points(self, points: np.ndarray, frame: str | None = None) -> Cloud:
        """Return a copy with new coordinates (same fields), e.g. after a transform."""
        return replace(self, points=points, frame=self.frame if frame is None else frame)


@dataclass(frozen=True)
class Box3D:
    """An oriented 3D box (rotation about z only).

    Parameters
    ----------
    center : (3,) ndarray
        Box centre in metres, in frame ``frame``.
    size : (3,) ndarray
        Extents (dx, dy, dz) along the box's own axes, in metres.
    yaw : float
        Rotation about z from the frame's x axis to the box's x axis, radians.
    label : str
        Class name ("Unknown" when none).
    score : float
        Confidence in [0, 1].
    track_id : int
        Identity (-1 when none).
    frame : str
        Frame the box is expressed in.
    """

    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0
    label: str = "Unknown"
    score: float = 0.0
    track_id: int = -1
    frame: str = "lidar"

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=np.float64).reshape(-1)
        s = np.asarray(self.size, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or s.shape != (3,):
            raise ShapeError(f"Box3D: center and size must have 3 values, got {c.shape}, {s.shape}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)
        object.__setattr__(self, "yaw", float(self.yaw))

    def corners_bev(self) -> np.ndarray:
        """Return the (4, 2) footprint corners in counter-clockwise order."""
        from .geometry import box_corners_bev

        return box_corners_bev(self.center[:2], self.size[:2], self.yaw)

    def to_dict(self) -> dict:
        """JSON-ready representation."""
        return {
            "center": [float(v) for v in self.center],
            "size": [float(v) for v in self.size],
            "yaw": float(self.yaw),
            "label": self.label,
            "score": float(self.score),
            "track_id": int(self.track_id),
            "frame": self.frame,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Box3D:
        """Inverse of :meth:`to_dict`."""
        return cls(
            center=d["center"],
            size=d["size"],
            yaw=d.get("yaw", 0.0),
            label=d.get("label", "Unknown"),
            score=d.get("score", 0.0),
            track_id=d.get("track_id", -1),
            frame=d.get("frame", "lidar"),
        )
