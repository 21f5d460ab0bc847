"""A mock calibration rig: a kinematic arm and a wrist camera that renders the ChArUco board.

The board (printed with a white margin) lies on the table at a known pose; the camera sits on the flange
at the *true* mount, which differs from the robot config's nominal one by ``mount_error_*``, so a
calibration has something to find.  The camera renders through ``estimator.synthetic.board_render`` at
the arm's current joints (FK of the robot model) with blur and pixel noise; its intrinsics are its own.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from calibration.board import BoardSpec, board_image
from estimator.config import check
from estimator.geometry import invert, make_transform
from estimator.synthetic.board_render import render_plane_texture
from robot_app.backends.base import (
    Camera,
    CameraIntrinsics,
    RGBDFrame,
    Robot,
    RobotCommandError,
    RobotState,
)
from robot_app.kinematics import RobotModel
from robot_app.trajectory import Trajectory

__all__ = ["MockArm", "MockBoardCamera", "MockRigConfig", "MockRigTruth", "make_mock_rig", "mock_devices"]

_ROBOT_MODE_ENABLED = 5
_PRINT_MARGIN_M = 0.01
_TEXTURE_PX_PER_M = 4000.0


@dataclass(frozen=True)
class MockRigConfig:
    """Mock world for calibration.

    Attributes:
        initial_q_rad: joints of the arm when it is connected [rad].
        board_center_base_m: board centre on the table in the base frame [m] (printed side up).
        board_yaw_rad: board rotation about the base z axis [rad].
        mount_error_translation_m / mount_error_rpy_rad: true mount = nominal mount @ this error
            (translation [m] and fixed-axis XYZ rotation [rad], in the nominal camera frame).
        width, height, fx, fy, cx, cy: the camera's intrinsics [px] (D435 colour at 640x480 by default).
        blur_sigma_px: optical blur [px]; noise_std: pixel noise [grey levels]; seed: noise seed.
    """

    initial_q_rad: tuple[float, float, float, float, float, float]
    board_center_base_m: tuple[float, float, float] = (0.45, 0.0, 0.0)
    board_yaw_rad: float = 0.0
    mount_error_translation_m: tuple[float, float, float] = (0.004, -0.006, 0.003)
    mount_error_rpy_rad: tuple[float, float, float] = (0.012, -0.008, 0.02)
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0
    blur_sigma_px: float = 0.7
    noise_std: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        check(all(abs(v) <= 0.05 for v in self.mount_error_translation_m), "mount_error_translation_m",
              "must be within 0.05 m per axis")
        check(all(abs(v) <= 0.2 for v in self.mount_error_rpy_rad), "mount_error_rpy_rad",
              "must be within 0.2 rad per axis")
        check(self.blur_sigma_px >= 0, "blur_sigma_px", "must be >= 0")
        check(self.noise_std >= 0, "noise_std", "must be >= 0")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)


@dataclass(frozen=True)
class MockRigTruth:
    """Ground truth of a mock rig: the true ``T_flange_camera`` and ``T_base_board`` (4, 4)."""

    T_flange_camera: NDArray[np.float64]
    T_base_board: NDArray[np.float64]


class MockArm(Robot):
    """A kinematic arm: ``execute`` jumps to the trajectory's last sample after checking its start."""

    def __init__(self, q: NDArray[np.float64], start_tolerance_rad: float = 1e-3) -> None:
        self._q = np.asarray(q, dtype=np.float64).copy()
        self._tolerance = start_tolerance_rad
        self._connected = False
        self.executed: list[Trajectory] = []

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def joint_positions(self) -> NDArray[np.float64]:
        self._require_connected()
        return self._q.copy()

    def state(self) -> RobotState:
        self._require_connected()
        return RobotState(self._q.copy(), _ROBOT_MODE_ENABLED, True, False)

    def execute(self, trajectory: Trajectory, timeout_s: float | None = None) -> None:
        self._require_connected()
        jump = float(np.max(np.abs(trajectory.q_start - self._q)))
        if jump > self._tolerance:
            raise RobotCommandError("execute", -1, f"trajectory starts {jump:.4f} rad from the current joints")
        self._q = trajectory.q_goal.copy()
        self.executed.append(trajectory)

    def stop(self) -> None:
        """Nothing moves between calls."""

    def clear_errors(self) -> None:
        """The mock arm has no error state."""


class MockBoardCamera(Camera):
    """Renders the board as seen from the true camera mount at ``arm``'s current joints."""

    def __init__(self, arm: Robot, model: RobotModel, truth: MockRigTruth, board: BoardSpec,
                 config: MockRigConfig) -> None:
        self._arm = arm
        self._model = model
        self._truth = truth
        self._config = config
        self._intrinsics = config.intrinsics
        self._rng = np.random.default_rng(config.seed)
        px_per_square = round(board.square_length_m * _TEXTURE_PX_PER_M)
        margin_px = round(_PRINT_MARGIN_M * px_per_square / board.square_length_m)
        self._texture = board_image(board, px_per_square, margin_px)
        pitch = board.square_length_m / px_per_square
        self._texture_size_m = (self._texture.shape[1] * pitch, self._texture.shape[0] * pitch)
        # The print's corner is the margin up-left of the board origin.
        self._T_base_print = truth.T_base_board @ make_transform(None, (-margin_px * pitch, -margin_px * pitch, 0.0))
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    def read(self, timeout_s: float = 5.0) -> RGBDFrame:
        self._require_connected()
        T_base_camera = self._model.fk(self._arm.joint_positions(), "flange") @ self._truth.T_flange_camera
        cfg = self._config
        render = render_plane_texture(
            self._texture, self._texture_size_m, invert(T_base_camera) @ self._T_base_print, self._intrinsics.K,
            (cfg.width, cfg.height), blur_sigma_px=cfg.blur_sigma_px, noise_std=cfg.noise_std, rng=self._rng,
        )
        return RGBDFrame(render.color, render.depth_m, self._intrinsics, time.monotonic())


def make_mock_rig(model: RobotModel, board: BoardSpec, config: MockRigConfig) -> tuple[MockArm, MockBoardCamera,
                                                                                        MockRigTruth]:
    """Arm, camera and ground truth of a mock rig whose nominal mount is ``model.T_flange_camera``."""
    error = make_transform(Rotation.from_euler("xyz", config.mount_error_rpy_rad).as_matrix(),
                           config.mount_error_translation_m)
    c, s = np.cos(config.board_yaw_rad), np.sin(config.board_yaw_rad)
    # Printed side up: the board's z (into the board) points down, its x along the yaw direction.
    R_base_board = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    origin = np.asarray(config.board_center_base_m) - R_base_board @ board.center_board
    T_base_board = make_transform(R_base_board, origin)
    truth = MockRigTruth(model.T_flange_camera @ error, T_base_board)
    arm = MockArm(np.asarray(config.initial_q_rad, dtype=np.float64))
    return arm, MockBoardCamera(arm, model, truth, board, config), truth


@contextlib.contextmanager
def mock_devices(model: RobotModel, board: BoardSpec, config: MockRigConfig) -> Iterator[tuple[MockArm,
                                                                                              MockBoardCamera, None]]:
    """Connected (arm, camera, safety_check) of a mock rig, disconnected on exit; the CLI's mock backend."""
    arm, camera, _truth = make_mock_rig(model, board, config)
    with arm, camera:
        yield arm, camera, None
