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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_app.backends.base import (
    DeviceNotConnectedError,
    Robot,
    RobotConnectionError,
    RobotError,
    RobotEStop,
    RobotPowerOff,
    RobotState,
    RobotTimeout,
)
from robot_app.backends.dobot.config import DobotConfig
from robot_app.backends.dobot.protocol import (
    ERROR_ESTOP,
    ERROR_POWER_OFF,
    AlarmIds,
    Feedback,
    ProtocolError,
    ProtocolVersion,
    Reply,
    RobotMode,
    classify_fault,
    format_command,
    get_pose_command,
    mode_fault,
    movj_joint_command,
    parse_error_ids,
    parse_pose,
    positive_kin_command,
    servoj_command,
    stop_command,
)
from robot_app.backends.dobot.transport import CommandChannel, FeedbackReader, open_socket
from robot_app.trajectory import Trajectory

__all__ = ["ControllerStatus", "DobotCR5Robot", "ExecutionStopped"]

log = logging.getLogger(__name__)

# The controller queues at most 64 commands; keep a margin for I/O commands queued by others.
_MAX_MOVJ_WAYPOINTS = 60
_DOF = 6
# connect() retries: the first pause, doubled after each failed attempt up to the cap [s].
_RETRY_FIRST_S = 0.05
_RETRY_CAP_S = 1.0


class ExecutionStopped(RobotError):
    """stop() was called while execute() was running; the arm was told to stop."""


@dataclass(frozen=True)
class ControllerStatus:
    """What the controller says about itself (:meth:`DobotCR5Robot.diagnose`).

    Attributes:
        mode: ``RobotMode()`` (the feedback's mode when that query failed).
        alarms: ``GetErrorID()`` ids, or None when the query failed.
        feedback: the latest valid feedback packet.
        fault: the fault all of it shows (``protocol.classify_fault``), or None.
    """

    mode: int
    alarms: AlarmIds | None
    feedback: Feedback
    fault: RobotError | None


class DobotCR5Robot(Robot):
    """A Dobot CR5 driven over the TCP/IP protocol.

    ``connect()`` opens every port and proves each with a round trip (retrying with a bounded
    backoff while the controller still holds an old session), stops and clears whatever motion
    a previous session left queued, logs where the arm is, and then, as configured, clears
    errors, enables the arm and sets the speed factor.  ``execute()`` streams ServoJ (paced by
    the wall clock) or queues MovJ waypoints and blocks until the arm rests at the goal; any
    fault on the way (alarm, collision, e-stop, power-off, a dropped link, a timeout, a stalled
    stream, ``stop()``) sends a best-effort Stop and raises the matching ``RobotError``, typed
    from what the controller reports about its state.  Nothing reconnects by itself.

    Thread safety: ``stop()`` may be called from another thread during ``execute()``; the
    tool-flange grippers share the dashboard channel through :meth:`command`.
    """

    def __init__(self, config: DobotConfig) -> None:
        self.config = config
        self._dashboard: CommandChannel | None = None
        self._motion: CommandChannel | None = None
        self._reader: FeedbackReader | None = None
        self._stop_requested = threading.Event()
        # Held while a motion command is checked against the stop flag and sent: stop() waits for
        # it (briefly) so a ServoJ/MovJ checked before the flag was set cannot reach the controller
        # after the Stop.
        self._motion_send = threading.Lock()

    # --- connection -----------------------------------------------------------------------
    @property
    def protocol(self) -> ProtocolVersion:
        return self.config.protocol

    @property
    def is_connected(self) -> bool:
        return self._dashboard is not None

    @property
    def link_ok(self) -> bool:
        """Connected, no command channel broken and the feedback thread alive."""
        dashboard, motion, reader = self._dashboard, self._motion, self._reader
        if dashboard is None or motion is None or reader is None:
            return False
        return not dashboard.broken and not motion.broken and reader.alive

    def connect(self) -> None:
        """Open and prove every port, stop leftover motion, then clear/enable/speed as configured.

        A robot whose link broke (a reply timeout, a dropped socket) may call connect() again:
        every socket is closed first.

        Raises:
            DeviceNotConnectedError: already connected and the link is healthy.
            RobotConnectionError: a port kept refusing, closing or not answering for
                ``connect_retry_window_s``, or no valid feedback arrived.
            RobotError: ClearError/EnableRobot/SpeedFactor failed (typed by ErrorID).
            Everything opened is closed again before the error propagates.
        """
        if self.is_connected:
            if self.link_ok:
                raise DeviceNotConnectedError("DobotCR5Robot is already connected")
            log.info("reconnecting: closing the broken link first")
            self.disconnect()
        cfg = self.config
        deadline = time.monotonic() + cfg.connect_retry_window_s
        pause_s = _RETRY_FIRST_S
        attempt = 1
        while True:
            try:
                self._open_links()
                break
            except (RobotConnectionError, RobotTimeout) as exc:
                left_s = deadline - time.monotonic()
                if left_s <= 0:
                    raise RobotConnectionError(
                        f"cannot connect to the Dobot at {cfg.host} after {attempt} attempt(s) in "
                        f"{cfg.connect_retry_window_s:.3g} s: {exc}"
                    ) from exc
                log.info("connect attempt %d failed (%s); retrying in %.2f s", attempt, exc, min(pause_s, left_s))
                time.sleep(min(pause_s, left_s))
                pause_s = min(2.0 * pause_s, _RETRY_CAP_S)
                attempt += 1
        try:
            if cfg.clear_error_on_connect:
                self.command("ClearError()")
            if cfg.enable_on_connect:
                self.enable()
            self.set_speed_factor(cfg.speed_factor_percent)
        except BaseException:
            self.disconnect()
            raise

    def _open_links(self) -> None:
        """One connect attempt: every port opened and proven, leftover motion stopped; closes all on failure."""
        cfg = self.config
        closers: list[Callable[[], None]] = []
        try:
            dashboard = CommandChannel(
                open_socket(cfg.host, cfg.dashboard_port, cfg.connect_timeout_s, "dashboard"),
                "dashboard",
                cfg.reply_timeout_s,
            )
            closers.append(dashboard.close)
            dashboard.request("RobotMode()")  # round trip: a held client slot accepts, then closes
            # A dropped session may have left queued waypoints running: stop and flush them first
            # (V3's Sync() on the motion port would otherwise wait for them).
            stop_code = dashboard.request_raw(stop_command(cfg.protocol)).code
            if stop_code != 0:
                log.warning("%s on connect answered ErrorID %d", stop_command(cfg.protocol), stop_code)
            motion = dashboard
            if cfg.protocol == "v3":
                motion = CommandChannel(
                    open_socket(cfg.host, cfg.motion_port, cfg.connect_timeout_s, "motion"),
                    "motion",
                    cfg.reply_timeout_s,
                )
                closers.append(motion.close)
                motion.request("Sync()")  # round trip on the motion port (the queue is empty now)
            reader = FeedbackReader(
                open_socket(cfg.host, cfg.feedback_port, cfg.connect_timeout_s, "feedback"),
                cfg.protocol,
                cfg.feedback_timeout_s,
            )
            closers.append(reader.stop)
            reader.start()
            fb = reader.wait_next(cfg.connect_timeout_s)
            started = time.monotonic()
            while fb.mode == RobotMode.RUNNING:  # the stop takes effect within a few packets
                if time.monotonic() - started > cfg.enable_timeout_s:
                    raise RobotTimeout(f"the arm still runs {cfg.enable_timeout_s:.3g} s after the connect-time stop")
                fb = reader.wait_next(cfg.feedback_timeout_s)
        except BaseException:
            for close in reversed(closers):
                close()
            raise
        self._dashboard, self._motion, self._reader = dashboard, motion, reader
        log.info(
            "connected to Dobot %s at %s: mode %d, arm at q = %s deg",
            cfg.protocol, cfg.host, fb.mode, np.round(np.degrees(fb.q_rad), 3).tolist(),
        )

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

    def feedback_stats(self) -> tuple[int, int]:
        """(valid feedback packets, rejected packets or stretches) since connect."""
        _, _, reader = self._channels()
        return reader.stats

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

    def controller_pose(self) -> NDArray[np.float64]:
        """(6,) the controller's flange pose (tool 0) in the base frame (user 0), ``GetPose``:
        x, y, z [m], rx, ry, rz [rad] (fixed-axis XYZ)."""
        return parse_pose(self.command(get_pose_command(self.protocol)))

    def controller_fk(self, q_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """(6,) the controller's own forward kinematics of the flange at ``q_rad`` (6,) [rad]
        (``PositiveKin`` / ``PositiveSolution``, tool 0, user 0; nothing moves), as :meth:`controller_pose`."""
        return parse_pose(self.command(positive_kin_command(q_rad, self.protocol)))

    def diagnose(self, reply_codes: tuple[int, ...] = ()) -> ControllerStatus:
        """Ask the controller what state it is in: ``RobotMode()``, ``GetErrorID()``, the feedback.

        ``reply_codes``: ErrorIDs seen just before (e.g. the Stop reply), used as the weakest
        evidence by ``protocol.classify_fault``.

        Raises:
            DeviceNotConnectedError, RobotConnectionError, RobotTimeout: the controller cannot be asked.
        """
        dashboard, _, reader = self._channels()
        timeout_s = min(self.config.reply_timeout_s, 1.0)
        fb = reader.latest()
        mode_reply = dashboard.request_raw("RobotMode()", timeout_s)
        errors_reply = dashboard.request_raw("GetErrorID()", timeout_s)
        mode = fb.mode
        if mode_reply.ok:
            (mode,) = mode_reply.ints()
        alarms = parse_error_ids(errors_reply) if errors_reply.ok else None
        codes = tuple(c for c in (*reply_codes, mode_reply.code, errors_reply.code) if c != 0)
        fault = classify_fault(
            mode,
            self.protocol,
            alarms=alarms,
            estop_alarm_ids=self.config.estop_alarm_ids,
            error_status=fb.error,
            collision_flag=fb.collision,
            reply_codes=codes,
        )
        return ControllerStatus(mode, alarms, fb, fault)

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
        self._stop_requested.set()  # no motion command starts after this
        # Let a motion command already past its check finish sending, so the Stop goes out last;
        # a motion channel that hangs must not hold the Stop back for longer than this.
        sent_last = self._motion_send.acquire(timeout=min(self.config.reply_timeout_s, 0.25))
        try:
            self._send_stop()
        finally:
            if sent_last:
                self._motion_send.release()

    def _send_stop(self) -> int | None:
        """Best-effort stop; returns its ErrorID (evidence for :meth:`diagnose`) or None."""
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
            raise self._refined(fault, ())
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
            stop_code = self._send_stop()
            refined = self._refined(exc, () if stop_code is None else (stop_code,))
            if refined is exc:
                raise
            raise refined from exc
        except BaseException:
            self._send_stop()
            raise

    def _refined(self, exc: RobotError, reply_codes: tuple[int, ...]) -> RobotError:
        """The fault the controller's state shows behind ``exc`` (an alarm mode, a rejected command).

        An alarm, a power loss and an e-stop look alike from one reply code or the mode alone;
        :meth:`diagnose` decides.  Link faults, timeouts and stop() are returned unchanged, and so
        is ``exc`` when the controller cannot be asked or shows nothing else.
        """
        if isinstance(exc, (RobotConnectionError, RobotTimeout, ExecutionStopped)) or not self.link_ok:
            return exc
        # A command already rejected with -3 / -4 (RobotEStop / RobotPowerOff) is evidence too.
        seen = (ERROR_ESTOP,) if isinstance(exc, RobotEStop) else (ERROR_POWER_OFF,) if isinstance(exc, RobotPowerOff) \
            else ()
        try:
            fault = self.diagnose(reply_codes + seen).fault
        except RobotError as diag_exc:
            log.warning("could not ask the controller for its state: %s", diag_exc)
            return exc
        if fault is None:
            return exc
        return type(fault)(f"{fault} (first seen as: {exc})")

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

    def _send_motion(self, motion: CommandChannel, reader: FeedbackReader, deadline: float, what: str,
                     command: str) -> Reply:
        """Check that the motion may go on (no stop, no fault, in time), then send ``command``; the
        check and the send are one step with respect to :meth:`stop`."""
        with self._motion_send:
            self._check_running(reader, deadline, what)
            return motion.request(command)

    def _stream_servoj(
        self, motion: CommandChannel, reader: FeedbackReader, trajectory: Trajectory, deadline: float
    ) -> None:
        """One ServoJ per ``servo_period_s`` of wall-clock time, never a backlog.

        Each point is due one period after the previous one was sent.  A point that is late
        (a slow reply, a scheduling hiccup) goes out at once and the rest of the stream shifts by
        the delay, so no two points leave back to back and none lies in the past; a point later
        than ``servoj_max_lag_s`` ends the stream with RobotTimeout (the arm has stopped on its
        last target by then, so resuming would jump).
        """
        cfg = self.config
        points = _resample(trajectory, cfg.servo_period_s)
        due = time.monotonic()
        for i, q in enumerate(points):
            late_s = time.monotonic() - due
            if late_s > cfg.servoj_max_lag_s:
                raise RobotTimeout(
                    f"ServoJ streaming fell {late_s:.3f} s behind at point {i + 1}/{len(points)} "
                    f"(servoj_max_lag_s {cfg.servoj_max_lag_s} s); stopped instead of sending a burst"
                )
            if late_s > 0:
                due += late_s  # re-time the rest of the stream
            self._send_motion(motion, reader, deadline, "ServoJ streaming",
                              servoj_command(q, cfg.servoj_time_s, cfg.servoj_aheadtime, cfg.servoj_gain,
                                             self.protocol))
            due += cfg.servo_period_s
            pause_s = due - time.monotonic()
            if pause_s > 0:
                time.sleep(pause_s)

    def _queue_movj(
        self, motion: CommandChannel, reader: FeedbackReader, trajectory: Trajectory, deadline: float
    ) -> int | None:
        """Queue the waypoints; returns the last V4 command id (None on V3, which has no ids)."""
        last_id = None
        for q in _waypoints(trajectory, self.config.movj_waypoint_period_s):
            reply = self._send_motion(motion, reader, deadline, "queueing MovJ", movj_joint_command(q, self.protocol))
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
