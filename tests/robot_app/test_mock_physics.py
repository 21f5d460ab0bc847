"""The mock backend with ``mock.physics: mujoco``: the hand follows the arm through a MuJoCo world."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator.config import ConfigError
from estimator.geometry import viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.backends.factory import make_devices
from robot_app.backends.mock import MockConfig, make_mock_devices
from robot_app.backends.mock.physics import tcp_waypoints
from robot_app.backends.registry import parse_mock
from robot_app.kinematics import RobotModel
from robot_app.planning import GraspPlan, plan_grasp
from robot_app.runlog import read_events
from robot_app.selection import execution_pose
from robot_app.session import open_session
from tests.robot_app.app_helpers import CUBE_ID, REPO, TopObjectEstimator, app_config, cube_scene

DROP_Q = np.array([-1.2, 0.1, -1.8, -1.0, 1.5708, 0.0])


@pytest.fixture(scope="module")
def model():
    return RobotModel.from_config(REPO / "configs" / "robot" / "cr5.yaml")


def physics_config(tmp_path, **mock):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    return dataclasses.replace(cfg, mock={**cfg.mock, "physics": "mujoco", **mock})


def raised_pixels(depth_m: np.ndarray, height_m: float = 0.03) -> int:
    """Pixels more than ``height_m`` closer than the table (the median depth of a top-down view)."""
    valid = depth_m[depth_m > 0]
    return int(np.count_nonzero(valid < np.median(valid) - height_m))


def test_the_clutter_run_clears_a_one_cube_table_in_the_physics_world(tmp_path):
    cfg = physics_config(tmp_path)
    with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator()) as session:
        summary = session.run()
        world = session.devices.mock_world
    assert world.physics is not None
    assert summary.final_state == "DONE" and summary.stop_reason == "WORKSPACE_EMPTY"
    assert (summary.objects_at_start, summary.successes, summary.attempts, summary.objects_left) == (1, 1, 1, 0)
    assert world.removed == [CUBE_ID] and world.world.object_ids == () and world.physics.physics.object_ids == ()
    verify = [e for e in read_events(tmp_path / "run" / "events.jsonl") if e["kind"] == "verify"]
    assert verify[0]["held"] and verify[0]["width_after_lift_m"] == pytest.approx(0.05, abs=0.004)
    # The camera renders the physics state: the cube is in the first reference view, gone from the next.
    frames = tmp_path / "run" / "frames"
    assert raised_pixels(np.load(frames / "cycle_000_ref.npz")["depth_m"]) > 1000
    assert raised_pixels(np.load(frames / "cycle_001_ref.npz")["depth_m"]) == 0


def top_down_plan(model, shared, q_start, xyz_table_m, width_m=0.07) -> GraspPlan:
    """A top-down grasp whose fingertip line is at ``xyz_table_m`` (table frame)."""
    T_base_table = model.cell.T_base_table
    centre = T_base_table @ np.array([*xyz_table_m, 1.0])
    R = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])
    grasp = GraspSet.create(score=[1.0], width=width_m, rotation=R, translation=centre[None, :3], depth=0.0)
    plan = plan_grasp(model, q_start, execution_pose(grasp, 0), drop_q=DROP_Q, period_s=0.008, open_width_m=width_m)
    assert isinstance(plan, GraspPlan), plan
    return plan


def test_a_grasp_in_empty_space_is_not_held_and_leaves_the_cube_alone(model, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), depth_noise=None, mount_error_m=0.0,
                     mount_error_deg=0.0, physics="mujoco")
    shared, robot, _, gripper = make_mock_devices(cfg, model)
    before = shared.world.pose(CUBE_ID)
    with robot, gripper:
        plan = top_down_plan(model, shared, robot.joint_positions(), (0.12, 0.0, 0.02))
        gripper.open(0.07)
        robot.execute(plan.pregrasp)
        robot.execute(plan.approach)
        tcp = shared.physics.physics.tcp_pose()[:3, 3]
        # The hand is where the arm is, up to the weld's sag under gravity (g * weld_timeconst_s^2 ~ 4 mm).
        np.testing.assert_allclose(tcp, shared.T_table_tcp()[:3, 3], atol=0.005)
        result = gripper.close()
        assert not result.object_detected and result.width_m < 0.002
        robot.execute(plan.lift)
        assert gripper.width() < 0.002
    np.testing.assert_allclose(shared.world.pose(CUBE_ID)[:3, 3], before[:3, 3], atol=0.002)


def test_waypoints_are_a_few_centimetres_apart_and_end_at_the_goal():
    T = np.tile(np.eye(4), (101, 1, 1))
    T[:, 0, 3] = np.linspace(0.0, 0.1, 101)  # 1 mm per sample
    keep = tcp_waypoints(T, max_step_m=0.0195)
    assert keep.tolist() == [20, 40, 60, 80, 100]
    assert tcp_waypoints(T[:1]).tolist() == []


def test_a_bad_physics_value_or_a_missing_physics_config_is_named(model, tmp_path):
    with pytest.raises(ConfigError) as err:
        parse_mock({"physics": "bullet"})
    assert "mock.physics" in str(err.value) and "\n" not in str(err.value)
    assert parse_mock({}).physics == "none"
    # A relative physics_config resolves against the app config's folder, like scene_file.
    cfg = physics_config(tmp_path, physics_config="nowhere/physics.yaml")
    with pytest.raises(ConfigError, match="cannot read file") as err:
        make_devices(cfg, model)
    assert str(cfg.base_dir / "nowhere" / "physics.yaml") in str(err.value)
