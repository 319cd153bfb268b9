"""Calibration boards: plain chessboards and ChArUco boards (OpenCV 5.x ``cv2.aruco`` API).

A :class:`Board` knows its geometry in its own frame (z = 0 on the printed face), renders
the printed pattern as an image texture and detects itself in a camera image with subpixel
corners.

Board frames
------------
- ``chessboard:COLSxROWS`` counts *inner* corners (``9x6`` for OpenCV's ``left*.jpg``).
  The origin is the first inner corner, x runs along a row of ``COLS`` corners, y across
  the rows: corner ``k`` is at ``((k % COLS) * square, (k // COLS) * square, 0)``, which is
  the row-major order of ``cv2.findChessboardCorners(image, (COLS, ROWS))``. The printed
  pattern has ``(COLS + 1) x (ROWS + 1)`` squares; the square diagonally outside corner 0
  is black.
- ``charuco:COLSxROWS:DICT`` counts *squares* (``5x7``) and is OpenCV's
  ``cv2.aruco.CharucoBoard((COLS, ROWS), square, marker, dictionary)``: the origin is the
  outer top-left corner of the pattern, and the ``(COLS - 1) * (ROWS - 1)`` chessboard
  corners are in ChArUco id order (``board.getChessboardCorners()``).

Rendering is exact area sampling: the pattern is a piecewise-constant function on a
tensor grid (square edges and marker cells), so every texture pixel gets the exact mean of
the pattern over its footprint, at any ``px_per_m``. ChArUco marker bits are read from
OpenCV's own ``CharucoBoard.generateImage``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from ..errors import WorkbenchError

__all__ = ["BOARD_SPEC_FORM", "Board", "BoardDetection", "BoardError"]

#: The accepted forms of a board spec, quoted in every parsing error.
BOARD_SPEC_FORM = "chessboard:COLSxROWS|charuco:COLSxROWS:DICT"

_SPEC_RE = re.compile(r"^\s*(chessboard|charuco):(\d+)x(\d+)(?::([A-Za-z0-9_]+))?\s*$")


class BoardError(WorkbenchError):
    """A board spec or board geometry that cannot be used."""


@dataclass(frozen=True)
class BoardDetection:
    """Corners of a board found in one image.

    Attributes
    ----------
    corners : (M, 2) float64
        Subpixel corner positions in pixels (OpenCV convention: pixel centres at integers).
    ids : (M,) int64
        Index of each corner into :meth:`Board.object_points`.
    marker_corners : tuple of (4, 2) arrays
        ChArUco only: the ArUco marker outlines found (empty for a chessboard).
    marker_ids : (K,) int64
        ChArUco only: the ids of those markers.
    """

    corners: np.ndarray
    ids: np.ndarray
    marker_corners: tuple = ()
    marker_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.ids)


def _to_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    elif img.ndim != 2:
        raise BoardError(f"image: expected shape (H, W) or (H, W, 3), got {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.size and float(np.nanmax(img)) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _overlap(lo: np.ndarray, hi: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(P, C) overlap lengths of intervals [lo_p, hi_p] with cells [edges_c, edges_c+1]."""
    a = np.maximum(lo[:, None], edges[None, :-1])
    b = np.minimum(hi[:, None], edges[None, 1:])
    return np.clip(b - a, 0.0, None)


@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    Parameters
    ----------
    kind : {"chessboard", "charuco"}
    cols, rows : int
        Inner corners (chessboard) or squares (ChArUco) along x and y.
    square : float
        Side of a square in metres.
    marker : float, optional
        Side of an ArUco marker in metres (ChArUco only).
    dictionary : str, optional
        OpenCV dictionary name, e.g. ``"DICT_6X6_250"`` (ChArUco only).

    Examples
    --------
    >>> b = Board.parse("chessboard:9x6", square=0.025)
    >>> b.spec, b.n_corners, b.object_points()[10].tolist()
    ('chessboard:9x6', 54, [0.025, 0.025, 0.0])
    >>> Board.parse("charuco:5x7:DICT_6X6_250", square=0.04, marker=0.02).n_corners
    24
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        where = f"board {self.kind}:{self.cols}x{self.rows}" + (f":{self.dictionary}" if self.dictionary else "")
        if self.kind not in ("chessboard", "charuco"):
            raise BoardError(f"board kind {self.kind!r}: expected {BOARD_SPEC_FORM}")
        if not np.isfinite(self.square) or self.square <= 0:
            raise BoardError(f"{where}: square must be a positive length in metres, got {self.square}")
        if self.kind == "chessboard":
            if self.cols < 2 or self.rows < 2:
                raise BoardError(f"{where}: a chessboard needs at least 2x2 inner corners")
            if self.marker is not None or self.dictionary is not None:
                raise BoardError(f"{where}: a chessboard has no marker size or dictionary")
        else:
            if self.cols < 2 or self.rows < 2 or self.cols * self.rows < 5:
                raise BoardError(f"{where}: a ChArUco board needs at least 2x2 squares")
            if self.dictionary is None or not hasattr(cv2.aruco, self.dictionary):
                raise BoardError(
                    f"{where}: unknown ArUco dictionary {self.dictionary!r}; expected an OpenCV "
                    "name such as DICT_4X4_50, DICT_5X5_100, DICT_6X6_250, DICT_ARUCO_ORIGINAL"
                )
            if self.marker is None or not np.isfinite(self.marker) or not 0 < self.marker < self.square:
                raise BoardError(
                    f"{where}: marker must be a length in metres between 0 and the square "
                    f"({self.square}), got {self.marker}"
                )
            n_markers = (self.cols * self.rows) // 2
            if n_markers > self._cv_dictionary.bytesList.shape[0]:
                raise BoardError(
                    f"{where}: needs {n_markers} markers but {self.dictionary} has "
                    f"{self._cv_dictionary.bytesList.shape[0]}"
                )

    # ------------------------------------------------------------------ construction
    @classmethod
    def parse(cls, spec: str, square: float, marker: float | None = None) -> Board:
        """Board from a spec ``chessboard:COLSxROWS`` or ``charuco:COLSxROWS:DICT``.

        Raises
        ------
        BoardError
            Naming the spec and the expected form.
        """
        m = _SPEC_RE.match(str(spec))
        if m is None:
            raise BoardError(f"board spec {spec!r}: expected {BOARD_SPEC_FORM}")
        kind, cols, rows, dictionary = m.group(1), int(m.group(2)), int(m.group(3)), m.group(4)
        if kind == "chessboard":
            if dictionary is not None:
                raise BoardError(f"board spec {spec!r}: a chessboard takes no dictionary; expected {BOARD_SPEC_FORM}")
            marker = None
        elif dictionary is None:
            raise BoardError(f"board spec {spec!r}: a ChArUco board needs a dictionary; expected {BOARD_SPEC_FORM}")
        elif marker is None:
            raise BoardError(f"board spec {spec!r}: a ChArUco board needs a marker size (--marker M)")
        try:
            square = float(square)
            marker = None if marker is None else float(marker)
        except (TypeError, ValueError) as exc:
            raise BoardError(f"board spec {spec!r}: square/marker must be numbers in metres") from exc
        return cls(kind, cols, rows, square, marker, dictionary.upper() if dictionary else None)

    @property
    def spec(self) -> str:
        """The spec string this board parses from."""
        base = f"{self.kind}:{self.cols}x{self.rows}"
        return f"{base}:{self.dictionary}" if self.kind == "charuco" else base

    @property
    def n_corners(self) -> int:
        """Number of corners a full detection has."""
        if self.kind == "chessboard":
            return self.cols * self.rows
        return (self.cols - 1) * (self.rows - 1)

    @cached_property
    def _cv_dictionary(self):
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    @cached_property
    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard`` (ChArUco only)."""
        if self.kind != "charuco":
            raise BoardError(f"board {self.spec}: a chessboard has no cv2.aruco board")
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, self._cv_dictionary)

    @cached_property
    def _charuco_detector(self):
        return cv2.aruco.CharucoDetector(self.cv_board)

    # ------------------------------------------------------------------ geometry
    def object_points(self) -> np.ndarray:
        """Corner positions in the board frame.

        Returns
        -------
        (n_corners, 3) float64
            z = 0; in the order :meth:`detect` reports ids.
        """
        if self.kind == "chessboard":
            j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
            pts = np.stack([j.ravel(), i.ravel(), np.zeros(j.size)], axis=1) * self.square
            return pts.astype(np.float64)
        return np.asarray(self.cv_board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def extent(self) -> tuple[float, float, float, float]:
        """The printed pattern (no white margin) in the board frame: ``(xmin, ymin, xmax, ymax)``."""
        s = self.square
        if self.kind == "chessboard":
            return (-s, -s, self.cols * s, self.rows * s)
        return (0.0, 0.0, self.cols * s, self.rows * s)

    def outline(self, margin: float = 0.0) -> np.ndarray:
        """Corners of the printed pattern plus ``margin`` (m) of white, in the board frame.

        Returns
        -------
        (4, 3) float64
            Counter-clockwise in the image of the board seen from the front:
            (xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax).
        """
        x0, y0, x1, y1 = self.extent()
        x0, y0, x1, y1 = x0 - margin, y0 - margin, x1 + margin, y1 + margin
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    # ------------------------------------------------------------------ rendering
    def _darkness_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Piecewise-constant pattern: x edges (nx+1), y edges (ny+1), darkness (ny, nx) in [0, 1]."""
        s = self.square
        x0, y0, x1, y1 = self.extent()
        if self.kind == "chessboard":
            xe = x0 + s * np.arange(self.cols + 2)
            ye = y0 + s * np.arange(self.rows + 2)
            ix = np.arange(self.cols + 1)[None, :]
            iy = np.arange(self.rows + 1)[:, None]
            return xe, ye, ((ix + iy) % 2 == 0).astype(np.float64)
        # ChArUco: square edges plus every marker cell edge (OpenCV's marker geometry).
        cells = self._cv_dictionary.markerSize + 2
        markers = np.asarray(self.cv_board.getObjPoints(), dtype=np.float64)  # (K, 4, 3)
        mx0, mx1 = markers[:, :, 0].min(axis=1), markers[:, :, 0].max(axis=1)
        my0, my1 = markers[:, :, 1].min(axis=1), markers[:, :, 1].max(axis=1)
        t = np.arange(cells + 1) / cells
        xe = np.concatenate([s * np.arange(self.cols + 1), (mx0[:, None] + (mx1 - mx0)[:, None] * t).ravel()])
        ye = np.concatenate([s * np.arange(self.rows + 1), (my0[:, None] + (my1 - my0)[:, None] * t).ravel()])
        xe = _unique_edges(xe)
        ye = _unique_edges(ye)
        # Sample OpenCV's generated image at every tensor-cell centre (cells >= 8 px there).
        cell = float(min((mx1 - mx0).min(), (my1 - my0).min())) / cells
        k = int(np.ceil(8.0 * s / cell))
        W, H = self.cols * k, self.rows * k
        ref = self.cv_board.generateImage((W, H), marginSize=0, borderBits=1)
        cx = 0.5 * (xe[:-1] + xe[1:])
        cy = 0.5 * (ye[:-1] + ye[1:])
        jx = np.clip(np.floor(cx * k / s).astype(int), 0, W - 1)
        iy = np.clip(np.floor(cy * k / s).astype(int), 0, H - 1)
        dark = 1.0 - ref[np.ix_(iy, jx)].astype(np.float64) / 255.0
        return xe, ye, dark

    def render(self, px_per_m: float, margin: float | None = None) -> tuple[np.ndarray, tuple[float, float]]:
        """The printed pattern as a grey texture with a white margin.

        Parameters
        ----------
        px_per_m : float
            Texture resolution in pixels per metre.
        margin : float, optional
            White border around the pattern in metres (default: one square).

        Returns
        -------
        image : (H, W) uint8
            Texture pixel (row i, col j) has its centre at board coordinates
            ``x = origin_x + (j + 0.5) / px_per_m``, ``y = origin_y + (i + 0.5) / px_per_m``;
            each pixel is the exact mean of the pattern over its footprint.
        origin_xy : (float, float)
            Board coordinates of the texture's top-left pixel corner.
        """
        p = float(px_per_m)
        if not np.isfinite(p) or p <= 0:
            raise BoardError(f"board {self.spec}: px_per_m must be positive, got {px_per_m}")
        m = self.square if margin is None else float(margin)
        if not np.isfinite(m) or m < 0:
            raise BoardError(f"board {self.spec}: margin must be >= 0 metres, got {margin}")
        x0, y0, x1, y1 = self.extent()
        ox, oy = x0 - m, y0 - m
        W = int(np.ceil((x1 - x0 + 2 * m) * p - 1e-9))
        H = int(np.ceil((y1 - y0 + 2 * m) * p - 1e-9))
        if W * H > 64e6:
            raise BoardError(f"board {self.spec}: a {W}x{H} texture is too large; lower px_per_m")
        xe, ye, dark = self._darkness_grid()
        jx = np.arange(W)
        iy = np.arange(H)
        Ax = _overlap(ox + jx / p, ox + (jx + 1) / p, xe) * p  # (W, nx)
        Ay = _overlap(oy + iy / p, oy + (iy + 1) / p, ye) * p  # (H, ny)
        img = 255.0 * (1.0 - Ay @ dark @ Ax.T)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8), (float(ox), float(oy))

    # ------------------------------------------------------------------ detection
    def detect(self, image: np.ndarray, subpix_window: int | None = None) -> BoardDetection | None:
        """Find the board in an image, with subpixel corners.

        Chessboard: ``cv2.findChessboardCorners`` (adaptive threshold, normalised image),
        then ``cv2.cornerSubPix`` with a half-window of ``min(11, ceil(d / 2))`` px (``d``
        the smallest distance between neighbouring corners, as ROS ``camera_calibration``
        sizes it; 11 is OpenCV's calibration sample, and the two agree on OpenCV's ``left*.jpg``).
        When ``COLS + ROWS`` is odd the board
        is not symmetric under a half turn, and the order is made to start at the corner
        whose outer diagonal square is black, so ids always mean :meth:`object_points`.
        ChArUco: ``cv2.aruco.CharucoDetector.detectBoard`` (its subpixel refinement).

        Parameters
        ----------
        image : (H, W) or (H, W, 3) uint8 (BGR)
        subpix_window : int, optional
            Chessboard only: the half-window of ``cornerSubPix`` in pixels instead of the rule
            above. A window wider than a square takes in neighbouring corners: on
            ``left02.jpg`` (22 px squares) the default 11 is why OpenCV reports 1.18 px for
            that view; 5 gives 0.17 px.

        Returns
        -------
        BoardDetection or None
            None when the board is not found.
        """
        gray = _to_gray(image)
        if self.kind == "chessboard":
            return self._detect_chessboard(gray, subpix_window)
        corners, ids, mcorners, mids = self._charuco_detector.detectBoard(gray)
        if ids is None or len(ids) == 0:
            return None
        ids = np.asarray(ids, dtype=np.int64).ravel()
        order = np.argsort(ids, kind="stable")
        return BoardDetection(
            corners=np.asarray(corners, dtype=np.float64).reshape(-1, 2)[order],
            ids=ids[order],
            marker_corners=tuple(np.asarray(c, dtype=np.float64).reshape(4, 2) for c in (mcorners or ())),
            marker_ids=np.asarray(mids if mids is not None else [], dtype=np.int64).ravel(),
        )

    def draw(self, image: np.ndarray, detection: BoardDetection | None) -> np.ndarray:
        """A BGR copy of ``image`` with the detection drawn (OpenCV's own drawing functions).

        Chessboard: ``cv2.drawChessboardCorners`` (the coloured rows when complete);
        ChArUco: the markers (``drawDetectedMarkers``) and corners with their ids
        (``drawDetectedCornersCharuco``). ``None`` returns the plain copy.
        """
        img = np.asarray(image)
        out = cv2.cvtColor(_to_gray(img), cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[..., :3].copy()
        out = np.ascontiguousarray(out, dtype=np.uint8)
        if detection is None or len(detection) == 0:
            return out
        c = np.asarray(detection.corners, dtype=np.float32).reshape(-1, 1, 2)
        if self.kind == "chessboard":
            complete = len(detection) == self.n_corners
            cv2.drawChessboardCorners(out, (self.cols, self.rows), c, complete)
        else:
            if len(detection.marker_ids):
                mc = tuple(np.asarray(m, dtype=np.float32).reshape(1, 4, 2) for m in detection.marker_corners)
                cv2.aruco.drawDetectedMarkers(out, mc, detection.marker_ids.reshape(-1, 1).astype(np.int32))
            ids = detection.ids.reshape(-1, 1).astype(np.int32)
            cv2.aruco.drawDetectedCornersCharuco(out, c, ids, (0, 0, 255))
        return out

    def _detect_chessboard(self, gray: np.ndarray, subpix_window: int | None) -> BoardDetection | None:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, (self.cols, self.rows), flags=flags)
        if not found or corners is None:
            return None
        c = corners.reshape(self.rows, self.cols, 2).astype(np.float64)
        d = min(
            np.linalg.norm(np.diff(c, axis=1), axis=2).min(),
            np.linalg.norm(np.diff(c, axis=0), axis=2).min(),
        )
        win = int(min(11, max(2, np.ceil(0.5 * d)))) if subpix_window is None else int(subpix_window)
        if win < 1:
            raise BoardError(f"board {self.spec}: subpix_window must be >= 1 px, got {subpix_window}")
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-4)
        refined = cv2.cornerSubPix(gray, corners.astype(np.float32), (win, win), (-1, -1), crit)
        pts = refined.reshape(-1, 2).astype(np.float64)
        if (self.cols + self.rows) % 2 == 1 and self._starts_at_white(gray, pts):
            pts = pts[::-1].copy()
        return BoardDetection(corners=pts, ids=np.arange(len(pts), dtype=np.int64))

    def _starts_at_white(self, gray: np.ndarray, pts: np.ndarray) -> bool:
        """True when the outer square diagonal from corner 0 is brighter than its neighbour.

        Around an inner corner, diagonal squares share a colour: the outer diagonal square
        (black in this board's frame) is compared with the square beside it along the first
        row (white), both sampled at their centres.
        """
        c = pts.reshape(self.rows, self.cols, 2)
        dx = c[0, 1] - c[0, 0]
        dy = c[1, 0] - c[0, 0]
        diagonal = c[0, 0] - 0.5 * (dx + dy)
        beside = c[0, 0] + 0.5 * (dx - dy)
        r = max(1, int(0.15 * min(np.linalg.norm(dx), np.linalg.norm(dy))))
        return _patch_mean(gray, diagonal, r) > _patch_mean(gray, beside, r)


def _patch_mean(gray: np.ndarray, xy: np.ndarray, r: int) -> float:
    h, w = gray.shape
    x, y = int(round(xy[0])), int(round(xy[1]))
    x0, x1 = np.clip([x - r, x + r + 1], 0, w)
    y0, y1 = np.clip([y - r, y + r + 1], 0, h)
    if x1 <= x0 or y1 <= y0:  # outside the image: treat as white margin
        return 255.0
    return float(gray[y0:y1, x0:x1].mean())


def _unique_edges(e: np.ndarray) -> np.ndarray:
    e = np.sort(e)
    keep = np.concatenate([[True], np.diff(e) > 1e-12])
    return e[keep]
