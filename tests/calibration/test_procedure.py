"""End to end against the app's mock world: recover the true mount from 15 poses; refusals are clear."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.detection import DetectionConfig, FrameStatus
from calibration.io import load_capture
from calibration.mock import MockCalibrationConfig, mock_app_config
from calibration.poses import PoseSetConfig
from calibration.procedure import (
    BoardNotVisibleError,
    CalibrationError,
    MissingIntrinsicsError,
    run_calibration,
    solve_capture,
)
from calibration.solve import DegeneratePoseSetError
from estimator.geometry import invert, rotation_angle
from robot_app.backends.base import Camera, DeviceNotConnectedError
from robot_app.backends.factory import make_devices
from robot_app.kinematics import RobotModel
from robot_app.safety import GuardedRobot, SafetyLayer

REPO = Path(__file__).resolve().parents[2]
ROBOT = REPO / "configs" / "robot" / "cr5.yaml"
BOARD = BoardSpec()
FIFTEEN = PoseSetConfig(num_poses=15)
MOCK = MockCalibrationConfig(world={"seed": 0, "mount_error_m": 0.008, "mount_error_deg": 1.5},
                             board_center_table_m=(0.0, 0.0), board_yaw_rad=0.2)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_config(ROBOT)


class _Rig:
    """Mock devices behind the safety layer, and the ground truth."""

    def __init__(self, model: RobotModel, folder: Path, mock: MockCalibrationConfig = MOCK) -> None:
        placement = mock_app_config(ROBOT, BOARD, mock, folder)
        app = placement.app_config
        self.devices = make_devices(app, model)
        self.safety = SafetyLayer(model, app.safety)
        self.robot = GuardedRobot(self.devices.robot, self.safety)
        world = self.devices.mock_world
        self.T_flange_camera_true = world.T_flange_camera_true
        self.T_base_board_true = world.T_base_table @ placement.T_table_board


def _calibrate(model, rig: _Rig, camera: Camera, capture_dir: Path, poses=FIFTEEN, detection=None, **kwargs):
    with rig.robot, camera:
        return run_calibration(rig.robot, camera, model, board=BOARD, start_q=model.home_q, poses=poses,
                               detection=detection or DetectionConfig(), capture_dir=capture_dir, settle_s=0.0,
                               safety_check=rig.safety.violations, backend="mock",
                               T_flange_camera_true=rig.T_flange_camera_true, **kwargs)


def _error(T_est, T_true):
    E = invert(T_true) @ T_est
    return 1000.0 * np.linalg.norm(E[:3, 3]), np.degrees(rotation_angle(E[:3, :3], np.eye(3)))


@pytest.fixture(scope="module")
def calibrated(model, tmp_path_factory):
    folder = tmp_path_factory.mktemp("calib")
    rig = _Rig(model, folder)
    outcome = _calibrate(model, rig, rig.devices.camera, folder / "capture")
    return outcome, rig, folder / "capture"


def test_recovers_the_true_mount_from_15_poses(model, calibrated):
    outcome, rig, _capture = calibrated
    assert len(outcome.frames) == 15
    assert all(f.observation.ok for f in outcome.frames)
    assert outcome.result.pose_count == 15
    # The configured mount is 8 mm / 1.5 deg off the true one: the calibration has to find the difference.
    nominal_mm, nominal_deg = _error(model.T_flange_camera, rig.T_flange_camera_true)
    assert nominal_mm == pytest.approx(8.0, abs=1e-6) and nominal_deg == pytest.approx(1.5, abs=1e-6)
    err_mm, err_deg = _error(outcome.result.best.T_flange_camera, rig.T_flange_camera_true)
    assert err_mm < 2.0 and err_deg < 0.2
    board_mm, board_deg = _error(outcome.result.best.T_base_board, rig.T_base_board_true)
    assert board_mm < 3.0 and board_deg < 0.5
    assert len(outcome.result.solutions) + len(outcome.result.failed) == 5
    # Every motion went through the safety layer, and the arm came back to where the pose set started.
    executed = rig.devices.mock_world.executed
    assert len(executed) == 1 + 15 + 1
    assert np.max(np.abs(executed[-1].q_goal - executed[1].q_start)) < 1e-9
    text = outcome.summary()
    assert "15 captured, 15 used" in text and "chosen:" in text


def test_capture_folder_resolves_offline_to_the_same_answer(calibrated):
    outcome, _rig, capture = calibrated
    manifest = load_capture(capture)
    assert len(manifest.records) == 15
    assert all((capture / r.color).is_file() and (capture / r.depth).is_file() for r in manifest.records)
    offline = solve_capture(capture)
    # Re-detection of the saved PNGs (lossless) gives the same corners, hence the same solution.
    np.testing.assert_allclose(offline.result.best.T_flange_camera, outcome.result.best.T_flange_camera, atol=1e-6)
    assert offline.result.best.method == outcome.result.best.method


def test_board_out_of_view_is_a_clear_error(model, tmp_path):
    rig = _Rig(model, tmp_path, replace(MOCK, board_center_table_m=(0.0, 0.6)))
    with pytest.raises(BoardNotVisibleError, match="board not visible from the start pose"):
        _calibrate(model, rig, rig.devices.camera, tmp_path / "c")


class _Wrapped(Camera):
    """Delegates to a camera; subclasses change what it reports."""

    def __init__(self, inner: Camera) -> None:
        self.inner = inner
        self.reads = 0

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    @property
    def intrinsics(self):
        return self.inner.intrinsics

    def read(self, timeout_s: float = 5.0):
        self.reads += 1
        return self.inner.read(timeout_s)


def test_camera_without_intrinsics_is_refused(model, tmp_path):
    class NoIntrinsics(_Wrapped):
        @property
        def intrinsics(self):
            raise DeviceNotConnectedError("colour stream not started")

    rig = _Rig(model, tmp_path)
    with pytest.raises(MissingIntrinsicsError, match="reports no intrinsics.*colour stream not started"):
        _calibrate(model, rig, NoIntrinsics(rig.devices.camera), tmp_path / "c")


def test_degenerate_pose_set_is_refused_before_moving(model, tmp_path):
    # A safety check that passes the move to the start pose and one pose only: 1 pose is refused before moving.
    allowed = iter([[], []])
    rig = _Rig(model, tmp_path)
    refused = pytest.raises(DegeneratePoseSetError, match="pose set refused before moving: .*at least 3 usable "
                            "poses, got 1")
    with refused, rig.robot, rig.devices.camera:
        run_calibration(rig.robot, rig.devices.camera, model, board=BOARD, start_q=model.home_q, poses=FIFTEEN,
                        detection=DetectionConfig(), capture_dir=tmp_path / "c", settle_s=0.0,
                        safety_check=lambda traj: next(allowed, ["blocked"]), backend="mock")
    assert not (tmp_path / "c").exists()
    assert len(rig.devices.mock_world.executed) == 1  # only the move to the start pose


def test_frames_without_board_are_rejected_and_counted(model, tmp_path):
    class BoardOnlyAtStart(_Wrapped):
        def read(self, timeout_s: float = 5.0):
            frame = super().read(timeout_s)
            return frame if self.reads == 1 else replace(frame, color=np.full_like(frame.color, 128))

    rig = _Rig(model, tmp_path)
    with pytest.raises(DegeneratePoseSetError, match=r"0 of 6 frames usable; rejected: 6 no_board"):
        _calibrate(model, rig, BoardOnlyAtStart(rig.devices.camera), tmp_path / "c", poses=PoseSetConfig(num_poses=6))
    assert len(load_capture(tmp_path / "c").records) == 6  # every frame saved all the same


def test_operator_can_abort(model, tmp_path):
    rig = _Rig(model, tmp_path)
    with pytest.raises(CalibrationError, match="aborted by the operator"):
        _calibrate(model, rig, rig.devices.camera, tmp_path / "c", confirm=lambda message: False)
    assert rig.devices.mock_world.executed == []


def test_start_frame_rejection_names_the_reason(model, tmp_path):
    # The board is in view, but min_corners asks for more corners than the board has.
    rig = _Rig(model, tmp_path)
    with pytest.raises(BoardNotVisibleError, match=FrameStatus.TOO_FEW_CORNERS.value):
        _calibrate(model, rig, rig.devices.camera, tmp_path / "c",
                   detection=DetectionConfig(min_corners=BOARD.num_corners + 1))


def test_frames_queued_while_moving_are_dropped(model, tmp_path):
    rig = _Rig(model, tmp_path)
    camera = _Wrapped(rig.devices.camera)
    outcome = _calibrate(model, rig, camera, tmp_path / "c", poses=PoseSetConfig(num_poses=4), discard_frames=2)
    assert len(outcome.frames) == 4
    assert camera.reads == (1 + 4) * 3  # start view and each pose: two dropped, one kept
