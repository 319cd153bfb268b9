"""Boards: spec parsing, object points in OpenCV's detection order, exact rendering, detection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.camera import Board, BoardError
from workbench.camera.boards import BOARD_SPEC_FORM
from workbench.errors import WorkbenchError

CHESS = Board.parse("chessboard:9x6", square=0.025)
CHARUCO = Board.parse("charuco:5x7:DICT_6X6_250", square=0.04, marker=0.02)


def expected_pixels(board: Board, origin, px_per_m, ids=None) -> np.ndarray:
    """Where the texture convention puts each object point (OpenCV pixel centres at integers)."""
    op = board.object_points() if ids is None else board.object_points()[ids]
    return np.c_[(op[:, 0] - origin[0]) * px_per_m - 0.5, (op[:, 1] - origin[1]) * px_per_m - 0.5]


def test_parse_and_fields():
    assert (CHESS.kind, CHESS.cols, CHESS.rows, CHESS.square) == ("chessboard", 9, 6, 0.025)
    assert CHESS.spec == "chessboard:9x6" and CHESS.n_corners == 54
    assert CHARUCO.spec == "charuco:5x7:DICT_6X6_250" and CHARUCO.n_corners == 24
    assert (CHARUCO.marker, CHARUCO.dictionary) == (0.02, "DICT_6X6_250")
    assert Board.parse("chessboard:9x6", 0.025) == CHESS  # frozen, comparable


@pytest.mark.parametrize(
    "spec, square, marker, needle",
    [
        ("chess:9x6", 0.025, None, "form"),
        ("chessboard:9", 0.025, None, "form"),
        ("chessboard:9x6:DICT_4X4_50", 0.025, None, "takes no dictionary"),
        ("charuco:5x7", 0.04, 0.02, "needs a dictionary"),
        ("charuco:5x7:DICT_NOPE", 0.04, 0.02, "DICT_NOPE"),
        ("charuco:5x7:DICT_6X6_250", 0.04, None, "marker"),
        ("charuco:5x7:DICT_6X6_250", 0.04, 0.05, "marker"),
        ("chessboard:9x6", -1.0, None, "square"),
        ("chessboard:1x6", 0.025, None, "2x2"),
        ("charuco:30x30:DICT_4X4_50", 0.04, 0.02, "markers"),
    ],
)
def test_parse_errors_name_the_spec(spec, square, marker, needle):
    with pytest.raises(BoardError) as exc:
        Board.parse(spec, square=square, marker=marker)
    assert isinstance(exc.value, WorkbenchError)
    assert (needle == "form" or needle in str(exc.value)) and spec in str(exc.value)
    if "expected chess" in str(exc.value) or "form" in needle:
        assert BOARD_SPEC_FORM in str(exc.value)


def test_object_points_match_opencv_order():
    op = CHESS.object_points()
    # row-major, x along a row of COLS corners (cv2.findChessboardCorners with (cols, rows))
    assert op.shape == (54, 3) and np.all(op[:, 2] == 0)
    assert np.allclose(op[1] - op[0], [0.025, 0, 0]) and np.allclose(op[9] - op[0], [0, 0.025, 0])
    # ChArUco: OpenCV's own chessboard corners, in id order
    ref = np.asarray(CHARUCO.cv_board.getChessboardCorners()).reshape(-1, 3)
    assert np.array_equal(CHARUCO.object_points(), ref)


@pytest.mark.parametrize("board, px_per_m", [(CHESS, 1000.0), (CHESS, 1600.0), (CHARUCO, 1000.0), (CHARUCO, 1600.0)])
def test_render_detect_roundtrip_exact_grid(board, px_per_m):
    img, origin = board.render(px_per_m)
    det = board.detect(img)
    assert det is not None and len(det) == board.n_corners
    assert np.array_equal(det.ids, np.arange(board.n_corners))
    err = np.abs(det.corners - expected_pixels(board, origin, px_per_m, det.ids))
    assert err.max() < 0.01


@pytest.mark.parametrize("board, px_per_m", [(CHESS, 777.7), (CHARUCO, 1234.5)])
def test_render_detect_roundtrip_fractional_squares(board, px_per_m):
    # Edges at fractional pixels. On the sharp texture cornerSubPix has its own bias (~0.1 px);
    # it shrinks as the optics blur the edges, which a render offset would not.
    img, origin = board.render(px_per_m)
    errs = []
    for sigma in (0.0, 1.0, 1.5):
        im = img if sigma == 0 else cv2.GaussianBlur(img, (0, 0), sigma)
        det = board.detect(im)
        assert det is not None and len(det) >= board.n_corners // 2
        e = np.linalg.norm(det.corners - expected_pixels(board, origin, px_per_m, det.ids), axis=1)
        errs.append(e.max())
    assert errs[0] < 0.15 and errs[2] < 0.05 and errs[2] < errs[1] < errs[0]


@pytest.mark.parametrize("board", [CHESS, CHARUCO])
def test_render_is_exact_area_sampling(board):
    # the mean over a 4x4 block of a 4x finer texture is the coarse texture pixel (square is 20 px)
    coarse, o1 = board.render(800.0)
    fine, o2 = board.render(3200.0)
    assert o1 == o2 and fine.shape == (4 * coarse.shape[0], 4 * coarse.shape[1])
    down = cv2.resize(fine, coarse.shape[::-1], interpolation=cv2.INTER_AREA)
    assert np.abs(down.astype(int) - coarse).max() <= 1


def test_charuco_render_is_opencvs_generate_image():
    img, origin = CHARUCO.render(1600.0, margin=0.01)  # 64 px squares, 4 px marker cells
    assert origin == (-0.01, -0.01)
    ref = CHARUCO.cv_board.generateImage((img.shape[1], img.shape[0]), marginSize=16, borderBits=1)
    assert np.array_equal(img, ref)


def test_chessboard_render_layout():
    img, (ox, oy) = CHESS.render(1000.0, margin=0.01)
    assert (ox, oy) == (-0.035, -0.035) and img.shape == (int(0.195 * 1000), int(0.27 * 1000))
    assert img[0, 0] == 255  # white margin
    assert img[15, 15] == 0  # outer square diagonal from corner 0 is black
    assert img[15, 40] == 255


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_chessboard_ids_survive_rotation(turns):
    # 9 + 6 is odd: the corner next to the black outer square is always id 0
    img, origin = CHESS.render(1000.0)
    det = CHESS.detect(np.rot90(img, turns).copy())
    uv = expected_pixels(CHESS, origin, 1000.0)
    h, w = img.shape
    for _ in range(turns):  # np.rot90: (u, v) -> (v, W - 1 - u), then the width becomes h
        uv = np.c_[uv[:, 1], w - 1 - uv[:, 0]]
        h, w = w, h
    assert np.abs(det.corners - uv).max() < 0.01


def test_charuco_partial_view_and_colour_input():
    img, origin = CHARUCO.render(1000.0)
    crop = img[:, : img.shape[1] // 2 + 20]
    det = CHARUCO.detect(cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR))
    assert det is not None and 0 < len(det) < CHARUCO.n_corners
    assert np.all(np.diff(det.ids) > 0) and len(det.marker_ids) > 0
    assert np.abs(det.corners - expected_pixels(CHARUCO, origin, 1000.0, det.ids)).max() < 0.01


def test_detect_none_and_bad_image():
    blank = np.full((200, 300), 255, np.uint8)
    assert CHESS.detect(blank) is None
    assert CHARUCO.detect(blank) is None
    with pytest.raises(BoardError, match=r"\(H, W\)"):
        CHESS.detect(np.zeros((2, 3, 4, 5), np.uint8))


def test_outline_and_extent():
    assert np.allclose(CHESS.extent(), (-0.025, -0.025, 0.225, 0.15))  # 10 x 7 squares
    assert np.allclose(CHARUCO.outline(0.01)[2], [0.21, 0.29, 0])


def test_chessboard_order_check_sees_a_reversed_detection():
    # what detect() does when findChessboardCorners starts at the far end of the board
    img, origin = CHESS.render(700.0)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    det = CHESS.detect(img)
    assert not CHESS._starts_at_white(img, det.corners)
    assert CHESS._starts_at_white(img, det.corners[::-1].copy())


@pytest.mark.parametrize("board", [CHESS, CHARUCO])
def test_draw_detection(board):
    img, _ = board.render(1000.0)
    det = board.detect(img)
    drawn = board.draw(img, det)
    assert drawn.shape == img.shape + (3,) and drawn.dtype == np.uint8
    colour = (drawn.max(axis=2).astype(int) - drawn.min(axis=2)) > 60  # coloured pixels were drawn
    assert colour.sum() > 100 and not (img.ndim == 3)
    plain = board.draw(img, None)
    assert np.array_equal(plain[..., 0], img)
