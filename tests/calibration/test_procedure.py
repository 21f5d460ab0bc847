"""End to end against the mock rig: recover the true mount from 15 poses; refusals with clear messages."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.detection import DetectionConfig, FrameStatus
from calibration.io import load_capture
from calibration.mock import MockBoardCamera, MockRigConfig, make_mock_rig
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
from robot_app.backends.base import DeviceNotConnectedError
from robot_app.kinematics import RobotModel

ROBOT = Path(__file__).resolve().parents[2] / "configs" / "robot" / "cr5.yaml"
BOARD = BoardSpec()
FIFTEEN = PoseSetConfig(num_poses=15)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_config(ROBOT)


def _rig_config(model: RobotModel, **overrides) -> MockRigConfig:
    return replace(MockRigConfig(initial_q_rad=tuple(model.home_q), board_yaw_rad=0.2), **overrides)


def _run(model, rig_cfg, capture_dir, poses=FIFTEEN, **kwargs):
    arm, camera, truth = make_mock_rig(model, BOARD, rig_cfg)
    with arm, camera:
        outcome = run_calibration(arm, camera, model, board=BOARD, start_q=model.home_q, poses=poses,
                                  detection=DetectionConfig(), capture_dir=capture_dir, settle_s=0.0, **kwargs)
    return outcome, truth, arm


def _error(T_est, T_true):
    E = invert(T_true) @ T_est
    return 1000.0 * np.linalg.norm(E[:3, 3]), np.degrees(rotation_angle(E[:3, :3], np.eye(3)))


@pytest.fixture(scope="module")
def calibrated(model, tmp_path_factory):
    capture = tmp_path_factory.mktemp("calib") / "capture"
    return (*_run(model, _rig_config(model), capture), capture)


def test_recovers_the_true_mount_from_15_poses(model, calibrated):
    outcome, truth, arm, _capture = calibrated
    assert len(outcome.frames) == 15
    assert all(f.observation.ok for f in outcome.frames)
    assert outcome.result.pose_count == 15
    # The configured mount is off by ~7.8 mm and ~1.4 deg: the calibration has to find the difference.
    nominal_mm, nominal_deg = _error(model.T_flange_camera, truth.T_flange_camera)
    assert nominal_mm > 5.0 and nominal_deg > 1.0
    err_mm, err_deg = _error(outcome.result.best.T_flange_camera, truth.T_flange_camera)
    assert err_mm < 2.0 and err_deg < 0.2
    board_mm, _ = _error(outcome.result.best.T_base_board, truth.T_base_board)
    assert board_mm < 3.0
    assert len(outcome.result.solutions) + len(outcome.result.failed) == 5
    # The arm came back to where the pose set started.
    assert np.max(np.abs(arm.executed[-1].q_goal - arm.executed[1].q_start)) < 1e-9
    text = outcome.summary()
    assert "15 captured, 15 used" in text and "chosen:" in text


def test_capture_folder_resolves_offline_to_the_same_answer(calibrated):
    outcome, _truth, _arm, capture = calibrated
    manifest = load_capture(capture)
    assert len(manifest.records) == 15
    assert all((capture / r.color).is_file() and (capture / r.depth).is_file() for r in manifest.records)
    offline = solve_capture(capture)
    # Re-detection of the saved PNGs (lossless) gives the same corners, hence the same solution.
    np.testing.assert_allclose(offline.result.best.T_flange_camera, outcome.result.best.T_flange_camera, atol=1e-6)
    assert offline.result.best.method == outcome.result.best.method


def test_board_out_of_view_is_a_clear_error(model, tmp_path):
    with pytest.raises(BoardNotVisibleError, match="board not visible from the start pose"):
        _run(model, _rig_config(model, board_center_base_m=(0.45, 0.6, 0.0)), tmp_path / "c")


def test_camera_without_intrinsics_is_refused(model, tmp_path):
    class NoIntrinsics(MockBoardCamera):
        @property
        def intrinsics(self):
            raise DeviceNotConnectedError("colour stream not started")

    arm, camera, truth = make_mock_rig(model, BOARD, _rig_config(model))
    broken = NoIntrinsics(arm, model, truth, BOARD, _rig_config(model))
    with arm, broken, pytest.raises(MissingIntrinsicsError, match="reports no intrinsics.*colour stream not started"):
        run_calibration(arm, broken, model, board=BOARD, start_q=model.home_q, poses=PoseSetConfig(),
                        detection=DetectionConfig(), capture_dir=tmp_path / "c", settle_s=0.0)


def test_degenerate_pose_set_is_refused_before_moving(model, tmp_path):
    # A safety layer that allows only the first two moves leaves 2 poses: refused before the pose set runs.
    allowed = iter([[], []])
    with pytest.raises(DegeneratePoseSetError, match="pose set refused before moving: .*at least 3 usable poses"):
        _run(model, _rig_config(model), tmp_path / "c", safety_check=lambda traj: next(allowed, ["blocked"]))
    assert not (tmp_path / "c").exists()


def test_frames_without_board_are_rejected_and_counted(model, tmp_path):
    # Blank frames everywhere but the start: after the pose set, nothing is usable.
    class BoardOnlyAtStart(MockBoardCamera):
        reads = 0

        def read(self, timeout_s: float = 5.0):
            frame = super().read(timeout_s)
            type(self).reads += 1
            if type(self).reads > 1:
                return replace(frame, color=np.full_like(frame.color, 128))
            return frame

    arm, _camera, truth = make_mock_rig(model, BOARD, _rig_config(model))
    camera = BoardOnlyAtStart(arm, model, truth, BOARD, _rig_config(model))
    with arm, camera, pytest.raises(DegeneratePoseSetError, match=r"0 of 6 frames usable; rejected: 6 no_board"):
        run_calibration(arm, camera, model, board=BOARD, start_q=model.home_q, poses=PoseSetConfig(num_poses=6),
                        detection=DetectionConfig(), capture_dir=tmp_path / "c", settle_s=0.0)
    assert len(load_capture(tmp_path / "c").records) == 6  # every frame saved all the same


def test_operator_can_abort(model, tmp_path):
    with pytest.raises(CalibrationError, match="aborted by the operator"):
        _run(model, _rig_config(model), tmp_path / "c", confirm=lambda message: False)


def test_start_frame_rejection_names_the_reason(model, tmp_path):
    # The board is in view, but min_corners asks for more corners than the board has.
    arm, camera, _truth = make_mock_rig(model, BOARD, _rig_config(model))
    with arm, camera, pytest.raises(BoardNotVisibleError, match=FrameStatus.TOO_FEW_CORNERS.value):
        run_calibration(arm, camera, model, board=BOARD, start_q=model.home_q, poses=PoseSetConfig(),
                        detection=DetectionConfig(min_corners=BOARD.num_corners + 1), capture_dir=tmp_path / "c",
                        settle_s=0.0)
