"""Frustum association: labelled 3D obstacles straight from 2D detections.

This is all_seaing's ``bbox_project_pcloud`` node (its boat stack), read from its
source, and the workbench's version of it:

1. **Frustum points.** The node transforms the cloud into the camera frame, projects
   every point with the camera model and keeps, for each 2D box (widened by
   ``bbox_object_margin`` pixels and clipped to the image), the points in front of the
   camera whose pixel falls inside the image and the box. A point inside several
   boxes goes to **every** one of them. (It first drops a box when more than
   ``overlap_filter_thres`` of its area lies inside a larger box; the workbench does
   not.) Here: :meth:`CameraModel.project` with distortion, points at or behind the
   camera and non-finite points excluded, the point's pixel tested against the box
   (or against the detection's mask when ``use_masks`` and masks exist).
   ``shared="all"`` keeps the node's rule; ``shared="nearest_center"`` gives a point
   inside several boxes only to the detection whose box centre is nearest in the
   image (pixels).
2. **Clustering.** The node runs PCL's *conditional* Euclidean clustering
   (``clustering_distance``, ``obstacle_size_min`` / ``obstacle_size_max``) on each
   box's points, linking two neighbours only when their HSV colours are similar.
   Here: the Euclidean clustering of the LiDAR chain
   (:func:`workbench.lidar.euclidean_clusters`, PCL semantics) with
   ``cluster_tolerance``, ``min_points``, ``max_points``.
3. **Choice of the cluster.** The node scores every (cluster, colour contour) pair of
   a box with a weighted cost (``matching_weights.yaml``): the mean squared pixel
   distance between the cluster's projected points and the class-coloured contour,
   the HSV deviation of the cluster from the class colour, minus the size product,
   plus ``cluster_distance_weight`` times the squared range of the cluster centroid
   from the camera, minus ``cluster_area_ratio_weight`` times the share of the box
   the cluster covers; the cheapest cluster wins. Its two strongest geometric terms
   are offered here as separate rules: ``choose="largest"`` (most points, the
   default), ``"nearest"`` (the cluster whose centroid is closest to the camera: an
   object in front of a larger background, but also the edge of an occluder in front
   of a far object) and ``"most_central"`` (projected centroid nearest to the box or
   mask centre). On the generated scenes (floor removed, truth 2D boxes, objects with
   >= 20 points) ``"largest"`` found every object, ``"nearest"`` lost a fifth of them
   to occluders and ``"most_central"`` a tenth; with the colour refinement all three
   found every object (tests/test_fusion_frustum.py prints the figures).
4. **Colour refinement** (``color_ranges``): before clustering, only the points whose
   image colour at their pixel lies in the detection's class colour range are kept
   (OpenCV HSV ranges ``name: [h_min, h_max, s_min, s_max, v_min, v_max]`` as
   :mod:`workbench.detect.color` reads them, red + red2 merged, tested with
   :meth:`~workbench.detect.color.ColorSegmenter.raw_mask`, i.e. ``cv2.inRange``
   without morphology). This is the colour evidence of the node's cost in its
   simplest form: a point of another colour (background, another object) cannot
   join. A detection whose class has no colour range keeps its points unrefined
   (the node skips such a detection).
5. **Box.** One box is fitted to the chosen cluster with the LiDAR chain's boxes
   (:func:`workbench.lidar.fit_boxes`: axis-aligned, or the OBB step search), in the
   cloud's frame, labelled with the detection's class name and score. The node
   publishes the refined points as an obstacle in ``base_link``; several cameras are
   merged by :func:`merge_cameras` in the robot frame.

The cloud should be the obstacle points (floor removed, e.g. with
:func:`workbench.lidar.remove_floor`), as the node's input is its filtered cloud: a
floor seen through a box's frustum behind the object is one long cluster.

Everything is vectorised over points: one projection of the whole cloud, one boolean
test per detection, one HSV conversion per image.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera.models import CameraModel
from ..errors import ParamsError, ShapeError, WorkbenchError
from ..geometry import check_transform, transform_points
from ..lidar import euclidean_clusters, fit_boxes
from ..types import Box3D, Cloud, Detections2D, check_points

__all__ = [
    "CHOOSE_RULES",
    "SHARED_RULES",
    "FrustumAssociation",
    "frustum_associate",
    "frustum_association",
    "merge_cameras",
    "transform_box",
]

#: How the cluster of a detection is chosen (see the module docstring).
CHOOSE_RULES = ("largest", "nearest", "most_central")
#: What happens to a point inside several detections' boxes.
SHARED_RULES = ("all", "nearest_center")


@dataclass(frozen=True, eq=False)
class FrustumAssociation:
    """Result of :func:`frustum_association`, one entry per input detection.

    Attributes
    ----------
    boxes : list of Box3D
        The labelled obstacles, in detection order, only for detections that got a
        cluster (frame of the cloud).
    box_det : (K,) int ndarray
        Index of the detection each box comes from.
    frustum : list of (n_i,) int ndarray
        Per detection, indices into the cloud of the points inside its box or mask
        (after the ``shared`` rule, before the colour refinement).
    refined : list of (m_i,) int ndarray
        Per detection, the points left after the colour refinement (= ``frustum``
        without it).
    chosen : list of (k_i,) int ndarray
        Per detection, the points of the chosen cluster (empty when none).
    n_clusters : (N,) int ndarray
        Clusters found per detection.
    """

    boxes: list[Box3D]
    box_det: np.ndarray
    frustum: list[np.ndarray]
    refined: list[np.ndarray]
    chosen: list[np.ndarray]
    n_clusters: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def _color_lookup(color_ranges, class_colors):
    """A ColorSegmenter and a function class (name, id) -> colour name or None."""
    from ..detect.color import ColorConfig, ColorSegmenter

    seg = ColorSegmenter(color_ranges if isinstance(color_ranges, ColorConfig)
                         else ColorConfig(color_ranges), erode=0, dilate=0, masks=False)
    colours = seg.names
    extra = dict(class_colors or {})
    for cls, col in extra.items():
        if col not in colours:
            raise ParamsError(f"class_colors[{cls!r}]: colour {col!r} has no range "
                              f"(colours: {', '.join(colours)})")
    by_id = {i: c for c in colours for i in seg.config.label_ids(c)}

    def colour_of(name: str, class_id: int) -> str | None:
        if name in extra:
            return extra[name]
        if name in colours:
            return name
        return by_id.get(int(class_id))

    return seg, colour_of


def frustum_association(
    cloud: Cloud | np.ndarray,
    dets: Detections2D,
    camera: CameraModel,
    T_cam_lidar: np.ndarray,
    *,
    use_masks: bool = True,
    margin: float = 0.0,
    shared: str = "all",
    cluster_tolerance: float = 0.3,
    min_points: int = 3,
    max_points: int = 100000,
    choose: str = "largest",
    color_ranges: object | None = None,
    class_colors: Mapping[str, str] | None = None,
    image: np.ndarray | None = None,
    obb: bool = False,
    step: int = 5,
) -> FrustumAssociation:
    """Associate LiDAR points with 2D detections through their frustums (all details).

    Parameters
    ----------
    cloud : Cloud or (N, 3) array_like
        Obstacle points (floor removed) in the LiDAR frame; NaN points are ignored.
    dets : Detections2D
        The 2D detections of the image (boxes, optionally masks at the image size).
    camera : CameraModel
        Intrinsics and distortion; its ``width`` x ``height`` is the image size.
    T_cam_lidar : (4, 4) array_like
        ``p_cam = T_cam_lidar @ p_lidar`` (camera optical frame).
    use_masks : bool
        Test points against the detections' masks when they have masks (else boxes).
    margin : float
        Pixels added on every side of each box (the node's ``bbox_object_margin``);
        not applied to masks.
    shared : {"all", "nearest_center"}
        A point inside several boxes/masks goes to all of them (the node) or only to
        the detection whose centre (box centre; mask centroid with masks) is nearest
        to its pixel.
    cluster_tolerance : float
        Euclidean clustering distance, metres (the node's ``clustering_distance``).
    min_points, max_points : int
        Cluster size limits (``obstacle_size_min`` / ``obstacle_size_max``).
    choose : {"largest", "nearest", "most_central"}
        Cluster chosen per detection: most points, centroid closest to the camera, or
        projected centroid closest to the box (mask) centre. Ties: the larger cluster,
        then the one with the smallest point index.
    color_ranges : ColorConfig or mapping, optional
        Colour ranges ``name: [h_min, h_max, s_min, s_max, v_min, v_max]`` (OpenCV
        HSV) for the colour refinement; None: no refinement.
    class_colors : mapping of str to str, optional
        Class name -> colour name. Without an entry a class uses the colour of its own
        name, else the colour whose label ids (``ColorConfig.labels``) hold its id.
    image : (H, W, 3) uint8 ndarray, optional
        The BGR image, needed with ``color_ranges``.
    obb, step : bool, int
        Box fitting as the clustering node (axis-aligned, or the OBB search by
        ``step`` degrees).

    Returns
    -------
    FrustumAssociation

    Raises
    ------
    ShapeError
        Bad cloud, transform, mask or image shapes (named).
    ParamsError
        Unknown ``choose`` / ``shared``, bad sizes, colour refinement without image.
    """
    if choose not in CHOOSE_RULES:
        raise ParamsError(f"choose: expected one of {CHOOSE_RULES}, got {choose!r}")
    if shared not in SHARED_RULES:
        raise ParamsError(f"shared: expected one of {SHARED_RULES}, got {shared!r}")
    if not isinstance(dets, Detections2D):
        raise WorkbenchError(f"dets: expected Detections2D, got {type(dets).__name__}")
    if not isinstance(camera, CameraModel):
        raise WorkbenchError(f"camera: expected CameraModel, got {type(camera).__name__}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ParamsError(f"margin: expected pixels >= 0, got {margin}")
    if int(min_points) < 1 or int(max_points) < int(min_points):
        raise ParamsError(f"min_points / max_points: expected 1 <= min <= max, got "
                          f"{min_points}, {max_points}")
    pts = check_points(cloud.points if isinstance(cloud, Cloud) else cloud, "cloud")
    frame = cloud.frame if isinstance(cloud, Cloud) else "lidar"
    T = check_transform(T_cam_lidar, "T_cam_lidar")
    n_det = len(dets)
    W, H = camera.width, camera.height
    masks = dets.masks if (use_masks and dets.masks is not None) else None
    if masks is not None and masks.shape[1:] != (H, W):
        raise ShapeError(f"Detections2D.masks: expected ({n_det}, {H}, {W}) for the camera's "
                         f"{W}x{H} image, got {masks.shape}")
    seg = colour_of = hsv = None
    if color_ranges is not None:
        if image is None:
            raise ParamsError("color_ranges: the colour refinement needs the image (image=...)")
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[:2] != (H, W) or img.shape[2] != 3:
            raise ShapeError(f"image: expected ({H}, {W}, 3) BGR for the camera's {W}x{H}, "
                             f"got {img.shape}")
        seg, colour_of = _color_lookup(color_ranges, class_colors)
        hsv = seg.hsv(img.astype(np.uint8, copy=False))
    empty = np.zeros(0, np.int64)
    if n_det == 0:
        return FrustumAssociation([], empty.copy(), [], [], [], np.zeros(0, np.int64))

    # 1. project everything once; pixel index = round(uv) (OpenCV: centres at integers)
    p_cam = transform_points(T, pts.astype(np.float64))
    uv, valid = camera.project(p_cam)
    ok = np.flatnonzero(valid & camera.in_image(uv))
    # continuous coordinates of Detections2D (pixel u covers [u, u + 1))
    uc = uv[ok, 0] + 0.5
    vc = uv[ok, 1] + 0.5
    col = np.clip(np.floor(uc).astype(np.int64), 0, W - 1)
    row = np.clip(np.floor(vc).astype(np.int64), 0, H - 1)
    xyxy = dets.xyxy
    x1, y1 = xyxy[:, 0] - margin, xyxy[:, 1] - margin
    x2, y2 = xyxy[:, 2] + margin, xyxy[:, 3] + margin
    inside = ((uc[None] >= x1[:, None]) & (uc[None] < x2[:, None])
              & (vc[None] >= y1[:, None]) & (vc[None] < y2[:, None]))  # (D, M)
    if masks is not None:
        inside &= masks[:, row, col]
    if masks is not None:  # centre of each detection: mask centroid (box centre if empty)
        centres = np.empty((n_det, 2))
        for d in range(n_det):
            r, c = np.nonzero(masks[d])
            centres[d] = ((c.mean() + 0.5, r.mean() + 0.5) if len(r)
                          else ((xyxy[d, 0] + xyxy[d, 2]) / 2, (xyxy[d, 1] + xyxy[d, 3]) / 2))
    else:
        centres = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2], 1)
    if shared == "nearest_center" and n_det > 1:
        d2 = (uc[None] - centres[:, 0:1]) ** 2 + (vc[None] - centres[:, 1:2]) ** 2
        d2 = np.where(inside, d2, np.inf)
        owner = np.argmin(d2, axis=0)
        inside &= np.arange(n_det)[:, None] == owner[None]

    names = dets.labels
    boxes: list[Box3D] = []
    box_det, frustum, refined, chosen = [], [], [], []
    n_clusters = np.zeros(n_det, np.int64)
    colour_masks: dict[str, np.ndarray] = {}
    for d in range(n_det):
        sel = np.flatnonzero(inside[d])
        frustum.append(ok[sel])
        if seg is not None:
            colour = colour_of(names[d], int(dets.class_ids[d]))
            if colour is not None:
                if colour not in colour_masks:
                    colour_masks[colour] = seg.raw_mask(hsv, colour) > 0
                sel = sel[colour_masks[colour][row[sel], col[sel]]]
        refined.append(ok[sel])
        if len(sel) < int(min_points):
            chosen.append(empty.copy())
            continue
        idx = ok[sel]
        clusters = euclidean_clusters(pts[idx], cluster_tolerance, int(min_points),
                                      int(max_points))
        n_clusters[d] = len(clusters)
        if not clusters:
            chosen.append(empty.copy())
            continue
        if choose == "largest" or len(clusters) == 1:
            best = 0
        elif choose == "nearest":
            rng = [np.linalg.norm(p_cam[idx[c]].mean(axis=0)) for c in clusters]
            best = int(np.argmin(rng))  # first (= larger) on ties
        else:
            cen = [np.hypot(uc[sel[c]].mean() - centres[d, 0], vc[sel[c]].mean() - centres[d, 1])
                   for c in clusters]
            best = int(np.argmin(cen))
        members = idx[clusters[best]]
        chosen.append(members)
        (box,) = fit_boxes(pts, [members], bool(obb), int(step), frame=frame)
        boxes.append(Box3D(box.center, box.size, box.yaw, label=names[d],
                           score=float(dets.scores[d]), frame=frame))
        box_det.append(d)
    return FrustumAssociation(boxes, np.asarray(box_det, np.int64), frustum, refined, chosen,
                              n_clusters)


def frustum_associate(
    cloud: Cloud | np.ndarray,
    dets: Detections2D,
    camera: CameraModel,
    T_cam_lidar: np.ndarray,
    **options,
) -> list[Box3D]:
    """Labelled 3D obstacles from 2D detections: points in each frustum, clustered.

    The short form of :func:`frustum_association` (same parameters), returning only
    the boxes: one per detection that got a cluster, in detection order, labelled
    with the detection's class name and score, in the cloud's frame.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.camera import CameraModel
    >>> from workbench.types import Detections2D
    >>> cam = CameraModel(K=[500, 0, 320, 0, 500, 240, 0, 0, 1], D=[], width=640, height=480)
    >>> T = np.array([[0., -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])  # x fwd
    >>> g = np.mgrid[0:3, 0:3, 0:3].reshape(3, -1).T * 0.1
    >>> cloud = np.vstack([g + [5, -0.1, -0.1], g + [9, -0.1, -0.1]])  # object and wall
    >>> dets = Detections2D([[300, 220, 340, 260]], [0.9], [0], ("box",))
    >>> boxes = frustum_associate(cloud, dets, cam, T, choose="nearest")
    >>> [(b.label, b.score, b.center.round(2).tolist()) for b in boxes]
    [('box', 0.9, [5.1, 0.0, 0.0])]
    """
    return frustum_association(cloud, dets, camera, T_cam_lidar, **options).boxes


# ------------------------------------------------------------------------ several cameras


def transform_box(box: Box3D, T_to_from: np.ndarray, frame: str | None = None) -> Box3D:
    """A box moved into another frame: centre transformed, yaw turned by the z rotation.

    A :class:`~workbench.types.Box3D` rotates about z only, so the rotation's tilt
    (roll/pitch of the transform) is not represented: the box keeps its size and turns
    by ``atan2(R[1, 0], R[0, 0])``. Exact for z-up mounts; a few degrees of tilt move
    the box's edges by size * sin(tilt).
    """
    T = check_transform(T_to_from, "T_to_from")
    c = T[:3, :3] @ box.center + T[:3, 3]
    yaw = box.yaw + math.atan2(T[1, 0], T[0, 0])
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    return Box3D(c, box.size, yaw, box.label, box.score, box.track_id,
                 box.frame if frame is None else frame)


def _union_box(members: Sequence[Box3D], ref: Box3D, frame: str) -> Box3D:
    from ..geometry import box_corners_3d

    corners = np.vstack([box_corners_3d(b) for b in members])
    c, s = math.cos(ref.yaw), math.sin(ref.yaw)
    local = corners[:, :2] @ np.array([[c, -s], [s, c]])  # into the reference box's axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    zlo, zhi = corners[:, 2].min(), corners[:, 2].max()
    mid = (lo + hi) / 2
    center = np.array([c * mid[0] - s * mid[1], s * mid[0] + c * mid[1], (zlo + zhi) / 2])
    return Box3D(center, [hi[0] - lo[0], hi[1] - lo[1], zhi - zlo], ref.yaw, ref.label,
                 ref.score, ref.track_id, frame)


def _overlap(a: Box3D, b: Box3D, how: str, grow: float) -> float:
    """BEV overlap of two boxes grown by ``grow`` metres per side."""
    from ..geometry import box_corners_bev, convex_intersection, polygon_area

    sa, sb = a.size[:2] + 2 * grow, b.size[:2] + 2 * grow
    pa = box_corners_bev(a.center[:2], sa, a.yaw)
    pb = box_corners_bev(b.center[:2], sb, b.yaw)
    inter = max(polygon_area(convex_intersection(pa, pb)), 0.0)
    area_a, area_b = float(sa[0] * sa[1]), float(sb[0] * sb[1])
    den = min(area_a, area_b) if how == "smaller" else area_a + area_b - inter
    return inter / den if den > 0 else 0.0


def merge_cameras(
    per_camera: Sequence[Sequence[Box3D]],
    T_robot_from: Sequence[np.ndarray] | np.ndarray | None = None,
    *,
    overlap_threshold: float = 0.3,
    overlap: str = "smaller",
    grow: float = 0.1,
    combine: str = "union",
    frame: str = "robot",
) -> list[Box3D]:
    """Merge the obstacles of several cameras into one list in the robot frame.

    Each camera's boxes are moved into the robot frame (:func:`transform_box`). The
    boxes are then taken by decreasing score (camera order on ties); a box joins the
    first group of the **same label** that has a member overlapping it by at least
    ``overlap_threshold`` and no member from the same camera (one camera's boxes are
    distinct objects); otherwise it starts a new group. Each group is one obstacle.

    The overlap is measured on the bird's-eye footprints grown by ``grow`` metres on
    every side: a LiDAR box of a partial view is thin (the points of the faces one
    camera sees) and can be a sliver inside another camera's box, which gives a tiny
    IoU; ``overlap="smaller"`` (default) divides the intersection by the smaller
    footprint, ``"iou"`` by the union.

    Parameters
    ----------
    per_camera : sequence of sequence of Box3D
        The obstacles of each camera (e.g. :func:`frustum_associate` per camera).
    T_robot_from : (4, 4) array_like, or one per camera, optional
        ``T_robot_<frame of that camera's boxes>`` (e.g. ``T_robot_lidar`` for boxes of
        :func:`frustum_associate`); one matrix for all cameras, or None when the boxes
        are already in a common frame.
    overlap_threshold : float
        Minimum overlap (in (0, 1]) for two boxes to be one obstacle.
    overlap : {"smaller", "iou"}
        Intersection over the smaller footprint, or over the union (BEV IoU).
    grow : float
        Metres added on every side of the footprints for the overlap test only.
    combine : {"union", "best"}
        The merged box: ``"union"`` encloses every member's corners (aligned with the
        best-scoring member; each camera sees a part of the object, the union covers
        what they saw together), ``"best"`` is the best-scoring member's box. The score
        is the best member's score, the label the group's label.
    frame : str
        Frame name written into the merged boxes.

    Returns
    -------
    list of Box3D
        One box per obstacle, sorted by decreasing score; ``track_id`` = the number of
        cameras that saw it.
    """
    if not 0 < overlap_threshold <= 1:
        raise ParamsError(f"overlap_threshold: expected a value in (0, 1], got "
                          f"{overlap_threshold}")
    if overlap not in ("smaller", "iou"):
        raise ParamsError(f"overlap: expected 'smaller' or 'iou', got {overlap!r}")
    if not (np.isfinite(grow) and grow >= 0):
        raise ParamsError(f"grow: expected metres >= 0, got {grow}")
    if combine not in ("union", "best"):
        raise ParamsError(f"combine: expected 'union' or 'best', got {combine!r}")
    n_cam = len(per_camera)
    if T_robot_from is None:
        Ts = [None] * n_cam
    else:
        arr = np.asarray(T_robot_from, dtype=np.float64)
        if arr.shape == (4, 4):
            Ts = [arr] * n_cam
        elif arr.shape == (n_cam, 4, 4):
            Ts = list(arr)
        else:
            raise ShapeError(f"T_robot_from: expected (4, 4) or ({n_cam}, 4, 4) for {n_cam} "
                             f"cameras, got {arr.shape}")
    items = []
    for k, (boxes, T) in enumerate(zip(per_camera, Ts, strict=True)):
        for b in boxes:
            if not isinstance(b, Box3D):
                raise WorkbenchError(f"per_camera[{k}]: expected Box3D, got {type(b).__name__}")
            items.append((k, b if T is None else transform_box(b, T, frame)))
    order = sorted(range(len(items)), key=lambda i: -items[i][1].score)
    groups: list[list[int]] = []
    for i in order:
        cam_i, bi = items[i]
        for g in groups:
            if bi.label != items[g[0]][1].label or any(items[j][0] == cam_i for j in g):
                continue
            if any(_overlap(bi, items[j][1], overlap, grow) >= overlap_threshold for j in g):
                g.append(i)
                break
        else:
            groups.append([i])
    out = []
    for g in groups:
        best = items[g[0]][1]
        members = [items[j][1] for j in g]
        box = _union_box(members, best, frame) if combine == "union" and len(g) > 1 else best
        out.append(Box3D(box.center, box.size, box.yaw, best.label, best.score, len(g), frame))
    return out
