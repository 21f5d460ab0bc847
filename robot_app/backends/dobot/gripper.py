"""Grippers on the CR5 tool flange, driven through the robot's dashboard connection.

* :class:`DobotAG95Gripper`: DH-Robotics AG-95 on the tool RS-485, through the controller's
  Modbus-RTU master (``SetHoldRegs`` / ``GetHoldRegs`` with the DH register map).
* :class:`DobotDigitalGripper`: a gripper switched by the tool digital outputs.

Both take a :class:`ToolCommander` (a connected :class:`DobotCR5Robot` is one) and do not own
the link: disconnecting the gripper leaves the robot connected.

Example:
    >>> with DobotCR5Robot(robot_cfg) as robot:  # doctest: +SKIP
    ...     with DobotAG95Gripper(robot, AG95GripperConfig()) as gripper:
    ...         result = gripper.close()  # GraspResult(width_m=..., object_detected=...)
"""

from __future__ import annotations

import enum
import logging
import time
from typing import Protocol

import numpy as np

from robot_app.backends.base import DeviceNotConnectedError, GraspResult, Gripper, GripperError, RobotError
from robot_app.backends.dobot.config import AG95GripperConfig, DigitalGripperConfig
from robot_app.backends.dobot.protocol import ProtocolVersion, Reply, format_command, tool_do_command

__all__ = ["AG95Register", "DobotAG95Gripper", "DobotDigitalGripper", "GripState", "ToolCommander"]

log = logging.getLogger(__name__)


class ToolCommander(Protocol):
    """What a tool-flange gripper needs from the robot: its protocol and dashboard commands."""

    @property
    def protocol(self) -> ProtocolVersion: ...

    @property
    def is_connected(self) -> bool: ...

    def command(self, command: str, timeout_s: float | None = None) -> Reply:
        """Send a dashboard command; raise the typed RobotError for a non-zero ErrorID."""
        ...


class AG95Register(enum.IntEnum):
    """DH-Robotics Modbus holding registers (dh_gripper_ros ``dh_modbus_gripper.cpp``)."""

    INITIALIZE = 0x0100  # write 0xA5 to (re)initialise
    FORCE = 0x0101  # %
    POSITION_TARGET = 0x0103  # 0 (closed) .. 1000 (open)
    SPEED = 0x0104  # %
    INIT_STATE = 0x0200  # 1 = initialised
    GRIP_STATE = 0x0201  # see GripState
    POSITION = 0x0202  # 0 .. 1000


class GripState(enum.IntEnum):
    """Values of ``GRIP_STATE`` (from a third-party comment on the DH protocol)."""

    MOVING = 0
    REACHED = 1
    CAUGHT = 2  # stopped on an object
    DROPPED = 3  # the object slipped out


_INIT_COMMAND = 0xA5
_FULL_SCALE = 1000
_TOOL_COMMAND_GAP_S = 0.004  # the controller needs >= 4 ms between tool-port commands (robot-stack.md 3)


def _require_robot(robot: ToolCommander) -> None:
    if not robot.is_connected:
        raise DeviceNotConnectedError("the robot carrying the gripper is not connected")


class DobotAG95Gripper(Gripper):
    """AG-95 over the tool RS-485 (Modbus RTU via the controller), DH register map.

    ``connect()`` sets the tool port up in the documented order (robot-stack.md section 3), at
    least 4 ms between the tool commands: ``SetToolMode(1,0)`` (RS-485), ``SetToolPower(1)``
    (the gripper gets no power otherwise and the bus stays silent), the line settings (V4
    ``SetTool485(baud,"N",1)``; V3 ``SetTerminal485(baud,8,"N",1)``), then the Modbus master
    (V4 ``ModbusRTUCreate(id,baud,"N",8,1)``; V3 ``ModbusCreate("127.0.0.1",60000,id,1)``, the
    controller's transparent tool port).  It sets force and speed and initialises the gripper
    unless it already reports initialised.  Any failed command or a wait past its timeout
    raises GripperError.
    """

    def __init__(self, robot: ToolCommander, config: AG95GripperConfig) -> None:
        self.robot = robot
        self.config = config
        self._index: int | None = None

    @property
    def is_connected(self) -> bool:
        return self._index is not None and self.robot.is_connected

    def _send(self, command: str) -> Reply:
        try:
            return self.robot.command(command)
        except RobotError as exc:
            raise GripperError(f"AG-95: {exc}") from exc

    def connect(self) -> None:
        if self._index is not None:
            raise DeviceNotConnectedError("DobotAG95Gripper is already connected")
        _require_robot(self.robot)
        cfg = self.config
        self._send(format_command("SetToolMode", 1, 0))
        time.sleep(_TOOL_COMMAND_GAP_S)
        self._send(format_command("SetToolPower", 1))
        time.sleep(max(cfg.tool_power_settle_s, _TOOL_COMMAND_GAP_S))
        if self.robot.protocol == "v4":
            self._send(format_command("SetTool485", cfg.baud, "N", 1))
            # Pass parity explicitly: ModbusRTUCreate defaults to even parity, the DH gripper is 8N1.
            reply = self._send(format_command("ModbusRTUCreate", cfg.slave_id, cfg.baud, "N", 8, 1))
        else:
            self._send(format_command("SetTerminal485", cfg.baud, 8, "N", 1))
            reply = self._send(format_command("ModbusCreate", "127.0.0.1", 60000, cfg.slave_id, 1))
        try:
            (index,) = reply.ints()
        except (ValueError, RobotError) as exc:
            raise GripperError(f"AG-95: Modbus master reply {reply.values} is not one index") from exc
        self._index = index
        try:
            self._write(AG95Register.FORCE, cfg.force_percent)
            self._write(AG95Register.SPEED, cfg.speed_percent)
            if self._read(AG95Register.INIT_STATE) != 1:
                self._write(AG95Register.INITIALIZE, _INIT_COMMAND)
                deadline = time.monotonic() + cfg.init_timeout_s
                while self._read(AG95Register.INIT_STATE) != 1:
                    if time.monotonic() > deadline:
                        raise GripperError(f"AG-95: initialisation did not finish within {cfg.init_timeout_s:.3g} s")
                    time.sleep(cfg.poll_period_s)
        except BaseException:
            self.disconnect()
            raise
        log.info("AG-95 ready on Modbus master %d (slave %d)", index, cfg.slave_id)

    def disconnect(self) -> None:
        """Close the Modbus master (best effort; the robot link stays up)."""
        index, self._index = self._index, None
        if index is None or not self.robot.is_connected:
            return
        try:
            self.robot.command(format_command("ModbusClose", index))
        except RobotError as exc:
            log.warning("AG-95: ModbusClose(%d) failed: %s", index, exc)

    def _write(self, register: int, value: int) -> None:
        self._send(format_command("SetHoldRegs", self._index, register, 1, [value], "U16"))

    def _read(self, register: int) -> int:
        reply = self._send(format_command("GetHoldRegs", self._index, register, 1, "U16"))
        try:
            (value,) = reply.ints()
        except (ValueError, RobotError) as exc:
            raise GripperError(f"AG-95: register {register:#06x} read returned {reply.values}") from exc
        return value

    def _move(self, target: int, timeout_s: float) -> tuple[int, int]:
        """Command ``target`` (0..1000) and poll until stopped; returns the final (grip state, position)."""
        self._require_connected()
        self._write(AG95Register.POSITION_TARGET, target)
        deadline = time.monotonic() + timeout_s
        while True:
            state, position = self._read(AG95Register.GRIP_STATE), self._read(AG95Register.POSITION)
            reached = state != GripState.MOVING and abs(position - target) <= self.config.position_tolerance_permille
            if state == GripState.CAUGHT or reached:
                return state, position
            if time.monotonic() > deadline:
                raise GripperError(f"AG-95: move to {target} did not finish within {timeout_s:.3g} s")
            time.sleep(self.config.poll_period_s)

    def _to_m(self, position: int) -> float:
        return position / _FULL_SCALE * self.config.max_width_m

    def open(self, width_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Open to ``width_m`` (fully when None); GripperError if the fingers do not get there in ``timeout_s``."""
        target = _FULL_SCALE if width_m is None else int(round(np.clip(width_m / self.config.max_width_m, 0.0, 1.0)
                                                              * _FULL_SCALE))
        state, position = self._move(target, timeout_s)
        if state == GripState.CAUGHT:
            raise GripperError(f"AG-95: opening blocked at {self._to_m(position):.4f} m")

    def close(self, timeout_s: float = 5.0) -> GraspResult:
        """Close fully; ``object_detected`` when the fingers stopped on an object (grip state 2)."""
        state, position = self._move(0, timeout_s)
        return GraspResult(width_m=self._to_m(position), object_detected=state == GripState.CAUGHT)

    def width(self) -> float:
        self._require_connected()
        return self._to_m(self._read(AG95Register.POSITION))


class DobotDigitalGripper(Gripper):
    """A gripper on the tool digital outputs (see :class:`DigitalGripperConfig` for the wiring).

    open()/close() switch the outputs and wait ``settle_s`` (completion cannot be observed).
    Widths are the configured nominal ones, not measurements: close() always reports
    ``closed_width_m``, object or not.  ``object_detected`` comes from ``object_input`` when one
    is configured; without it the gripper cannot tell (``senses_objects`` is False) and close()
    reports ``object_detected=False``.
    """

    def __init__(self, robot: ToolCommander, config: DigitalGripperConfig) -> None:
        self.robot = robot
        self.config = config
        self._connected = False
        self._closed = False

    @property
    def is_connected(self) -> bool:
        return self._connected and self.robot.is_connected

    @property
    def senses_objects(self) -> bool:
        return self.config.object_input is not None

    def connect(self) -> None:
        if self._connected:
            raise DeviceNotConnectedError("DobotDigitalGripper is already connected")
        _require_robot(self.robot)
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def _switch(self, closed: bool) -> None:
        self._require_connected()
        cfg = self.config
        active, inactive = cfg.level, 1 - cfg.level
        levels = {cfg.close_output: active if closed else inactive}
        if cfg.open_output is not None:
            levels[cfg.open_output] = inactive if closed else active
        # Release the opposing valve side first so both sides are never driven together.
        for index in sorted(levels, key=lambda i: levels[i] == active):
            command = tool_do_command(index, levels[index], queued=cfg.queued, protocol=self.robot.protocol)
            try:
                self.robot.command(command)
            except RobotError as exc:
                raise GripperError(f"digital gripper: {exc}") from exc
        time.sleep(cfg.settle_s)
        self._closed = closed

    def open(self, width_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Switch to open and wait ``settle_s``; always opens fully (``width_m`` cannot be honoured, and
        ``timeout_s`` is unused: completion is not observable)."""
        self._switch(closed=False)

    def close(self, timeout_s: float = 5.0) -> GraspResult:
        self._switch(closed=True)
        cfg = self.config
        if cfg.object_input is None:
            return GraspResult(width_m=cfg.closed_width_m, object_detected=False)
        try:
            (level,) = self.robot.command(format_command("ToolDI", cfg.object_input)).ints()
        except (ValueError, RobotError) as exc:
            raise GripperError(f"digital gripper: reading ToolDI({cfg.object_input}) failed: {exc}") from exc
        return GraspResult(width_m=cfg.closed_width_m, object_detected=level == cfg.object_level)

    def width(self) -> float:
        """Nominal opening [m] for the last commanded state (not measured)."""
        self._require_connected()
        return self.config.closed_width_m if self._closed else self.config.open_width_m
