"""Planning: every sample of every trajectory within the limits, at 8 ms and 30 ms; grasp plans and failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import ruckig

from estimator.geometry import make_transform, rot_z, rotation_angle, viewpoint_to_rotation
from robot_app.kinematics import RobotModel
from robot_app.planning import (
    GraspPlan,
    PlanFailure,
    PlanStatus,
    check_limits,
    gripper_box_tcp,
    min_joint_move_time_s,
    plan_cartesian_line,
    plan_grasp,
    plan_joint_move,
)
from robot_app.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[2]
PERIODS = [0.008, 0.030]
# Stored qd/qdd must integrate to the sampled q/qd; see LimitReport for the definitions.
VELOCITY_CONSISTENCY = 0.02
ACCELERATION_CONSISTENCY = 0.1


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_config(ROOT / "configs" / "robot" / "cr5.yaml")


@pytest.fixture(scope="module")
def drop_q(model) -> np.ndarray:
    q = model.home_q.copy()
    q[0] -= 1.2
    return q


def top_down_grasp(x: float, y: float, z: float, angle: float = 0.0) -> np.ndarray:
    """GraspNet gripper frame approaching straight down (-z base), turned by ``angle`` about it."""
    R = viewpoint_to_rotation(np.array([[0.0, 0.0, -1.0]]), angle)[0]
    return make_transform(R, [x, y, z])


def assert_within_limits(traj: Trajectory, model: RobotModel) -> None:
    report = check_limits(traj, model)
    assert report.within(), report  # position, velocity, acceleration and jerk
    assert report.velocity_consistency <= VELOCITY_CONSISTENCY, report
    assert report.acceleration_consistency <= ACCELERATION_CONSISTENCY, report
    np.testing.assert_array_equal(traj.qd[-1], 0.0)  # ends at rest


# --- check_limits -----------------------------------------------------------------------------
def test_check_limits_measures_stored_and_finite_difference_values(model):
    dt = 0.01
    t = np.arange(101)[:, None] * dt
    v = 0.5 * model.max_velocity  # a constant-velocity ramp at half speed
    q = model.home_q + t * v
    good = Trajectory(dt, q, np.broadcast_to(v, q.shape).copy(), np.zeros_like(q))
    report = check_limits(good, model)
    assert report.velocity == pytest.approx(0.5)
    assert report.acceleration < 1e-9 and report.velocity_consistency < 1e-9
    # stored velocities hide the motion: the finite differences still show it
    hidden = Trajectory(dt, q, np.zeros_like(q), np.zeros_like(q))
    assert check_limits(hidden, model).velocity == pytest.approx(0.5)
    assert check_limits(hidden, model).velocity_consistency == pytest.approx(0.5)
    fast = Trajectory(dt, model.home_q + 3 * t * v, np.zeros_like(q), np.zeros_like(q))
    assert check_limits(fast, model).velocity == pytest.approx(1.5)
    assert not check_limits(fast, model).within()
    # one position sample past the upper limit of joint 3
    q_out = q.copy()
    q_out[50, 2] = model.upper_limits[2] + 0.1
    assert check_limits(Trajectory(dt, q_out, good.qd, good.qdd), model).position > 1.0
    # a single acceleration spike
    qdd = np.zeros_like(q)
    qdd[10, 4] = 2 * model.max_acceleration[4]
    spiky = check_limits(Trajectory(dt, q, good.qd, qdd), model)
    assert spiky.acceleration == pytest.approx(2.0)
    assert spiky.jerk > 1.0 and not spiky.within(jerk=False)


# --- joint moves ------------------------------------------------------------------------------
@pytest.mark.parametrize("period", PERIODS)
def test_joint_moves_are_exact_time_optimal_and_within_all_limits(model, period):
    rng = np.random.default_rng(10)
    for _ in range(10):
        q0, q1 = rng.uniform(model.lower_limits, model.upper_limits, size=(2, 6))
        traj = plan_joint_move(q0, q1, model, period)
        assert traj.period_s == period
        np.testing.assert_allclose(traj.q[0], q0, atol=1e-12)
        np.testing.assert_array_equal(traj.q[-1], q1)
        np.testing.assert_array_equal(traj.qdd[-1], 0.0)
        assert_within_limits(traj, model)
        # time-optimal up to rounding to whole periods
        bound = min_joint_move_time_s(q0, q1, model)
        assert bound - 1e-9 <= traj.duration_s <= bound + period + 1e-9


def test_min_joint_move_time_matches_closed_forms(model):
    # limits 1.5 rad/s, 4 rad/s^2, 40 rad/s^3 on every joint (configs/robot/cr5.yaml)
    q0 = model.home_q
    cases = {
        3.0: 3.0 / 1.5 + 1.5 / 4 + 4 / 40,  # cruises at v
        0.5: 2 * (2 * (np.sqrt(0.01 + 0.5) - 0.1) / 4 + 0.1),  # reaches a, not v
        0.001: 4 * (0.001 / 80) ** (1 / 3),  # pure jerk phases
    }
    for d, expected in cases.items():
        q1 = q0.copy()
        q1[5] += d
        assert min_joint_move_time_s(q0, q1, model) == pytest.approx(expected, rel=1e-12)
        # and ruckig agrees for the single joint
        otg, inp, out = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
        inp.current_position, inp.target_position = [0.0], [d]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.5], [4.0], [40.0]
        otg.calculate(inp, out)
        assert out.duration == pytest.approx(expected, rel=1e-9)


def test_joint_move_to_itself_is_one_sample(model):
    traj = plan_joint_move(model.home_q, model.home_q, model, 0.008)
    assert len(traj) == 1 and traj.duration_s == 0.0


def test_joint_move_rejects_configurations_outside_the_limits(model):
    q = model.home_q.copy()
    q[2] = 3.0
    with pytest.raises(ValueError, match=r"q_to\[2\]"):
        plan_joint_move(model.home_q, q, model, 0.008)


# --- Cartesian lines --------------------------------------------------------------------------
def distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (N,) of points p (N, 3) to segment a-b and their fractions along it."""
    ab = b - a
    s = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1), s


@pytest.mark.parametrize("period", PERIODS)
def test_cartesian_line_follows_a_straight_line_within_limits(model, period):
    T0 = model.fk(model.home_q, "tcp")
    T1 = T0 @ make_transform(rot_z(0.3), [0.0, 0.0, 0.0])
    T1[:3, 3] += [0.08, -0.1, -0.12]
    traj = plan_cartesian_line(model.home_q, T1, model, period)
    assert isinstance(traj, Trajectory)
    assert_within_limits(traj, model)
    T = np.array([model.fk(q, "tcp") for q in traj.q])
    np.testing.assert_allclose(T[-1], T1, atol=1e-4)
    dist, s = distance_to_segment(T[:, :3, 3], T0[:3, 3], T1[:3, 3])
    assert dist.max() < 2e-4
    # orientation follows the slerp at the same fraction of the line
    expected = T0[:3, :3] @ np.array([rot_z(0.3 * si) for si in s])
    assert rotation_angle(T[:, :3, :3], expected).max() < np.radians(0.5)
    assert np.all(np.diff(s) >= -1e-6)  # never goes back


def test_cartesian_line_to_an_unreachable_point_fails_with_ik(model):
    T1 = model.fk(model.home_q, "tcp")
    T1[:3, 3] = [1.3, 0.0, 0.3]
    failure = plan_cartesian_line(model.home_q, T1, model, 0.008)
    assert isinstance(failure, PlanFailure) and failure.status is PlanStatus.IK_FAILED
    assert "unreachable" in failure.reason


def test_cartesian_line_refuses_joint_jumps(model):
    T1 = model.fk(model.home_q, "tcp")
    T1[2, 3] -= 0.05
    assert isinstance(plan_cartesian_line(model.home_q, T1, model, 0.008), Trajectory)
    failure = plan_cartesian_line(model.home_q, T1, model, 0.008, max_joint_step_rad=1e-3)
    assert isinstance(failure, PlanFailure) and failure.status is PlanStatus.IK_FAILED
    assert "joint jump" in failure.reason


def test_cartesian_line_through_the_wrist_singularity_is_refused(model):
    # the flange z passes through the joint-5 singularity (q5 = 0) when the line crosses it
    q = np.array([0.0, 0.3, -1.6, 0.0, 0.05, 0.0])
    q_other = q.copy()
    q_other[4] = -0.3
    T1 = model.fk(q_other, "tcp")
    failure = plan_cartesian_line(q, T1, model, 0.008)
    assert isinstance(failure, PlanFailure) and failure.status is PlanStatus.IK_FAILED


# --- grasp plans ------------------------------------------------------------------------------
@pytest.mark.parametrize("period", PERIODS)
def test_top_down_grasp_plan(model, drop_q, period):
    T_grasp = top_down_grasp(0.45, 0.05, 0.05, angle=0.4)
    plan = plan_grasp(model, model.home_q, T_grasp, drop_q=drop_q, period_s=period)
    assert isinstance(plan, GraspPlan), plan
    assert plan.status is PlanStatus.OK
    for traj in plan.segments.values():
        assert traj.period_s == period
        assert_within_limits(traj, model)
    # segments join and visit the key configurations
    whole = Trajectory.concatenate(list(plan.segments.values()))
    assert whole.duration_s == pytest.approx(plan.duration_s)
    np.testing.assert_allclose(plan.pregrasp.q[0], model.home_q, atol=1e-12)
    np.testing.assert_array_equal(plan.pregrasp.q[-1], plan.q_pregrasp)
    np.testing.assert_array_equal(plan.approach.q[-1], plan.q_grasp)
    np.testing.assert_array_equal(plan.lift.q[-1], plan.q_lift)
    np.testing.assert_array_equal(plan.place.q[-1], drop_q)
    # TCP poses: the grasp (or its symmetric twin), 0.1 m back along the approach, 0.15 m up
    T_tcp = model.grasp_to_tcp(T_grasp)
    turned = rotation_angle(plan.T_base_tcp[:3, :3], T_tcp[:3, :3])
    assert turned < 1e-9 or abs(turned - np.pi) < 1e-9
    T_at_grasp = model.fk(plan.q_grasp, "tcp")
    np.testing.assert_allclose(T_at_grasp[:3, 3], [0.45, 0.05, 0.05], atol=1e-4)
    np.testing.assert_allclose(T_at_grasp[:3, 2], [0.0, 0.0, -1.0], atol=1e-4)  # z points down
    np.testing.assert_allclose(model.fk(plan.q_pregrasp, "tcp")[:3, 3], [0.45, 0.05, 0.15], atol=1e-4)
    np.testing.assert_allclose(model.fk(plan.q_lift, "tcp")[:3, 3], [0.45, 0.05, 0.20], atol=1e-4)
    # nothing goes below the table on any sample
    for traj in plan.segments.values():
        for q in traj.q[::3]:
            assert model.fk(q, "tcp")[2, 3] > model.table_z_m
            assert min(model.fk(q, link)[2, 3] for link in ["Link2", "Link3", "Link4", "Link5", "Link6"]) > 0.0


def test_random_tilted_grasps_plan_within_limits(model, drop_q):
    rng = np.random.default_rng(11)
    for i in range(8):
        tilt, azimuth = rng.uniform(0.0, np.radians(20)), rng.uniform(0, 2 * np.pi)
        approach = [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)]
        R = viewpoint_to_rotation(np.array([approach]), rng.uniform(0, np.pi))[0]
        T = make_transform(R, [rng.uniform(0.3, 0.6), rng.uniform(-0.2, 0.2), 0.05])
        plan = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=PERIODS[i % 2])
        assert isinstance(plan, GraspPlan), plan
        for traj in plan.segments.values():
            assert_within_limits(traj, model)


def test_symmetric_twin_shortens_the_wrist_turn(model, drop_q):
    # a grasp turned so that the direct TCP needs a large joint-6 rotation from home
    T = top_down_grasp(0.45, 0.0, 0.05, angle=np.pi / 2 + 0.3)
    direct = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=0.008, symmetric=False)
    best = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=0.008)
    assert isinstance(direct, GraspPlan) and isinstance(best, GraspPlan)
    assert best.pregrasp.duration_s < direct.pregrasp.duration_s
    assert abs(best.q_pregrasp[5] - model.home_q[5]) <= np.pi / 2 + 0.1


def test_unreachable_grasp_is_ik_failed(model, drop_q):
    result = plan_grasp(model, model.home_q, top_down_grasp(1.2, 0.0, 0.05), drop_q=drop_q, period_s=0.008)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.IK_FAILED


def test_grasp_under_the_table_is_a_collision(model, drop_q):
    result = plan_grasp(model, model.home_q, top_down_grasp(0.45, 0.0, -0.03), drop_q=drop_q, period_s=0.008)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.COLLISION
    # the TCP sits at the fingertips: a grasp 1 cm above the table is fine
    ok = plan_grasp(model, model.home_q, top_down_grasp(0.45, 0.0, 0.01), drop_q=drop_q, period_s=0.008)
    assert isinstance(ok, GraspPlan), ok


def test_grasp_tilted_into_the_table_is_a_collision(model, drop_q):
    # approaching almost horizontally 1 cm above the table: the gripper box dips below it
    R = viewpoint_to_rotation(np.array([[1.0, 0.0, -0.05]]), np.pi / 2)[0]
    result = plan_grasp(model, model.home_q, make_transform(R, [0.5, 0.0, 0.012]), drop_q=drop_q, period_s=0.008)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.COLLISION


def test_moves_that_dip_below_the_table_are_a_collision(model, drop_q):
    # a drop configuration with the TCP 10 cm under the table: the place move ends below it
    low = model.ik(model.grasp_to_tcp(top_down_grasp(0.5, 0.3, -0.1)), model.home_q)
    assert low.success and model.fk(low.q, "tcp")[2, 3] < -0.09
    result = plan_grasp(model, model.home_q, top_down_grasp(0.45, 0.0, 0.05), drop_q=low.q, period_s=0.008)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.COLLISION
    assert result.reason.startswith("place:")


def test_scene_points_in_the_approach_sweep_are_a_collision(model, drop_q):
    T = top_down_grasp(0.45, 0.0, 0.05)  # closing along base y (angle 0)
    lo, hi = gripper_box_tcp(model)
    half_open = 0.5 * model.gripper.max_width_m
    finger_y = half_open + 0.5 * model.gripper.finger_width_m
    between = np.array([[0.45, 0.0, 0.06], [0.45, 0.01, 0.09]])  # the object, between the fingers
    plan = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=0.008, scene_points_base=between)
    assert isinstance(plan, GraspPlan), plan
    # a neighbour right where a finger comes down, 5 cm above the grasp
    neighbour = np.array([[0.45, finger_y, 0.10]])
    result = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=0.008, scene_points_base=neighbour,
                        symmetric=False)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.COLLISION
    # an object taller than the fingers: the palm comes down on it
    tall = np.array([[0.45, 0.0, 0.05 + model.gripper.finger_length_m + 0.01]])
    result = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=0.008, scene_points_base=tall)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.COLLISION
    # the box spans the open fingers across and palm + fingers along the approach (TCP z)
    assert hi[1] - lo[1] == pytest.approx(2 * (half_open + model.gripper.finger_width_m))
    assert hi[2] == pytest.approx(0.0) and lo[2] == pytest.approx(
        -model.gripper.finger_length_m - model.gripper.palm_thickness_m)


def test_start_outside_the_limits_is_limits(model, drop_q):
    q = model.home_q.copy()
    q[2] = -2.9
    result = plan_grasp(model, q, top_down_grasp(0.45, 0.0, 0.05), drop_q=drop_q, period_s=0.008)
    assert isinstance(result, PlanFailure) and result.status is PlanStatus.LIMITS
    assert "q_start[2]" in result.reason


def test_malformed_input_raises(model, drop_q):
    with pytest.raises(ValueError, match="T_base_grasp"):
        plan_grasp(model, model.home_q, np.eye(3), drop_q=drop_q)
    with pytest.raises(ValueError, match="drop_q"):
        plan_grasp(model, model.home_q, np.eye(4), drop_q=drop_q[:5])
