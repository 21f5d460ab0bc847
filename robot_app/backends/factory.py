"""Build devices from the app config; vendor SDKs are imported only inside their own branch.

``backend: real`` builds the devices named in the config (the table of kinds, types and config
classes is in ``robot_app.backends.registry``); ``backend: mock`` builds MockRobot, MockCamera and
MockGripper around one simulated world instead.  The robot's speed factor and the mock world's
table frame are the cell's (``model.cell``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from robot_app.app_config import AppConfig
from robot_app.backends.base import Camera, Gripper, Robot
from robot_app.backends.registry import parse_backend, parse_mock
from robot_app.kinematics import RobotModel
from robot_app.safety import check_speed_factor

__all__ = ["Devices", "make_devices"]


@dataclass
class Devices:
    """The three devices of one set-up (not yet connected) and, for the mock, the world oracle."""

    robot: Robot
    camera: Camera
    gripper: Gripper
    count_objects: Callable[[], int] | None = None
    mock_world: object | None = None


def make_devices(cfg: AppConfig, model: RobotModel, *, seed: int | None = None) -> Devices:
    """Devices for ``cfg.backend`` (``seed`` overrides the mock world's seed); the speed factor and
    the table frame are the cell's (``model.cell``)."""
    check_speed_factor(model.cell.speed_factor_percent, cfg.safety)  # before anything connects
    if cfg.backend == "mock":
        from robot_app.backends.mock import make_mock_devices

        mock = parse_mock(cfg.mock)
        if seed is not None:
            mock = dataclasses.replace(mock, seed=seed)
        shared, robot, camera, gripper = make_mock_devices(mock, model, base_dir=cfg.base_dir)
        return Devices(robot, camera, gripper, count_objects=shared.count_objects, mock_world=shared)
    robot_cfg = dataclasses.replace(parse_backend("robot", cfg.robot),
                                    speed_factor_percent=model.cell.speed_factor_percent)
    camera_cfg = parse_backend("camera", cfg.camera)
    gripper_cfg = parse_backend("gripper", cfg.gripper)
    # BACKENDS has one robot and one camera type today; the grippers ride on the Dobot's tool port.
    from robot_app.backends.dobot import DobotAG95Gripper, DobotCR5Robot, DobotDigitalGripper
    from robot_app.backends.realsense import RealSenseCamera

    robot = DobotCR5Robot(robot_cfg)
    gripper_cls = DobotAG95Gripper if cfg.gripper.type == "ag95" else DobotDigitalGripper
    return Devices(robot, RealSenseCamera(camera_cfg), gripper_cls(robot, gripper_cfg))
