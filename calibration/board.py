"""ChArUco calibration board: its spec, the OpenCV board object, and a printable image at true scale.

Board frame (OpenCV's): origin at the outer top-left corner of the chessboard as printed, x along the
``squares_x`` direction (right), y along ``squares_y`` (down), z = x cross y, into the board (away from a
camera that sees the printed side).  Units are metres.

Example:
    >>> spec = BoardSpec(squares_x=7, squares_y=5, square_length_m=0.030, marker_length_m=0.022)
    >>> spec.num_corners
    24
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image

from estimator.config import check, to_dict

__all__ = ["BoardSpec", "PrintedBoard", "board_image", "write_board"]

_DICTIONARIES = sorted(name for name in dir(cv2.aruco) if name.startswith("DICT_"))
_M_PER_INCH = 0.0254


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares_x`` x ``squares_y`` chessboard squares with ArUco markers in the white ones.

    Attributes:
        squares_x, squares_y: number of squares along x and y (at least 3 each).
        square_length_m: chessboard square side [m], as measured on the print.
        marker_length_m: ArUco marker side [m], smaller than the square.
        dictionary: an OpenCV predefined dictionary name, e.g. ``DICT_5X5_100``.
        legacy_pattern: the pre-4.6 OpenCV layout (boards with an even row count made by old OpenCV or calib.io).
    """

    squares_x: int = 7
    squares_y: int = 5
    square_length_m: float = 0.030
    marker_length_m: float = 0.022
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        check(self.squares_x >= 3, "squares_x", f"must be >= 3, got {self.squares_x}")
        check(self.squares_y >= 3, "squares_y", f"must be >= 3, got {self.squares_y}")
        check(0 < self.square_length_m <= 1.0, "square_length_m", f"must be in (0, 1] m, got {self.square_length_m}")
        check(
            0 < self.marker_length_m < self.square_length_m,
            "marker_length_m",
            f"must be > 0 and < square_length_m ({self.square_length_m}), got {self.marker_length_m}",
        )
        check(
            self.dictionary in _DICTIONARIES,
            "dictionary",
            f"unknown ArUco dictionary {self.dictionary!r} (known: {', '.join(_DICTIONARIES)})",
        )
        available = self.aruco_dictionary().bytesList.shape[0]
        check(
            self.num_markers <= available,
            "dictionary",
            f"{self.dictionary} has {available} markers, the board needs {self.num_markers}",
        )

    @property
    def num_markers(self) -> int:
        return (self.squares_x * self.squares_y) // 2

    @property
    def num_corners(self) -> int:
        """Inner chessboard corners, the points ChArUco detection returns."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """Chessboard extent (width along x, height along y) [m]."""
        return self.squares_x * self.square_length_m, self.squares_y * self.square_length_m

    @property
    def center_board(self) -> NDArray[np.float64]:
        """(3,) centre of the chessboard in the board frame [m]."""
        w, h = self.size_m
        return np.array([w / 2.0, h / 2.0, 0.0])

    def aruco_dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def create(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object (object points in the board frame, metres)."""
        board = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_length_m, self.marker_length_m, self.aruco_dictionary()
        )
        board.setLegacyPattern(self.legacy_pattern)
        return board


def board_image(spec: BoardSpec, px_per_square: int, margin_px: int = 0) -> NDArray[np.uint8]:
    """Greyscale (H, W) image of the board, every square exactly ``px_per_square`` pixels, white margin around.

    With ``margin_px = 0`` the image covers exactly the chessboard extent ``spec.size_m`` (a texture for
    rendering); pixel (u, v) then covers board coordinates [u, u+1) x [v, v+1) times the pixel pitch.
    """
    if px_per_square < 10:
        raise ValueError(f"board_image: px_per_square must be >= 10 for a decodable marker, got {px_per_square}")
    if margin_px < 0:
        raise ValueError(f"board_image: margin_px must be >= 0, got {margin_px}")
    size = (spec.squares_x * px_per_square + 2 * margin_px, spec.squares_y * px_per_square + 2 * margin_px)
    return spec.create().generateImage(size, marginSize=margin_px, borderBits=1)


@dataclass(frozen=True)
class PrintedBoard:
    """What ``write_board`` produced: files, pixel pitch and the size the print must have."""

    image_path: Path
    spec_path: Path
    px_per_m: int
    image_size_px: tuple[int, int]
    printed_size_mm: tuple[float, float]


def write_board(spec: BoardSpec, out_png: str | Path, dpi: float = 300.0, margin_m: float = 0.01) -> PrintedBoard:
    """Write a printable PNG of the board and its spec (``<name>.yaml`` beside it, loadable as BoardSpec).

    Each square gets a whole number of pixels, and the PNG's resolution tag is set to the matching pixels
    per metre (close to ``dpi``), so a print at "actual size" reproduces ``square_length_m`` exactly.
    """
    if not 50.0 <= dpi <= 2400.0:
        raise ValueError(f"write_board: dpi must be in [50, 2400], got {dpi}")
    if margin_m < 0:
        raise ValueError(f"write_board: margin_m must be >= 0, got {margin_m}")
    out_png = Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise ValueError(f"write_board: output must be a .png file, got {out_png}")
    px_per_square = round(spec.square_length_m * dpi / _M_PER_INCH)
    # PNG stores resolution as integer pixels per metre: pick the square size so that it is exact.
    px_per_m = round(px_per_square / spec.square_length_m)
    margin_px = round(margin_m * px_per_m)
    image = board_image(spec, px_per_square, margin_px)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(out_png, dpi=(px_per_m * _M_PER_INCH, px_per_m * _M_PER_INCH))
    height_px, width_px = image.shape
    printed = (1000.0 * width_px / px_per_m, 1000.0 * height_px / px_per_m)
    spec_path = out_png.with_suffix(".yaml")
    header = (
        f"# ChArUco board for hand-eye-calibrate, image {out_png.name}: {width_px} x {height_px} px at "
        f"{px_per_m} px/m ({px_per_m * _M_PER_INCH:.2f} dpi).\n"
        f"# Print at actual size: the sheet area is {printed[0]:.1f} x {printed[1]:.1f} mm and a square "
        f"{1000 * spec.square_length_m:.2f} mm.\n"
        "# Measure a square on the print with a calliper; if it differs, put the measured value (and the\n"
        "# marker side scaled alike) into square_length_m / marker_length_m of the calibration config.\n"
    )
    spec_path.write_text(header + yaml.safe_dump(to_dict(spec), sort_keys=False))
    return PrintedBoard(out_png, spec_path, px_per_m, (width_px, height_px), printed)
