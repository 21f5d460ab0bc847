"""The safety layer (the one motion choke point) and the mock robot/camera/gripper on the synthetic world."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator.geometry import invert, rot_x, rotation_angle, viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.app_config import SafetyConfig
from robot_app.backends.base import CameraTimeout, RobotAlarm, RobotCommandError
from robot_app.backends.factory import make_devices
from robot_app.backends.mock import MockConfig, MockFault, make_mock_devices
from robot_app.kinematics import RobotModel
from robot_app.planning import GraspPlan, plan_grasp, plan_joint_move
from robot_app.safety import GuardedRobot, SafetyLayer, SafetyViolation, check_speed_factor
from robot_app.selection import execution_pose
from robot_app.trajectory import Trajectory
from sim.objects import ObjectLibrary
from sim.scenes import SceneConfig, generate_scene
from tests.robot_app.app_helpers import CUBE_HALF_M, CUBE_ID, REPO, app_config, cube_scene

T_BASE_TABLE = RobotModel.from_config(REPO / "configs" / "robot" / "cr5.yaml").cell.T_base_table


@pytest.fixture(scope="module")
def model():
    return RobotModel.from_config(REPO / "configs" / "robot" / "cr5.yaml")


@pytest.fixture
def mock(model, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), depth_noise=None, mount_error_m=0.0,
                     mount_error_deg=0.0)
    shared, robot, camera, gripper = make_mock_devices(cfg, model)
    with robot, camera, gripper:
        yield shared, robot, camera, gripper


def scaled(traj: Trajectory, factor: float) -> Trajectory:
    """The same path run ``factor`` times faster (velocities x factor, accelerations x factor^2)."""
    return Trajectory(traj.period_s, traj.q[::1], traj.qd * factor, traj.qdd * factor**2)


def test_safety_passes_planned_motion_and_refuses_each_kind_of_violation(model):
    safety = SafetyLayer(model, SafetyConfig())
    q0 = model.home_q
    q1 = q0 + np.array([0.3, -0.2, 0.2, 0.1, 0.0, 0.4])
    traj = plan_joint_move(q0, q1, model, 0.008)
    assert safety.violations(traj, q0) == []
    assert any("velocity" in p for p in safety.violations(scaled(traj, 1.5)))
    fast = Trajectory(traj.period_s, traj.q[::3], traj.qd[::3], traj.qdd[::3])  # positions jump 3x per period
    assert any("velocity" in p for p in safety.violations(fast))
    assert any("starts" in p for p in safety.violations(traj, q0 + 0.05))
    tight = SafetyLayer(model, SafetyConfig(limit_margin=0.5))
    assert any("allowed 0.5" in p for p in tight.violations(traj))
    # A move that takes the TCP into the table.
    T_low = model.fk(q0, "tcp")
    T_low[2, 3] = -0.05
    ik = model.ik(T_low, q0)
    assert ik.success
    into_table = plan_joint_move(q0, ik.q, model, 0.008)
    assert any("TCP leaves the safety box" in p for p in safety.violations(into_table))
    with pytest.raises(SafetyViolation, match="motion refused"):
        safety.check(into_table)
    with pytest.raises(SafetyViolation, match="speed factor 80"):
        check_speed_factor(80, SafetyConfig())


def test_guarded_robot_never_forwards_a_refused_motion(model, mock):
    shared, robot, _, _ = mock
    guarded = GuardedRobot(robot, SafetyLayer(model, SafetyConfig()))
    traj = plan_joint_move(model.home_q, model.home_q + 0.3, model, 0.008)
    with pytest.raises(SafetyViolation):
        guarded.execute(scaled(traj, 2.0))
    assert shared.executed == [] and np.allclose(robot.joint_positions(), model.home_q)
    guarded.execute(traj)
    assert len(shared.executed) == 1 and np.allclose(robot.joint_positions(), traj.q[-1])


def test_mock_robot_rejects_what_a_controller_would(model, mock):
    shared, robot, _, _ = mock
    traj = plan_joint_move(model.home_q, model.home_q + 0.2, model, 0.008)
    with pytest.raises(RobotCommandError, match="limits"):
        robot.execute(scaled(traj, 3.0))
    with pytest.raises(RobotCommandError, match="starts"):
        robot.execute(plan_joint_move(model.home_q + 0.1, model.home_q + 0.2, model, 0.008))
    assert shared.executed == []


def test_mock_faults_stop_the_arm_part_way_and_block_further_motion(model, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), depth_noise=None,
                     faults=[MockFault("alarm", at_call=2, at_fraction=0.5), MockFault("camera_timeout", at_call=1)])
    shared, robot, camera, _ = make_mock_devices(cfg, model)
    with robot, camera:
        with pytest.raises(CameraTimeout):
            camera.read()
        camera.read()  # only the first read was injected
        a = plan_joint_move(model.home_q, model.home_q + 0.2, model, 0.008)
        robot.execute(a)
        b = plan_joint_move(a.q[-1], a.q[-1] - 0.4, model, 0.008)
        with pytest.raises(RobotAlarm):
            robot.execute(b)
        assert np.allclose(robot.joint_positions(), b.q[round(0.5 * (len(b) - 1))], atol=1e-9)
        assert robot.state().error
        with pytest.raises(RobotAlarm):
            robot.execute(plan_joint_move(robot.joint_positions(), model.home_q, model, 0.008))
        robot.clear_errors()
        robot.execute(plan_joint_move(robot.joint_positions(), model.home_q, model, 0.008))


def test_mock_camera_sees_the_table_where_kinematics_says(model, mock):
    shared, robot, camera, _ = mock
    frame = camera.read()
    assert frame.color.shape == (480, 640, 3) and frame.depth_m.dtype == np.float32
    K = frame.intrinsics.K
    # A table pixel away from the cube: its depth is the camera's distance to the plane z = 0 along that ray.
    T_table_cam = shared.T_table_camera()
    v, u = 470, 10
    ray_cam = np.linalg.solve(K, [u, v, 1.0])
    ray_table = T_table_cam[:3, :3] @ ray_cam
    z_expected = -T_table_cam[2, 3] / ray_table[2]  # ray parameter where it meets z = 0, with ray_cam z = 1
    assert frame.depth_m[v, u] == pytest.approx(z_expected, abs=2e-4)


def test_mock_camera_mount_differs_from_the_configured_one_by_the_configured_error(model, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), mount_error_m=0.002, mount_error_deg=0.5)
    shared, *_ = make_mock_devices(cfg, model)
    error = invert(model.T_flange_camera) @ shared.T_flange_camera_true
    assert np.rad2deg(rotation_angle(error[:3, :3], np.eye(3))) == pytest.approx(0.5, abs=1e-9)
    assert np.linalg.norm(error[:3, 3]) == pytest.approx(0.002, abs=1e-9)


def pick_plan(model, shared, q_start, object_id=CUBE_ID, half_height_m=CUBE_HALF_M) -> GraspPlan:
    """A hand-computed top-down grasp across two faces of an upright cube, 1.5 cm below its top,
    closing along the cube's own x axis."""
    T_table_cube = shared.world.pose(object_id)
    top = T_BASE_TABLE @ T_table_cube @ np.array([0.0, 0.0, half_height_m - 0.015, 1.0])
    x_cube = (T_BASE_TABLE @ T_table_cube)[:3, 0]
    yaw = np.arctan2(x_cube[1], x_cube[0])
    # Approach down; viewpoint_to_rotation's closing axis is base y, turned by the in-plane angle.
    R = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])[0] @ rot_x(-yaw + np.pi / 2)
    assert abs(abs(R[:, 1] @ x_cube) - 1.0) < 1e-9
    grasp = GraspSet.create(score=[1.0], width=0.07, rotation=R[None], translation=top[None, :3], depth=0.01)
    plan = plan_grasp(model, q_start, execution_pose(grasp, 0), drop_q=np.array([-1.2, 0.1, -1.8, -1.0, 1.5708, 0]),
                      period_s=0.008, open_width_m=0.07)
    assert isinstance(plan, GraspPlan), plan
    return plan


def test_full_pick_of_one_object_through_mock_robot_and_gripper(model, mock):
    shared, robot, _, gripper = mock
    plan = pick_plan(model, shared, robot.joint_positions())
    z0 = shared.world.pose(CUBE_ID)[2, 3]
    robot.execute(plan.pregrasp)
    gripper.open(0.07)
    robot.execute(plan.approach)
    result = gripper.close()
    assert result.object_detected and result.width_m == pytest.approx(0.05, abs=1e-3)
    robot.execute(plan.lift)
    assert shared.world.pose(CUBE_ID)[2, 3] == pytest.approx(z0 + 0.15, abs=1e-3)  # it moved with the TCP
    robot.execute(plan.place)
    gripper.open()
    assert shared.world.object_ids == () and shared.removed == [CUBE_ID]


def test_the_analytic_verdict_holds_a_grasp_across_the_cube_and_nothing_else(mock):
    """``MockWorld.analytic_grasp`` (what ``MockGripper.close`` decides by) on pick_plan's grasp."""
    shared = mock[0]
    z0 = shared.world.pose(CUBE_ID)[2, 3]
    T_table_cube = shared.world.pose(CUBE_ID)
    R = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])[0]
    yaw = np.arctan2(T_table_cube[1, 0], T_table_cube[0, 0])
    R = R @ rot_x(-yaw + np.pi / 2)
    tip = T_table_cube[:3, 3] + np.array([0.0, 0.0, CUBE_HALF_M - 0.015 - 0.01])  # 1 cm finger depth past the line
    T_table_tip = np.eye(4)
    T_table_tip[:3, :3], T_table_tip[:3, 3] = R, tip
    holds, result = shared.analytic_grasp(T_table_tip, 0.07)
    assert holds and result.object_id[0] == CUBE_ID and result.contact_width[0] == pytest.approx(0.05, abs=1e-3)
    assert not shared.analytic_grasp(T_table_tip, 0.04)[0]  # opened narrower than the 5 cm cube: collides
    beside = T_table_tip.copy()
    beside[:3, 3] += 0.12 * R[:, 1]
    assert not shared.analytic_grasp(beside, 0.07)[0]  # nothing between the fingers
    assert shared.world.pose(CUBE_ID)[2, 3] == z0  # a verdict moves nothing
    # the batched verdict: one call, one opening per grasp, the same answers
    holds, batch = shared.analytic_grasps(np.stack([T_table_tip, T_table_tip, beside]), np.array([0.07, 0.04, 0.07]))
    assert holds.tolist() == [True, False, False]
    assert batch.object_id[0] == CUBE_ID and batch.contact_width[0] == pytest.approx(result.contact_width[0])


def test_a_slippery_world_or_a_missed_object_leaves_it_in_place(model, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), depth_noise=None, friction_mu=0.05)
    shared, robot, _, gripper = make_mock_devices(cfg, model)
    with robot, gripper:
        plan = pick_plan(model, shared, robot.joint_positions())
        before = shared.world.pose(CUBE_ID)
        for traj in (plan.pregrasp, plan.approach):
            robot.execute(traj)
        assert not gripper.close().object_detected  # mu 0.1 needed, 0.05 available
        robot.execute(plan.lift)
        np.testing.assert_allclose(shared.world.pose(CUBE_ID), before)


def test_mock_world_is_reproducible_and_the_factory_builds_it(model, tmp_path):
    cfg = app_config(tmp_path, noise=True, mount_error=True)
    frames = []
    for _ in range(2):
        devices = make_devices(cfg, model, seed=7)
        with devices.camera:
            frames.append(devices.camera.read().depth_m)
        assert devices.count_objects() == 5
    np.testing.assert_array_equal(frames[0], frames[1])
    other = make_devices(dataclasses.replace(cfg), model, seed=8)
    assert other.mock_world.world.object_ids != make_devices(cfg, model, seed=7).mock_world.world.object_ids


def test_pick_from_a_seeded_scene_with_a_hand_computed_grasp(model, tmp_path):
    library = ObjectLibrary()
    scene = generate_scene(library, SceneConfig(num_objects=3), seed=11, object_ids=[CUBE_ID, 103, 105])
    assert CUBE_ID in scene.object_ids.tolist()
    scene.save(tmp_path / "seeded.json")
    cfg = MockConfig(scene_file=str(tmp_path / "seeded.json"), depth_noise=None, mount_error_m=0.0,
                     mount_error_deg=0.0)
    shared, robot, _, gripper = make_mock_devices(cfg, model, library=library)
    with robot, gripper:
        plan = pick_plan(model, shared, robot.joint_positions())
        robot.execute(plan.pregrasp)
        gripper.open(0.07)
        robot.execute(plan.approach)
        assert gripper.close().object_detected
        for traj in (plan.lift, plan.place):
            robot.execute(traj)
        gripper.open()
    assert shared.removed == [CUBE_ID] and sorted(shared.world.object_ids) == [103, 105]
