"""A wire-level fake Dobot CR5 controller (TCP/IP protocol V3 and V4) for tests.

It listens on 127.0.0.1 with ephemeral ports and speaks the real text protocol and the real
1440-byte feedback packets, so the driver under test runs unmodified over real sockets.
The packet writer here is independent of ``robot_app.backends.dobot.protocol`` on purpose.

Roles and ports (``fake.ports``): ``dashboard`` (29999: one client; V4 also takes motion
commands), ``motion`` (V3 only, 30003), ``feedback`` (30004: a packet every 8 ms).

Simulated: joints (ServoJ moves linearly to its target over ``t``; MovJ/JointMovJ are queued
and move at ``joint_speed_deg_s`` x SpeedFactor, all joints arriving together, and keep running
when the client drops; V4 command ids and CurrentCommandId; mode 7 while moving, 5 when idle),
enable/disable, its own forward kinematics (:class:`FakeKinematics`, DH parameters written from
the CR5 geometry, independent of ``robot_app.kinematics``) behind ``GetPose``, ``PositiveKin`` /
``PositiveSolution`` and the feedback's ToolVectorActual, ``GetErrorID`` alarm ids, tool DO/DI,
the tool RS-485 (mode and power must be set) with its Modbus master and a DH AG-95 behind it
(:class:`FakeAG95`), and faults.  Only the commands the driver uses are known; anything else is
an unknown command (-10000).

Checks: syntax (``Name(...)``), unknown command (-10000), parameter count (-20000), type
(-3000X, including string parameters without their double quotes), range (-4000X: joints,
ServoJ t/aheadtime/gain, SpeedFactor, ...), unknown optional parameter (-5000X), the port a
command belongs to, and state (motion while disabled -1, alarm/collision -2, e-stop -3, power
off -4; queries such as RobotMode/GetErrorID/GetPose answer in every state, and a latched e-stop
answers ``Stop()`` with 0, as a real controller may).

Link behaviour: the dashboard (and the V3 motion port) serve one client, and after that client
leaves the slot stays taken for ``hold_session_s`` (new connections are accepted and closed at
once).  Injectable: a delayed reply (:meth:`FakeDobotController.delay_reply`), a packet cut
short and spliced onto the next (:meth:`~FakeDobotController.splice_feedback`), corrupt packets.

Example:
    with FakeDobotController("v4") as fake:
        robot = DobotCR5Robot(fake.robot_config())
        fake.schedule(Fault.ALARM, after_motion_commands=5)
        ...
        fake.commands()           # every command received, with the ErrorID it got
        fake.fault_index          # index into fake.commands() where the fault was applied
"""

from __future__ import annotations

import contextlib
import enum
import math
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from robot_app.backends.dobot.config import DobotConfig

__all__ = ["ALARM_ID", "ESTOP_ALARM_ID", "FakeAG95", "FakeDobotController", "FakeKinematics", "Fault", "Received"]

# CR5 joint limits [deg] (cr5_robot.xacro: +-6.28 rad, J3 +-2.792 rad).
JOINT_LIMITS_DEG = np.array([360.0, 360.0, 160.0, 360.0, 360.0, 360.0])
MOTION_COMMANDS = {"servoj", "movj", "jointmovj"}
QUEUE_DEPTH = 64
# Commands that only read state: answered in every state (alarm, e-stop, power off).
QUERIES = {"robotmode", "getangle", "geterrorid", "getpose", "positivekin", "positivesolution"}
ESTOP_ALARM_ID = 1537  # "Emergency stop button pressed" in Dobot's TCP-IP-Python-V4 alarm example
ALARM_ID = 48  # "Joint1 is overspeed" (Dobot alarmController.json)


class Fault(enum.Enum):
    ALARM = "alarm"  # mode 9, the drives switch off, commands get -2
    COLLISION = "collision"  # V4: mode 11, stays enabled; V3: an alarm
    ESTOP = "estop"  # mode 9, commands get -3
    POWER_OFF = "power_off"  # V4 mode 3 / V3 mode 4, commands get -4
    DROP = "drop"  # every client connection is closed


@dataclass(frozen=True)
class Received:
    """One command as received: port role, raw text, lower-case name, the ErrorID replied, and
    when it arrived (``time.monotonic()`` [s])."""

    role: str
    text: str
    name: str
    code: int
    at_s: float


class FakeKinematics:
    """The CR5's forward kinematics from standard DH parameters, as a controller computes them.

    Written from the arm's dimensions (d1 147, a2 427, a3 357, d4 141, d5 116, d6 105 mm; zero
    pose upright), not from the project's URDF or ``robot_app.kinematics``.  ``vendor_offsets``
    adds the +-0.34866 mm y offsets of joints 3 and 4 of Dobot's ``cr5_robot.xacro`` (a real
    controller's model; the project URDF drops them).  ``tool_offset_mm`` is where the
    controller's tool 0 lies in the flange frame: (0, 0, 0) on a correct controller; anything
    else makes GetPose / PositiveKin deliberately disagree with the project's flange.
    """

    # a [mm], alpha [rad], d [mm], theta offset [rad], per joint
    DH = (
        (0.0, math.pi / 2, 147.0, 0.0),
        (427.0, 0.0, 0.0, math.pi / 2),
        (357.0, 0.0, 0.0, 0.0),
        (0.0, math.pi / 2, 141.0, math.pi / 2),
        (0.0, -math.pi / 2, 116.0, 0.0),
        (0.0, 0.0, 105.0, 0.0),
    )
    XACRO_Y_OFFSET_MM = 0.34866

    def __init__(self, *, vendor_offsets: bool = True, tool_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.vendor_offsets = vendor_offsets
        self.tool_offset_mm = np.asarray(tool_offset_mm, dtype=float)

    @staticmethod
    def _dh(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        return np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
        )

    def pose_mm_deg(self, q_deg: np.ndarray) -> np.ndarray:
        """(6,) tool-0 pose at joints ``q_deg`` (6,): x, y, z [mm], rx, ry, rz [deg], fixed-axis XYZ."""
        T = np.eye(4)
        for i, (a, alpha, d, offset) in enumerate(self.DH):
            T = T @ self._dh(a, alpha, d, math.radians(q_deg[i]) + offset)
            if self.vendor_offsets and i in (1, 2):  # after joint 2: +y; after joint 3: -y (DH frames)
                shift = np.eye(4)
                shift[1, 3] = self.XACRO_Y_OFFSET_MM if i == 1 else -self.XACRO_Y_OFFSET_MM
                T = T @ shift
        p = T[:3, 3] + T[:3, :3] @ self.tool_offset_mm
        return np.concatenate([p, Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)])


class _Reject(Exception):
    def __init__(self, code: int) -> None:
        self.code = code


class FakeAG95:
    """DH-Robotics AG-95 register model (0..1000 position scale, 1000 = open).

    ``object_width_m``: closing stops there with grip state 2 (caught); None = nothing to grip.
    ``stuck``: the fingers never move (for timeout tests).
    """

    INITIALIZE, FORCE, TARGET, SPEED = 0x0100, 0x0101, 0x0103, 0x0104
    INIT_STATE, GRIP_STATE, POSITION = 0x0200, 0x0201, 0x0202

    def __init__(
        self,
        slave_id: int = 1,
        baud: int = 115200,
        object_width_m: float | None = None,
        max_width_m: float = 0.095,
        full_speed_permille_s: float = 5000.0,
        init_time_s: float = 0.05,
        stuck: bool = False,
    ) -> None:
        self.slave_id = slave_id
        self.baud = baud
        self.object_width_m = object_width_m
        self.max_width_m = max_width_m
        self.full_speed_permille_s = full_speed_permille_s
        self.init_time_s = init_time_s
        self.stuck = stuck
        self.registers = {self.FORCE: 20, self.SPEED: 100, self.INIT_STATE: 0, self.GRIP_STATE: 0, self.POSITION: 0}
        self.init_count = 0
        self._init_left_s: float | None = None
        self._position = 0.0
        self._target: int | None = None

    def write(self, register: int, value: int) -> None:
        self.registers[register] = value
        if register == self.INITIALIZE and value == 0xA5:
            self.init_count += 1
            self.registers[self.INIT_STATE] = 0
            self._init_left_s = self.init_time_s
        elif register == self.TARGET and self.registers[self.INIT_STATE] == 1:
            self._target = min(max(value, 0), 1000)
            self.registers[self.GRIP_STATE] = 0

    def read(self, register: int) -> int:
        return self.registers.get(register, 0)

    def step(self, dt: float) -> None:
        if self._init_left_s is not None:
            self._init_left_s -= dt
            if self._init_left_s <= 0:
                self._init_left_s = None
                self._position, self._target = 1000.0, None
                self.registers.update({self.INIT_STATE: 1, self.GRIP_STATE: 1, self.POSITION: 1000})
        if self._target is None or self.stuck:
            return
        stop_at: float = self._target
        caught = False
        if self.object_width_m is not None:
            obj = self.object_width_m / self.max_width_m * 1000.0
            if self._target < obj <= self._position:
                stop_at, caught = obj, True
        step = self.full_speed_permille_s * self.registers[self.SPEED] / 100.0 * dt
        if abs(stop_at - self._position) <= step:
            self._position, self._target = stop_at, None
            self.registers[self.GRIP_STATE] = 2 if caught else 1
        else:
            self._position += math.copysign(step, stop_at - self._position)
        self.registers[self.POSITION] = int(round(self._position))


@dataclass
class _QueueItem:
    id: int
    target_deg: np.ndarray | None = None  # a MovJ
    tool_do: tuple[int, int] | None = None  # a queued ToolDO
    started: bool = False


def _split_args(text: str) -> list[str]:
    parts, depth, quote, current = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "{[(":
            depth += 1
        elif ch in "}])":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
            continue
        current.append(ch)
    last = "".join(current).strip()
    return parts + [last] if (parts or last) else []


def _number(text: str, position: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise _Reject(-30000 - position) from None


def _in_range(value: float, low: float, high: float, position: int) -> float:
    if not low <= value <= high:
        raise _Reject(-40000 - position)
    return value


def _string(text: str, position: int) -> str:
    """A string parameter: it must be double-quoted, as the guides show (``"U16"``, ``"N"``)."""
    text = text.strip()
    if len(text) < 2 or text[0] != '"' or text[-1] != '"':
        raise _Reject(-30000 - position)
    return text[1:-1]


class FakeDobotController:
    """Thread-based fake controller; use as a context manager or start()/stop().

    Args:
        protocol: "v3" or "v4".
        q_deg: initial joints [deg].
        kinematics: the controller's forward kinematics (default: a correct CR5 with the vendor
            offsets); give one with a ``tool_offset_mm`` to make it deliberately wrong.
        enabled: start enabled (else EnableRobot() is needed).
        joint_speed_deg_s: MovJ joint speed at SpeedFactor 100.
        feedback_period_s: feedback packet period.
        enable_delay_s: EnableRobot() takes this long to reach mode 5.
        reply_chunk_bytes: send each reply in chunks of this many bytes (split-reply tests).
        refuse: roles whose port refuses connections.
        feedback_silent: accept feedback clients but never send a packet.
        gripper: the AG-95 on the tool RS-485 (None: nothing answers on the bus).
        hold_session_s: a single-client port stays taken this long after its client left.
    """

    def __init__(
        self,
        protocol: str = "v4",
        *,
        q_deg: tuple[float, ...] = (0.0, 10.0, 90.0, 0.0, -90.0, 0.0),
        kinematics: FakeKinematics | None = None,
        enabled: bool = False,
        joint_speed_deg_s: float = 180.0,
        feedback_period_s: float = 0.008,
        enable_delay_s: float = 0.02,
        reply_chunk_bytes: int | None = None,
        refuse: tuple[str, ...] = (),
        feedback_silent: bool = False,
        gripper: FakeAG95 | None = None,
        hold_session_s: float = 0.0,
    ) -> None:
        if protocol not in ("v3", "v4"):
            raise ValueError(f"protocol must be 'v3' or 'v4', got {protocol!r}")
        self.protocol = protocol
        self.roles = ("dashboard", "motion", "feedback") if protocol == "v3" else ("dashboard", "feedback")
        self.joint_speed_deg_s = joint_speed_deg_s
        self.feedback_period_s = feedback_period_s
        self.enable_delay_s = enable_delay_s
        self.reply_chunk_bytes = reply_chunk_bytes
        self.refuse = refuse
        self.feedback_silent = feedback_silent
        self.gripper = gripper
        self.kinematics = kinematics or FakeKinematics()
        self.hold_session_s = hold_session_s
        self.tool_do = {1: 0, 2: 0}
        self.tool_di = {1: 0, 2: 0}

        self._lock = threading.RLock()
        self._q = np.asarray(q_deg, dtype=float).copy()
        self._qd = np.zeros(6)
        self._enabled = enabled
        self._enable_at: float | None = None
        self._speed_factor = 100
        self._alarm = self._collision = self._estop = self._power_off = False
        self._servo: tuple[np.ndarray, np.ndarray, float, float] | None = None  # start, target, t, elapsed
        self._queue: deque[_QueueItem] = deque()
        self._next_id = 1
        self._current_id = 0
        self._corrupt: str | None = None
        self._splice_at: int | None = None
        self._delays: list[list] = []  # [command name, replies to let pass first, delay s]
        self._held_until: dict[str, float] = {}
        self._tool = {"mode": 0, "power": 0, "baud": 0, "parity": "", "stop_bits": 0}
        self._masters: dict[int, dict] = {}

        self._received: list[Received] = []
        self.fault_index: int | None = None
        self._scheduled: tuple[Fault, int] | None = None
        self._motion_count = 0

        self.ports: dict[str, int] = {}
        self._listeners: dict[str, socket.socket] = {}
        self._clients: dict[str, list[socket.socket]] = {role: [] for role in self.roles}
        self._threads: list[threading.Thread] = []
        self._running = False
        self._t0 = 0.0
        self._last_step = 0.0
        # Per accepted ServoJ: how far [deg] its target lay from where the arm was when it arrived.
        self.servo_jumps_deg: list[float] = []

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> FakeDobotController:
        self._running = True
        self._t0 = self._last_step = time.monotonic()
        for role in self.roles:
            listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            listener.bind(("127.0.0.1", 0))
            self.ports[role] = listener.getsockname()[1]
            if role in self.refuse:
                listener.close()  # the port is now closed: connecting is refused
                continue
            listener.listen(4)
            listener.settimeout(0.05)
            self._listeners[role] = listener
            self._spawn(self._accept_loop, role, listener)
        self._spawn(self._sim_loop)
        return self

    def stop(self) -> None:
        self._running = False
        for listener in self._listeners.values():
            listener.close()
        self._close_clients()
        for thread in self._threads:
            thread.join(2.0)

    def __enter__(self) -> FakeDobotController:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _spawn(self, target: Callable, *args) -> None:
        thread = threading.Thread(target=target, args=args, name=f"fake-dobot-{target.__name__}", daemon=True)
        self._threads.append(thread)
        thread.start()

    def robot_config(self, **overrides) -> DobotConfig:
        """A DobotConfig pointing at this fake, with test-friendly timings."""
        values = {
            "host": "127.0.0.1",
            "protocol": self.protocol,
            "dashboard_port": self.ports["dashboard"],
            "motion_port": self.ports.get("motion", 30003),
            "feedback_port": self.ports["feedback"],
            # Generous timeouts: the test machine may be loaded (a starved process misses 1 s easily).
            "connect_timeout_s": 2.0,
            "connect_retry_window_s": 2.0,
            "reply_timeout_s": 2.0,
            "feedback_timeout_s": 3.0,
            "enable_timeout_s": 2.0,
            "servo_period_s": 0.01 if self.protocol == "v4" else 0.02,
            "servoj_max_lag_s": 5.0,  # generous: the test machine may be loaded
            "speed_factor_percent": 100,
            "completion_timeout_margin_s": 10.0,
        }
        values.update(overrides)
        return DobotConfig(**values)

    # --- test-facing state ----------------------------------------------------------------
    @property
    def q_deg(self) -> np.ndarray:
        with self._lock:
            return self._q.copy()

    @property
    def mode(self) -> int:
        with self._lock:
            return self._mode()

    @property
    def enabled(self) -> bool:
        with self._lock:
            return self._enabled

    @property
    def speed_factor(self) -> int:
        with self._lock:
            return self._speed_factor

    @property
    def tcp_pose_mm_deg(self) -> np.ndarray:
        """(6,) ToolVectorActual now: the fake's own FK of tool 0 at the current joints [mm, deg]."""
        with self._lock:
            return self.kinematics.pose_mm_deg(self._q)

    @property
    def queued_motions(self) -> int:
        """Queued MovJ/ToolDO commands not yet finished, plus a ServoJ still moving."""
        with self._lock:
            return len(self._queue) + (self._servo is not None)

    def commands(self, role: str | None = None) -> list[Received]:
        with self._lock:
            return [r for r in self._received if role is None or r.role == role]

    def open_connections(self, role: str) -> int:
        with self._lock:
            return len(self._clients[role])

    def corrupt_feedback(self, kind: str) -> None:
        """From now on send packets with a wrong ``"length"`` field or ``"test_value"``."""
        if kind not in ("length", "test_value"):
            raise ValueError(kind)
        with self._lock:
            self._corrupt = kind

    def splice_feedback(self, cut_bytes: int = 720) -> None:
        """Send the next packet cut short after ``cut_bytes``, so the one after it follows on directly."""
        if not 0 < cut_bytes < 1440:
            raise ValueError(cut_bytes)
        with self._lock:
            self._splice_at = cut_bytes

    def delay_reply(self, name: str, delay_s: float, *, after: int = 0) -> None:
        """Hold the reply to a ``name`` command (lower case) for ``delay_s``, letting ``after`` pass first."""
        with self._lock:
            self._delays.append([name, after, delay_s])

    def trigger(self, fault: Fault) -> None:
        """Apply ``fault`` now."""
        with self._lock:
            self._apply(fault)

    def schedule(self, fault: Fault, *, after_motion_commands: int) -> None:
        """Apply ``fault`` right after replying to the n-th accepted motion command from now."""
        with self._lock:
            self._scheduled = (fault, self._motion_count + after_motion_commands)

    def _apply(self, fault: Fault) -> None:
        self.fault_index = len(self._received)
        if fault is Fault.DROP:  # the links go; queued and streamed motion goes on, unwatched
            self._close_clients()
            return
        self._servo = None
        self._queue.clear()
        self._qd[:] = 0.0
        if fault is Fault.ALARM or (fault is Fault.COLLISION and self.protocol == "v3"):
            self._alarm, self._enabled = True, False
        elif fault is Fault.COLLISION:
            self._collision = True
        elif fault is Fault.ESTOP:
            self._estop, self._enabled = True, False
        elif fault is Fault.POWER_OFF:
            self._power_off, self._enabled = True, False

    def _close_clients(self) -> None:
        with self._lock:
            clients = [s for sockets in self._clients.values() for s in sockets]
            for sockets in self._clients.values():
                sockets.clear()
        for sock in clients:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    # --- networking -----------------------------------------------------------------------
    def _accept_loop(self, role: str, listener: socket.socket) -> None:
        while self._running:
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                single = role == "dashboard" or (role == "motion" and self.protocol == "v3")
                if single and (self._clients[role] or time.monotonic() < self._held_until.get(role, 0.0)):
                    conn.close()  # one client at a time, and the old session's slot is not free yet
                    continue
                self._clients[role].append(conn)
            self._spawn(self._watch_feedback if role == "feedback" else self._serve, role, conn)

    def _forget(self, role: str, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients[role]:
                self._clients[role].remove(conn)
                self._held_until[role] = time.monotonic() + self.hold_session_s
        conn.close()

    def _watch_feedback(self, role: str, conn: socket.socket) -> None:
        """Feedback clients never send; notice when they hang up, even while the feed is silent."""
        conn.settimeout(0.05)
        while self._running:
            try:
                if not conn.recv(64):
                    break
            except TimeoutError:
                continue
            except OSError:
                break
        self._forget(role, conn)

    def _serve(self, role: str, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buffer = ""
        while self._running:
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            buffer += data.decode("ascii", errors="replace")
            while (taken := self._take_command(buffer)) is not None:
                text, buffer = taken
                reply = self._handle(role, text)
                self._hold_reply(text)
                try:
                    self._send_reply(conn, reply)
                except OSError:
                    break
                with self._lock:
                    if self._scheduled and self._motion_count >= self._scheduled[1]:
                        fault, self._scheduled = self._scheduled[0], None
                        self._apply(fault)
        self._forget(role, conn)

    def _hold_reply(self, text: str) -> None:
        name = text[: text.index("(")].strip().lower()
        with self._lock:
            rule = next((r for r in self._delays if r[0] == name), None)
            if rule is None:
                return
            if rule[1] > 0:
                rule[1] -= 1
                return
            self._delays.remove(rule)
        deadline = time.monotonic() + rule[2]
        while self._running and time.monotonic() < deadline:
            time.sleep(0.005)

    def _send_reply(self, conn: socket.socket, reply: str) -> None:
        data = reply.encode("ascii")
        if not self.reply_chunk_bytes:
            conn.sendall(data)
            return
        for i in range(0, len(data), self.reply_chunk_bytes):
            conn.sendall(data[i : i + self.reply_chunk_bytes])
            time.sleep(0.001)

    @staticmethod
    def _take_command(buffer: str) -> tuple[str, str] | None:
        """Cut the first complete ``Name(...)`` off ``buffer`` (requests may be concatenated)."""
        start = buffer.find("(")
        if start < 0:
            return None
        depth, quote = 0, ""
        for i in range(start, len(buffer)):
            ch = buffer[i]
            if quote:
                quote = "" if ch == quote else quote
            elif ch in "\"'":
                quote = ch
            elif ch in "({[":
                depth += 1
            elif ch in ")}]":
                depth -= 1
                if depth == 0:
                    return buffer[: i + 1].strip(), buffer[i + 1 :]
        return None

    # --- commands -------------------------------------------------------------------------
    def _handle(self, role: str, text: str) -> str:
        name = text[: text.index("(")].strip()
        key = name.lower()
        with self._lock:
            try:
                if not name.isidentifier():
                    raise _Reject(-10000)
                code, values = 0, self._dispatch(role, key, text[text.index("(") + 1 : -1])
            except _Reject as rej:
                code, values = rej.code, ""
            self._received.append(Received(role, text, key, code, time.monotonic()))
            if code == 0 and key in MOTION_COMMANDS:
                self._motion_count += 1
        return f"{code},{{{values}}},{text};"

    def _spec(self, role: str, key: str) -> tuple[int, int, tuple[str, ...], Callable]:
        v4 = self.protocol == "v4"
        motion_role = "dashboard" if v4 else "motion"
        dashboard: dict[str, tuple[int, int, tuple[str, ...], Callable]] = {
            "enablerobot": (0, 5 if v4 else 4, (), self._enable_robot),
            "disablerobot": (0, 0, (), self._disable_robot),
            "clearerror": (0, 0, (), self._clear_error),
            "poweron": (0, 0, (), self._power_on),
            "speedfactor": (1, 1, (), self._speed_factor_cmd),
            "robotmode": (0, 0, (), lambda pos, named: str(self._mode())),
            "getangle": (0, 0, (), lambda pos, named: ",".join(f"{v:.6f}" for v in self._q)),
            "geterrorid": (0, 0, (), self._get_error_id),
            "tooldo": (2, 2, (), self._tool_do_queued),
            "tooldi": (1, 1, (), self._tool_di_cmd),
            "settoolmode": (2, 3, (), self._set_tool_mode),
            "settoolpower": (1, 2, (), self._set_tool_power),
            "modbuscreate": (3, 4, (), self._modbus_create),
            "modbusclose": (1, 1, (), self._modbus_close),
            "setholdregs": (4, 5, (), self._set_hold_regs),
            "getholdregs": (3, 4, (), self._get_hold_regs),
        }
        if v4:
            dashboard |= {
                "stop": (0, 0, (), self._stop_motion),
                "tooldoinstant": (2, 2, (), self._tool_do_instant),
                "settool485": (1, 4, (), self._set_tool_485),
                "modbusrtucreate": (2, 5, (), self._modbus_rtu_create),
                "getpose": (0, 0, ("user", "tool"), self._get_pose),
                "positivekin": (6, 6, ("user", "tool"), self._positive_kin),
            }
        else:
            dashboard |= {
                "resetrobot": (0, 0, (), self._stop_motion),
                "tooldoexecute": (2, 2, (), self._tool_do_instant),
                "setterminal485": (4, 4, (), self._set_terminal_485),
                "getpose": (0, 2, (), self._get_pose),
                "positivesolution": (8, 8, (), self._positive_kin),
            }
        motion = {
            "servoj": (6, 6 if v4 else 9, ("t", "aheadtime", "gain") if v4 else (), self._servoj),
            "movj" if v4 else "jointmovj": (
                0 if v4 else 6,
                0 if v4 else 6,
                ("joint", "pose", "user", "tool", "a", "v", "cp") if v4 else ("SpeedJ", "AccJ"),
                self._movj if v4 else self._joint_movj,
            ),
        }
        if not v4:
            motion["sync"] = (0, 0, (), lambda pos, named: "")  # the queue drains at once in this fake
        table = (motion if role == motion_role else {}) | (dashboard if role == "dashboard" else {})
        if key not in table:
            raise _Reject(-10000)
        return table[key]

    def _dispatch(self, role: str, key: str, args_text: str) -> str:
        low, high, optional, handler = self._spec(role, key)
        positional: list[str] = []
        named: dict[str, tuple[int, str]] = {}
        for position, arg in enumerate(_split_args(args_text), start=1):
            head, eq, value = arg.partition("=")
            if eq and head.strip().isidentifier():
                if head.strip().lower() not in {o.lower() for o in optional}:
                    raise _Reject(-50000 - position)
                named[head.strip().lower()] = (position, value.strip())
            elif named:
                raise _Reject(-20000)  # a positional after a named parameter
            else:
                positional.append(arg)
        if not low <= len(positional) <= high:
            raise _Reject(-20000)
        self._check_state(key)
        return handler(positional, named)

    def _check_state(self, key: str) -> None:
        if key in QUERIES:
            return
        if self._estop and key not in ("stop", "resetrobot"):  # a latched e-stop may accept Stop()
            raise _Reject(-3)
        if self._power_off and key != "poweron":
            raise _Reject(-4)
        if (self._alarm or self._collision) and (key in MOTION_COMMANDS or key in ("enablerobot", "tooldo")):
            raise _Reject(-2)
        if key in MOTION_COMMANDS and not self._enabled:
            raise _Reject(-1)

    @staticmethod
    def _joints(texts: list[str], position: int | None = None) -> np.ndarray:
        """Six joint values [deg]; errors name ``position``, or each joint's own position if None."""
        positions = [position or i + 1 for i in range(len(texts))]
        q = np.array([_number(t, p) for t, p in zip(texts, positions)])
        for i, (value, p) in enumerate(zip(q, positions)):
            _in_range(value, -JOINT_LIMITS_DEG[i], JOINT_LIMITS_DEG[i], p)
        return q

    def _enable_robot(self, pos, named) -> str:
        if len(pos) not in (0, 1, 4, 5):
            raise _Reject(-20000)
        if not self._enabled:
            self._enable_at = time.monotonic() + self.enable_delay_s
        return ""

    def _disable_robot(self, pos, named) -> str:
        self._enabled, self._enable_at = False, None
        self._stop_motion(pos, named)
        return ""

    def _clear_error(self, pos, named) -> str:
        self._alarm = self._collision = False
        return ""

    def _power_on(self, pos, named) -> str:
        self._power_off = False
        return ""

    def _speed_factor_cmd(self, pos, named) -> str:
        value = _in_range(_number(pos[0], 1), 1, 100, 1)
        if value != int(value):
            raise _Reject(-30001)
        self._speed_factor = int(value)
        return ""

    def _stop_motion(self, pos, named) -> str:
        self._servo = None
        self._queue.clear()
        self._qd[:] = 0.0
        return ""

    def _servoj(self, pos, named) -> str:
        v4 = self.protocol == "v4"
        if len(pos) not in (6, 9):
            raise _Reject(-20000)  # V3 takes t, lookahead_time and gain all or none
        target = self._joints(pos[:6])
        t, t_pos = 0.1, 7
        if v4 and "t" in named:
            t_pos, t_text = named["t"]
            t = _number(t_text, t_pos)
        elif len(pos) == 9:
            t = _number(pos[6], 7)
            _in_range(_number(pos[7], 8), 20, 100, 8)
            _in_range(_number(pos[8], 9), 200, 1000, 9)
        _in_range(t, 0.004 if v4 else 0.02, 3600, t_pos)
        for key, (low, high) in (("aheadtime", (20, 100)), ("gain", (200, 1000))):
            if key in named:
                position, text = named[key]
                _in_range(_number(text, position), low, high, position)
        if self._queue:
            raise _Reject(-1)  # ServoJ does not mix with queued motion
        self._advance()  # the arm's state now, however late the simulation thread runs
        self.servo_jumps_deg.append(float(np.max(np.abs(target - self._q))))
        self._servo = (self._q.copy(), target, t, 0.0)
        return ""

    def _enqueue(self, item: _QueueItem) -> str:
        if len(self._queue) >= QUEUE_DEPTH:
            raise _Reject(-1)
        self._queue.append(item)
        return str(item.id) if self.protocol == "v4" else ""

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def _movj(self, pos, named) -> str:
        if "pose" in named:
            raise _Reject(-1)  # the fake has no kinematics
        if "joint" not in named:
            raise _Reject(-20000)
        position, text = named["joint"]
        if not (text.startswith("{") and text.endswith("}")):
            raise _Reject(-30000 - position)
        values = _split_args(text[1:-1])
        if len(values) != 6:
            raise _Reject(-40000 - position)
        return self._enqueue(_QueueItem(self._new_id(), target_deg=self._joints(values, position)))

    def _joint_movj(self, pos, named) -> str:
        return self._enqueue(_QueueItem(self._new_id(), target_deg=self._joints(pos)))

    def _get_error_id(self, pos, named) -> str:
        ids = [ESTOP_ALARM_ID] if self._estop else [ALARM_ID] if self._alarm else []
        return "[" + ",".join(["[" + ",".join(map(str, ids)) + "]"] + ["[]"] * 6) + "]"

    def _frames(self, user_text: str | None, tool_text: str | None, first: int) -> None:
        """Only user 0 / tool 0 (the base and the bare flange) exist in this fake; others get -1."""
        for i, text in enumerate((user_text, tool_text)):
            if text is not None and _number(text, first + i) != 0:
                raise _Reject(-1)

    def _pose_text(self, q_deg: np.ndarray) -> str:
        return ",".join(f"{v:.6f}" for v in self.kinematics.pose_mm_deg(q_deg))

    def _get_pose(self, pos, named) -> str:
        if self.protocol == "v4":
            if ("user" in named) != ("tool" in named):
                raise _Reject(-20000)  # pass both or neither
            user, tool = named.get("user"), named.get("tool")
            self._frames(user and user[1], tool and tool[1], 1)
        else:
            if len(pos) == 1:
                raise _Reject(-20000)
            self._frames(*(pos or (None, None)), 1)
        return self._pose_text(self._q)

    def _positive_kin(self, pos, named) -> str:
        q = self._joints(pos[:6])
        if self.protocol == "v4":
            user, tool = named.get("user"), named.get("tool")
            self._frames(user and user[1], tool and tool[1], 7)
        else:
            self._frames(pos[6], pos[7], 7)
        return self._pose_text(q)

    def _tool_index(self, text: str, position: int, table: dict[int, int]) -> int:
        index = _number(text, position)
        if index not in table:
            raise _Reject(-40000 - position)
        return int(index)

    def _tool_level(self, text: str) -> int:
        level = _number(text, 2)
        if level not in (0, 1):
            raise _Reject(-40002)
        return int(level)

    def _tool_do_queued(self, pos, named) -> str:
        item = _QueueItem(self._new_id(), tool_do=(self._tool_index(pos[0], 1, self.tool_do), self._tool_level(pos[1])))
        return self._enqueue(item)

    def _tool_do_instant(self, pos, named) -> str:
        self.tool_do[self._tool_index(pos[0], 1, self.tool_do)] = self._tool_level(pos[1])
        return ""

    def _tool_di_cmd(self, pos, named) -> str:
        return str(self.tool_di[self._tool_index(pos[0], 1, self.tool_di)])

    def _set_tool_mode(self, pos, named) -> str:
        self._tool["mode"] = int(_number(pos[0], 1))
        _number(pos[1], 2)
        return ""

    def _set_tool_power(self, pos, named) -> str:
        self._tool["power"] = int(_in_range(_number(pos[0], 1), 0, 1, 1))
        return ""

    def _set_tool_485(self, pos, named) -> str:
        self._tool["baud"] = int(_number(pos[0], 1))
        self._tool["parity"] = _string(pos[1], 2) if len(pos) > 1 else "N"
        self._tool["stop_bits"] = int(_number(pos[2], 3)) if len(pos) > 2 else 1
        return ""

    def _set_terminal_485(self, pos, named) -> str:
        # Line settings only: the tool port still needs SetToolMode and SetToolPower, as on V4.
        self._tool.update(
            baud=int(_number(pos[0], 1)),
            parity=_string(pos[2], 3),
            stop_bits=int(_number(pos[3], 4)),
        )
        return ""

    def _new_master(self, link: dict) -> str:
        free = [i for i in range(5) if i not in self._masters]
        if not free:
            raise _Reject(-1)
        self._masters[free[0]] = link
        return str(free[0])

    def _modbus_rtu_create(self, pos, named) -> str:
        return self._new_master(
            {
                "slave": int(_number(pos[0], 1)),
                "baud": int(_number(pos[1], 2)),
                "parity": _string(pos[2], 3) if len(pos) > 2 else "E",  # the V4 default is even parity
                "tool_port": True,
            }
        )

    def _modbus_create(self, pos, named) -> str:
        rtu = len(pos) == 4 and _number(pos[3], 4) == 1
        # Only the controller's transparent tool RS-485 port (127.0.0.1:60000, RTU) has a slave here.
        tool_port = rtu and _string(pos[0], 1) == "127.0.0.1" and _number(pos[1], 2) == 60000
        return self._new_master(
            {"slave": int(_number(pos[2], 3)), "baud": None, "parity": None, "tool_port": tool_port}
        )

    def _modbus_close(self, pos, named) -> str:
        if self._masters.pop(int(_number(pos[0], 1)), None) is None:
            raise _Reject(-1)
        return ""

    def _bus_slave(self, index_text: str) -> FakeAG95:
        """The gripper behind master ``index``; -1 (no answer) unless the whole bus is set up right."""
        link = self._masters.get(int(_number(index_text, 1)))
        if link is None:
            raise _Reject(-1)
        g, tool = self.gripper, self._tool
        port_ok = tool["mode"] == 1 and tool["power"] == 1 and g is not None and tool["baud"] == g.baud
        port_ok = port_ok and tool["parity"] == "N"
        if link["baud"] is not None:  # V4 ModbusRTUCreate carries its own line settings
            port_ok = port_ok and link["baud"] == tool["baud"] and link["parity"] == "N"
        if not (port_ok and link["tool_port"] and link["slave"] == g.slave_id):
            raise _Reject(-1)
        return g

    def _set_hold_regs(self, pos, named) -> str:
        gripper = self._bus_slave(pos[0])
        addr = int(_number(pos[1], 2))
        count = int(_in_range(_number(pos[2], 3), 1, 4, 3))
        table = pos[3].strip()
        if not (table.startswith("{") and table.endswith("}")):
            raise _Reject(-30004)
        values = [int(_number(v, 4)) for v in _split_args(table[1:-1])]
        if len(values) != count:
            raise _Reject(-40004)
        if len(pos) == 5 and _string(pos[4], 5) != "U16":
            raise _Reject(-40005)
        for i, value in enumerate(values):
            gripper.write(addr + i, value)
        return ""

    def _get_hold_regs(self, pos, named) -> str:
        gripper = self._bus_slave(pos[0])
        addr = int(_number(pos[1], 2))
        count = int(_in_range(_number(pos[2], 3), 1, 16, 3))
        if len(pos) == 4 and _string(pos[3], 4) != "U16":
            raise _Reject(-40004)
        return ",".join(str(gripper.read(addr + i)) for i in range(count))

    # --- simulation -----------------------------------------------------------------------
    def _mode(self) -> int:
        if self._power_off:
            return 3 if self.protocol == "v4" else 4
        if self._estop or self._alarm:
            return 9
        if self._collision:
            return 11
        if not self._enabled:
            return 4
        if self._servo is not None or self._queue:
            return 7
        return 5

    def _step(self, dt: float) -> None:
        if self._enable_at is not None and time.monotonic() >= self._enable_at:
            self._enabled, self._enable_at = True, None
        if self.gripper is not None:
            self.gripper.step(dt)
        previous = self._q.copy()
        if self._servo is not None:
            start, target, t, elapsed = self._servo
            elapsed += dt
            alpha = min(1.0, elapsed / t)
            self._q = start + alpha * (target - start)
            self._servo = None if alpha >= 1.0 else (start, target, t, elapsed)
        elif self._queue:
            item = self._queue[0]
            if not item.started:
                item.started, self._current_id = True, item.id
            if item.tool_do is not None:
                self.tool_do[item.tool_do[0]] = item.tool_do[1]
                self._queue.popleft()
            else:
                remaining = item.target_deg - self._q
                distance = float(np.max(np.abs(remaining)))
                step = self.joint_speed_deg_s * self._speed_factor / 100.0 * dt
                if distance <= step:
                    self._q = item.target_deg.copy()
                    self._queue.popleft()
                else:
                    self._q = self._q + remaining * (step / distance)
        self._qd = (self._q - previous) / dt if dt > 0 else np.zeros(6)

    def _packet(self) -> bytes:
        buf = bytearray(1440)
        struct.pack_into("<H", buf, 0, 1441 if self._corrupt == "length" else 1440)
        stamp_ms = int((time.monotonic() - self._t0) * 1000)
        struct.pack_into("<4Q", buf, 8, 0, 0, self._mode(), stamp_ms)
        struct.pack_into("<Q", buf, 48, 0x0123456789ABCDEE if self._corrupt == "test_value" else 0x0123456789ABCDEF)
        struct.pack_into("<d", buf, 64, 1.0)
        struct.pack_into("<6d", buf, 432, *self._q)
        struct.pack_into("<6d", buf, 480, *self._qd)
        struct.pack_into("<6d", buf, 624, *self.kinematics.pose_mm_deg(self._q))
        buf[1025] = int(self._enabled)  # brakes released while enabled
        buf[1026] = int(self._enabled)
        buf[1028] = int(self._servo is not None or bool(self._queue))
        buf[1029] = int(self._alarm or self._estop)
        buf[1031] = 5
        if self.protocol == "v4":
            buf[1038] = int(self._collision)
            struct.pack_into("<Q", buf, 1112, self._current_id)
        return bytes(buf)

    def _advance(self) -> None:
        """Step the simulation up to now (caller holds the lock)."""
        now = time.monotonic()
        self._step(now - self._last_step)
        self._last_step = now

    def _sim_loop(self) -> None:
        while self._running:
            now = time.monotonic()
            with self._lock:
                self._advance()
                packet = self._packet()
                if self._splice_at is not None:
                    packet, self._splice_at = packet[: self._splice_at], None
                clients = list(self._clients["feedback"])
            if not self.feedback_silent:
                for conn in clients:
                    try:
                        conn.settimeout(0.5)
                        conn.sendall(packet)
                    except OSError:
                        self._forget("feedback", conn)
            time.sleep(max(0.0, self.feedback_period_s - (time.monotonic() - now)))
