"""Build devices from the app config; vendor SDKs are imported only inside their own branch.

=========  ==========================================  ===========================================
kind       type                                        config dataclass
=========  ==========================================  ===========================================
robot      ``dobot``                                   ``robot_app.backends.dobot.DobotConfig``
camera     ``realsense``                               ``robot_app.backends.realsense.RealSenseConfig``
gripper    ``ag95`` (tool RS-485 Modbus), ``digital``  ``AG95GripperConfig``, ``DigitalGripperConfig``
=========  ==========================================  ===========================================

``backend: mock`` builds MockRobot, MockCamera and MockGripper around one simulated world instead.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimator.config import ConfigError, from_dict, load_yaml
from estimator.geometry import make_transform
from robot_app.app_config import AppConfig, BackendSpec
from robot_app.backends.base import Camera, Gripper, Robot
from robot_app.backends.mock.config import MockConfig
from robot_app.kinematics import RobotModel
from robot_app.safety import check_speed_factor

__all__ = ["BACKENDS", "Devices", "make_devices", "parse_backend", "parse_mock"]

# kind -> type -> "module:ConfigClass".  Config modules never import vendor SDKs.
BACKENDS: dict[str, dict[str, str]] = {
    "robot": {"dobot": "robot_app.backends.dobot.config:DobotConfig"},
    "camera": {"realsense": "robot_app.backends.realsense.config:RealSenseConfig"},
    "gripper": {"ag95": "robot_app.backends.dobot.config:AG95GripperConfig",
                "digital": "robot_app.backends.dobot.config:DigitalGripperConfig"},
}


@dataclass
class Devices:
    """The three devices of one set-up (not yet connected) and, for the mock, the world oracle."""

    robot: Robot
    camera: Camera
    gripper: Gripper
    count_objects: Callable[[], int] | None = None
    mock_world: object | None = None


def _config_class(module_attr: str) -> type:
    module, name = module_attr.split(":")
    return getattr(importlib.import_module(module), name)


def parse_backend(kind: str, spec: BackendSpec, *, source: str | None = None):
    """Validate ``spec`` against its backend's config dataclass; errors name file and key."""
    types = BACKENDS[kind]
    if spec.type not in types:
        raise ConfigError(f"unknown {kind} type {spec.type!r} (known: {', '.join(types)})", source=source,
                          key=f"{kind}.type")
    cls = _config_class(types[spec.type])
    if spec.config_file is not None:
        return from_dict(cls, load_yaml(spec.config_file) or {}, source=str(spec.config_file))
    return from_dict(cls, spec.settings, source=source, prefix=f"{kind}.settings")


def parse_mock(settings: dict, *, source: str | None = None) -> MockConfig:
    return from_dict(MockConfig, settings, source=source, prefix="mock")


def make_devices(cfg: AppConfig, model: RobotModel, *, seed: int | None = None) -> Devices:
    """Devices for ``cfg.backend`` (``seed`` overrides the mock world's seed)."""
    if cfg.backend == "mock":
        from robot_app.backends.mock import make_mock_devices

        mock = parse_mock(cfg.mock)
        if seed is not None:
            mock = dataclasses.replace(mock, seed=seed)
        T_base_table = make_transform(np.eye(3), cfg.workspace.center_base_m)
        shared, robot, camera, gripper = make_mock_devices(mock, model, T_base_table, cfg.workspace.size_m,
                                                           base_dir=cfg.base_dir)
        return Devices(robot, camera, gripper, count_objects=shared.count_objects, mock_world=shared)
    robot_cfg = parse_backend("robot", cfg.robot)
    camera_cfg = parse_backend("camera", cfg.camera)
    gripper_cfg = parse_backend("gripper", cfg.gripper)
    check_speed_factor(robot_cfg.speed_factor_percent, cfg.safety)  # before anything connects
    # BACKENDS has one robot and one camera type today; the grippers ride on the Dobot's tool port.
    from robot_app.backends.dobot import DobotAG95Gripper, DobotCR5Robot, DobotDigitalGripper
    from robot_app.backends.realsense import RealSenseCamera

    robot = DobotCR5Robot(robot_cfg)
    gripper_cls = DobotAG95Gripper if cfg.gripper.type == "ag95" else DobotDigitalGripper
    return Devices(robot, RealSenseCamera(camera_cfg), gripper_cls(robot, gripper_cfg))
