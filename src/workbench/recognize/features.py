"""Colour and surface-normal histograms of an object's cloud (the seed's features).

As the RoboND seed's ``features.py`` defines them:

* ``compute_color_histograms``: per point the colour (RGB, or HSV scaled to 0..255 as
  ``matplotlib.colors.rgb_to_hsv(rgb / 255) * 255``), one ``np.histogram`` of ``bins`` bins
  over ``range=(0, 256)`` per channel, the three concatenated and divided by their sum;
* ``compute_normal_histograms``: the unit normals' x, y and z, one histogram of ``bins``
  bins over ``(-1, 1)`` each, concatenated and divided by their sum.

The feature vector is the two concatenated (``6 * bins`` values, 192 with 32 bins).
Normals are Open3D's ``estimate_normals`` with a hybrid radius search (the at most
``max_nn`` nearest within the radius, the smallest eigenvector of their covariance),
computed by the workbench's compiled k-NN (:func:`workbench.lidar.knn.knn_normals`, the same
normals within float rounding in less time), oriented towards the sensor (the cloud's
viewpoint), as PCL's ``NormalEstimation`` orients them.
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError
from ..types import Cloud, check_points
from .chain import TabletopError, colour_field

__all__ = [
    "cloud_rgb",
    "compute_color_histograms",
    "compute_normal_histograms",
    "estimate_normals",
    "estimate_normals_many",
    "extract_features",
    "extract_features_many",
    "rgb_to_hsv",
]


def cloud_rgb(cloud: Cloud) -> np.ndarray:
    """``(N, 3)`` uint8 R, G, B of every point, unpacked from PCL's ``rgb``/``rgba`` word.

    The word is ``0x00RRGGBB`` (``rgba``: ``0xAARRGGBB``), stored as uint32 or as the
    float32 with the same bits (PCL's ``TYPE F`` rgb).

    Raises
    ------
    TabletopError
        The cloud has no colour field.
    """
    name = colour_field(cloud)
    vals = np.asarray(cloud.fields[name])
    if vals.ndim != 1 or vals.dtype.itemsize != 4:
        raise ShapeError(f"field {name!r}: expected one packed 4-byte colour per point, got "
                         f"{vals.dtype} {vals.shape}")
    word = np.ascontiguousarray(vals).view(np.uint32)
    return np.stack([(word >> 16) & 0xFF, (word >> 8) & 0xFF, word & 0xFF],
                    axis=1).astype(np.uint8)


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """HSV in ``[0, 1]`` of ``(N, 3)`` RGB colours, matplotlib's ``rgb_to_hsv`` formula.

    Parameters
    ----------
    rgb : (N, 3) array_like
        uint8 colours (0..255) or floats in ``[0, 1]``.

    Returns
    -------
    (N, 3) ndarray of float64
        Hue in ``[0, 1)``, saturation and value in ``[0, 1]``.

    Examples
    --------
    >>> rgb_to_hsv(np.array([[255, 0, 0], [0, 0, 255], [128, 128, 128]], np.uint8)).round(3)
    array([[0.   , 1.   , 1.   ],
           [0.667, 1.   , 1.   ],
           [0.   , 0.   , 0.502]])
    """
    a = np.asarray(rgb)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ShapeError(f"rgb: expected shape (N, 3), got {a.shape}")
    c = a.astype(np.float64) / 255.0 if a.dtype.kind in "ui" else a.astype(np.float64)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    v = c.max(axis=1)
    delta = v - c.min(axis=1)
    s = np.divide(delta, v, out=np.zeros_like(v), where=v > 0)
    h = np.zeros_like(v)
    nz = delta > 0
    d = np.where(nz, delta, 1.0)
    # matplotlib assigns red, then green, then blue: on a tie the later channel wins
    h = np.where((r == v) & nz, (g - b) / d, h)
    h = np.where((g == v) & nz, 2.0 + (b - r) / d, h)
    h = np.where((b == v) & nz, 4.0 + (r - g) / d, h)
    h = (h / 6.0) % 1.0
    return np.stack([h, s, v], axis=1)


def _normalised(hist: np.ndarray) -> np.ndarray:
    total = hist.sum()
    return hist / total if total > 0 else hist


def compute_color_histograms(
    data: Cloud | np.ndarray, *, using_hsv: bool = True, bins: int = 32
) -> np.ndarray:
    """Concatenated colour histograms of a cloud, normalised to sum 1 (the seed's).

    Parameters
    ----------
    data : Cloud or (N, 3) uint8 ndarray
        An XYZRGB cloud, or its RGB colours (:func:`cloud_rgb`).
    using_hsv : bool
        Histogram HSV (scaled to 0..255) instead of RGB.
    bins : int
        Bins per channel over ``[0, 256)``.

    Returns
    -------
    (3 * bins,) ndarray of float64
        Channel 1, 2, 3 histograms; all zeros for an empty cloud.

    Examples
    --------
    >>> red = np.tile([[250, 10, 10]], (4, 1)).astype(np.uint8)
    >>> h = compute_color_histograms(red, using_hsv=False, bins=32)
    >>> h.shape, h[[31, 32 + 1, 64 + 1]].round(4).tolist()
    ((96,), [0.3333, 0.3333, 0.3333])
    """
    rgb = cloud_rgb(data) if isinstance(data, Cloud) else np.asarray(data)
    if rgb.ndim != 2 or rgb.shape[1] != 3:
        raise ShapeError(f"colours: expected shape (N, 3), got {rgb.shape}")
    values = rgb_to_hsv(rgb) * 255.0 if using_hsv else rgb.astype(np.float64)
    hist = np.concatenate([np.histogram(values[:, k], bins=int(bins), range=(0, 256))[0]
                           for k in range(3)]).astype(np.float64)
    return _normalised(hist)


def compute_normal_histograms(normals: np.ndarray, *, bins: int = 32) -> np.ndarray:
    """Concatenated histograms of the normals' x, y, z over ``(-1, 1)``, normalised (the seed's).

    Parameters
    ----------
    normals : (N, 3) array_like
        Unit surface normals.
    bins : int
        Bins per component.

    Returns
    -------
    (3 * bins,) ndarray of float64

    Examples
    --------
    >>> h = compute_normal_histograms(np.tile([[0.0, 0.0, 1.0]], (5, 1)), bins=4)
    >>> h.reshape(3, 4).round(3).tolist()
    [[0.0, 0.0, 0.333, 0.0], [0.0, 0.0, 0.333, 0.0], [0.0, 0.0, 0.0, 0.333]]
    """
    n = check_points(normals, "normals")
    hist = np.concatenate([np.histogram(n[:, k], bins=int(bins), range=(-1, 1))[0]
                           for k in range(3)]).astype(np.float64)
    return _normalised(hist)


def estimate_normals(
    points: np.ndarray,
    radius: float,
    *,
    max_nn: int = 30,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """Unit normals as Open3D's hybrid search (radius, at most k) gives them, facing ``viewpoint``.

    Each point's at most ``max_nn`` nearest points (itself included) strictly within
    ``radius`` give the covariance whose smallest eigenvector is the normal; fewer than 3
    give (0, 0, 1), as in Open3D's ``estimate_normals``.

    Parameters
    ----------
    points : (N, 3) array_like
    radius : float
        Search radius in metres.
    max_nn : int
        At most this many neighbours per point.
    viewpoint : (3,) array_like, optional
        Sensor position in the points' frame (default the origin, PCL's default): each
        normal is flipped to face it.

    Returns
    -------
    (N, 3) ndarray of float64
        NaN for a point with a non-finite coordinate (which is nobody's neighbour).
    """
    return estimate_normals_many([points], radius, max_nn=max_nn, viewpoint=viewpoint)[0]


def estimate_normals_many(
    point_sets: list,
    radius: float,
    *,
    max_nn: int = 30,
    viewpoint: np.ndarray | None = None,
) -> list:
    """:func:`estimate_normals` of several clouds at once (they share the threads).

    Returns a list of (N_i, 3) float64 arrays, one per cloud.
    """
    from ..lidar.knn import knn_normals_many

    if not radius > 0:
        raise TabletopError(f"normal_radius: expected > 0 m, got {radius!r}")
    if int(max_nn) < 1:
        raise TabletopError(f"max_nn: expected >= 1 neighbours, got {max_nn!r}")
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
    sets = [check_points(p) for p in point_sets]
    finite = [np.isfinite(p).all(axis=1) for p in sets]
    found = knn_normals_many([p[f] for p, f in zip(sets, finite, strict=True)], float(radius),
                             int(max_nn))
    out = []
    for pts, f, nrm in zip(sets, finite, found, strict=True):
        normals = np.full((len(pts), 3), np.nan)
        flip = np.einsum("ij,ij->i", nrm, vp - pts[f]) < 0
        nrm[flip] *= -1.0
        normals[f] = nrm
        out.append(normals)
    return out


def extract_features(
    cloud: Cloud,
    *,
    using_hsv: bool = True,
    bins: int = 32,
    normal_radius: float = 0.015,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """The seed's feature vector of one object's cloud: colour then normal histograms.

    Parameters
    ----------
    cloud : Cloud
        One object's XYZRGB points.
    using_hsv, bins :
        As in :func:`compute_color_histograms`.
    normal_radius : float
        Normal search radius, metres (Open3D's hybrid search, at most 30 neighbours).
    viewpoint : (3,) array_like, optional
        Sensor position for orienting normals (default: the cloud's viewpoint tx, ty, tz).

    Returns
    -------
    (6 * bins,) ndarray of float64
    """
    return extract_features_many([cloud], using_hsv=using_hsv, bins=bins,
                                 normal_radius=normal_radius, viewpoint=viewpoint)[0]


def extract_features_many(
    clouds: list,
    *,
    using_hsv: bool = True,
    bins: int = 32,
    normal_radius: float = 0.015,
    viewpoint: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`extract_features` of several object clouds: a (len(clouds), 6 * bins) array.

    The normals of all the clouds are estimated in one call (the clouds share the threads);
    each cloud's normals face its own viewpoint unless ``viewpoint`` is given.
    """
    by_vp: dict = {}  # clouds grouped by their viewpoint, one normals call per group
    for i, cloud in enumerate(clouds):
        vp = cloud.viewpoint[:3] if viewpoint is None else viewpoint
        by_vp.setdefault(tuple(np.asarray(vp, dtype=np.float64).tolist()), []).append(i)
    normals = [None] * len(clouds)
    for vp, idx in by_vp.items():
        found = estimate_normals_many([clouds[i].points for i in idx], normal_radius,
                                      viewpoint=np.array(vp))
        for i, nrm in zip(idx, found, strict=True):
            normals[i] = nrm
    return _histogram_rows(clouds, normals, using_hsv=using_hsv, bins=bins)


def _histogram_rows(clouds: list, normals: list, *, using_hsv: bool, bins: int) -> np.ndarray:
    """The features of clouds whose normals are known: colour then normal histograms, a row each."""
    rows = [np.concatenate([compute_color_histograms(c, using_hsv=using_hsv, bins=bins),
                            compute_normal_histograms(n, bins=bins)])
            for c, n in zip(clouds, normals, strict=True)]
    return np.array(rows).reshape(len(clouds), 6 * int(bins))
