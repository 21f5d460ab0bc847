"""One description of the cell: the table moved in the cell YAML alone moves planning, safety,
segmentation and the mock world with it; backend sections may not restate cell facts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from estimator.cell import Box, load_cell
from estimator.config import ConfigError
from estimator.geometry import make_transform, viewpoint_to_rotation
from robot_app.app_config import SafetyConfig, load_app_config
from robot_app.kinematics import RobotModel
from robot_app.planning import PlanFailure, PlanStatus, plan_grasp
from robot_app.runlog import read_events
from robot_app.safety import SafetyLayer
from robot_app.session import open_session
from sim.scenes import SceneConfig
from tests.robot_app.app_helpers import (
    CELL,
    REPO,
    ROBOT,
    TopObjectEstimator,
    app_config,
    cube_scene,
    demo_data,
    robot_with_cell,
)

RAISE_M = 0.04  # the table moved up by 4 cm, in the cell YAML only


def _top_down_grasp(z_m: float) -> np.ndarray:
    """A top-down grasp at the workspace centre, its centre at base height ``z_m``."""
    R = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])[0]
    return make_transform(R, [0.45, 0.0, z_m])


def test_moving_the_table_in_the_cell_file_moves_planning_safety_segmentation_and_the_mock(tmp_path):
    lab = RobotModel.from_config(ROBOT)
    raised = RobotModel.from_config(robot_with_cell(tmp_path, table_origin_base_m=[0.45, 0.0, RAISE_M]))
    # Planning: a grasp 3 cm above the lab table is fine there, and under the raised table's plane.
    grasp = _top_down_grasp(0.03)
    ok = plan_grasp(lab, lab.home_q, grasp, drop_q=lab.home_q)
    below = plan_grasp(raised, raised.home_q, grasp, drop_q=raised.home_q)
    assert not isinstance(ok, PlanFailure) or ok.status is not PlanStatus.COLLISION
    assert isinstance(below, PlanFailure) and below.status is PlanStatus.COLLISION and "below the table" in below.reason
    # Safety: the lowest TCP sample follows the plane.
    assert SafetyLayer(lab, SafetyConfig()).tcp_box.min_m[2] == pytest.approx(0.002)
    assert SafetyLayer(raised, SafetyConfig()).tcp_box.min_m[2] == pytest.approx(RAISE_M + 0.002)

    # The whole app on the raised table: the mock's table, the observation poses, the crop box and
    # the object/table split all follow, so the cube is seen, picked, and the table found clear
    # (were segmentation still at z = 0, the raised table would count as an object forever).
    demo = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    cfg = dataclasses.replace(demo, robot_config=tmp_path / "robot.yaml")
    with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator()) as session:
        summary = session.run()
        world = session.devices.mock_world
    assert (summary.successes, summary.objects_left, summary.stop_reason) == (1, 0, "WORKSPACE_EMPTY")
    assert world.T_base_table[2, 3] == pytest.approx(RAISE_M)
    crop = next(e["crop_box_base_m"] for e in read_events(tmp_path / "run" / "events.jsonl")
                if e["kind"] == "observation_poses")
    assert crop[0][2] == pytest.approx(RAISE_M - cfg.segmentation.crop_below_m)
    assert crop[1][2] == pytest.approx(RAISE_M + load_cell(CELL).workspace_height_m)
    # Synthetic scenes (datagen, the mock) lie in the table frame and cover the cell's workspace.
    assert SceneConfig().workspace_size_m == load_cell(CELL).workspace_size_m


def test_backend_sections_may_not_restate_cell_facts(tmp_path):
    lab = yaml.safe_load((REPO / "configs" / "app" / "cr5_d435.yaml").read_text())
    lab["robot_config"] = str(ROBOT)
    lab["camera"]["config_file"] = str(REPO / "configs" / "camera" / "d435.yaml")
    lab["robot"]["settings"]["speed_factor_percent"] = 30
    (tmp_path / "lab.yaml").write_text(yaml.safe_dump(lab))
    with pytest.raises(ConfigError, match="state it once, in the cell YAML") as info:
        load_app_config(tmp_path / "lab.yaml")
    assert info.value.key == "robot.settings.speed_factor_percent"
    demo = demo_data()
    demo["mock"]["scene"]["workspace_size_m"] = [0.5, 0.5]
    (tmp_path / "demo.yaml").write_text(yaml.safe_dump(demo))
    with pytest.raises(ConfigError, match="state it once") as info:
        load_app_config(tmp_path / "demo.yaml")
    assert info.value.key == "mock.scene.workspace_size_m"


@pytest.mark.parametrize(("changes", "key"), [
    ({"table_origin_base_m": [0.45, ".nan", 0.0]}, "table_origin_base_m"),
    ({"controller_period_s": 0.5}, "controller_period_s"),
    ({"speed_factor_percent": 0}, "speed_factor_percent"),
    ({"table_height_m": 0.0}, "table_height_m"),
])
def test_a_bad_cell_file_names_the_file_and_the_key(tmp_path, changes, key):
    robot = robot_with_cell(tmp_path, **changes)
    text = (tmp_path / "cell.yaml").read_text().replace("'.nan'", ".nan")
    (tmp_path / "cell.yaml").write_text(text)
    with pytest.raises(ConfigError) as info:
        RobotModel.from_config(robot)
    assert str(tmp_path / "cell.yaml") in str(info.value)
    assert info.value.key.startswith(key)


def test_box_bounds_are_inclusive_and_frames_move_points():
    box = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    np.testing.assert_array_equal(box.contains([[0, 0, 0], [1, 2, 3], [1.0001, 1, 1], [0.5, -1e-9, 1]]),
                                  [True, True, False, False])
    T_box_points = make_transform(np.eye(3), [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(box.contains([[0.6, 1.6, 2.6], [-0.6, 0, 0]], T_box_points), [False, False])
    np.testing.assert_array_equal(box.contains([[0.4, 1.4, 2.4]], T_box_points), [True])
    grown = box.grown(xy_m=0.1, below_m=0.2, above_m=0.3)
    assert grown.min_m == pytest.approx((-0.1, -0.1, -0.2)) and grown.max_m == pytest.approx((1.1, 2.1, 3.3))
    with pytest.raises(ConfigError, match="must exceed min_m"):
        Box((0.0, 0.0, 0.0), (1.0, 0.0, 1.0))
