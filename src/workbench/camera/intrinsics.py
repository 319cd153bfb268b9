"""Intrinsic calibration from board images (OpenCV's ``calibrateCamera`` / ``fisheye.calibrate``).

The split follows ROS ``camera_calibration`` (calibrator.py): an
:class:`IntrinsicsCalibrator` keeps a sample database (one :class:`ViewSample` per image
with its detection and coverage parameters) and decides with small methods
(:meth:`~IntrinsicsCalibrator.get_parameters`, :meth:`~IntrinsicsCalibrator.is_good_sample`,
:meth:`~IntrinsicsCalibrator.compute_goodenough`); :func:`calibrate_intrinsics` is the batch
path over images (progress bar) and :func:`recalibrate` solves again from a subset of views
without detecting again.

Models (ROS ``distortion_model`` names):

- ``plumb_bob``: k1 k2 p1 p2 k3 (``cv2.calibrateCamera``),
- ``rational_polynomial``: k1 k2 p1 p2 k3 k4 k5 k6 (``CALIB_RATIONAL_MODEL``),
- ``equidistant``: fisheye k1..k4 (``cv2.fisheye.calibrate``, skew fixed at 0).

Options: ``fix_aspect`` (``CALIB_FIX_ASPECT_RATIO``, fx = fy) and ``zero_tangent``
(``CALIB_ZERO_TANGENT_DIST``), pinhole models only.

Error being minimised: the reprojection error, the sum over views v and corners i of
``|| project(K, D, T_cam_board_v @ X_i) - u_vi ||^2``; ``rms`` is the square root of its mean
over all corners and ``per_view`` the same over the corners of one view (OpenCV's definitions).

Outlier rule: after a solve, the worst view is rejected when its RMS exceeds *both*
``reject_px`` (2 px) and ``reject_ratio`` (5) times the median view RMS, then the rest is
solved again, until no view qualifies or only ``min_views`` remain. A broken detection (a
mis-ordered or mis-detected board) is off by several pixels; a valid but harder view stays:
``left02.jpg`` of OpenCV's set (1.18 px, OpenCV's published RMS of 0.3926 includes it) is
below 2 px.

Coverage, exactly as camera_calibration measures it (see ../shared/reference/FORMATS.md):
per detection x, y, size and skew from its outer corners (ChArUco: the largest rectangle of
detected corners); detections with a corner within 8 px of the image edge are not samples;
a sample joins the database only when its L1 distance to every kept sample exceeds 0.2;
coverage per measure is ``min((max - min) / range, 1)`` with ranges (0.7, 0.7, 0.4, 0.5)
and the minimum of size and skew taken as 0; good enough when all four are 1 or there are
40 samples.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..errors import DataMissingError, WorkbenchError
from .boards import Board, BoardDetection
from .models import DISTORTION_MODELS, CameraModel

__all__ = [
    "CalibrationError",
    "CalibrationInputError",
    "Coverage",
    "IntrinsicsCalibrator",
    "IntrinsicsResult",
    "ViewSample",
    "calibrate_intrinsics",
    "recalibrate",
]

#: Ranges of x, y, size and skew that count as full coverage (camera_calibration).
PARAM_RANGES = (0.7, 0.7, 0.4, 0.5)
#: L1 distance in (x, y, size, skew) a new sample must keep from every kept sample.
MIN_SAMPLE_DISTANCE = 0.2
#: A detection with a corner closer than this to the image edge is not a coverage sample.
EDGE_BORDER_PX = 8
#: Samples after which camera_calibration calls the set good enough regardless of coverage.
GOODENOUGH_SAMPLES = 40
#: Corners a view needs to be solvable.
MIN_CORNERS_PER_VIEW = 6
#: Second over first singular value of a view's board points below which they are collinear.
COLLINEAR_RATIO = 0.05


class CalibrationError(WorkbenchError):
    """The images cannot give a calibration (too few views, no board, degenerate corners)."""


class CalibrationInputError(WorkbenchError):
    """Bad input to a calibration: an unreadable image, mixed image sizes, bad options."""


@dataclass(frozen=True)
class Coverage:
    """How well the views span the image and the board poses (camera_calibration's bars).

    Attributes
    ----------
    x, y, size, skew : float
        Coverage of each measure in [0, 1].
    good_enough : bool
        camera_calibration's verdict.
    n_samples : int
        Samples in the database (distinct detections away from the image edge).
    """

    x: float
    y: float
    size: float
    skew: float
    good_enough: bool
    n_samples: int

    def as_dict(self) -> dict[str, float]:
        """``{"x", "y", "size", "skew"}``."""
        return {"x": self.x, "y": self.y, "size": self.size, "skew": self.skew}


@dataclass(frozen=True)
class ViewSample:
    """One image with the board found in it.

    Attributes
    ----------
    name : str
        The image's name (file name for paths).
    detection : BoardDetection
    params : (x, y, size, skew) or None
        Coverage parameters; None when a corner is within 8 px of the image edge.
    problem : str or None
        Why the view cannot be used (too few or collinear corners), else None.
    """

    name: str
    detection: BoardDetection
    params: tuple[float, float, float, float] | None
    problem: str | None = None


@dataclass(frozen=True, eq=False)
class IntrinsicsResult:
    """A calibration.

    Attributes
    ----------
    camera : CameraModel
        K, D, the image size; P as camera_calibration writes it (alpha 0).
    rms : float
        Reprojection RMS in pixels over every corner of the views used.
    per_view : dict
        ``{name: RMS px}`` of the views used, in input order.
    rejected : dict
        ``{name: reason}`` of every image not used (board not found, collinear corners,
        outlier with its error, left out by the caller).
    coverage : Coverage
        Of the views used.
    T_cam_board : dict
        ``{name: (4, 4)}`` board pose of each view used.
    detections : dict
        ``{name: BoardDetection}`` of every image where the board was found.
    reprojected : dict
        ``{name: (M, 2)}`` the detected corners' board points projected with the result.
    std : dict or None
        One-sigma uncertainty of ``fx fy cx cy`` (pinhole models; None for fisheye).
    """

    camera: CameraModel
    rms: float
    per_view: dict[str, float]
    rejected: dict[str, str]
    coverage: Coverage
    T_cam_board: dict[str, np.ndarray]
    detections: dict[str, BoardDetection]
    reprojected: dict[str, np.ndarray]
    board: Board
    model: str
    fix_aspect: bool = False
    zero_tangent: bool = False
    std: dict[str, float] | None = None
    order: tuple[str, ...] = field(default=())

    @property
    def views(self) -> list[str]:
        """Names of the views used."""
        return list(self.per_view)

    @property
    def worst_view(self) -> str:
        """The view with the largest RMS."""
        return max(self.per_view, key=self.per_view.get)

    def to_json(self) -> dict:
        """The ``workbench calibrate intrinsics --json`` document.

        Keys: ``rms``, ``K`` (3x3 list), ``D``, ``image_size`` [w, h], ``per_view``
        {name: px}, ``rejected`` [names], ``coverage`` {x, y, size, skew}, plus
        ``rejected_reasons``, ``good_enough``, ``model``, ``board``, ``worst_view``, ``std``.
        """
        cam = self.camera
        return {
            "rms": float(self.rms),
            "K": np.asarray(cam.K, dtype=float).tolist(),
            "D": np.asarray(cam.D, dtype=float).ravel().tolist(),
            "image_size": [int(cam.width), int(cam.height)],
            "per_view": {k: float(v) for k, v in self.per_view.items()},
            "rejected": list(self.rejected),
            "coverage": self.coverage.as_dict(),
            "rejected_reasons": dict(self.rejected),
            "good_enough": bool(self.coverage.good_enough),
            "n_samples": int(self.coverage.n_samples),
            "model": self.model,
            "board": {"spec": self.board.spec, "square": self.board.square, "marker": self.board.marker},
            "worst_view": self.worst_view,
            "std": self.std,
        }


# ---------------------------------------------------------------------------- coverage maths
def _outer_corners(board: Board, det: BoardDetection) -> np.ndarray | None:
    """UL, UR, DR, DL (4, 2) of a detection, or None when no rectangle is found."""
    if board.kind == "chessboard":
        c = det.corners
        n = board.cols
        return np.stack([c[0], c[n - 1], c[-1], c[-n]])
    # ChArUco: the largest rectangle of the corner grid with its four corners detected
    ncol = board.cols - 1
    ids = det.ids
    pos = {int(i): k for k, i in enumerate(ids)}
    col, row = ids % ncol, ids // ncol
    c1, c2 = col[:, None], col[None, :]
    r1, r2 = row[:, None], row[None, :]
    ok = (c2 > c1) & (r2 > r1)
    ur = r1 * ncol + c2
    dl = r2 * ncol + c1
    present = np.zeros(board.n_corners + 1, dtype=bool)
    present[ids] = True
    ok &= present[np.where(ok, ur, board.n_corners)] & present[np.where(ok, dl, board.n_corners)]
    if not ok.any():
        return None
    area = np.where(ok, (c2 - c1) * (r2 - r1), -1)
    a, b = np.unravel_index(np.argmax(area), area.shape)
    ul_id, dr_id = int(ids[a]), int(ids[b])
    ur_id = int(row[a] * ncol + col[b])
    dl_id = int(row[b] * ncol + col[a])
    return det.corners[[pos[ul_id], pos[ur_id], pos[dr_id], pos[dl_id]]]


def _skew(outer: np.ndarray) -> float:
    ul, ur, dr, _ = outer
    ab, cb = ul - ur, dr - ur
    cosang = float(np.dot(ab, cb) / (np.linalg.norm(ab) * np.linalg.norm(cb)))
    angle = math.acos(min(1.0, max(-1.0, cosang)))
    return min(1.0, 2.0 * abs(math.pi / 2.0 - angle))


def _area(outer: np.ndarray) -> float:
    ul, ur, dr, dl = outer
    a, b, c = ur - ul, dr - ur, dl - dr
    p, q = b + c, a + b
    return abs(p[0] * q[1] - p[1] * q[0]) / 2.0


def _object_image_points(board: Board, det: BoardDetection) -> tuple[np.ndarray, np.ndarray]:
    return board.object_points()[det.ids], det.corners


def _view_problem(board: Board, det: BoardDetection) -> str | None:
    n = len(det.ids)
    if n < MIN_CORNERS_PER_VIEW:
        return f"too few corners ({n}, a view needs {MIN_CORNERS_PER_VIEW})"
    xy = board.object_points()[det.ids, :2]
    s = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    if s[0] <= 0 or s[1] / s[0] < COLLINEAR_RATIO:
        return f"collinear corners ({n} corners on one line of the board)"
    return None


def _T(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


# ---------------------------------------------------------------------------- the session
class IntrinsicsCalibrator:
    """A calibration session: a sample database and the decisions on it.

    Parameters
    ----------
    board : Board
    model : {"plumb_bob", "rational_polynomial", "equidistant"}
    fix_aspect : bool
        fx = fy (pinhole models).
    zero_tangent : bool
        p1 = p2 = 0 (pinhole models).
    reject_px, reject_ratio : float
        The outlier rule (module docstring); ``reject_px=inf`` turns it off.
    min_views : int
        Views a calibration needs (>= 3).
    camera_name : str
        ``camera_name`` of the result.

    Examples
    --------
    >>> cal = IntrinsicsCalibrator(Board.parse("chessboard:9x6", 0.025))
    >>> cal.is_good_sample((0.5, 0.5, 0.3, 0.1))  # the first sample is always new
    True
    """

    def __init__(
        self,
        board: Board,
        *,
        model: str = "plumb_bob",
        fix_aspect: bool = False,
        zero_tangent: bool = False,
        reject_px: float = 2.0,
        reject_ratio: float = 5.0,
        min_views: int = 3,
        camera_name: str = "camera",
    ) -> None:
        if not isinstance(board, Board):
            raise CalibrationInputError(f"board: expected a workbench.camera.Board, got {type(board).__name__}")
        if model not in DISTORTION_MODELS:
            raise CalibrationInputError(f"model {model!r}: expected one of {', '.join(DISTORTION_MODELS)}")
        if model == "equidistant" and (fix_aspect or zero_tangent):
            opt = "fix_aspect" if fix_aspect else "zero_tangent"
            raise CalibrationInputError(
                f"{opt} is not available for the equidistant (fisheye) model: cv2.fisheye has "
                "no such flag and no tangential terms; use plumb_bob or rational_polynomial"
            )
        if int(min_views) < 3:
            raise CalibrationInputError(f"min_views must be >= 3, got {min_views}")
        self.board = board
        self.model = model
        self.fix_aspect = bool(fix_aspect)
        self.zero_tangent = bool(zero_tangent)
        self.reject_px = float(reject_px)
        self.reject_ratio = float(reject_ratio)
        self.min_views = int(min_views)
        self.camera_name = camera_name
        self.image_size: tuple[int, int] | None = None
        self._size_from: str | None = None
        self.samples: dict[str, ViewSample] = {}
        self.no_board: list[str] = []
        self._db: list[tuple[float, float, float, float]] = []

    # ------------------------------------------------------------------ adding views
    def _check_size(self, size: tuple[int, int], name: str) -> None:
        if self.image_size is None:
            self.image_size, self._size_from = size, name
        elif size != self.image_size:
            w, h = size
            W, H = self.image_size
            raise CalibrationInputError(
                f"image {name} is {w}x{h} but {self._size_from} is {W}x{H}: "
                "all views must come from one camera at one resolution"
            )

    def _unique(self, name: str) -> str:
        if name in self.samples or name in self.no_board:
            raise CalibrationInputError(f"image name {name!r} given twice: views need distinct names")
        return name

    def add_image(self, image: np.ndarray, name: str) -> ViewSample | None:
        """Detect the board in one image and add the view.

        Returns
        -------
        ViewSample or None
            None when the board is not found (the name is kept in :attr:`no_board`).
        """
        name = self._unique(str(name))
        img = np.asarray(image)
        if img.ndim not in (2, 3) or img.shape[0] < 2 or img.shape[1] < 2:
            raise CalibrationInputError(f"image {name}: expected shape (H, W) or (H, W, 3), got {img.shape}")
        self._check_size((int(img.shape[1]), int(img.shape[0])), name)
        det = self.board.detect(img)
        if det is None:
            self.no_board.append(name)
            return None
        return self.add_detection(det, name, check_name=False)

    def add_detection(
        self,
        detection: BoardDetection,
        name: str,
        image_size: tuple[int, int] | None = None,
        *,
        check_name: bool = True,
    ) -> ViewSample:
        """Add a view from corners found elsewhere (or true corners of a generated session)."""
        name = self._unique(str(name)) if check_name else str(name)
        if image_size is not None:
            self._check_size((int(image_size[0]), int(image_size[1])), name)
        if self.image_size is None:
            raise CalibrationInputError(f"view {name}: the image size is unknown; pass image_size")
        corners = np.asarray(detection.corners, dtype=np.float64)
        ids = np.asarray(detection.ids, dtype=np.int64)
        if corners.ndim != 2 or corners.shape[1] != 2 or len(ids) != len(corners):
            raise CalibrationInputError(
                f"view {name}: corners must be (M, 2) with M ids, got {corners.shape} and {ids.shape}"
            )
        if len(ids) and (ids.min() < 0 or ids.max() >= self.board.n_corners or len(np.unique(ids)) != len(ids)):
            raise CalibrationInputError(
                f"view {name}: corner ids must be distinct and in [0, {self.board.n_corners})"
            )
        problem = _view_problem(self.board, detection)
        params = None if problem else self.get_parameters(detection)
        sample = ViewSample(name, detection, params, problem)
        self.samples[name] = sample
        if params is not None and self.is_good_sample(params):
            self._db.append(params)
        return sample

    # ------------------------------------------------------------------ decisions
    def get_parameters(self, detection: BoardDetection) -> tuple[float, float, float, float] | None:
        """camera_calibration's (x, y, size, skew) of a detection; None near the image edge."""
        w, h = self.image_size
        c = detection.corners
        b = EDGE_BORDER_PX
        if not np.all((c[:, 0] > b) & (c[:, 0] < w - b) & (c[:, 1] > b) & (c[:, 1] < h - b)):
            return None
        outer = _outer_corners(self.board, detection)
        if outer is None:
            return None
        area = _area(outer)
        border = math.sqrt(area)
        px = min(1.0, max(0.0, (float(c[:, 0].mean()) - border / 2) / (w - border)))
        py = min(1.0, max(0.0, (float(c[:, 1].mean()) - border / 2) / (h - border)))
        size = math.sqrt(area / (w * h))
        return (px, py, size, _skew(outer))

    def is_good_sample(
        self,
        params: tuple[float, float, float, float],
        db: Sequence[tuple[float, float, float, float]] | None = None,
    ) -> bool:
        """True when ``params`` is farther than 0.2 (L1) from every sample of the database."""
        db = self._db if db is None else db
        if not db:
            return True
        d = np.abs(np.asarray(db) - np.asarray(params)).sum(axis=1)
        return bool(d.min() > MIN_SAMPLE_DISTANCE)

    def database(self, names: Iterable[str] | None = None) -> list[tuple[float, float, float, float]]:
        """The samples kept, adding the views ``names`` (default all) in input order."""
        if names is None:
            return list(self._db)
        wanted = set(names)
        db: list[tuple[float, float, float, float]] = []
        for name, s in self.samples.items():
            if name in wanted and s.params is not None and self.is_good_sample(s.params, db):
                db.append(s.params)
        return db

    def compute_goodenough(self, names: Iterable[str] | None = None) -> Coverage:
        """Coverage of the database (of the views ``names``) and the good-enough verdict."""
        db = self.database(names)
        if not db:
            return Coverage(0.0, 0.0, 0.0, 0.0, False, 0)
        arr = np.asarray(db)
        lo = arr.min(axis=0)
        hi = arr.max(axis=0)
        lo[2:] = 0.0  # do not reward small size or skew
        prog = [min((h - lo_) / r, 1.0) for lo_, h, r in zip(lo, hi, PARAM_RANGES, strict=True)]
        good = len(db) >= GOODENOUGH_SAMPLES or all(p == 1.0 for p in prog)
        return Coverage(*(float(p) for p in prog), good_enough=bool(good), n_samples=len(db))

    # ------------------------------------------------------------------ solving
    def _usable(self, names: Iterable[str] | None) -> tuple[list[str], dict[str, str]]:
        chosen = list(self.samples) if names is None else [str(n) for n in names]
        unknown = [n for n in chosen if n not in self.samples]
        if unknown:
            raise CalibrationInputError(
                f"views {', '.join(unknown)} have no detection (known: {', '.join(self.samples) or 'none'})"
            )
        rejected = {n: "board not found" for n in self.no_board}
        chosen_set = set(chosen)
        for n, s in self.samples.items():
            if n not in chosen_set:
                rejected[n] = "left out"
            elif s.problem:
                rejected[n] = s.problem
        usable = [n for n in self.samples if n in chosen_set and not self.samples[n].problem]
        return usable, rejected

    def _solve(self, names: list[str]) -> tuple:
        board, size = self.board, self.image_size
        obj, img = [], []
        for n in names:
            o, i = _object_image_points(board, self.samples[n].detection)
            obj.append(o)
            img.append(i)
        try:
            if self.model == "equidistant":
                flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
                crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
                rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                    [o.reshape(-1, 1, 3) for o in obj], [i.reshape(-1, 1, 2) for i in img],
                    size, None, None, flags=flags, criteria=crit,
                )  # fmt: skip
                std = None
            else:
                flags = 0
                if self.model == "rational_polynomial":
                    flags |= cv2.CALIB_RATIONAL_MODEL
                if self.fix_aspect:
                    flags |= cv2.CALIB_FIX_ASPECT_RATIO
                if self.zero_tangent:
                    flags |= cv2.CALIB_ZERO_TANGENT_DIST
                K0 = np.eye(3)  # fx / fy = 1 when the aspect is fixed
                rms, K, D, rvecs, tvecs, sd_int, _, _ = cv2.calibrateCameraExtended(
                    [o.astype(np.float32) for o in obj], [i.astype(np.float32) for i in img],
                    size, K0, None, flags=flags,
                )  # fmt: skip
                sd = np.asarray(sd_int, dtype=float).ravel()
                std = {"fx": sd[0], "fy": sd[1], "cx": sd[2], "cy": sd[3]}
                std = {k: float(v) for k, v in std.items()}
                if self.fix_aspect:  # fx = (fx / fy) fy: one parameter
                    std["fx"] = std["fy"] * float(K[0, 0] / K[1, 1])
        except cv2.error as exc:
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "cv2.error"
            raise CalibrationError(
                f"OpenCV could not calibrate from {len(names)} views ({msg.strip()}): the board "
                "poses are degenerate (e.g. all parallel) or the corners are wrong"
            ) from exc
        n_coef = DISTORTION_MODELS[self.model]
        D = np.asarray(D, dtype=np.float64).ravel()[:n_coef]
        K = np.asarray(K, dtype=np.float64)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D)) and K[0, 0] > 0 and K[1, 1] > 0):
            raise CalibrationError(
                f"calibration from {len(names)} views diverged (K or D not finite): the board "
                "poses are degenerate or the corners are wrong"
            )
        per_view, reproj, poses = {}, {}, {}
        for n, o, i, rv, tv in zip(names, obj, img, rvecs, tvecs, strict=True):
            if self.model == "equidistant":
                proj = cv2.fisheye.projectPoints(o.reshape(-1, 1, 3), rv, tv, K, D)[0]
            else:
                proj = cv2.projectPoints(o, rv, tv, K, D)[0]
            proj = proj.reshape(-1, 2)
            per_view[n] = float(np.sqrt(np.mean(np.sum((proj - i) ** 2, axis=1))))
            reproj[n] = proj
            poses[n] = _T(rv, tv)
        return float(rms), K, D, per_view, reproj, poses, std

    def _camera(self, K: np.ndarray, D: np.ndarray) -> CameraModel:
        w, h = self.image_size
        if self.model == "equidistant":
            P3 = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D, (w, h), np.eye(3), balance=0.0)
        else:
            P3 = cv2.getOptimalNewCameraMatrix(K, D, (w, h), 0.0)[0]
        P = np.hstack([np.asarray(P3, dtype=np.float64), np.zeros((3, 1))])
        return CameraModel(K=K, D=D, width=w, height=h, distortion_model=self.model,
                           name=self.camera_name, R=np.eye(3), P=P)  # fmt: skip

    def _check_determined(self, K: np.ndarray, std: dict[str, float] | None, n: int) -> None:
        """Raise when the solution is not a camera (degenerate board poses)."""
        w, h = self.image_size
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        sigma = 0.0 if std is None else max(std["fx"], std["fy"])
        bad = (
            not (0.05 * max(w, h) < fx < 50 * max(w, h) and 0.05 * max(w, h) < fy < 50 * max(w, h))
            or not (0 <= cx <= w and 0 <= cy <= h)
            or sigma > 0.1 * fx
        )
        if bad:
            pm = f" +- {sigma:.1f}" if std is not None else ""
            raise CalibrationError(
                f"the {n} views do not determine the intrinsics (fx = {fx:.4g}{pm}, fy = {fy:.4g}, "
                f"cx = {cx:.4g}, cy = {cy:.4g} px for a {w}x{h} image): the board poses are "
                "degenerate (e.g. all parallel to the image); tilt the board between views"
            )

    def calibrate(self, views: Iterable[str] | None = None, *, reject_outliers: bool = True) -> IntrinsicsResult:
        """Solve from the views ``views`` (default every detected view).

        Raises
        ------
        CalibrationError
            No image had the board, fewer than ``min_views`` usable views, degenerate poses.
        """
        n_images = len(self.samples) + len(self.no_board)
        if n_images == 0:
            raise CalibrationError("no images to calibrate from")
        if not self.samples:
            shown = ", ".join(self.no_board[:3]) + (", ..." if len(self.no_board) > 3 else "")
            raise CalibrationError(
                f"board {self.board.spec} found in none of the {n_images} images ({shown}); "
                "check --board (chessboard sizes count inner corners, ChArUco squares) and the dictionary"
            )
        usable, rejected = self._usable(views)
        if len(usable) < self.min_views:
            bad = [n for n in rejected if rejected[n] not in ("board not found", "left out")]
            if not usable and bad:
                raise CalibrationError(
                    f"the board's corners are collinear or too few in every view found "
                    f"({len(bad)} views, e.g. {bad[0]}: {rejected[bad[0]]}): cannot calibrate"
                )
            extra = f", {len(bad)} more with collinear or too few corners" if bad else ""
            raise CalibrationError(
                f"{len(usable)} usable views (board found in {len(self.samples)} of {n_images} "
                f"images{extra}); calibration needs at least {self.min_views} views"
            )
        names = list(usable)
        while True:
            rms, K, D, per_view, reproj, poses, std = self._solve(names)
            if not reject_outliers or len(names) <= self.min_views:
                break
            worst = max(per_view, key=per_view.get)
            others = [v for n, v in per_view.items() if n != worst]
            limit = max(self.reject_px, self.reject_ratio * float(np.median(others)))
            if per_view[worst] <= limit:
                break
            rejected[worst] = (
                f"outlier: {per_view[worst]:.2f} px > {limit:.2f} px "
                f"(max of {self.reject_px:g} px and {self.reject_ratio:g}x the median view error)"
            )
            names.remove(worst)
        self._check_determined(K, std, len(names))
        order = tuple(n for n in list(self.samples) + self.no_board)
        return IntrinsicsResult(
            camera=self._camera(K, D),
            rms=rms,
            per_view=per_view,
            rejected={n: rejected[n] for n in order if n in rejected},
            coverage=self.compute_goodenough(names),
            T_cam_board=poses,
            detections={n: s.detection for n, s in self.samples.items()},
            reprojected=reproj,
            board=self.board,
            model=self.model,
            fix_aspect=self.fix_aspect,
            zero_tangent=self.zero_tangent,
            std=std,
            order=order,
        )


# ---------------------------------------------------------------------------- batch path
def _read_gray(path: Path) -> np.ndarray:
    if not path.is_file():
        raise DataMissingError(f"image {path}: no such file")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationInputError(f"image {path}: not an image OpenCV can read")
    return img


def _names(images: Sequence[object], names: Sequence[str] | None) -> list[str]:
    if names is not None:
        if len(names) != len(images):
            raise CalibrationInputError(f"names: {len(names)} names for {len(images)} images")
        return [str(n) for n in names]
    out = []
    for k, im in enumerate(images):
        out.append(Path(im).name if isinstance(im, str | Path) else f"view{k:03d}")
    if len(set(out)) != len(out):  # same file name in two folders: use the paths
        out = [str(im) if isinstance(im, str | Path) else f"view{k:03d}" for k, im in enumerate(images)]
    return out


def calibrate_intrinsics(
    images: Sequence[str | Path | np.ndarray],
    board: Board,
    *,
    model: str = "plumb_bob",
    fix_aspect: bool = False,
    zero_tangent: bool = False,
    names: Sequence[str] | None = None,
    reject_px: float = 2.0,
    reject_ratio: float = 5.0,
    min_views: int = 3,
    camera_name: str = "camera",
    progress: bool = True,
) -> IntrinsicsResult:
    """Calibrate a camera from images of a board (detection included).

    Parameters
    ----------
    images : sequence of paths or (H, W[, 3]) uint8 arrays
        One view each, all of one size. Paths are named by their file name.
    board : Board
    model : {"plumb_bob", "rational_polynomial", "equidistant"}
    fix_aspect, zero_tangent : bool
        ``CALIB_FIX_ASPECT_RATIO`` / ``CALIB_ZERO_TANGENT_DIST`` (pinhole models).
    names : sequence of str, optional
        View names (default: file names, or ``view000``... for arrays).
    reject_px, reject_ratio : float
        Outlier rule (module docstring).
    min_views : int
        Views needed (>= 3).
    camera_name : str
    progress : bool
        tqdm bar over the images.

    Returns
    -------
    IntrinsicsResult

    Raises
    ------
    CalibrationError
        Cannot calibrate: no board found, too few views, collinear corners, degenerate poses.
    CalibrationInputError, DataMissingError
        Unreadable or missing images, images of different sizes, bad options.
    """
    images = list(images)
    view_names = _names(images, names)
    cal = IntrinsicsCalibrator(
        board, model=model, fix_aspect=fix_aspect, zero_tangent=zero_tangent,
        reject_px=reject_px, reject_ratio=reject_ratio, min_views=min_views, camera_name=camera_name,
    )  # fmt: skip
    bar = tqdm(zip(images, view_names, strict=True), total=len(images), desc="detect board",
               unit="image", disable=not progress)  # fmt: skip
    for im, name in bar:
        img = _read_gray(Path(im)) if isinstance(im, str | Path) else im
        cal.add_image(img, name)
        bar.set_postfix_str(f"found {len(cal.samples)}/{len(cal.samples) + len(cal.no_board)}")
    return cal.calibrate()


def recalibrate(
    result: IntrinsicsResult,
    views: Iterable[str],
    *,
    reject_outliers: bool = False,
    reject_px: float = 2.0,
    reject_ratio: float = 5.0,
) -> IntrinsicsResult:
    """Solve again from a subset of a result's views, reusing its detections.

    Parameters
    ----------
    result : IntrinsicsResult
    views : iterable of str
        Names of detected views to use (e.g. the views ticked in the notebook).
    reject_outliers : bool
        Apply the outlier rule to the subset (default off: the caller chose the views).

    Returns
    -------
    IntrinsicsResult
        The views left out appear in ``rejected`` as ``"left out"``.
    """
    cal = IntrinsicsCalibrator(
        result.board, model=result.model, fix_aspect=result.fix_aspect,
        zero_tangent=result.zero_tangent, reject_px=reject_px, reject_ratio=reject_ratio,
        camera_name=result.camera.name,
    )  # fmt: skip
    cal.image_size = result.camera.size
    cal._size_from = "the first view"
    for name in result.order:
        if name in result.detections:
            cal.add_detection(result.detections[name], name)
        else:
            cal.no_board.append(name)
    return cal.calibrate(list(views), reject_outliers=reject_outliers)
