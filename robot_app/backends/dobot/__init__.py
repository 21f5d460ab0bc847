"""Dobot CR5 backend (TCP/IP protocol V3 and V4) and the grippers on its tool flange.

Public API::

    DobotConfig, AG95GripperConfig, DigitalGripperConfig      # typed configs (YAML via estimator.config)
    DobotCR5Robot(config)                                     # robot_app.backends.base.Robot
    ControllerStatus                                          # DobotCR5Robot.diagnose(): mode, alarm ids, fault
    DobotAG95Gripper(robot, config), DobotDigitalGripper(robot, config)  # base.Gripper
    ExecutionStopped                                          # RobotError: stop() ended execute()

Faults are the ``robot_app.backends.base`` types (RobotAlarm, RobotCollision, RobotEStop,
RobotPowerOff, RobotConnectionError, RobotTimeout, RobotCommandError, GripperError, ...).
"""

from robot_app.backends.dobot.config import AG95GripperConfig, DigitalGripperConfig, DobotConfig
from robot_app.backends.dobot.gripper import DobotAG95Gripper, DobotDigitalGripper, ToolCommander
from robot_app.backends.dobot.protocol import AlarmIds, Feedback, ProtocolError, RobotMode
from robot_app.backends.dobot.robot import ControllerStatus, DobotCR5Robot, ExecutionStopped

__all__ = [
    "AG95GripperConfig",
    "AlarmIds",
    "ControllerStatus",
    "DigitalGripperConfig",
    "DobotAG95Gripper",
    "DobotCR5Robot",
    "DobotConfig",
    "DobotDigitalGripper",
    "ExecutionStopped",
    "Feedback",
    "ProtocolError",
    "RobotMode",
    "ToolCommander",
]
