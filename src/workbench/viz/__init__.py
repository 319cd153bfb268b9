"""Matplotlib figures: bird's-eye views, parameter sweeps, camera calibration and overlays."""

from .bev import STATUS_COLORS, plot_bev, plot_stages, plot_sweep
from .camera import (
    depth_overlay_image,
    plot_corners,
    plot_coverage,
    plot_distortion,
    plot_overlay,
    plot_overlay_pair,
    plot_reprojection_residuals,
    plot_undistortion,
    plot_view_errors,
    project_lidar,
)

__all__ = [
    "STATUS_COLORS",
    "depth_overlay_image",
    "plot_bev",
    "plot_corners",
    "plot_coverage",
    "plot_distortion",
    "plot_overlay",
    "plot_overlay_pair",
    "plot_reprojection_residuals",
    "plot_stages",
    "plot_sweep",
    "plot_undistortion",
    "plot_view_errors",
    "project_lidar",
]
