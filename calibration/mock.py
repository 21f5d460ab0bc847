"""The calibration's mock set-up: the app's mock world (``robot_app.backends.mock``) with the board on its table.

The mock world's camera renders from the *true* mount (the configured one moved by the mock's
``mount_error_m`` / ``mount_error_deg``) and composites the board texture, printed with a white margin,
lying face up on the table at ``board_center_table_m`` turned by ``board_yaw_rad``.  This module writes
that texture from the calibration's ``BoardSpec`` (and, unless the settings name a scene, an empty-table
scene) and builds the app config that makes those devices.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibration.board import BoardSpec, board_image
from estimator.config import check
from estimator.geometry import make_transform
from robot_app.app_config import AppConfig
from sim.scenes import Scene

__all__ = ["EMPTY_SCENE_FILE", "MOCK_BOARD_FILE", "MockBoardPlacement", "MockCalibrationConfig", "mock_app_config"]

MOCK_BOARD_FILE = "mock_board.png"
EMPTY_SCENE_FILE = "mock_empty_table.json"
# The print lies on the table; lifting it this much keeps it clear of the table plane in the depth test.
_BOARD_LIFT_M = 0.001


@dataclass(frozen=True)
class MockCalibrationConfig:
    """Mock backend of ``hand-eye-calibrate``.

    Attributes:
        world: settings of ``robot_app.backends.mock.MockConfig`` (seed, mount_error_m, mount_error_deg,
            depth_noise, ...), without ``board``: that is made from the calibration's board.  Without ``scene``
            or ``scene_file`` the table is empty (objects would hide the board).
        board_center_table_m: board centre on the table, in the cell's table frame (origin at the workspace centre) [m].
        board_yaw_rad: rotation of the board about the table's z axis [rad].
        print_margin_m: white margin of the print around the chessboard [m].
        texture_px_per_square: texture resolution (about 4 px/mm by default: finer than the camera sees).
    """

    world: dict = field(default_factory=dict)
    board_center_table_m: tuple[float, float] = (0.0, 0.0)
    board_yaw_rad: float = 0.0
    print_margin_m: float = 0.01
    texture_px_per_square: int = 120

    def __post_init__(self) -> None:
        check("board" not in self.world, "world.board",
              "is made from the calibration's board, board_center_table_m and board_yaw_rad; remove it")
        check(0.0 <= self.print_margin_m <= 0.1, "print_margin_m", f"must be in [0, 0.1] m, got {self.print_margin_m}")
        check(self.texture_px_per_square >= 20, "texture_px_per_square", "must be >= 20")


@dataclass(frozen=True)
class MockBoardPlacement:
    """The app config for the mock devices and the chessboard pose ``T_table_board`` (4, 4) it puts on the table."""

    app_config: AppConfig
    T_table_board: NDArray[np.float64]


def mock_app_config(
    robot_config: Path, board: BoardSpec, mock: MockCalibrationConfig, folder: Path, *,
    base: AppConfig | None = None, base_dir: Path | None = None,
) -> MockBoardPlacement:
    """Write the board texture (and the empty scene) into ``folder`` and build a mock ``AppConfig`` showing it.

    Args:
        robot_config: the robot YAML the devices are built for.
        base: an app config whose safety limits to use; defaults otherwise (the table frame is the cell's,
            named by ``robot_config``).
        base_dir: folder that relative paths inside ``mock.world`` (e.g. ``scene_file``) are relative to.
    """
    folder = Path(folder).resolve()  # the world reads these files back wherever the working directory is
    pps = mock.texture_px_per_square
    pitch = board.square_length_m / pps
    margin_px = round(mock.print_margin_m / pitch)
    texture = board_image(board, pps, margin_px)
    folder.mkdir(parents=True, exist_ok=True)
    image = folder / MOCK_BOARD_FILE
    if not cv2.imwrite(str(image), texture):
        raise OSError(f"could not write {image}")
    c, s = np.cos(mock.board_yaw_rad), np.sin(mock.board_yaw_rad)
    # Face up: the board z (into the board) points down the table's z; x along the yaw direction.
    R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    centre = np.array([*mock.board_center_table_m, _BOARD_LIFT_M])
    T_table_board = make_transform(R, centre - R @ board.center_board)
    T_table_print = T_table_board @ make_transform(None, (-margin_px * pitch, -margin_px * pitch, 0.0))
    world = dict(mock.world)
    if "scene" not in world and "scene_file" not in world:
        empty = folder / EMPTY_SCENE_FILE
        Scene(seed=-1, layout="empty", object_ids=np.zeros(0, np.int64), poses=np.zeros((0, 4, 4))).save(empty)
        world["scene_file"] = str(empty)
    world["board"] = {
        "image": str(image),
        "size_m": [texture.shape[1] * pitch, texture.shape[0] * pitch],
        "pose_in_table_xyz_m": T_table_print[:3, 3].tolist(),
        "pose_in_table_rpy_rad": Rotation.from_matrix(T_table_print[:3, :3]).as_euler("xyz").tolist(),
    }
    app = AppConfig(robot_config=robot_config, backend="mock", mock=world, base_dir=base_dir) if base is None else \
        dataclasses.replace(base, robot_config=robot_config, backend="mock", mock=world, base_dir=base_dir)
    return MockBoardPlacement(app, T_table_board)
