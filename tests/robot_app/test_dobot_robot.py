"""DobotCR5Robot against the wire-level fake controller, for protocol V3 and V4."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from robot_app.backends.base import (
    DeviceNotConnectedError,
    RobotAlarm,
    RobotCollision,
    RobotCommandError,
    RobotConnectionError,
    RobotEStop,
    RobotPowerOff,
    RobotTimeout,
)
from robot_app.backends.dobot import DobotCR5Robot, ExecutionStopped
from robot_app.trajectory import Trajectory
from tests.fakes.dobot_controller import MOTION_COMMANDS, FakeDobotController, Fault

PROTOCOLS = ["v4", "v3"]
STOP = {"v4": "stop", "v3": "resetrobot"}


def _wait_until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _trajectory(q0: np.ndarray, delta_deg, duration_s: float = 0.3, period_s: float = 0.01) -> Trajectory:
    """Smoothstep from q0 to q0 + delta (rest to rest), sampled every period_s."""
    s = np.linspace(0.0, 1.0, round(duration_s / period_s) + 1)[:, None]
    goal = q0 + np.radians(delta_deg)
    q = q0 + (goal - q0) * (3 * s**2 - 2 * s**3)
    return Trajectory(period_s, q, np.gradient(q, period_s, axis=0), np.zeros_like(q))


DELTA = [6.0, -4.0, 3.0, 2.0, -5.0, 8.0]


@pytest.fixture(params=PROTOCOLS)
def fake(request):
    with FakeDobotController(request.param) as controller:
        yield controller


@pytest.fixture
def robot(fake):
    r = DobotCR5Robot(fake.robot_config())
    r.connect()
    yield r
    r.disconnect()


def _feed_lost(robot: DobotCR5Robot) -> bool:
    try:
        robot.joint_positions()
    except RobotConnectionError:
        return True
    return False


def _motion_after(fake: FakeDobotController, start: int):
    return [c for c in fake.commands()[start:] if c.name in MOTION_COMMANDS]


# --- connect, state ----------------------------------------------------------------------
def test_connect_enables_sets_speed_and_reads_joints_in_si(fake):
    cfg = fake.robot_config(speed_factor_percent=35)
    assert not fake.enabled
    with DobotCR5Robot(cfg) as robot:
        assert fake.enabled and fake.speed_factor == 35
        names = [c.name for c in fake.commands("dashboard")]
        # A round trip proves the port, leftover motion is stopped, then enable and speed.
        assert names[:4] == ["robotmode", STOP[fake.protocol], "enablerobot", "speedfactor"]
        state = robot.state()
        assert (state.mode, state.enabled, state.error) == (5, True, False)
        np.testing.assert_allclose(robot.joint_positions(), np.radians(fake.q_deg), atol=1e-12)
        x, y, z, rx, ry, rz = fake.tcp_pose_mm_deg
        np.testing.assert_allclose(robot.tcp_pose(), [x / 1000, y / 1000, z / 1000, *np.radians([rx, ry, rz])])
    assert not robot.is_connected


def test_use_without_connection_and_double_connect(fake):
    robot = DobotCR5Robot(fake.robot_config())
    with pytest.raises(DeviceNotConnectedError):
        robot.joint_positions()
    robot.stop()  # never raises, even unconnected
    robot.connect()
    with pytest.raises(DeviceNotConnectedError, match="already"):
        robot.connect()
    robot.disconnect()
    robot.disconnect()


def test_split_replies_are_reassembled():
    with FakeDobotController("v4", reply_chunk_bytes=3) as fake, DobotCR5Robot(fake.robot_config()) as robot:
        assert robot.command("RobotMode()").ints() == (5,)
        assert robot.command("GetAngle()").floats() == pytest.approx(tuple(fake.q_deg))


# --- execution ----------------------------------------------------------------------------
def test_servoj_execution_lands_at_goal(fake, robot):
    traj = _trajectory(robot.joint_positions(), DELTA)
    robot.execute(traj)
    # execute() returns at rest within the settle tolerance (the last ServoJ may still be finishing).
    np.testing.assert_allclose(np.radians(fake.q_deg), traj.q_goal, atol=robot.config.settle_tolerance_rad)
    servo = [c for c in fake.commands() if c.name == "servoj"]
    period = fake.robot_config().servo_period_s
    assert len(servo) == int(np.ceil(traj.duration_s / period - 1e-9))
    assert all(c.code == 0 for c in servo)
    assert servo[0].role == ("dashboard" if fake.protocol == "v4" else "motion")


def test_movj_execution_queues_waypoints_and_lands_at_goal(fake):
    with DobotCR5Robot(fake.robot_config(execution="movj", movj_waypoint_period_s=0.25)) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA, duration_s=1.0)
        robot.execute(traj)
        np.testing.assert_allclose(np.radians(fake.q_deg), traj.q_goal, atol=1e-6)
    moves = [c for c in fake.commands() if c.name in ("movj", "jointmovj")]
    assert len(moves) == 4 and all(c.code == 0 for c in moves)
    assert moves[-1].text.startswith("MovJ(joint={" if fake.protocol == "v4" else "JointMovJ(")


def test_execute_rejects_a_trajectory_away_from_the_arm(fake, robot):
    traj = _trajectory(robot.joint_positions() + 0.1, DELTA)
    with pytest.raises(ValueError, match="starts 0.1"):
        robot.execute(traj)
    assert not _motion_after(fake, 0)


def test_execute_refuses_while_in_alarm(fake, robot):
    fake.trigger(Fault.ALARM)
    assert _wait_until(lambda: robot.state().mode == 9)
    with pytest.raises(RobotAlarm):
        robot.execute(_trajectory(robot.joint_positions(), DELTA))
    assert not _motion_after(fake, 0)


def test_execute_times_out_and_stops(fake):
    fake.joint_speed_deg_s = 5.0  # far too slow for the 0.3 s plan
    with DobotCR5Robot(fake.robot_config(execution="movj")) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA)
        with pytest.raises(RobotTimeout):
            robot.execute(traj, timeout_s=0.3)
    assert fake.commands()[-1].name == STOP[fake.protocol]


def test_stop_from_another_thread_ends_execute(fake, robot):
    traj = _trajectory(robot.joint_positions(), DELTA, duration_s=2.0)
    timer = threading.Timer(0.2, robot.stop)
    timer.start()
    with pytest.raises(ExecutionStopped):
        robot.execute(traj)
    timer.join()
    first_motion = next(i for i, c in enumerate(fake.commands()) if c.name in MOTION_COMMANDS)
    stop = _stop_index(fake, first_motion)
    assert not _motion_after(fake, stop + 1)
    assert np.max(np.abs(np.radians(fake.q_deg) - traj.q_goal)) > 0.01  # it did not finish


# --- faults during execution -------------------------------------------------------------
FAULT_CASES = [
    (Fault.ALARM, {"v4": RobotAlarm, "v3": RobotAlarm}),
    (Fault.COLLISION, {"v4": RobotCollision, "v3": RobotAlarm}),  # V3 reports a collision as an alarm
    (Fault.ESTOP, {"v4": RobotEStop, "v3": RobotEStop}),
    (Fault.POWER_OFF, {"v4": RobotPowerOff, "v3": RobotPowerOff}),
]


@pytest.mark.parametrize("execution", ["servoj", "movj"])
@pytest.mark.parametrize(("fault", "expected"), FAULT_CASES, ids=[f.value for f, _ in FAULT_CASES])
def test_fault_during_execute_raises_stops_and_sends_no_more_motion(fake, execution, fault, expected):
    with DobotCR5Robot(fake.robot_config(execution=execution, movj_waypoint_period_s=0.1)) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA, duration_s=0.6)
        # servoj: mid-stream; movj: after the last of the 6 waypoints, while the arm moves.
        fake.schedule(fault, after_motion_commands=5 if execution == "servoj" else 6)
        with pytest.raises(expected[fake.protocol]):
            robot.execute(traj)
    after = fake.commands()[fake.fault_index :]
    stops = [i for i, c in enumerate(after) if c.name == STOP[fake.protocol]]
    assert stops, "no stop command after the fault"
    # At most the one command in flight when the fault hit reached the controller, and it was rejected.
    assert all(c.code != 0 for c in after[: stops[0]] if c.name in MOTION_COMMANDS)
    assert len([c for c in after[: stops[0]] if c.name in MOTION_COMMANDS]) <= 1
    assert not [c for c in after[stops[0] :] if c.name in MOTION_COMMANDS]


@pytest.mark.parametrize("execution", ["servoj", "movj"])
def test_dropped_connection_during_execute(fake, execution):
    robot = DobotCR5Robot(fake.robot_config(execution=execution, movj_waypoint_period_s=0.1))
    robot.connect()
    traj = _trajectory(robot.joint_positions(), DELTA, duration_s=0.6)
    fake.schedule(Fault.DROP, after_motion_commands=3)
    with pytest.raises(RobotConnectionError):
        robot.execute(traj)
    robot.stop()  # a dead link: must not raise
    assert _wait_until(lambda: _feed_lost(robot))
    robot.disconnect()
    assert not fake.commands()[fake.fault_index :]


def test_clear_errors_recovers_from_an_alarm(fake, robot):
    fake.trigger(Fault.ALARM)
    assert _wait_until(lambda: robot.state().mode == 9)
    robot.clear_errors()
    assert robot.state().mode == 5 and fake.enabled
    names = [c.name for c in fake.commands()]
    assert names[-2:] == ["clearerror", "enablerobot"]
    robot.execute(_trajectory(robot.joint_positions(), DELTA))


# --- error codes through the fake --------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "code"),
    [
        ("FlyAway()", -10000),
        ("SpeedFactor(1,2)", -20000),
        ("SpeedFactor(fast)", -30001),
        ("SpeedFactor(150)", -40001),
        ("EnableRobot(1,2)", -20000),
    ],
)
def test_rejected_commands_raise_command_errors(robot, command, code):
    with pytest.raises(RobotCommandError) as info:
        robot.command(command)
    assert (info.value.code, info.value.command) == (code, command)
    assert robot.command("RobotMode()").ints() == (5,)  # the link survives a rejection


def test_motion_argument_errors_from_the_controller():
    with FakeDobotController("v4") as fake, DobotCR5Robot(fake.robot_config()) as robot:
        with pytest.raises(RobotCommandError) as info:
            robot.command("ServoJ(0,0,170,0,0,0,t=0.03)")  # J3 beyond +-160 deg
        assert info.value.code == -40003
        with pytest.raises(RobotCommandError) as info:
            robot.command("ServoJ(0,0,0,0,0,0,t=0.001)")
        assert info.value.code == -40007
        with pytest.raises(RobotCommandError) as info:
            robot.command("ServoJ(0,0,0,0,0,0,speed=3)")
        assert info.value.code == -50007
        robot.command("DisableRobot()")
        with pytest.raises(RobotCommandError) as info:
            robot.command("MovJ(joint={0,0,0,0,0,0})")
        assert info.value.code == -1  # motion while disabled


@pytest.mark.parametrize(
    ("fault", "kind"), [(Fault.ALARM, RobotAlarm), (Fault.ESTOP, RobotEStop), (Fault.POWER_OFF, RobotPowerOff)]
)
def test_state_error_codes(fake, robot, fault, kind):
    fake.trigger(fault)
    with pytest.raises(kind, match="ErrorID"):
        robot.command("EnableRobot()")


# --- feedback health and partial connects -------------------------------------------------
@pytest.mark.parametrize("kind", ["length", "test_value"])
def test_bad_feedback_packet_breaks_the_feed(fake, robot, kind):
    fake.corrupt_feedback(kind)
    assert _wait_until(lambda: _feed_lost(robot), timeout_s=10.0)
    with pytest.raises(RobotConnectionError, match="feedback stream lost"):
        robot.joint_positions()


def _threads() -> set[str]:
    return {t.name for t in threading.enumerate() if t.name.startswith("dobot")}


CONNECT_FAILURES = [
    (protocol, failure)
    for protocol in PROTOCOLS
    for failure in ("refuse-feedback", "refuse-motion", "silent-feedback", "alarm")
    if not (protocol == "v4" and failure == "refuse-motion")  # V4 has no motion port
]


@pytest.mark.parametrize(("protocol", "failure"), CONNECT_FAILURES)
def test_failed_connect_cleans_up(protocol, failure):
    options = {
        "refuse-feedback": {"refuse": ("feedback",)},
        "refuse-motion": {"refuse": ("motion",)},
        "silent-feedback": {"feedback_silent": True},
        "alarm": {},
    }[failure]
    with FakeDobotController(protocol, **options) as fake:
        if failure == "alarm":
            fake.trigger(Fault.ALARM)  # EnableRobot() is then rejected with -2
        robot = DobotCR5Robot(fake.robot_config(connect_timeout_s=0.3, connect_retry_window_s=0.3))
        with pytest.raises(RobotAlarm if failure == "alarm" else RobotConnectionError):
            robot.connect()
        assert not robot.is_connected
        # Every socket the driver opened is closed (the fake sees the peers go) and the reader thread is gone.
        assert _wait_until(lambda: all(fake.open_connections(role) == 0 for role in fake.roles) and not _threads())
        assert any(c.name == "enablerobot" for c in fake.commands()) == (failure == "alarm")


# --- issue 14: hardening found by an independent controller simulator -----------------------
def _stop_index(fake: FakeDobotController, start: int = 0) -> int:
    return next(i for i, c in enumerate(fake.commands()[start:], start) if c.name == STOP[fake.protocol])


@pytest.mark.parametrize("execution", ["servoj", "movj"])
def test_estop_is_told_from_the_controller_state_although_stop_answers_0(fake, execution):
    # Item 1: a latched e-stop answers Stop() with 0; GetErrorID()'s e-stop alarm id decides.
    with DobotCR5Robot(fake.robot_config(execution=execution, movj_waypoint_period_s=0.1)) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA, duration_s=0.6)
        fake.schedule(Fault.ESTOP, after_motion_commands=5 if execution == "servoj" else 6)
        with pytest.raises(RobotEStop, match="1537"):
            robot.execute(traj)
    stop = fake.commands()[_stop_index(fake, fake.fault_index)]
    assert stop.code == 0
    assert any(c.name == "geterrorid" for c in fake.commands()[fake.fault_index :])


def test_execute_refuses_a_latched_estop_as_an_estop(fake, robot):
    fake.trigger(Fault.ESTOP)
    assert _wait_until(lambda: robot.state().mode == 9)
    with pytest.raises(RobotEStop):
        robot.execute(_trajectory(robot.joint_positions(), DELTA))
    assert not _motion_after(fake, 0)


def _servo_step_deg(traj: Trajectory, period_s: float) -> float:
    """Largest joint step [deg] between consecutive ServoJ points of ``traj`` streamed at ``period_s``."""
    t = np.arange(0.0, traj.duration_s + period_s, period_s)
    q = np.stack([np.interp(t, traj.t_s, traj.q[:, j]) for j in range(6)], axis=1)
    return float(np.degrees(np.max(np.abs(np.diff(q, axis=0)))))


def test_servoj_stall_beyond_the_margin_stops_instead_of_bursting(fake):
    # Item 3: a 1.2 s reply delay (under the reply timeout) must not release a backlog of points.
    cfg = fake.robot_config(servoj_max_lag_s=0.4, reply_timeout_s=3.0)
    with DobotCR5Robot(cfg) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA, duration_s=1.0)
        fake.delay_reply("servoj", 1.2, after=9)
        with pytest.raises(RobotTimeout, match="fell .* behind"):
            robot.execute(traj, timeout_s=30.0)
    servo = [i for i, c in enumerate(fake.commands()) if c.name == "servoj"]
    assert len(servo) <= 10  # nothing after the stalled point
    assert _stop_index(fake, servo[-1]) > servo[-1]
    # No point was ever far ahead of where the arm was when it arrived.
    assert max(fake.servo_jumps_deg) <= 3 * _servo_step_deg(traj, cfg.servo_period_s)


def test_servoj_short_stall_retimes_the_stream_without_a_burst(fake):
    cfg = fake.robot_config()  # a margin far above the stall (and the test machine's hiccups)
    with DobotCR5Robot(cfg) as robot:
        traj = _trajectory(robot.joint_positions(), DELTA, duration_s=1.0)
        fake.delay_reply("servoj", 0.15, after=9)
        robot.execute(traj, timeout_s=60.0)
        np.testing.assert_allclose(np.radians(fake.q_deg), traj.q_goal, atol=cfg.settle_tolerance_rad)
    assert len(fake.servo_jumps_deg) == int(np.ceil(traj.duration_s / cfg.servo_period_s - 1e-9))
    # After the stall the stream resumes one point per period: no backlog sent back to back, so no
    # point lies more than a couple of steps ahead of the arm (a burst would be 7-15 steps).
    assert max(fake.servo_jumps_deg) <= 3 * _servo_step_deg(traj, cfg.servo_period_s)


@pytest.mark.parametrize("how", ["disconnect-first", "connect-on-the-broken-link"])
def test_reconnect_after_a_reply_timeout_waits_for_the_controller_to_free_its_slot(fake, how):
    # Item 4: the controller keeps the old session's slot for a while; connect() must retry and
    # prove every port (V3: the motion port too) before it returns.
    fake.hold_session_s = 0.5
    robot = DobotCR5Robot(fake.robot_config(execution="movj", reply_timeout_s=1.0, connect_retry_window_s=5.0))
    robot.connect()
    fake.delay_reply("robotmode", 2.0)
    with pytest.raises(RobotTimeout):
        robot.command("RobotMode()")
    if how == "disconnect-first":
        robot.disconnect()
    robot.connect()  # on a broken link every socket is closed first
    try:
        assert all(fake.open_connections(role) == 1 for role in fake.roles)
        traj = _trajectory(robot.joint_positions(), DELTA)
        robot.execute(traj, timeout_s=30.0)
        np.testing.assert_allclose(np.radians(fake.q_deg), traj.q_goal, atol=1e-6)
    finally:
        robot.disconnect()


def test_reconnect_after_a_drop_stops_the_queued_waypoints_first(fake, caplog):
    # Item 5: after a dropped link the controller still runs the queued waypoints; the next
    # connect() must stop them before anything else, then report where the arm is.
    fake.joint_speed_deg_s = 8.0  # the 4 waypoints take about 1 s
    robot = DobotCR5Robot(fake.robot_config(execution="movj", movj_waypoint_period_s=0.25))
    robot.connect()
    traj = _trajectory(robot.joint_positions(), DELTA, duration_s=1.0)
    fake.schedule(Fault.DROP, after_motion_commands=4)
    with pytest.raises(RobotConnectionError):
        robot.execute(traj)
    assert fake.queued_motions > 0
    robot.disconnect()
    caplog.set_level(logging.INFO, logger="robot_app.backends.dobot.robot")
    robot.connect()
    try:
        names = [c.name for c in fake.commands()[fake.fault_index :]]
        assert names.index(STOP[fake.protocol]) < names.index("enablerobot")
        assert fake.queued_motions == 0
        assert np.max(np.abs(np.radians(fake.q_deg) - traj.q_goal)) > 0.01  # they did not run on
        assert "arm at q =" in caplog.text
    finally:
        robot.disconnect()


def test_a_spliced_feedback_packet_never_reaches_the_state(fake, robot):
    # Item 6: 720 bytes of one packet, then the next from its start: dropped, and the feed resyncs.
    seen: list[tuple[bool, int]] = []
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            fb = robot.feedback()
            seen.append((fb.enabled, fb.mode))
            time.sleep(0.001)

    watcher = threading.Thread(target=watch)
    stamp = robot.feedback().timestamp_ms
    watcher.start()
    fake.splice_feedback(720)
    try:
        # The feed lives on: packets keep coming long after the spliced one (0.2 s of controller time).
        assert _wait_until(lambda: robot.feedback().timestamp_ms > stamp + 200, timeout_s=10.0)
    finally:
        done.set()
        watcher.join()
    assert seen and all(s == (True, 5) for s in seen)
    assert robot.feedback_stats()[1] >= 1  # the spliced packet was dropped, and counted
    np.testing.assert_allclose(robot.joint_positions(), np.radians(fake.q_deg), atol=1e-12)
