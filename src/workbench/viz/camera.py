"""Camera figures: detected corners, per-view errors, coverage bars, distortion, LiDAR overlays.

Matplotlib figures for the calibration notebooks (03, 04) and fast image renders for the
widgets: :func:`depth_overlay_image` paints LiDAR points coloured by depth straight into a
copy of the image (vectorised numpy, no per-point drawing calls), so a slider can redraw a
100k-point overlay well within a fraction of a second.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import cv2
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from ..camera.models import CameraModel
from ..errors import ShapeError, WorkbenchError

__all__ = [
    "COVERAGE_RANGES",
    "depth_colors",
    "depth_overlay_image",
    "plot_corners",
    "plot_coverage",
    "plot_distortion",
    "plot_overlay",
    "plot_overlay_pair",
    "plot_refine_frames",
    "plot_reprojection_residuals",
    "plot_undistortion",
    "plot_view_errors",
    "project_lidar",
]

#: camera_calibration's full-coverage ranges of x, y, size, skew (the spread of the samples
#: that fills a bar).
COVERAGE_RANGES = {"x": 0.7, "y": 0.7, "size": 0.4, "skew": 0.5}


def _ax(ax: Axes | None, figsize=(6, 4.5)) -> Axes:
    if ax is None:
        _, ax = plt.subplots(figsize=figsize)
    return ax


def _rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ShapeError(f"image: expected (H, W) or (H, W, 3), got {img.shape}")
    return img[..., 2::-1]  # BGR -> RGB


# ---------------------------------------------------------------------------- intrinsics
def plot_corners(image: np.ndarray, corners: np.ndarray | None,
                 reprojected: np.ndarray | None = None, *, ax: Axes | None = None,
                 title: str | None = None, scale: float = 1.0) -> Axes:
    """An image with its detected board corners (circles) and their reprojection (crosses).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
        Grey or BGR.
    corners : (M, 2) ndarray or None
        Detected corners (pixels).
    reprojected : (M, 2) ndarray, optional
        The same corners projected with the calibration.
    scale : float
        Length multiplier of the drawn error vectors (detected -> reprojected).
    """
    ax = _ax(ax)
    ax.imshow(_rgb(image))
    if corners is not None and len(corners):
        c = np.asarray(corners, dtype=float).reshape(-1, 2)
        ax.scatter(c[:, 0], c[:, 1], s=22, facecolors="none", edgecolors="#2ca02c",
                   linewidths=1.0, label="detected")
        if reprojected is not None:
            r = np.asarray(reprojected, dtype=float).reshape(-1, 2)
            end = c + scale * (r - c)
            ax.scatter(end[:, 0], end[:, 1], s=18, marker="+", c="#d62728",
                       linewidths=1.0, label="reprojected" + (f" (error x{scale:g})"
                                                             if scale != 1 else ""))
        ax.legend(loc="lower right", fontsize=8, framealpha=0.8)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def plot_view_errors(per_view: Mapping[str, float], excluded: Iterable[str] = (),
                     rms: float | None = None, *, ax: Axes | None = None,
                     highlight: str | None = None) -> Axes:
    """Per-view reprojection RMS as bars; views left out in grey, the overall RMS as a line.

    Parameters
    ----------
    per_view : mapping of str to float
        View name -> RMS px (views used, and views left out with their last known error).
    excluded : iterable of str
        Views not in the calibration (drawn grey, hatched).
    rms : float, optional
        Overall RMS of the calibration (dashed line).
    highlight : str, optional
        The view shown beside (outlined).
    """
    ax = _ax(ax, (7, 3))
    names = list(per_view)
    out = set(excluded)
    vals = np.array([per_view[n] for n in names], dtype=float)
    colors = ["#bbbbbb" if n in out else "#1f77b4" for n in names]
    bars = ax.bar(range(len(names)), vals, color=colors,
                  edgecolor=["black" if n == highlight else "none" for n in names])
    for b, n in zip(bars, names, strict=True):
        if n in out:
            b.set_hatch("//")
    if rms is not None:
        ax.axhline(rms, color="#d62728", linestyle="--", linewidth=1.2,
                   label=f"RMS {rms:.3f} px")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([n.rsplit(".", 1)[0] for n in names], rotation=60, fontsize=7, ha="right")
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title("per-view error (grey: left out)", fontsize=10)
    return ax


def plot_coverage(coverage, *, ax: Axes | None = None) -> Axes:
    """camera_calibration's four coverage bars (x, y, size, skew) and its good-enough verdict.

    Parameters
    ----------
    coverage : workbench.camera.Coverage
        ``x, y, size, skew`` in [0, 1], ``good_enough``, ``n_samples``.
    """
    ax = _ax(ax, (5, 2.2))
    keys = ["x", "y", "size", "skew"]
    vals = [float(getattr(coverage, k)) for k in keys]
    # camera_calibration colours a bar from red (empty) to green (full)
    colors = [plt.cm.RdYlGn(0.15 + 0.75 * v) for v in vals]
    ax.barh(range(4), vals, color=colors)
    ax.barh(range(4), [1.0] * 4, fill=False, edgecolor="#888")
    for i, (k, v) in enumerate(zip(keys, vals, strict=True)):
        ax.text(1.02, i, f"{v:.2f}  (full at a spread of {COVERAGE_RANGES[k]:g})",
                va="center", fontsize=8)
    ax.set_yticks(range(4))
    ax.set_yticklabels(keys)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.75)
    ax.set_xticks([0, 0.5, 1.0])
    verdict = "good enough" if coverage.good_enough else "not yet good enough"
    ax.set_title(f"coverage: {verdict} ({coverage.n_samples} samples; all bars full or 40 "
                 "samples)", fontsize=9)
    for s in ("top", "right"):
        ax.spines[s].set_visible(False)
    return ax


def plot_reprojection_residuals(detected: Mapping[str, np.ndarray],
                                reprojected: Mapping[str, np.ndarray], *,
                                ax: Axes | None = None, title: str | None = None) -> Axes:
    """Scatter of the corner residuals (reprojected - detected, px) of every view used.

    This is the error calibration minimises: the cloud of the residuals of all corners, its
    RMS radius being the calibration's RMS.
    """
    ax = _ax(ax, (4, 4))
    res = [np.asarray(reprojected[n], dtype=float).reshape(-1, 2)
           - np.asarray(detected[n], dtype=float).reshape(-1, 2) for n in reprojected]
    r = np.concatenate(res) if res else np.zeros((0, 2))
    ax.scatter(r[:, 0], r[:, 1], s=4, alpha=0.5)
    if len(r):
        rms = float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))
        ax.add_patch(plt.Circle((0, 0), rms, fill=False, color="#d62728", linestyle="--",
                                label=f"RMS {rms:.3f} px"))
        lim = max(float(np.abs(r).max()) * 1.1, 1.5 * rms, 1e-3)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(lim, -lim)
        ax.legend(loc="upper right", fontsize=8)
    ax.axhline(0, color="#aaa", linewidth=0.6)
    ax.axvline(0, color="#aaa", linewidth=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("du (px)")
    ax.set_ylabel("dv (px)")
    ax.set_title(title or f"corner residuals ({len(r)} corners)", fontsize=10)
    return ax


def plot_distortion(camera: CameraModel, *, ax: Axes | None = None, n: int = 17,
                    title: str | None = None) -> Axes:
    """Where the lens moves the pixels: a grid of ideal (undistorted) pixels and its image.

    Each arrow goes from the pixel a ray would hit in a perfect pinhole camera with the same
    K to the pixel it hits with the distortion D (:meth:`CameraModel.project`).
    """
    ax = _ax(ax, (6, 4.5))
    w, h = camera.size
    u, v = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, max(3, n * h // w)))
    ideal = np.c_[u.ravel(), v.ravel()]
    xy = camera.normalized_from_pixels(ideal)
    rays = np.c_[xy, np.ones(len(xy))]
    if camera.is_fisheye:  # keep rays the fisheye model can take (angle < 90 degrees)
        rays = rays[np.linalg.norm(xy, axis=1) < 50]
        ideal = camera.pixels_from_normalized(rays[:, :2])
    uv, ok = camera.project(rays)
    ideal, uv = ideal[ok], uv[ok]
    d = uv - ideal
    ax.quiver(ideal[:, 0], ideal[:, 1], d[:, 0], d[:, 1], np.linalg.norm(d, axis=1),
              angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.003)
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="#444", linewidth=0.8)
    ax.set_xlim(-0.1 * w, 1.1 * w)
    ax.set_ylim(1.1 * h, -0.1 * h)
    ax.set_aspect("equal")
    mx = float(np.linalg.norm(d, axis=1).max()) if len(d) else 0.0
    ax.set_title(title or f"{camera.distortion_model}: ideal pixel -> distorted pixel "
                 f"(up to {mx:.0f} px)", fontsize=10)
    return ax


def plot_undistortion(image: np.ndarray, camera: CameraModel, alpha: float = 0.0, *,
                      axes: Sequence[Axes] | None = None) -> Sequence[Axes]:
    """The image as taken beside the image undistorted with ``camera`` (``alpha`` as in
    :meth:`CameraModel.new_camera_matrix`: 0 crops to valid pixels, 1 keeps them all)."""
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    und = camera.undistort_image(np.asarray(image), camera.new_camera_matrix(alpha))
    axes[0].imshow(_rgb(image))
    axes[0].set_title("as taken (straight lines bent)", fontsize=10)
    axes[1].imshow(_rgb(und))
    axes[1].set_title(f"undistorted (alpha {alpha:g})", fontsize=10)
    for a in axes:
        a.set_axis_off()
    return axes


# ---------------------------------------------------------------------------- LiDAR overlays
def project_lidar(camera: CameraModel, T_cam_lidar: np.ndarray, points: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LiDAR points that land in the image: their pixels, depths and indices.

    Parameters
    ----------
    camera : CameraModel
    T_cam_lidar : (4, 4) ndarray
    points : (N, 3) ndarray
        LiDAR frame.

    Returns
    -------
    uv : (M, 2) ndarray
    depth : (M,) ndarray
        z in the camera optical frame (metres).
    index : (M,) int ndarray
        Indices into ``points``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(f"points: expected shape (N, 3), got {pts.shape}")
    T = np.asarray(T_cam_lidar, dtype=np.float64)
    pc = pts @ T[:3, :3].T + T[:3, 3]
    uv, ok = camera.project(pc)
    ok &= camera.in_image(uv)
    idx = np.flatnonzero(ok)
    return uv[idx], pc[idx, 2], idx


def depth_colors(depth: np.ndarray, max_depth: float = 40.0, cmap: str = "turbo") -> np.ndarray:
    """(M, 3) uint8 RGB colours of depths (near = blue/green, far = red), clipped at
    ``max_depth``."""
    lut = (plt.get_cmap(cmap)(np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    k = np.clip(np.asarray(depth, dtype=float) / max_depth, 0, 1) * 255
    return lut[k.astype(np.int64)]


def depth_overlay_image(image: np.ndarray, uv: np.ndarray, depth: np.ndarray, *,
                        radius: int = 1, max_depth: float = 40.0, dim: float = 0.6
                        ) -> np.ndarray:
    """A BGR copy of ``image`` (dimmed) with the points painted as squares coloured by depth.

    Nearer points are painted last, so they stay on top. Vectorised: one fancy-indexing
    assignment per offset of the square.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    uv : (M, 2) ndarray
        Pixels inside the image.
    depth : (M,) ndarray
    radius : int
        Half size of a point's square (0: one pixel).
    dim : float
        Brightness factor of the background image.
    """
    img = np.asarray(image)
    out = (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[..., :3]).astype(
        np.float32) * dim
    out = out.astype(np.uint8)
    h, w = out.shape[:2]
    if len(uv) == 0:
        return out
    order = np.argsort(-np.asarray(depth))  # far first, near last (on top)
    p = np.round(np.asarray(uv, dtype=float)[order]).astype(np.int64)
    col = depth_colors(np.asarray(depth)[order], max_depth)[:, ::-1]  # RGB -> BGR
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            u = np.clip(p[:, 0] + du, 0, w - 1)
            v = np.clip(p[:, 1] + dv, 0, h - 1)
            out[v, u] = col
    return out


def plot_overlay(image: np.ndarray, camera: CameraModel, T_cam_lidar: np.ndarray,
                 points: np.ndarray, *, ax: Axes | None = None, title: str | None = None,
                 max_depth: float = 40.0, radius: int = 1) -> Axes:
    """LiDAR points coloured by depth over the image, as a matplotlib axes."""
    ax = _ax(ax, (9, 3.5))
    uv, depth, _ = project_lidar(camera, T_cam_lidar, points)
    ax.imshow(_rgb(depth_overlay_image(image, uv, depth, radius=radius, max_depth=max_depth)))
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def plot_overlay_pair(image: np.ndarray, camera: CameraModel, points: np.ndarray,
                      T_before: np.ndarray, T_after: np.ndarray, *,
                      labels: tuple[str, str] = ("before", "after"),
                      crop: tuple[int, int, int, int] | None = None, max_depth: float = 40.0):
    """Before / after overlays of one frame, one above the other (a matplotlib Figure).

    ``crop`` = (u0, v0, u1, v1) zooms both on a part of the image where the difference shows.
    """
    h, w = np.asarray(image).shape[:2]
    fig, axes = plt.subplots(2, 1, figsize=(10, 2 * 4.5 * h / w + 0.8))
    for ax, T, lab in zip(axes, (T_before, T_after), labels, strict=True):
        plot_overlay(image, camera, T, points, ax=ax, title=lab, max_depth=max_depth)
        if crop is not None:
            u0, v0, u1, v1 = crop
            ax.set_xlim(u0, u1)
            ax.set_ylim(v1, v0)
    fig.tight_layout()
    return fig


def plot_refine_frames(result, *, ax: Axes | None = None) -> Axes:
    """What each frame gave a targetless refine: its LiDAR edge points in view at the solution
    (bars; the weak frames, that face little structure, in red) and their median distance to
    an image edge (dots, right axis).

    Parameters
    ----------
    result : ExtrinsicsResult
        A refine's result (``details["per_frame"]`` and ``details["weak_frames"]``).
    """
    per_frame = result.details.get("per_frame")
    if not per_frame:
        raise WorkbenchError("plot_refine_frames: the result has no per-frame figures "
                         f"(method {result.method!r}; only a refine has them)")
    ax = _ax(ax, (7, 3))
    names = list(per_frame)
    weak = set(result.details.get("weak_frames", ()))
    x = np.arange(len(names))
    ax.bar(x, [per_frame[n]["edge_points"] for n in names],
           color=["#d62728" if n in weak else "#1f77b4" for n in names])
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=60 if len(names) > 8 else 0, fontsize=7)
    ax.set_ylabel("edge points in view")
    ax.set_title("per frame (red: few edges in view)" if weak else "per frame", fontsize=10)
    med = np.array([np.nan if per_frame[n]["median_px"] is None else per_frame[n]["median_px"]
                    for n in names], dtype=float)
    ax2 = ax.twinx()
    ax2.plot(x, med, "o", color="black", markersize=4)
    ax2.set_ylabel("median edge distance (px)")
    ax2.set_ylim(0, max(float(np.nanmax(med)) * 1.3 if np.isfinite(med).any() else 1.0, 0.5))
    return ax
