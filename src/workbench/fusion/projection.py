"""3D boxes -> 2D boxes in the camera image: ``projection_node`` exactly, and a corrected version.

The deployed node (SEMANTICS.md, ``projection_node``) and :func:`project_boxes_deployed`:

* **Extrinsics.** The node transforms with the static transform cloud -> image, both in
  ROS body frames (x forward, y left, z up), and then swaps to the optical frame
  ``(X, Y, Z) = (-y, -z, x)``. Here the caller gives ``T_cam_lidar`` (optical), which is
  ``T_optical_body @ T_image_cloud`` with ``T_optical_body`` the pure rotation
  ``[[0, -1, 0], [0, 0, -1], [1, 0, 0]]``; the two are the same transform, so
  ``centre_cam = T_cam_lidar @ centre`` is what the node computes.
* **Only the centre is transformed.** The box's yaw is ignored and its size
  ``(dx, dy, dz)`` is added to the transformed centre along the axes of the *image body
  frame* (``centre_body + (+-dx/2, +-dy/2, +-dz/2)``). After the swap to the optical frame
  that is: ``dy`` along optical X, ``dz`` along optical Y and ``dx`` along optical Z (depth),
  i.e. the corners are ``centre_cam + (-+dy/2, -+dz/2, +-dx/2)``. The 8 corners are listed
  here in the node's body-frame order ``for sx in (-1, 1): for sy in (-1, 1): for sz in
  (-1, 1)`` (the order does not change the rectangle).
* **Projection.** Centre and corners go through the pinhole + distortion of the camera
  (plumb_bob in the node) as ``cv::projectPoints`` does: ``x = X / Z, y = Y / Z`` with no
  check of the sign of ``Z`` (``Z == 0`` is taken as ``Z = 1``, OpenCV's rule), so a point
  behind the camera lands wherever the formula sends it (mirrored through the centre).
* **Rectangle.** The 2D box is the integer bounding rectangle of the 8 projected corners,
  as ``cv::boundingRect`` makes it: ``x = floor(min u)``, ``width = floor(max u) - floor(min
  u) + 1`` (same in v). :attr:`Projections2D.xyxy` holds it as ``[x, y, x + width, y +
  height]`` in the continuous pixel convention of :class:`~workbench.types.Detections2D`.
  The 2D box's centre is the projected 3D centre (:attr:`Projections2D.centre`), *not* the
  rectangle's centre.
* **Behind the camera.** Nothing is dropped: a box with its centre or a corner at ``Z <= 0``
  is flagged in :attr:`Projections2D.behind` and keeps whatever the formula gives.
* **Defect.** The node does not copy the class hypotheses of the 3D box to the 2D box; see
  :func:`workbench.fusion.transfer_labels` (``deployed_defect``).

The corrected projection, :func:`project_boxes`: the 8 real corners of the oriented box
(:func:`~workbench.geometry.box_corners_3d`), the 12 edges clipped against the near plane
``Z = near`` (corners behind it replaced by the edge's crossing points), the continuous
bounding rectangle of the projected clipped polygon, and boxes outside the image dropped
(``clip="drop"``) or their rectangle also clipped to the image (``clip="clip"``). Its centre
is the projection of the box centre when that is in front of the near plane, else the
rectangle's centre. Only vertices are projected: with strong distortion an edge's image is
curved, and the rectangle of the vertices can miss a bulge of an edge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera.models import CameraModel, distort_normalized
from ..errors import ShapeError, WorkbenchError
from ..geometry import check_transform
from ..types import Box3D

__all__ = [
    "BOX_EDGES",
    "Projections2D",
    "T_OPTICAL_BODY",
    "project_boxes",
    "project_boxes_deployed",
]

#: Rotation from a ROS body frame (x forward, y left, z up) to the optical frame (X right,
#: Y down, Z forward): ``(X, Y, Z) = (-y, -z, x)``; ``T_cam_lidar = T_OPTICAL_BODY @
#: T_image_cloud`` for the node's static transform ``T_image_cloud``.
T_OPTICAL_BODY = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0],
                           [0.0, 0.0, 0.0, 1.0]])
T_OPTICAL_BODY.setflags(write=False)

#: The 12 edges of a box as corner index pairs of :func:`~workbench.geometry.box_corners_3d`.
BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]])
BOX_EDGES.setflags(write=False)

# the node's corner offsets in the image body frame, in its loop order, as multiples of
# (dx/2, dy/2, dz/2); rotated to the optical frame they become (-sy dy, -sz dz, sx dx) / 2
_BODY_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                       dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Projections2D:
    """2D boxes of projected 3D boxes, as arrays (one row per projection).

    Parameters
    ----------
    xyxy : (N, 4) float64 ndarray
        ``x1, y1, x2, y2`` in continuous pixel coordinates (as
        :class:`~workbench.types.Detections2D`). Deployed: the integer rectangle
        ``[x, y, x + width, y + height]`` (whole numbers); corrected: the continuous
        rectangle (clipped to the image with ``clip="clip"``).
    centre : (N, 2) float64 ndarray
        The 2D box centre as the node publishes it: the projected 3D centre.
    valid : (N,) bool ndarray
        The row holds a usable box (False only for a non-finite box projected with
        ``on_nan="flag"``: its ``xyxy`` is NaN).
    behind : (N,) bool ndarray
        The box's centre or a corner is at or behind the camera (``Z <= 0``) in the
        deployed projection, or a corner is behind the near plane in the corrected one
        (then clipped).
    box_index : (N,) int64 ndarray
        Index of the projected box in the input list (``arange(N)`` for the deployed
        projection, which drops nothing).
    n_boxes : int
        Number of input boxes.
    kind : {"deployed", "corrected"}
        Which projection made the rows. The deployed matcher skips a frame whose number of
        deployed projections is not the number of 3D boxes.
    """

    xyxy: np.ndarray
    centre: np.ndarray
    valid: np.ndarray
    behind: np.ndarray
    box_index: np.ndarray
    n_boxes: int = -1
    kind: str = "deployed"

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy, dtype=np.float64)
        if xyxy.size == 0:
            xyxy = xyxy.reshape(0, 4)
        if xyxy.ndim != 2 or xyxy.shape[1] != 4:
            raise ShapeError(f"Projections2D.xyxy: expected shape (N, 4), got {xyxy.shape}")
        n = len(xyxy)
        centre = np.asarray(self.centre, dtype=np.float64).reshape(-1, 2) if np.size(
            self.centre) == 0 else np.asarray(self.centre, dtype=np.float64)
        if centre.shape != (n, 2):
            raise ShapeError(f"Projections2D.centre: expected shape ({n}, 2), got {centre.shape}")
        out = {"xyxy": xyxy, "centre": centre}
        for name, dtype in (("valid", bool), ("behind", bool), ("box_index", np.int64)):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n,):
                raise ShapeError(f"Projections2D.{name}: expected shape ({n},), got {arr.shape}")
            out[name] = arr.astype(dtype, copy=False)
        if self.kind not in ("deployed", "corrected"):
            raise WorkbenchError(f"Projections2D.kind: expected 'deployed' or 'corrected', "
                                 f"got {self.kind!r}")
        n_boxes = int(self.n_boxes)
        if n_boxes < 0:
            n_boxes = int(out["box_index"].max()) + 1 if n else 0
        out["n_boxes"] = n_boxes
        for key, val in out.items():
            object.__setattr__(self, key, val)

    def __len__(self) -> int:
        return len(self.xyxy)

    @property
    def wh(self) -> np.ndarray:
        """``(N, 2)`` width and height of the rectangles (the node's integer sizes)."""
        return self.xyxy[:, 2:] - self.xyxy[:, :2]

    def message_xyxy(self) -> np.ndarray:
        """``(N, 4)`` the box as the node's message carries it: centre +- size / 2.

        The node publishes the projected 3D centre with the rectangle's width and height; a
        consumer that rebuilds corners from them gets this box, shifted from :attr:`xyxy`
        when the projected centre is not the rectangle's centre.
        """
        half = self.wh / 2.0
        return np.hstack([self.centre - half, self.centre + half])

    def select(self, mask_or_index: np.ndarray) -> Projections2D:
        """The projections of a boolean mask or index array (same ``n_boxes`` and ``kind``)."""
        idx = np.asarray(mask_or_index)
        return Projections2D(self.xyxy[idx], self.centre[idx], self.valid[idx],
                             self.behind[idx], self.box_index[idx], self.n_boxes, self.kind)

    def to_dicts(self) -> list[dict]:
        """JSON-ready rows: ``{"box_index", "xyxy", "centre", "valid", "behind"}``."""
        return [{"box_index": int(i), "xyxy": [float(v) for v in b],
                 "centre": [float(v) for v in c], "valid": bool(ok), "behind": bool(bh)}
                for i, b, c, ok, bh in zip(self.box_index, self.xyxy, self.centre, self.valid,
                                           self.behind, strict=True)]


def _box_arrays(boxes: Sequence[Box3D], on_nan: str) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray, np.ndarray]:
    """Centres (N, 3), sizes (N, 3), yaws (N,) and the finite mask of a list of boxes."""
    if on_nan not in ("raise", "flag"):
        raise WorkbenchError(f"on_nan: expected 'raise' or 'flag', got {on_nan!r}")
    if isinstance(boxes, Box3D):
        raise WorkbenchError("boxes: expected a list of Box3D, got one Box3D")
    boxes = list(boxes)
    for i, b in enumerate(boxes):
        if not isinstance(b, Box3D):
            raise WorkbenchError(f"boxes[{i}]: expected a Box3D, got {type(b).__name__}")
    n = len(boxes)
    centres = np.array([b.center for b in boxes], dtype=np.float64).reshape(n, 3)
    sizes = np.array([b.size for b in boxes], dtype=np.float64).reshape(n, 3)
    yaws = np.array([b.yaw for b in boxes], dtype=np.float64).reshape(n)
    finite = np.isfinite(centres).all(1) & np.isfinite(sizes).all(1) & np.isfinite(yaws)
    if on_nan == "raise" and not finite.all():
        bad = np.flatnonzero(~finite)
        b = boxes[bad[0]]
        raise WorkbenchError(
            f"boxes[{bad[0]}]: not finite (center {b.center.tolist()}, size {b.size.tolist()}, "
            f"yaw {b.yaw!r}); {len(bad)} such box(es) at {bad[:10].tolist()} "
            "(pass on_nan='flag' to keep them as invalid rows)")
    return centres, sizes, yaws, finite


def _pixels_no_check(camera: CameraModel, P: np.ndarray) -> np.ndarray:
    """Pixels of optical-frame points ``(..., 3)`` as cv::projectPoints computes them: no
    check of the sign of Z, Z == 0 taken as 1."""
    shape = P.shape[:-1]
    P = P.reshape(-1, 3)
    z = np.where(P[:, 2] != 0.0, P[:, 2], 1.0)
    xy = P[:, :2] / z[:, None]
    with np.errstate(over="ignore", invalid="ignore"):
        uv = camera.pixels_from_normalized(distort_normalized(xy, camera.D,
                                                              camera.distortion_model))
    return uv.reshape(*shape, 2)


def _check_camera(camera: object, T_cam_lidar: object) -> np.ndarray:
    if not isinstance(camera, CameraModel):
        raise WorkbenchError(f"camera: expected a CameraModel, got {type(camera).__name__}")
    return check_transform(T_cam_lidar, "T_cam_lidar")


def project_boxes_deployed(
    boxes: Sequence[Box3D], camera: CameraModel, T_cam_lidar: np.ndarray, *,
    on_nan: str = "raise",
) -> Projections2D:
    """Project 3D boxes as the deployed ``projection_node`` does (see the module doc).

    Parameters
    ----------
    boxes : list of Box3D
        Boxes in the frame ``T_cam_lidar`` maps from (the cluster frame).
    camera : CameraModel
        Intrinsics and distortion (``camera_from_projection_params`` gives the node's).
    T_cam_lidar : (4, 4) array_like
        Box frame -> camera optical frame (``T_OPTICAL_BODY @ T_image_cloud`` for the
        node's static transform cloud -> image).
    on_nan : {"raise", "flag"}
        A box with a non-finite centre, size or yaw: raise a :class:`WorkbenchError`
        naming it, or keep it as a row with ``valid = False`` and NaN coordinates.

    Returns
    -------
    Projections2D
        One row per box, in input order (``box_index = arange(N)``, ``kind="deployed"``).

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.camera import CameraModel
    >>> cam = CameraModel([500, 0, 320, 0, 500, 240, 0, 0, 1], [0] * 5, 640, 480)
    >>> p = project_boxes_deployed([Box3D([10, 0, 0], [2, 2, 2])], cam, T_OPTICAL_BODY)
    >>> p.xyxy.tolist(), p.centre.tolist(), p.behind.tolist()
    ([[264.0, 184.0, 376.0, 296.0]], [[320.0, 240.0]], [False])
    """
    T = _check_camera(camera, T_cam_lidar)
    centres, sizes, _, finite = _box_arrays(boxes, on_nan)
    n = len(centres)
    c_cam = centres @ T[:3, :3].T + T[:3, 3]
    # body offsets (sx dx, sy dy, sz dz) / 2 -> optical (-sy dy, -sz dz, sx dx) / 2
    off_body = _BODY_SIGNS[None, :, :] * sizes[:, None, :] / 2.0
    off_opt = off_body @ T_OPTICAL_BODY[:3, :3].T
    corners = c_cam[:, None, :] + off_opt  # (N, 8, 3)
    with np.errstate(invalid="ignore"):
        behind = (c_cam[:, 2] <= 0) | (corners[..., 2] <= 0).any(axis=1)
    # centre and corners through one projection call: (N, 9, 3), the centre first
    both = _pixels_no_check(camera, np.concatenate([c_cam[:, None, :], corners], axis=1))
    uv_c, uv = both[:, 0], both[:, 1:]
    with np.errstate(invalid="ignore"):
        lo = np.floor(uv.min(axis=1))
        hi = np.floor(uv.max(axis=1)) + 1.0  # x + width with width = floor(max) - floor(min) + 1
    xyxy = np.hstack([lo, hi]) if n else np.zeros((0, 4))
    valid = finite & np.isfinite(xyxy).all(axis=1) & np.isfinite(uv_c).all(axis=1)
    xyxy[~valid] = np.nan
    uv_c = uv_c.copy()
    uv_c[~valid] = np.nan
    behind = behind & finite
    return Projections2D(xyxy, uv_c, valid, behind, np.arange(n), n, "deployed")


def _corners_batch(centres: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(N, 8, 3) corners of z-rotated boxes in the order of geometry.box_corners_3d."""
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
    xy = local[None] * sizes[:, None, :2] / 2.0  # (N, 4, 2)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    rx = xy[..., 0] * c - xy[..., 1] * s + centres[:, None, 0]
    ry = xy[..., 0] * s + xy[..., 1] * c + centres[:, None, 1]
    z0 = np.repeat((centres[:, 2] - sizes[:, 2] / 2.0)[:, None], 4, axis=1)
    z1 = np.repeat((centres[:, 2] + sizes[:, 2] / 2.0)[:, None], 4, axis=1)
    bottom = np.stack([rx, ry, z0], axis=-1)
    top = np.stack([rx, ry, z1], axis=-1)
    return np.concatenate([bottom, top], axis=1)


def project_boxes(
    boxes: Sequence[Box3D], camera: CameraModel, T_cam_lidar: np.ndarray, *,
    clip: str = "clip", near: float = 0.1, on_nan: str = "raise",
) -> Projections2D:
    """Project 3D boxes correctly: orientation kept, near-plane clipping, image bounds.

    Parameters
    ----------
    boxes : list of Box3D
        Oriented boxes in the frame ``T_cam_lidar`` maps from.
    camera : CameraModel
    T_cam_lidar : (4, 4) array_like
        Box frame -> camera optical frame.
    clip : {"clip", "drop"}
        Both drop a box whose rectangle does not overlap the image ``[0, width] x [0,
        height]`` (or that lies wholly behind the near plane); ``"clip"`` also clips the
        kept rectangles to the image, ``"drop"`` leaves them as projected.
    near : float
        Near plane ``Z = near`` in metres (> 0): the box's edges are clipped there.
    on_nan : {"raise", "flag"}
        As in :func:`project_boxes_deployed`; a flagged box is dropped (it cannot be seen).

    Returns
    -------
    Projections2D
        The kept boxes (``box_index`` into ``boxes``, ``kind="corrected"``); ``behind``
        marks boxes that had a corner behind the near plane.

    Examples
    --------
    >>> from workbench.camera import CameraModel
    >>> cam = CameraModel([500, 0, 320, 0, 500, 240, 0, 0, 1], [0] * 5, 640, 480)
    >>> p = project_boxes([Box3D([10, 0, 0], [2, 2, 2]), Box3D([-10, 0, 0], [2, 2, 2])],
    ...                   cam, T_OPTICAL_BODY)
    >>> p.box_index.tolist(), p.xyxy.round(2).tolist()
    ([0], [[264.44, 184.44, 375.56, 295.56]])
    """
    T = _check_camera(camera, T_cam_lidar)
    if clip not in ("clip", "drop"):
        raise WorkbenchError(f"clip: expected 'clip' or 'drop', got {clip!r}")
    near = float(near)
    if not (np.isfinite(near) and near > 0):
        raise WorkbenchError(f"near: expected a distance > 0 m, got {near!r}")
    centres, sizes, yaws, finite = _box_arrays(boxes, on_nan)
    n_in = len(centres)
    idx = np.flatnonzero(finite)
    centres, sizes, yaws = centres[idx], sizes[idx], yaws[idx]
    n = len(idx)
    corners = _corners_batch(centres, sizes, yaws) @ T[:3, :3].T + T[:3, 3]  # (n, 8, 3)
    c_cam = centres @ T[:3, :3].T + T[:3, 3]
    z = corners[..., 2]
    a, b = corners[:, BOX_EDGES[:, 0]], corners[:, BOX_EDGES[:, 1]]  # (n, 12, 3)
    za, zb = a[..., 2], b[..., 2]
    crosses = (za - near) * (zb - near) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (near - za) / (zb - za), 0.0)
    cut = a + t[..., None] * (b - a)
    cut[..., 2] = near  # exactly on the plane
    pts = np.concatenate([corners, cut], axis=1)  # (n, 20, 3)
    keep = np.concatenate([z >= near, crosses], axis=1)
    safe = np.where(keep[..., None], pts, [0.0, 0.0, 1.0])
    uv = _pixels_no_check(camera, safe) if n else np.zeros((0, 20, 2))
    big = np.inf
    lo = np.where(keep[..., None], uv, big).min(axis=1) if n else np.zeros((0, 2))
    hi = np.where(keep[..., None], uv, -big).max(axis=1) if n else np.zeros((0, 2))
    xyxy = np.hstack([lo, hi])
    any_kept = keep.any(axis=1)
    W, H = float(camera.width), float(camera.height)
    with np.errstate(invalid="ignore"):
        inside = (any_kept & (xyxy[:, 0] < W) & (xyxy[:, 2] > 0) & (xyxy[:, 1] < H)
                  & (xyxy[:, 3] > 0) & np.isfinite(xyxy).all(axis=1))
    if clip == "clip":
        xyxy = np.clip(xyxy, [0.0, 0.0, 0.0, 0.0], [W, H, W, H])
    behind = (z < near).any(axis=1)
    centre_uv = _pixels_no_check(camera, np.where(c_cam[:, 2:] >= near, c_cam, [0.0, 0.0, 1.0]))
    rect_c = (xyxy[:, :2] + xyxy[:, 2:]) / 2.0
    centre_uv = np.where((c_cam[:, 2] >= near)[:, None], centre_uv, rect_c)
    k = np.flatnonzero(inside)
    return Projections2D(xyxy[k], centre_uv[k], np.ones(len(k), bool), behind[k], idx[k],
                         n_in, "corrected")
