"""One small abstract base per device kind: Robot, Camera, Gripper.

Every backend is a context manager (``with make_robot(cfg) as robot: ...``), every blocking
call takes or has a timeout, and faults are typed exceptions (below) that the state machine
turns into SAFE_STOP.  Expected outcomes (an empty grasp) are values, not exceptions.

Units: SI (rad, m, s) everywhere; vendor units are converted inside the backend.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimator.geometry import PinholeCamera
from robot_app.trajectory import Trajectory

__all__ = [
    "BackendError",
    "Camera",
    "CameraError",
    "CameraIntrinsics",
    "CameraTimeout",
    "DeviceNotConnectedError",
    "Gripper",
    "GripperError",
    "GraspResult",
    "RGBDFrame",
    "Robot",
    "RobotAlarm",
    "RobotCollision",
    "RobotCommandError",
    "RobotConnectionError",
    "RobotEStop",
    "RobotError",
    "RobotPowerOff",
    "RobotState",
    "RobotTimeout",
]


# --- faults -----------------------------------------------------------------------------
class BackendError(RuntimeError):
    """Base of every device fault."""


class DeviceNotConnectedError(BackendError, ConnectionError):
    """A call needs a connected device, or connect() was called twice."""


class RobotError(BackendError):
    """Any robot fault."""


class RobotConnectionError(RobotError, ConnectionError):
    """The link to the controller failed or dropped."""


class RobotTimeout(RobotError, TimeoutError):
    """The controller did not answer or finish in time."""


class RobotCommandError(RobotError):
    """The controller rejected a command (ErrorID != 0)."""

    def __init__(self, command: str, code: int, message: str = "") -> None:
        self.command = command
        self.code = code
        super().__init__(f"{command!r} rejected with ErrorID {code}" + (f": {message}" if message else ""))


class RobotAlarm(RobotError):
    """The controller is in alarm/error state."""


class RobotEStop(RobotError):
    """Emergency stop is pressed or was triggered."""


class RobotPowerOff(RobotError):
    """The arm is not powered."""


class RobotCollision(RobotError):
    """The controller detected a collision and stopped."""


class CameraError(BackendError):
    """Any camera fault."""


class CameraTimeout(CameraError, TimeoutError):
    """No frame arrived in time."""


class GripperError(BackendError):
    """Any gripper fault (communication, not an empty grasp)."""


# --- data -------------------------------------------------------------------------------
# Pinhole intrinsics of an image [px] (width, height, fx, fy, cx, cy; ``.K``): the estimator's type,
# so frames go to the estimator and the synthetic renderer without conversion.
CameraIntrinsics = PinholeCamera


@dataclass(frozen=True)
class RGBDFrame:
    """One aligned colour + depth capture.

    Attributes:
        color: (H, W, 3) uint8 RGB.
        depth_m: (H, W) float32 depth along the optical axis [m]; 0 = invalid.
        intrinsics: of both images (depth is aligned to colour).
        stamp_s: capture time [s] (monotonic clock of the backend).
    """

    color: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    intrinsics: CameraIntrinsics
    stamp_s: float


@dataclass(frozen=True)
class RobotState:
    """Controller state snapshot: joint positions [rad], mode (vendor code) and flags."""

    q: NDArray[np.float64]
    mode: int
    enabled: bool
    error: bool


@dataclass(frozen=True)
class GraspResult:
    """Outcome of a gripper close: final opening [m] and whether an object stopped the fingers."""

    width_m: float
    object_detected: bool


# --- devices ----------------------------------------------------------------------------
class _Device(abc.ABC):
    """Connect/disconnect and context-manager plumbing shared by all device kinds."""

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device; on a partial failure release what was opened, then raise."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device; safe to call twice."""

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{type(self).__name__} is not connected")


class Robot(_Device):
    """A 6-axis arm that executes joint trajectories."""

    @abc.abstractmethod
    def joint_positions(self) -> NDArray[np.float64]:
        """(6,) measured joint positions [rad]."""

    @abc.abstractmethod
    def state(self) -> RobotState: ...

    @abc.abstractmethod
    def execute(self, trajectory: Trajectory, timeout_s: float | None = None) -> None:
        """Run ``trajectory`` and block until the arm is at its end, at rest.

        The trajectory must start at the current joint positions.  ``timeout_s`` defaults to
        the trajectory duration plus a backend margin.  Raises a RobotError on any fault.
        """

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop motion now (best effort, never raises for a dropped link)."""

    @abc.abstractmethod
    def clear_errors(self) -> None: ...


class Camera(_Device):
    """An RGB-D camera whose depth is aligned to its colour image."""

    @property
    @abc.abstractmethod
    def intrinsics(self) -> CameraIntrinsics: ...

    @abc.abstractmethod
    def read(self, timeout_s: float = 5.0) -> RGBDFrame:
        """Block for the next frame; raises CameraTimeout after ``timeout_s``."""


class Gripper(_Device):
    """A parallel-jaw gripper."""

    @abc.abstractmethod
    def open(self, width_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Open to ``width_m`` [m] (clipped to the gripper's range), or fully when None."""

    @abc.abstractmethod
    def close(self, timeout_s: float = 5.0) -> GraspResult:
        """Close until stopped; returns the reached width and whether an object is held."""

    @abc.abstractmethod
    def width(self) -> float:
        """Current opening [m]."""
