"""Matplotlib figures: bird's-eye views, parameter sweeps."""

from .bev import STATUS_COLORS, plot_bev, plot_stages, plot_sweep

__all__ = ["STATUS_COLORS", "plot_bev", "plot_stages", "plot_sweep"]
