"""Dobot CR5 robot backend over TCP/IP (controller V3 or V4).

Sockets: the dashboard (29999: settings; on V4 also motion), on V3 the motion port (30003),
and the 8 ms feedback port (30004) read by a background thread.  Joint state comes from the
feedback; commands go out as text and every reply's ErrorID is checked.

Example:
    >>> from robot_app.backends.dobot import DobotConfig, DobotCR5Robot
    >>> with DobotCR5Robot(DobotConfig(host="192.168.5.1", protocol="v4")) as robot:  # doctest: +SKIP
    ...     q = robot.joint_positions()
    ...     robot.execute(trajectory)  # a robot_app.trajectory.Trajectory starting at q
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from robot_app.backends.base import (
    DeviceNotConnectedError,
    Robot,
    RobotError,
    RobotEStop,
    RobotPowerOff,
    RobotState,
    RobotTimeout,
)
from robot_app.backends.dobot.config import DobotConfig
from robot_app.backends.dobot.protocol import (
    Feedback,
    ProtocolError,
    ProtocolVersion,
    Reply,
    RobotMode,
    format_command,
    mode_fault,
    movj_joint_command,
    servoj_command,
    stop_command,
)
from robot_app.backends.dobot.transport import CommandChannel, FeedbackReader, open_socket
from robot_app.trajectory import Trajectory

__all__ = ["DobotCR5Robot", "ExecutionStopped"]

log = logging.getLogger(__name__)

# The controller queues at most 64 commands; keep a margin for I/O commands queued by others.
_MAX_MOVJ_WAYPOINTS = 60
_DOF = 6


class ExecutionStopped(RobotError):
    """stop() was called while execute() was running; the arm was told to stop."""


class DobotCR5Robot(Robot):
    """A Dobot CR5 driven over the TCP/IP protocol.

    ``connect()`` opens the sockets, waits for the first feedback packet and, as configured,
    clears errors, enables the arm and sets the speed factor.  ``execute()`` streams ServoJ or
    queues MovJ waypoints and blocks until the arm rests at the goal; any fault on the way
    (alarm, collision, e-stop, power-off, a dropped link, a timeout, ``stop()``) sends a
    best-effort Stop and raises the matching ``RobotError``.  Nothing reconnects by itself.

    Thread safety: ``stop()`` may be called from another thread during ``execute()``; the
    tool-flange grippers share the dashboard channel through :meth:`command`.
    """

    def __init__(self, config: DobotConfig) -> None:
        self.config = config
        self._dashboard: CommandChannel | None = None
        self._motion: CommandChannel | None = None
        self._reader: FeedbackReader | None = None
        self._stop_requested = threading.Event()

    # --- connection -----------------------------------------------------------------------
    @property
    def protocol(self) -> ProtocolVersion:
        return self.config.protocol

    @property
    def is_connected(self) -> bool:
        return self._dashboard is not None

    def connect(self) -> None:
        """Open dashboard, (V3) motion and feedback sockets, then clear/enable/speed as configured.

        Raises:
            DeviceNotConnectedError: already connected.
            RobotConnectionError: a socket cannot be opened or no valid feedback arrives in time.
            RobotError: ClearError/EnableRobot/SpeedFactor failed (typed by ErrorID).
            Everything opened is closed again before the error propagates.
        """
        if self.is_connected:
            raise DeviceNotConnectedError("DobotCR5Robot is already connected")
        cfg = self.config
        closers: list[Callable[[], None]] = []
        try:
            dashboard = CommandChannel(
                open_socket(cfg.host, cfg.dashboard_port, cfg.connect_timeout_s, "dashboard"),
                "dashboard",
                cfg.reply_timeout_s,
            )
            closers.append(dashboard.close)
            motion = dashboard
            if cfg.protocol == "v3":
                motion = CommandChannel(
                    open_socket(cfg.host, cfg.motion_port, cfg.connect_timeout_s, "motion"),
                    "motion",
                    cfg.reply_timeout_s,
                )
                closers.append(motion.close)
            reader = FeedbackReader(
                open_socket(cfg.host, cfg.feedback_port, cfg.connect_timeout_s, "feedback"),
                cfg.protocol,
                cfg.feedback_timeout_s,
            )
            closers.append(reader.stop)
            reader.start()
            reader.wait_next(cfg.connect_timeout_s)
            self._dashboard, self._motion, self._reader = dashboard, motion, reader
            if cfg.clear_error_on_connect:
                dashboard.request("ClearError()")
            if cfg.enable_on_connect:
                self.enable()
            self.set_speed_factor(cfg.speed_factor_percent)
        except BaseException:
            self._dashboard = self._motion = self._reader = None
            for close in reversed(closers):
                close()
            raise
        log.info("connected to Dobot %s at %s (mode %d)", cfg.protocol, cfg.host, self.feedback().mode)

    def disconnect(self) -> None:
        """Close all sockets and stop the feedback thread (the arm stays enabled)."""
        reader, motion, dashboard = self._reader, self._motion, self._dashboard
        self._dashboard = self._motion = self._reader = None
        if reader is not None:
            reader.stop()
        if motion is not None and motion is not dashboard:
            motion.close()
        if dashboard is not None:
            dashboard.close()

    def _channels(self) -> tuple[CommandChannel, CommandChannel, FeedbackReader]:
        dashboard, motion, reader = self._dashboard, self._motion, self._reader
        if dashboard is None or motion is None or reader is None:
            raise DeviceNotConnectedError("DobotCR5Robot is not connected")
        return dashboard, motion, reader

    # --- commands and state ---------------------------------------------------------------
    def command(self, command: str, timeout_s: float | None = None) -> Reply:
        """Send one dashboard command (e.g. ``"ToolDI(1)"``) and return its reply (ErrorID 0).

        Raises the typed fault for a non-zero ErrorID (see ``protocol.error_for_code``).
        """
        dashboard, _, _ = self._channels()
        return dashboard.request(command, timeout_s)

    def feedback(self) -> Feedback:
        """The latest feedback packet (SI units); RobotConnectionError if the feed is stale or lost."""
        _, _, reader = self._channels()
        return reader.latest()

    def joint_positions(self) -> NDArray[np.float64]:
        return self.feedback().q_rad.copy()

    def tcp_pose(self) -> NDArray[np.float64]:
        """(6,) TCP pose in the base frame: x, y, z [m], rx, ry, rz [rad] (fixed-axis XYZ)."""
        return self.feedback().tcp_pose.copy()

    def state(self) -> RobotState:
        fb = self.feedback()
        return RobotState(
            q=fb.q_rad.copy(), mode=fb.mode, enabled=fb.enabled, error=fb.error or fb.mode == RobotMode.ERROR
        )

    def enable(self) -> None:
        """EnableRobot() and wait (``enable_timeout_s``) until the arm reports ENABLE."""
        dashboard, _, _ = self._channels()
        dashboard.request("EnableRobot()")
        self._wait(
            lambda fb: fb.mode == RobotMode.ENABLE,
            time.monotonic() + self.config.enable_timeout_s,
            "enabling",
            self._state_fault,
        )

    def set_speed_factor(self, percent: int) -> None:
        """Global speed ratio 1..100 % (scales MovJ; ServoJ ignores it)."""
        if not 1 <= percent <= 100:
            raise ValueError(f"speed factor must be in 1..100 %, got {percent}")
        self.command(format_command("SpeedFactor", int(percent)))

    def clear_errors(self) -> None:
        """ClearError(), wait until the alarm/collision is gone, and re-enable a disabled arm.

        Raises:
            RobotTimeout: an alarm, collision or power-off is still shown after ``enable_timeout_s``.
        """
        self.command("ClearError()")
        self._wait(
            lambda fb: self._state_fault(fb) is None,
            time.monotonic() + self.config.enable_timeout_s,
            "clearing the alarm",
            lambda fb: None,
        )
        if self.feedback().mode == RobotMode.DISABLED:
            self.enable()

    def stop(self) -> None:
        """Stop now: V4 ``Stop()`` / V3 ``ResetRobot()``; ends a running execute().  Never raises."""
        self._stop_requested.set()
        self._send_stop()

    def _send_stop(self) -> int | None:
        """Best-effort stop; returns its ErrorID (which tells e-stop/power-off apart) or None."""
        dashboard = self._dashboard
        if dashboard is None:
            return None
        try:
            return dashboard.request_raw(stop_command(self.protocol), min(self.config.reply_timeout_s, 1.0)).code
        except RobotError as exc:
            log.warning("stop command not delivered: %s", exc)
            return None

    # --- execution ------------------------------------------------------------------------
    def execute(self, trajectory: Trajectory, timeout_s: float | None = None) -> None:
        """Run ``trajectory`` (starting at the measured joints) and block until at rest at its goal.

        ``execution: servoj`` follows the trajectory's timing (resampled at ``servo_period_s``);
        ``movj`` goes through up to 60 waypoints at the controller's speed factor.

        Raises:
            ValueError: not a (T, 6) trajectory, or it starts away from the measured joints.
            RobotAlarm, RobotCollision, RobotEStop, RobotPowerOff, RobotConnectionError,
            RobotTimeout, RobotCommandError, ExecutionStopped: after a best-effort Stop.
        """
        _, motion, reader = self._channels()
        cfg = self.config
        if trajectory.q.shape[1] != _DOF:
            raise ValueError(f"trajectory must have {_DOF} joints, got q of shape {trajectory.q.shape}")
        fb = reader.latest()
        fault = self._state_fault(fb)
        if fault is not None:
            raise fault
        if fb.mode != RobotMode.ENABLE:
            raise RobotError(f"robot is not enabled and idle (mode {fb.mode}); cannot execute")
        offset = float(np.max(np.abs(trajectory.q_start - fb.q_rad)))
        if offset > cfg.start_tolerance_rad:
            raise ValueError(
                f"trajectory starts {offset:.4f} rad from the measured joints (tolerance {cfg.start_tolerance_rad} rad)"
            )
        budget_s = trajectory.duration_s + cfg.completion_timeout_margin_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + budget_s
        self._stop_requested.clear()
        try:
            if cfg.execution == "servoj":
                self._stream_servoj(motion, reader, trajectory, deadline)
                self._wait_settled(trajectory.q_goal, deadline, require_idle=False)
            else:
                last_id = self._queue_movj(motion, reader, trajectory, deadline)
                if last_id is None:
                    self._wait_settled(trajectory.q_goal, deadline, require_idle=True)
                else:
                    self._wait_command_done(last_id, trajectory.q_goal, deadline)
        except RobotError as exc:
            log.warning("execution failed (%s); stopping", exc)
            refined = self._refined(exc, self._send_stop())
            if refined is exc:
                raise
            raise refined from exc
        except BaseException:
            self._send_stop()
            raise

    def _refined(self, exc: RobotError, stop_code: int | None) -> RobotError:
        # An e-stop or power loss first shows as an alarm mode; the Stop reply tells which it is.
        if isinstance(exc, (RobotEStop, RobotPowerOff)) or stop_code not in (-3, -4):
            return exc
        kind = RobotEStop if stop_code == -3 else RobotPowerOff
        return kind(f"{exc} (stop rejected with ErrorID {stop_code})")

    def _state_fault(self, fb: Feedback) -> RobotError | None:
        """Alarm, collision or power-off shown by the feedback, else None."""
        return mode_fault(fb.mode, self.protocol, collision_flag=fb.collision)

    def _motion_fault(self, fb: Feedback) -> RobotError | None:
        """A state fault, or any mode but ENABLE/RUNNING (e.g. disabled or paused under us)."""
        fault = self._state_fault(fb)
        if fault is None and fb.mode not in (RobotMode.ENABLE, RobotMode.RUNNING):
            fault = RobotError(f"unexpected robot mode {fb.mode} during motion")
        return fault

    def _check_running(self, reader: FeedbackReader, deadline: float, what: str) -> None:
        if self._stop_requested.is_set():
            raise ExecutionStopped("stop() was called during execute()")
        fault = self._motion_fault(reader.latest())
        if fault is not None:
            raise fault
        if time.monotonic() > deadline:
            raise RobotTimeout(f"{what} did not finish before the execute() deadline")

    def _stream_servoj(
        self, motion: CommandChannel, reader: FeedbackReader, trajectory: Trajectory, deadline: float
    ) -> None:
        cfg = self.config
        points = _resample(trajectory, cfg.servo_period_s)
        t0 = time.monotonic()
        for i, q in enumerate(points):
            self._check_running(reader, deadline, "ServoJ streaming")
            motion.request(servoj_command(q, cfg.servoj_time_s, cfg.servoj_aheadtime, cfg.servoj_gain, self.protocol))
            pause_s = t0 + (i + 1) * cfg.servo_period_s - time.monotonic()
            if pause_s > 0:
                time.sleep(pause_s)

    def _queue_movj(
        self, motion: CommandChannel, reader: FeedbackReader, trajectory: Trajectory, deadline: float
    ) -> int | None:
        """Queue the waypoints; returns the last V4 command id (None on V3, which has no ids)."""
        last_id = None
        for q in _waypoints(trajectory, self.config.movj_waypoint_period_s):
            self._check_running(reader, deadline, "queueing MovJ")
            reply = motion.request(movj_joint_command(q, self.protocol))
            if self.protocol == "v4":
                ids = reply.ints()
                if len(ids) != 1:
                    raise ProtocolError(f"MovJ reply carries {reply.values}, expected one command id")
                last_id = ids[0]
        return last_id

    def _at_goal(self, fb: Feedback, goal: NDArray[np.float64]) -> bool:
        return float(np.max(np.abs(fb.q_rad - goal))) <= self.config.settle_tolerance_rad

    def _wait_settled(self, goal: NDArray[np.float64], deadline: float, *, require_idle: bool) -> None:
        # "At rest": it would move less than the position tolerance within one servo period.
        tol_rad_s = self.config.settle_tolerance_rad / self.config.servo_period_s

        def done(fb: Feedback) -> bool:
            at_rest = float(np.max(np.abs(fb.qd_rad_s))) <= tol_rad_s
            return self._at_goal(fb, goal) and at_rest and (fb.mode == RobotMode.ENABLE or not require_idle)

        self._wait(done, deadline, "reaching the goal", self._motion_fault, stoppable=True)

    def _wait_command_done(self, last_id: int, goal: NDArray[np.float64], deadline: float) -> None:
        # V4: done when CurrentCommandId > id, or == id with the arm back in ENABLE (CR-V4 README).
        def done(fb: Feedback) -> bool:
            cid = fb.current_command_id or 0
            return cid > last_id or (cid == last_id and fb.mode == RobotMode.ENABLE)

        fb = self._wait(done, deadline, f"MovJ command {last_id}", self._motion_fault, stoppable=True)
        if not self._at_goal(fb, goal):
            error = float(np.max(np.abs(fb.q_rad - goal)))
            raise RobotError(f"MovJ finished {error:.4f} rad away from the goal")

    def _wait(
        self,
        done: Callable[[Feedback], bool],
        deadline: float,
        what: str,
        fault_of: Callable[[Feedback], RobotError | None],
        *,
        stoppable: bool = False,
    ) -> Feedback:
        """Wait on fresh feedback until ``done``; raise ``fault_of``'s fault, past ``deadline``,
        or (``stoppable``: inside execute()) after stop()."""
        _, _, reader = self._channels()
        while True:
            fb = reader.wait_next(self.config.feedback_timeout_s)
            fault = fault_of(fb)
            if fault is not None:
                raise fault
            if done(fb):
                return fb
            if stoppable and self._stop_requested.is_set():
                raise ExecutionStopped(f"stop() was called while {what}")
            if time.monotonic() > deadline:
                raise RobotTimeout(f"timed out {what} (mode {fb.mode})")


def _resample(trajectory: Trajectory, period_s: float) -> NDArray[np.float64]:
    """(N, 6) positions at t = period, 2 period, ..., duration (the start itself is not sent)."""
    duration = trajectory.duration_s
    n = max(1, math.ceil(duration / period_s - 1e-9))
    t = np.minimum(np.arange(1, n + 1) * period_s, duration)
    return np.stack([np.interp(t, trajectory.t_s, trajectory.q[:, j]) for j in range(_DOF)], axis=1)


def _waypoints(trajectory: Trajectory, spacing_s: float) -> NDArray[np.float64]:
    """(N, 6) MovJ waypoints every ``spacing_s`` of trajectory time, ending at the goal, N <= 60."""
    duration = trajectory.duration_s
    n = min(_MAX_MOVJ_WAYPOINTS, max(1, math.ceil(duration / spacing_s - 1e-9)))
    t = np.linspace(0.0, duration, n + 1)[1:]
    return np.stack([np.interp(t, trajectory.t_s, trajectory.q[:, j]) for j in range(_DOF)], axis=1)
