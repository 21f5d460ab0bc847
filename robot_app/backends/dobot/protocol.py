"""Dobot TCP/IP wire protocol (controller V3 and V4): commands, replies, ErrorIDs, feedback packets.

Pure functions, no sockets.  This is the unit boundary: callers pass and get SI values
(rad, m); the text commands and the feedback packet carry degrees and millimetres.

* A request is ASCII ``Name(p1,...)``; a reply is ``ErrorID,{v1,...},Name(p1,...);``.
  Replies are framed on ``;`` (:class:`ReplyFramer`), never on recv boundaries.
* A non-zero ErrorID becomes a typed fault (:func:`error_for_code`).
* The feedback port sends 1440-byte little-endian packets (:func:`parse_feedback`,
  :func:`build_feedback`); offsets follow the V4 guide ch. 3 / ``dobot_api.py``.
"""

from __future__ import annotations

import enum
import math
import struct
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robot_app.backends.base import (
    RobotAlarm,
    RobotCollision,
    RobotCommandError,
    RobotConnectionError,
    RobotError,
    RobotEStop,
    RobotPowerOff,
)
from robot_app.backends.dobot.config import ProtocolVersion

__all__ = [
    "FEEDBACK_PACKET_SIZE",
    "FEEDBACK_TEST_VALUE",
    "Feedback",
    "ProtocolError",
    "ProtocolVersion",
    "Reply",
    "ReplyFramer",
    "RobotMode",
    "build_feedback",
    "describe_error",
    "error_for_code",
    "format_command",
    "mode_fault",
    "movj_joint_command",
    "parse_feedback",
    "parse_reply",
    "servoj_command",
    "stop_command",
    "tool_do_command",
]

FEEDBACK_PACKET_SIZE = 1440
FEEDBACK_TEST_VALUE = 0x0123456789ABCDEF


class ProtocolError(RobotConnectionError):
    """The controller sent bytes that do not follow the protocol (the link is unusable)."""


class RobotMode(enum.IntEnum):
    """RobotMode values (``RobotMode()`` and feedback offset 24)."""

    INIT = 1
    BRAKE_OPEN = 2
    POWER_OFF = 3  # V4; reserved on V3
    DISABLED = 4
    ENABLE = 5  # enabled and idle
    BACKDRIVE = 6
    RUNNING = 7
    SINGLE_MOVE = 8  # V4 jog/RunTo; V3 RECORDING
    ERROR = 9  # alarm; highest priority
    PAUSE = 10
    COLLISION = 11  # V4; V3 JOG


# --- requests -----------------------------------------------------------------------------
def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise ValueError(f"cannot send a non-finite number ({value})")
        text = f"{float(value):.6f}".rstrip("0").rstrip(".")
        return "0" if text in ("", "-0") else text
    if isinstance(value, (list, tuple, np.ndarray)):
        return "{" + ",".join(_fmt(v) for v in value) + "}"
    if isinstance(value, str):
        return value
    raise TypeError(f"cannot format {type(value).__name__} as a command parameter")


def format_command(name: str, *args: object, **kwargs: object) -> str:
    """``Name(a1,...,k=v,...)``: numbers up to 6 decimals, sequences as ``{...}``, strings verbatim.

    Strings are not quoted: pass ``'"N"'`` where the controller wants a quoted string.
    """
    if not name.isidentifier():
        raise ValueError(f"invalid command name {name!r}")
    parts = [_fmt(a) for a in args] + [f"{k}={_fmt(v)}" for k, v in kwargs.items()]
    return f"{name}({','.join(parts)})"


def _joints_deg(q_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.asarray(q_rad, dtype=np.float64)
    if q.shape != (6,):
        raise ValueError(f"expected 6 joint positions, got shape {q.shape}")
    return np.degrees(q)


def servoj_command(
    q_rad: NDArray[np.float64], t_s: float, aheadtime: float, gain: float, protocol: ProtocolVersion
) -> str:
    """ServoJ to joints ``q_rad`` (6,) [rad], reached in ``t_s`` [s].

    V4: ``ServoJ(j1..j6,t=,aheadtime=,gain=)`` on the dashboard port; V3 (3.5.5+):
    positional ``ServoJ(j1..j6,t,lookahead_time,gain)`` on the motion port.
    """
    q = _joints_deg(q_rad)
    if protocol == "v4":
        return format_command("ServoJ", *q, t=t_s, aheadtime=aheadtime, gain=gain)
    return format_command("ServoJ", *q, t_s, aheadtime, gain)


def movj_joint_command(q_rad: NDArray[np.float64], protocol: ProtocolVersion) -> str:
    """Queued joint-space move to ``q_rad`` (6,) [rad]: V4 ``MovJ(joint={...})``, V3 ``JointMovJ(...)``."""
    q = _joints_deg(q_rad)
    if protocol == "v4":
        return format_command("MovJ", joint=q)
    return format_command("JointMovJ", *q)


def stop_command(protocol: ProtocolVersion) -> str:
    """Stop motion and flush the queue: V4 ``Stop()``, V3 ``ResetRobot()``."""
    return "Stop()" if protocol == "v4" else "ResetRobot()"


def tool_do_command(index: int, level: int, *, queued: bool, protocol: ProtocolVersion) -> str:
    """Set tool digital output ``index`` to ``level``: queued ``ToolDO`` or the immediate variant."""
    if queued:
        name = "ToolDO"
    else:
        name = "ToolDOInstant" if protocol == "v4" else "ToolDOExecute"
    return format_command(name, index, level)


# --- replies ------------------------------------------------------------------------------
def _split_top_level(text: str) -> list[str]:
    """Split on commas that are not inside {} [] () or quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "{[(":
            depth += 1
        elif ch in "}])":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    tail = text[start:].strip()
    if tail or parts:
        parts.append(tail)
    return parts


@dataclass(frozen=True)
class Reply:
    """One parsed reply: ErrorID, the values inside ``{}`` (as text) and the echoed command."""

    code: int
    values: tuple[str, ...]
    echo: str

    @property
    def ok(self) -> bool:
        return self.code == 0

    def floats(self) -> tuple[float, ...]:
        try:
            return tuple(float(v) for v in self.values)
        except ValueError as exc:
            raise ProtocolError(f"reply to {self.echo!r} has non-numeric values {self.values}") from exc

    def ints(self) -> tuple[int, ...]:
        out = self.floats()
        if any(v != int(v) for v in out):
            raise ProtocolError(f"reply to {self.echo!r} has non-integer values {self.values}")
        return tuple(int(v) for v in out)


def parse_reply(text: str) -> Reply:
    """Parse ``ErrorID,{v1,...},Name(...)`` (the ``;`` already stripped).

    Raises:
        ProtocolError: no integer ErrorID or no ``{...}`` value block.
    """
    text = text.strip()
    head, sep, rest = text.partition(",")
    try:
        code = int(head)
    except ValueError:
        raise ProtocolError(f"reply without an integer ErrorID: {text!r}") from None
    rest = rest.lstrip()
    if not sep or not rest.startswith("{"):
        raise ProtocolError(f"reply without a {{...}} value block: {text!r}")
    depth, end = 0, -1
    for i, ch in enumerate(rest):
        depth += ch == "{"
        depth -= ch == "}"
        if depth == 0:
            end = i
            break
    if end < 0:
        raise ProtocolError(f"reply with an unterminated value block: {text!r}")
    values = tuple(_split_top_level(rest[1:end]))
    echo = rest[end + 1 :].lstrip(",").strip()
    return Reply(code, values, echo)


@dataclass
class ReplyFramer:
    """Accumulate received bytes and cut them into replies on ``;``.

    A reply split over several recv() calls waits for its ``;``; several replies in one
    recv() queue up and come out one by one.
    """

    max_pending_bytes: int = 65536
    _buffer: bytearray = field(default_factory=bytearray)
    _replies: deque[str] = field(default_factory=deque)

    def feed(self, data: bytes) -> None:
        self._buffer.extend(data)
        while (end := self._buffer.find(b";")) >= 0:
            raw = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            try:
                text = raw.decode("ascii").strip()
            except UnicodeDecodeError:
                raise ProtocolError(f"non-ASCII reply bytes {raw[:80]!r}") from None
            if text:
                self._replies.append(text)
        if len(self._buffer) > self.max_pending_bytes:
            raise ProtocolError(f"no ';' in {len(self._buffer)} received bytes: not a Dobot reply stream")

    def pop(self) -> str | None:
        """The oldest complete reply text, or None."""
        return self._replies.popleft() if self._replies else None


# --- error codes --------------------------------------------------------------------------
_FIXED_ERRORS = {
    -1: "failed (or the 64-deep command queue is full)",
    -2: "robot is in alarm",
    -3: "emergency stop",
    -4: "robot is powered off",
    -5: "a script is running or paused",
    -6: "MoveJog axis does not match its coordinate type",
    -7: "script paused",
    -8: "license expired",
    -10000: "unknown command",
    -20000: "wrong number of parameters",
}
_PARAMETER_ERRORS = {-30000: "type error", -40000: "range error", -50000: "optional-parameter error"}


def describe_error(code: int) -> str:
    """Human-readable meaning of a Dobot ErrorID (V4 guide ch. 5)."""
    if code in _FIXED_ERRORS:
        return _FIXED_ERRORS[code]
    for base, what in _PARAMETER_ERRORS.items():
        if base - 10000 < code < base:
            return f"{what} in parameter {base - code}"
    return "undocumented ErrorID"


def error_for_code(command: str, code: int) -> RobotError:
    """The fault for a rejected ``command``: alarm/e-stop/power-off get their own type."""
    message = f"{command!r} rejected with ErrorID {code} ({describe_error(code)})"
    if code == -2:
        return RobotAlarm(message)
    if code == -3:
        return RobotEStop(message)
    if code == -4:
        return RobotPowerOff(message)
    return RobotCommandError(command, code, describe_error(code))


def mode_fault(mode: int, protocol: ProtocolVersion, *, collision_flag: bool = False) -> RobotError | None:
    """The fault a feedback robot mode reports (alarm, collision, power-off), else None.

    V3 has no collision mode (11 is JOG there; a V3 collision is an alarm, mode 9) and no
    power-off mode (3 is reserved).
    """
    if mode == RobotMode.ERROR:
        return RobotAlarm(f"robot mode {mode} (ERROR): the controller is in alarm")
    if protocol == "v4" and (mode == RobotMode.COLLISION or collision_flag):
        return RobotCollision(f"robot mode {mode} (COLLISION): the controller detected a collision and stopped")
    if protocol == "v4" and mode == RobotMode.POWER_OFF:
        return RobotPowerOff(f"robot mode {mode} (POWEROFF)")
    return None


# --- feedback packet ----------------------------------------------------------------------
_OFF_LEN = 0
_OFF_DI = 8
_OFF_DO = 16
_OFF_MODE = 24
_OFF_TIMESTAMP = 32
_OFF_TEST_VALUE = 48
_OFF_SPEED_SCALING = 64
_OFF_Q_ACTUAL = 432
_OFF_QD_ACTUAL = 480
_OFF_TOOL_VECTOR_ACTUAL = 624
_OFF_ENABLE_STATUS = 1026
_OFF_ERROR_STATUS = 1029
_OFF_ROBOT_TYPE = 1031
_OFF_COLLISION_STATE = 1038  # V4 only
_OFF_CURRENT_COMMAND_ID = 1112  # V4.3.0+ only


@dataclass(frozen=True)
class Feedback:
    """One decoded feedback packet, in SI units.

    Attributes:
        mode: RobotMode (see :class:`RobotMode`).
        q_rad: (6,) QActual [rad].
        qd_rad_s: (6,) QDActual [rad/s].
        tcp_pose: (6,) ToolVectorActual: x, y, z [m] and rx, ry, rz [rad] (fixed-axis XYZ).
        timestamp_ms: controller time stamp [ms].
        digital_inputs: controller DI bitfield.
        digital_outputs: controller DO bitfield.
        speed_scaling: trajectory-limiter speed scaling.
        enabled: EnableStatus.
        error: ErrorStatus.
        robot_type: 5 = CR5, 115 = CR5 V2 / CR5A.
        collision: CollisionState (V4; always False on V3).
        current_command_id: CurrentCommandId (V4; None on V3).
    """

    mode: int
    q_rad: NDArray[np.float64]
    qd_rad_s: NDArray[np.float64]
    tcp_pose: NDArray[np.float64]
    timestamp_ms: int = 0
    digital_inputs: int = 0
    digital_outputs: int = 0
    speed_scaling: float = 1.0
    enabled: bool = False
    error: bool = False
    robot_type: int = 5
    collision: bool = False
    current_command_id: int | None = None


def _tcp_to_si(vec: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.concatenate([vec[:3] / 1000.0, np.radians(vec[3:])])


def parse_feedback(packet: bytes, protocol: ProtocolVersion) -> Feedback:
    """Decode one 1440-byte feedback packet.

    Raises:
        ProtocolError: wrong size, ``len`` field != 1440, or TestValue != 0x0123456789ABCDEF
            (the stream is misaligned or not a Dobot feed).
    """
    if len(packet) != FEEDBACK_PACKET_SIZE:
        raise ProtocolError(f"feedback packet is {len(packet)} bytes, expected {FEEDBACK_PACKET_SIZE}")
    (length,) = struct.unpack_from("<H", packet, _OFF_LEN)
    if length != FEEDBACK_PACKET_SIZE:
        raise ProtocolError(f"feedback packet len field is {length}, expected {FEEDBACK_PACKET_SIZE}")
    (test_value,) = struct.unpack_from("<Q", packet, _OFF_TEST_VALUE)
    if test_value != FEEDBACK_TEST_VALUE:
        raise ProtocolError(f"feedback TestValue is {test_value:#018x}, expected {FEEDBACK_TEST_VALUE:#018x}")
    di, do, mode, stamp = struct.unpack_from("<4Q", packet, _OFF_DI)
    (speed_scaling,) = struct.unpack_from("<d", packet, _OFF_SPEED_SCALING)
    q_deg = np.frombuffer(packet, "<f8", 6, _OFF_Q_ACTUAL)
    qd_deg = np.frombuffer(packet, "<f8", 6, _OFF_QD_ACTUAL)
    tool = np.frombuffer(packet, "<f8", 6, _OFF_TOOL_VECTOR_ACTUAL)
    v4 = protocol == "v4"
    return Feedback(
        mode=int(mode),
        q_rad=np.radians(q_deg),
        qd_rad_s=np.radians(qd_deg),
        tcp_pose=_tcp_to_si(tool),
        timestamp_ms=int(stamp),
        digital_inputs=int(di),
        digital_outputs=int(do),
        speed_scaling=float(speed_scaling),
        enabled=packet[_OFF_ENABLE_STATUS] != 0,
        error=packet[_OFF_ERROR_STATUS] != 0,
        robot_type=packet[_OFF_ROBOT_TYPE],
        collision=v4 and packet[_OFF_COLLISION_STATE] != 0,
        current_command_id=struct.unpack_from("<Q", packet, _OFF_CURRENT_COMMAND_ID)[0] if v4 else None,
    )


def build_feedback(fb: Feedback, protocol: ProtocolVersion) -> bytes:
    """Encode ``fb`` as a 1440-byte packet (the inverse of :func:`parse_feedback`)."""
    buf = bytearray(FEEDBACK_PACKET_SIZE)
    struct.pack_into("<H", buf, _OFF_LEN, FEEDBACK_PACKET_SIZE)
    struct.pack_into("<4Q", buf, _OFF_DI, fb.digital_inputs, fb.digital_outputs, fb.mode, fb.timestamp_ms)
    struct.pack_into("<Q", buf, _OFF_TEST_VALUE, FEEDBACK_TEST_VALUE)
    struct.pack_into("<d", buf, _OFF_SPEED_SCALING, fb.speed_scaling)
    tool = np.concatenate([np.asarray(fb.tcp_pose[:3]) * 1000.0, np.degrees(fb.tcp_pose[3:])])
    struct.pack_into("<6d", buf, _OFF_Q_ACTUAL, *np.degrees(fb.q_rad))
    struct.pack_into("<6d", buf, _OFF_QD_ACTUAL, *np.degrees(fb.qd_rad_s))
    struct.pack_into("<6d", buf, _OFF_TOOL_VECTOR_ACTUAL, *tool)
    buf[_OFF_ENABLE_STATUS] = int(fb.enabled)
    buf[_OFF_ERROR_STATUS] = int(fb.error)
    buf[_OFF_ROBOT_TYPE] = fb.robot_type
    if protocol == "v4":
        buf[_OFF_COLLISION_STATE] = int(fb.collision)
        struct.pack_into("<Q", buf, _OFF_CURRENT_COMMAND_ID, fb.current_command_id or 0)
    return bytes(buf)
