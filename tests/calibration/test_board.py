"""calibration.board: spec validation, the printable image at true scale, and its YAML beside it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PIL import Image

from calibration.board import BoardSpec, board_image, write_board
from estimator.config import ConfigError, load_config


def test_spec_geometry():
    spec = BoardSpec(squares_x=7, squares_y=5, square_length_m=0.03, marker_length_m=0.022)
    assert spec.num_corners == 24
    assert spec.num_markers == 17
    assert spec.size_m == pytest.approx((0.21, 0.15))
    assert spec.center_board == pytest.approx([0.105, 0.075, 0.0])
    corners = spec.create().getChessboardCorners()
    assert corners.shape == (24, 3)
    assert corners.min(axis=0)[:2] == pytest.approx([0.03, 0.03])
    assert corners.max(axis=0)[:2] == pytest.approx([0.18, 0.12])


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"marker_length_m": 0.03}, "marker_length_m"),
        ({"dictionary": "DICT_9X9_1"}, "dictionary"),
        ({"squares_x": 2}, "squares_x"),
        ({"squares_x": 15, "squares_y": 15, "dictionary": "DICT_4X4_50"}, "dictionary"),  # 112 markers > 50
    ],
)
def test_bad_spec_names_the_key(kwargs, key):
    with pytest.raises(ConfigError) as info:
        BoardSpec(**kwargs)
    assert info.value.key == key


def test_board_image_squares_are_exact():
    spec = BoardSpec()
    img = board_image(spec, 40, margin_px=10)
    assert img.shape == (5 * 40 + 20, 7 * 40 + 20)
    assert img.dtype == np.uint8
    # Top-left square is black (OpenCV's layout), margin white, square boundary exactly at 10 + 40 px.
    assert img[0, 0] == 255 and img[15, 15] == 0 and img[15, 49] == 0 and img[15, 50] == 255


def test_written_board_prints_at_scale_and_is_detected(tmp_path):
    spec = BoardSpec(squares_x=5, squares_y=4, square_length_m=0.025, marker_length_m=0.018)
    printed = write_board(spec, tmp_path / "board.png", dpi=150, margin_m=0.01)
    assert printed.spec_path == tmp_path / "board.yaml"
    assert load_config(printed.spec_path, BoardSpec) == spec
    with Image.open(printed.image_path) as im:
        dpi = im.info["dpi"]
        width_px, height_px = im.size
    px_per_square = round(0.025 * 150 / 0.0254)  # 148 px
    assert (width_px, height_px) == (5 * px_per_square + 2 * 59, 4 * px_per_square + 2 * 59)
    # Printed at the file's own resolution, a square measures exactly square_length_m.
    assert px_per_square / dpi[0] * 25.4 == pytest.approx(25.0, abs=0.01)
    detector = cv2.aruco.CharucoDetector(spec.create())
    corners, ids, _, _ = detector.detectBoard(cv2.imread(str(printed.image_path), cv2.IMREAD_GRAYSCALE))
    assert ids is not None and len(ids) == spec.num_corners


def test_legacy_flag_reaches_the_opencv_board():
    assert BoardSpec(squares_y=6, legacy_pattern=True).create().getLegacyPattern()
    assert not BoardSpec(squares_y=6).create().getLegacyPattern()


def test_write_board_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="dpi"):
        write_board(BoardSpec(), tmp_path / "b.png", dpi=10)
    with pytest.raises(ValueError, match=".png"):
        write_board(BoardSpec(), tmp_path / "b.jpg")
