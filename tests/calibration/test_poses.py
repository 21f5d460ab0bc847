"""calibration.poses: the pose set looks at the board from varied angles; planning keeps only safe poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.poses import PoseSetConfig, RejectReason, generate_camera_poses, plan_pose_sequence
from calibration.solve import check_pose_diversity
from estimator.config import ConfigError
from estimator.geometry import make_transform, rotation_angle
from robot_app.kinematics import RobotModel
from robot_app.planning import check_limits

ROBOT = Path(__file__).resolve().parents[2] / "configs" / "robot" / "cr5.yaml"
TARGET = np.array([0.45, 0.0, 0.0])


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_config(ROBOT)


def _start_view() -> np.ndarray:
    """Camera 0.45 m above TARGET looking straight down (x along base -y)."""
    R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return make_transform(R, TARGET + [0.0, 0.0, 0.45])


def test_poses_look_at_the_target_with_bounded_tilt():
    cfg = PoseSetConfig(num_poses=16, tilt_deg=25.0, min_tilt_fraction=0.5, roll_deg=20.0, shift_m=0.03, seed=3)
    T0 = _start_view()
    poses = generate_camera_poses(T0, TARGET, cfg)
    assert poses.shape == (16, 4, 4)
    np.testing.assert_allclose(poses[0], T0, atol=1e-12)  # already aimed: the start view unchanged
    for T in poses:
        R, eye = T[:3, :3], T[:3, 3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        view = (TARGET - eye) / np.linalg.norm(TARGET - eye)
        assert view @ R[:, 2] == pytest.approx(1.0, abs=1e-12)  # optical axis through the target
        # distance: +- shift, plus up to 2 mm from the sideways shift (sqrt(0.48^2 + 2 * 0.03^2) - 0.48)
        assert abs(np.linalg.norm(TARGET - eye) - 0.45) <= 0.03 + 0.002
    # Viewing directions tilt away from the start's by the drawn tilt (12.5-25 deg) give or take the angle of
    # the sideways shift (atan(0.03 sqrt(2) / 0.42) = 5.8 deg).
    tilts = [np.degrees(np.arccos(np.clip((T[:3, 2] @ T0[:3, 2]), -1, 1))) for T in poses[1:]]
    assert max(tilts) <= 25.0 + 5.8 and min(tilts) >= 12.5 - 5.8
    # Between consecutive poses the rotations differ a lot, about axes that are not parallel.
    steps = [np.degrees(rotation_angle(a[:3, :3], b[:3, :3])) for a, b in zip(poses[:-1], poses[1:])]
    assert min(steps) > 5.0
    check_pose_diversity(poses)  # does not raise


def test_pose_set_is_seeded():
    a = generate_camera_poses(_start_view(), TARGET, PoseSetConfig(seed=1))
    b = generate_camera_poses(_start_view(), TARGET, PoseSetConfig(seed=1))
    c = generate_camera_poses(_start_view(), TARGET, PoseSetConfig(seed=2))
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_start_must_face_the_board():
    T = _start_view()
    with pytest.raises(ValueError, match="start from a pose facing the board"):
        generate_camera_poses(T, TARGET + [0.4, 0.0, 0.0], PoseSetConfig())


def test_config_ranges():
    with pytest.raises(ConfigError) as info:
        PoseSetConfig(tilt_deg=60.0)
    assert info.value.key == "tilt_deg"


def test_planned_poses_reach_their_views_within_limits(model):
    q_start = model.home_q
    T0 = model.fk(q_start, "camera")
    target = T0[:3, 3] + 0.45 * T0[:3, 2]
    cfg = PoseSetConfig(num_poses=8, seed=0)
    views = generate_camera_poses(T0, target, cfg)
    plan = plan_pose_sequence(model, q_start, views, cfg, period_s=0.008)
    assert len(plan.poses) + len(plan.rejected) == 8 and len(plan.poses) >= 6
    q_prev = q_start
    for p in plan.poses:
        np.testing.assert_allclose(model.fk(p.q, "camera"), views[p.index], atol=1e-4)
        np.testing.assert_allclose(p.trajectory.q_start, q_prev, atol=1e-9)
        np.testing.assert_allclose(p.trajectory.q_goal, p.q, atol=1e-9)
        assert check_limits(p.trajectory, model).within()
        q_prev = p.q
    assert plan.return_trajectory is not None
    np.testing.assert_allclose(plan.return_trajectory.q_goal, q_start, atol=1e-9)


def test_unreachable_and_unsafe_poses_are_dropped(model):
    q_start = model.home_q
    T0 = model.fk(q_start, "camera")
    far = T0.copy()
    far[:3, 3] += [2.0, 0.0, 0.0]  # 2 m further out than the 0.9 m reach
    views = np.stack([T0, far, T0])
    refuse_second_move = iter([[], ["too close to the fixture"], [], []])
    plan = plan_pose_sequence(model, q_start, views, PoseSetConfig(num_poses=3), period_s=0.008,
                              safety_check=lambda traj: next(refuse_second_move))
    assert [r.reason for r in plan.rejected] == [RejectReason.IK_FAILED, RejectReason.SAFETY]
    assert [r.index for r in plan.rejected] == [1, 2]
    assert "too close to the fixture" in plan.rejected[1].detail
    assert [p.index for p in plan.poses] == [0]
