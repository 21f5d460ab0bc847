"""A wire-level fake Dobot CR5 controller (TCP/IP protocol V3 and V4) for tests.

It listens on 127.0.0.1 with ephemeral ports and speaks the real text protocol and the real
1440-byte feedback packets, so the driver under test runs unmodified over real sockets.
The packet writer here is independent of ``robot_app.backends.dobot.protocol`` on purpose.

Roles and ports (``fake.ports``): ``dashboard`` (29999: one client; V4 also takes motion
commands), ``motion`` (V3 only, 30003), ``feedback`` (30004: a packet every 8 ms).

Simulated: joints (ServoJ moves linearly to its target over ``t``; MovJ/JointMovJ are queued
and move at ``joint_speed_deg_s`` x SpeedFactor, all joints arriving together; V4 command ids
and CurrentCommandId; mode 7 while moving, 5 when idle), enable/disable, tool DO/DI, the tool
RS-485 Modbus master and a DH AG-95 behind it (:class:`FakeAG95`), and faults.  Only the
commands the driver uses are known; anything else is an unknown command (-10000).

Checks: syntax (``Name(...)``), unknown command (-10000), parameter count (-20000), type
(-3000X), range (-4000X: joints, ServoJ t/aheadtime/gain, SpeedFactor, ...), unknown optional
parameter (-5000X), the port a command belongs to, and state (motion while disabled -1,
alarm/collision -2, e-stop -3, power off -4).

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

from robot_app.backends.dobot.config import DobotConfig

__all__ = ["FakeAG95", "FakeDobotController", "Fault", "Received"]

# CR5 joint limits [deg] (cr5_robot.xacro: +-6.28 rad, J3 +-2.792 rad).
JOINT_LIMITS_DEG = np.array([360.0, 360.0, 160.0, 360.0, 360.0, 360.0])
MOTION_COMMANDS = {"servoj", "movj", "jointmovj"}
QUEUE_DEPTH = 64


class Fault(enum.Enum):
    ALARM = "alarm"  # mode 9, the drives switch off, commands get -2
    COLLISION = "collision"  # V4: mode 11, stays enabled; V3: an alarm
    ESTOP = "estop"  # mode 9, commands get -3
    POWER_OFF = "power_off"  # V4 mode 3 / V3 mode 4, commands get -4
    DROP = "drop"  # every client connection is closed


@dataclass(frozen=True)
class Received:
    """One command as received: port role, raw text, lower-case name, the ErrorID replied."""

    role: str
    text: str
    name: str
    code: int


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


def _unquote(text: str) -> str:
    return text.strip().strip("\"'")


class FakeDobotController:
    """Thread-based fake controller; use as a context manager or start()/stop().

    Args:
        protocol: "v3" or "v4".
        q_deg: initial joints [deg].
        tcp_pose_mm_deg: ToolVectorActual reported in every packet (no kinematics here).
        enabled: start enabled (else EnableRobot() is needed).
        joint_speed_deg_s: MovJ joint speed at SpeedFactor 100.
        feedback_period_s: feedback packet period.
        enable_delay_s: EnableRobot() takes this long to reach mode 5.
        reply_chunk_bytes: send each reply in chunks of this many bytes (split-reply tests).
        refuse: roles whose port refuses connections.
        feedback_silent: accept feedback clients but never send a packet.
        gripper: the AG-95 on the tool RS-485 (None: nothing answers on the bus).
    """

    def __init__(
        self,
        protocol: str = "v4",
        *,
        q_deg: tuple[float, ...] = (0.0, 10.0, 90.0, 0.0, -90.0, 0.0),
        tcp_pose_mm_deg: tuple[float, ...] = (400.0, -120.0, 500.0, 180.0, 0.0, 90.0),
        enabled: bool = False,
        joint_speed_deg_s: float = 180.0,
        feedback_period_s: float = 0.008,
        enable_delay_s: float = 0.02,
        reply_chunk_bytes: int | None = None,
        refuse: tuple[str, ...] = (),
        feedback_silent: bool = False,
        gripper: FakeAG95 | None = None,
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
        self.tcp_pose_mm_deg = np.asarray(tcp_pose_mm_deg, dtype=float)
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

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> FakeDobotController:
        self._running = True
        self._t0 = time.monotonic()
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
            "connect_timeout_s": 1.0,
            "reply_timeout_s": 1.0,
            "feedback_timeout_s": 1.0,
            "enable_timeout_s": 2.0,
            "servo_period_s": 0.01 if self.protocol == "v4" else 0.02,
            "speed_factor_percent": 100,
            "completion_timeout_margin_s": 2.0,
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
        self._servo = None
        self._queue.clear()
        self._qd[:] = 0.0
        if fault is Fault.DROP:
            self._close_clients()
            return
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
                if role == "dashboard" and self._clients[role]:
                    conn.close()  # the dashboard port serves one client
                    continue
                self._clients[role].append(conn)
            self._spawn(self._watch_feedback if role == "feedback" else self._serve, role, conn)

    def _forget(self, role: str, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients[role]:
                self._clients[role].remove(conn)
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
                try:
                    self._send_reply(conn, reply)
                except OSError:
                    break
                with self._lock:
                    if self._scheduled and self._motion_count >= self._scheduled[1]:
                        fault, self._scheduled = self._scheduled[0], None
                        self._apply(fault)
        self._forget(role, conn)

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
            self._received.append(Received(role, text, key, code))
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
            "tooldo": (2, 2, (), self._tool_do_queued),
            "tooldi": (1, 1, (), self._tool_di_cmd),
            "modbuscreate": (3, 4, (), self._modbus_create),
            "modbusclose": (1, 1, (), self._modbus_close),
            "setholdregs": (4, 5, (), self._set_hold_regs),
            "getholdregs": (3, 4, (), self._get_hold_regs),
        }
        if v4:
            dashboard |= {
                "stop": (0, 0, (), self._stop_motion),
                "tooldoinstant": (2, 2, (), self._tool_do_instant),
                "settoolmode": (2, 3, (), self._set_tool_mode),
                "settoolpower": (1, 2, (), self._set_tool_power),
                "settool485": (1, 4, (), self._set_tool_485),
                "modbusrtucreate": (2, 5, (), self._modbus_rtu_create),
            }
        else:
            dashboard |= {
                "resetrobot": (0, 0, (), self._stop_motion),
                "tooldoexecute": (2, 2, (), self._tool_do_instant),
                "setterminal485": (4, 4, (), self._set_terminal_485),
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
        if key in ("robotmode", "getangle"):
            return
        if self._estop:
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
        self._tool["parity"] = _unquote(pos[1]) if len(pos) > 1 else "N"
        self._tool["stop_bits"] = int(_number(pos[2], 3)) if len(pos) > 2 else 1
        return ""

    def _set_terminal_485(self, pos, named) -> str:
        # V3 has no SetToolMode/SetToolPower: the tool RS-485 is always powered in 485 mode.
        self._tool.update(
            mode=1,
            power=1,
            baud=int(_number(pos[0], 1)),
            parity=_unquote(pos[2]),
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
                "parity": _unquote(pos[2]) if len(pos) > 2 else "E",  # the V4 default is even parity
                "tool_port": True,
            }
        )

    def _modbus_create(self, pos, named) -> str:
        rtu = len(pos) == 4 and _number(pos[3], 4) == 1
        # Only the controller's transparent tool RS-485 port (127.0.0.1:60000, RTU) has a slave here.
        tool_port = rtu and _unquote(pos[0]) == "127.0.0.1" and _number(pos[1], 2) == 60000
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
        if len(pos) == 5 and _unquote(pos[4]) != "U16":
            raise _Reject(-40005)
        for i, value in enumerate(values):
            gripper.write(addr + i, value)
        return ""

    def _get_hold_regs(self, pos, named) -> str:
        gripper = self._bus_slave(pos[0])
        addr = int(_number(pos[1], 2))
        count = int(_in_range(_number(pos[2], 3), 1, 16, 3))
        if len(pos) == 4 and _unquote(pos[3]) != "U16":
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
        struct.pack_into("<6d", buf, 624, *self.tcp_pose_mm_deg)
        buf[1026] = int(self._enabled)
        buf[1029] = int(self._alarm or self._estop)
        buf[1031] = 5
        if self.protocol == "v4":
            buf[1038] = int(self._collision)
            struct.pack_into("<Q", buf, 1112, self._current_id)
        return bytes(buf)

    def _sim_loop(self) -> None:
        last = time.monotonic()
        while self._running:
            now = time.monotonic()
            with self._lock:
                self._step(now - last)
                packet = self._packet()
                clients = list(self._clients["feedback"])
            last = now
            if not self.feedback_silent:
                for conn in clients:
                    try:
                        conn.settimeout(0.5)
                        conn.sendall(packet)
                    except OSError:
                        self._forget("feedback", conn)
            time.sleep(max(0.0, self.feedback_period_s - (time.monotonic() - now)))
