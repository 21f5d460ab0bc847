"""Typed configs of the Dobot CR5 backend and its tool-flange grippers (YAML via ``estimator.config``).

Units are in the key names and SI (s, rad, m); the driver converts to the controller's mm/deg.

Example YAML for a V4 controller streaming ServoJ::

    host: 192.168.5.1
    protocol: v4
    execution: servoj
    servo_period_s: 0.03
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from estimator.config import check

__all__ = ["AG95GripperConfig", "DigitalGripperConfig", "DobotConfig", "ProtocolVersion"]

ProtocolVersion = Literal["v3", "v4"]  # controller TCP/IP protocol generation


def _check_port(value: int, key: str) -> None:
    check(1 <= value <= 65535, key, f"must be a TCP port in 1..65535, got {value}")


def _check_positive(value: float, key: str) -> None:
    check(math.isfinite(value) and value > 0, key, f"must be finite and > 0, got {value}")


def _check_non_negative(value: float, key: str) -> None:
    check(math.isfinite(value) and value >= 0, key, f"must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class DobotConfig:
    """Connection and execution settings of a Dobot CR5 over TCP/IP.

    Attributes:
        host: controller IP address (LAN1 default 192.168.5.1).
        protocol: "v4" (CR-A/E6/Nova; everything on the dashboard port) or "v3" (controller
            V3.5.2+; motion on ``motion_port``, feedback on ``feedback_port``).
        dashboard_port: dashboard port (29999); accepts one client.
        motion_port: V3 motion port (30003); unused for V4.
        feedback_port: 8 ms feedback port (30004).
        connect_timeout_s: per-socket connect timeout, also the wait for the first feedback packet [s].
        connect_retry_window_s: connect() retries (bounded exponential backoff, 0.05 s to 1 s) for this
            long while a port refuses, closes or does not answer its first round trip, e.g. while the
            controller still holds the previous session's client slot [s].
        reply_timeout_s: wait for one command reply [s]; a late reply breaks the link (RobotTimeout).
        feedback_timeout_s: the feed is stale (RobotConnectionError) after this long without a packet [s].
        enable_timeout_s: wait for the arm to report ENABLE after EnableRobot() [s].
        execution: "servoj" streams ServoJ at ``servo_period_s`` (follows the trajectory's timing);
            "movj" sends joint MovJ/JointMovJ waypoints (follows its path at the controller's speed).
        servo_period_s: ServoJ streaming period [s] (Dobot recommends 0.03).
        servoj_t_s: ServoJ ``t`` (time to reach each point) [s]; null = ``servo_period_s``.
        servoj_aheadtime: ServoJ look-ahead (20..100, the controller's D-like term).
        servoj_gain: ServoJ gain (200..1000, the controller's P-like term).
        servoj_max_lag_s: streaming is paced by the wall clock; a point that would go out more than
            this late (e.g. after a slow reply) ends execute() with RobotTimeout instead of a burst;
            smaller delays shift the rest of the stream, so no point is ever sent back to back [s].
        speed_factor_percent: global speed ratio sent on connect (1..100; scales MovJ, not ServoJ);
            the app sets it from the cell YAML and refuses it in an app config's robot settings.
        movj_waypoint_period_s: "movj": one waypoint per this much trajectory time (at most 60,
            the controller queue is 64 deep) [s].
        start_tolerance_rad: a trajectory must start within this of the measured joints [rad].
        settle_tolerance_rad: the motion is done when every joint is within this of the goal [rad].
        completion_timeout_margin_s: default execute() timeout = trajectory duration + this [s].
        enable_on_connect: send EnableRobot() (and wait for ENABLE) on connect.
        clear_error_on_connect: send ClearError() on connect, before enabling.
        estop_alarm_ids: GetErrorID() controller alarm ids that mean "emergency stop pressed"
            (1537 in Dobot's TCP-IP-Python-V4 alarm example; check the controller's alarm list).
    """

    host: str
    protocol: ProtocolVersion = "v4"
    dashboard_port: int = 29999
    motion_port: int = 30003
    feedback_port: int = 30004
    connect_timeout_s: float = 2.0
    connect_retry_window_s: float = 5.0
    reply_timeout_s: float = 2.0
    feedback_timeout_s: float = 0.5
    enable_timeout_s: float = 10.0
    execution: Literal["servoj", "movj"] = "servoj"
    servo_period_s: float = 0.030
    servoj_t_s: float | None = None
    servoj_aheadtime: float = 50.0
    servoj_gain: float = 500.0
    servoj_max_lag_s: float = 0.1
    speed_factor_percent: int = 20
    movj_waypoint_period_s: float = 0.5
    start_tolerance_rad: float = 0.01
    settle_tolerance_rad: float = 0.002
    completion_timeout_margin_s: float = 3.0
    enable_on_connect: bool = True
    clear_error_on_connect: bool = False
    estop_alarm_ids: tuple[int, ...] = (1537,)

    def __post_init__(self) -> None:
        check(bool(self.host.strip()), "host", "must not be empty")
        _check_port(self.dashboard_port, "dashboard_port")
        _check_port(self.motion_port, "motion_port")
        _check_port(self.feedback_port, "feedback_port")
        for key in (
            "connect_timeout_s",
            "connect_retry_window_s",
            "reply_timeout_s",
            "feedback_timeout_s",
            "enable_timeout_s",
            "movj_waypoint_period_s",
            "start_tolerance_rad",
            "settle_tolerance_rad",
            "servoj_max_lag_s",
        ):
            _check_positive(getattr(self, key), key)
        _check_non_negative(self.completion_timeout_margin_s, "completion_timeout_margin_s")
        # V4 accepts ServoJ t >= 0.004 s from firmware 4.6.0 (0.02 before); V3 needs >= 0.02 s.
        check(
            0.004 <= self.servo_period_s <= 1.0, "servo_period_s", f"must be in [0.004, 1], got {self.servo_period_s}"
        )
        if self.servoj_t_s is not None:
            check(
                0.004 <= self.servoj_t_s <= 3600.0,
                "servoj_t_s",
                f"must be in [0.004, 3600] s, got {self.servoj_t_s}",
            )
        check(
            20 <= self.servoj_aheadtime <= 100, "servoj_aheadtime", f"must be in [20, 100], got {self.servoj_aheadtime}"
        )
        check(200 <= self.servoj_gain <= 1000, "servoj_gain", f"must be in [200, 1000], got {self.servoj_gain}")
        check(
            1 <= self.speed_factor_percent <= 100,
            "speed_factor_percent",
            f"must be in 1..100, got {self.speed_factor_percent}",
        )
        check(self.servoj_max_lag_s <= 10.0, "servoj_max_lag_s", f"must be <= 10 s, got {self.servoj_max_lag_s}")

    @property
    def servoj_time_s(self) -> float:
        """The ServoJ ``t`` actually sent [s]."""
        return self.servo_period_s if self.servoj_t_s is None else self.servoj_t_s


@dataclass(frozen=True)
class AG95GripperConfig:
    """DH-Robotics AG-95 on the tool RS-485, driven through the controller's Modbus-RTU master.

    Attributes:
        slave_id: Modbus slave id of the gripper (DH default 1).
        baud: RS-485 baud rate (DH default 115200; 8N1).
        force_percent: gripping force (DH range 20..100).
        speed_percent: finger speed (1..100).
        max_width_m: opening at position 1000 [m].
        poll_period_s: register polling period while waiting [s].
        init_timeout_s: wait for the initialisation (a full finger stroke) to finish [s].
        tool_power_settle_s: pause after SetToolPower(1) before talking to the gripper [s] (at least
            the 4 ms the controller needs between tool-port commands is always kept).
        position_tolerance_permille: "reached" means within this of the target (0..1000 scale).
    """

    slave_id: int = 1
    baud: int = 115200
    force_percent: int = 50
    speed_percent: int = 50
    max_width_m: float = 0.095
    poll_period_s: float = 0.02
    init_timeout_s: float = 10.0
    tool_power_settle_s: float = 0.5
    position_tolerance_permille: int = 20

    def __post_init__(self) -> None:
        check(1 <= self.slave_id <= 247, "slave_id", f"must be a Modbus slave id in 1..247, got {self.slave_id}")
        check(self.baud > 0, "baud", f"must be > 0, got {self.baud}")
        check(20 <= self.force_percent <= 100, "force_percent", f"must be in 20..100, got {self.force_percent}")
        check(1 <= self.speed_percent <= 100, "speed_percent", f"must be in 1..100, got {self.speed_percent}")
        _check_positive(self.max_width_m, "max_width_m")
        _check_positive(self.poll_period_s, "poll_period_s")
        _check_positive(self.init_timeout_s, "init_timeout_s")
        _check_non_negative(self.tool_power_settle_s, "tool_power_settle_s")
        check(
            0 <= self.position_tolerance_permille <= 1000,
            "position_tolerance_permille",
            f"must be in 0..1000, got {self.position_tolerance_permille}",
        )


@dataclass(frozen=True)
class DigitalGripperConfig:
    """A gripper switched by the tool digital outputs (e.g. a pneumatic valve).

    With one output, ``close_output`` at ``level`` closes and at the other level opens.  With
    ``open_output`` too (a double valve), closing drives ``close_output`` to ``level`` and
    ``open_output`` to the other level, and opening does the reverse.  Without an
    ``object_input`` the gripper cannot sense an object: close() then reports
    ``object_detected=False`` and ``senses_objects`` is False, so the caller must verify otherwise.

    Attributes:
        close_output: tool DO index that closes the gripper (1 or 2).
        open_output: tool DO index that opens it, or null for a single-output gripper.
        level: active output level (1 = high).
        settle_s: time the fingers need to open/close after switching [s].
        queued: use the queued ToolDO (switches after the preceding motions) instead of the
            immediate ToolDOInstant (V4) / ToolDOExecute (V3).
        object_input: tool DI index that reads ``object_level`` when an object is held, or null.
        object_level: the ``object_input`` level meaning "object held".
        open_width_m: nominal opening when open [m] (not measured).
        closed_width_m: nominal opening when closed on nothing [m] (not measured).
    """

    close_output: int
    open_output: int | None = None
    level: int = 1
    settle_s: float = 0.5
    queued: bool = False
    object_input: int | None = None
    object_level: int = 1
    open_width_m: float = 0.085
    closed_width_m: float = 0.0

    def __post_init__(self) -> None:
        check(1 <= self.close_output <= 2, "close_output", f"must be a tool DO index 1 or 2, got {self.close_output}")
        if self.open_output is not None:
            check(1 <= self.open_output <= 2, "open_output", f"must be a tool DO index 1 or 2, got {self.open_output}")
            check(self.open_output != self.close_output, "open_output", "must differ from close_output")
        check(self.level in (0, 1), "level", f"must be 0 or 1, got {self.level}")
        _check_non_negative(self.settle_s, "settle_s")
        if self.object_input is not None:
            check(
                1 <= self.object_input <= 2, "object_input", f"must be a tool DI index 1 or 2, got {self.object_input}"
            )
        check(self.object_level in (0, 1), "object_level", f"must be 0 or 1, got {self.object_level}")
        _check_positive(self.open_width_m, "open_width_m")
        check(
            0 <= self.closed_width_m < self.open_width_m,
            "closed_width_m",
            f"must be in [0, open_width_m), got {self.closed_width_m}",
        )
