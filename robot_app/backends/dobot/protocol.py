"""Dobot TCP/IP wire protocol (controller V3 and V4): commands, replies, ErrorIDs, feedback packets.

Pure functions, no sockets.  This is the unit boundary: callers pass and get SI values
(rad, m); the text commands and the feedback packet carry degrees and millimetres.

* A request is ASCII ``Name(p1,...)``; a reply is ``ErrorID,{v1,...},Name(p1,...);``.
  Replies are framed on ``;`` (:class:`ReplyFramer`), never on recv boundaries.
* A non-zero ErrorID becomes a typed fault (:func:`error_for_code`); what the controller says
  about its state (robot mode, ``GetErrorID()`` alarm ids, feedback status bytes) is turned into
  the fault it means by :func:`classify_fault`.
* The feedback port sends 1440-byte little-endian packets (:func:`parse_feedback`,
  :func:`build_feedback`); offsets follow the V4 guide ch. 3 / ``dobot_api.py``.
  :class:`FeedbackFramer` cuts a byte stream into validated packets and resynchronises on
  misaligned or spliced data.
"""

from __future__ import annotations

import enum
import json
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
    "ERROR_ALARM",
    "ERROR_ESTOP",
    "ERROR_POWER_OFF",
    "FEEDBACK_PACKET_SIZE",
    "FEEDBACK_TEST_VALUE",
    "AlarmIds",
    "Feedback",
    "FeedbackFramer",
    "ProtocolError",
    "ProtocolVersion",
    "Reply",
    "ReplyFramer",
    "RobotMode",
    "build_feedback",
    "classify_fault",
    "describe_error",
    "error_for_code",
    "format_command",
    "get_pose_command",
    "mode_fault",
    "movj_joint_command",
    "parse_error_ids",
    "parse_feedback",
    "parse_pose",
    "parse_reply",
    "positive_kin_command",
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
        if not (value.isascii() and value.isprintable()) or any(c in value for c in '"(){},;'):
            raise ValueError(f"cannot send {value!r} as a string parameter")
        return f'"{value}"'
    raise TypeError(f"cannot format {type(value).__name__} as a command parameter")


def format_command(name: str, *args: object, **kwargs: object) -> str:
    """``Name(a1,...,k=v,...)``: numbers up to 6 decimals, sequences as ``{...}``, strings in double quotes.

    Strings go out quoted, as both guides show them (``SetHoldRegs(0,259,1,{500},"U16")``,
    ``SetTool485(115200,"N",1)``, ``ModbusCreate("127.0.0.1",60000,1,1)``).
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


def get_pose_command(protocol: ProtocolVersion) -> str:
    """The controller's pose of the bare flange (tool 0) in the base frame (user 0), ``GetPose``."""
    return "GetPose(user=0,tool=0)" if protocol == "v4" else "GetPose(0,0)"


def positive_kin_command(q_rad: NDArray[np.float64], protocol: ProtocolVersion) -> str:
    """The controller's forward kinematics of the flange (tool 0, user 0) at ``q_rad`` (6,) [rad]; no motion.

    V4: ``PositiveKin(j1..j6,user=0,tool=0)``; V3: ``PositiveSolution(j1..j6,0,0)``.
    """
    q = _joints_deg(q_rad)
    if protocol == "v4":
        return format_command("PositiveKin", *q, user=0, tool=0)
    return format_command("PositiveSolution", *q, 0, 0)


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


def parse_pose(reply: Reply) -> NDArray[np.float64]:
    """(6,) pose from a ``GetPose`` / ``PositiveKin`` reply: x, y, z [m], rx, ry, rz [rad] (fixed-axis XYZ)."""
    values = np.array(reply.floats(), dtype=np.float64)
    if values.shape != (6,) or not np.all(np.isfinite(values)):
        raise ProtocolError(f"reply to {reply.echo!r} is not a finite 6-value pose: {reply.values}")
    return _tcp_to_si(values)


@dataclass(frozen=True)
class AlarmIds:
    """``GetErrorID()``: the controller's alarm ids and each joint servo's.

    Attributes:
        controller: controller and algorithm alarm ids (empty when none).
        servo: one tuple of alarm ids per joint (empty tuple when the reply has no servo lists).
    """

    controller: tuple[int, ...]
    servo: tuple[tuple[int, ...], ...] = ()

    @property
    def any(self) -> bool:
        return bool(self.controller) or any(self.servo)


def parse_error_ids(reply: Reply) -> AlarmIds:
    """Parse ``{[[id,...],[id],...,[id]]}`` (controller list, then one list per joint servo).

    A flat ``{[id,...]}`` is read as the controller list alone; ``{}`` means no alarm.

    Raises:
        ProtocolError: anything else.
    """
    text = ",".join(reply.values).strip()
    if not text:
        return AlarmIds(())
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise ProtocolError(f"GetErrorID reply is not a list of id lists: {text!r}") from None

    def ids(group: object) -> tuple[int, ...]:
        if not isinstance(group, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in group):
            raise ProtocolError(f"GetErrorID reply is not a list of id lists: {text!r}")
        return tuple(group)

    if not isinstance(data, list):
        raise ProtocolError(f"GetErrorID reply is not a list of id lists: {text!r}")
    if all(isinstance(g, list) for g in data) and data:
        return AlarmIds(ids(data[0]), tuple(ids(g) for g in data[1:]))
    return AlarmIds(ids(data))


# --- error codes --------------------------------------------------------------------------
# Reply ErrorIDs that name the controller's state (V4 TCP/IP guide, ch. 5 "general error codes").
ERROR_ALARM = -2
ERROR_ESTOP = -3
ERROR_POWER_OFF = -4
_FIXED_ERRORS = {
    -1: "failed (or the 64-deep command queue is full)",
    ERROR_ALARM: "robot is in alarm",
    ERROR_ESTOP: "emergency stop",
    ERROR_POWER_OFF: "robot is powered off",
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
    if code == ERROR_ALARM:
        return RobotAlarm(message)
    if code == ERROR_ESTOP:
        return RobotEStop(message)
    if code == ERROR_POWER_OFF:
        return RobotPowerOff(message)
    return RobotCommandError(command, code, describe_error(code))


def classify_fault(
    mode: int,
    protocol: ProtocolVersion,
    *,
    alarms: AlarmIds | None,
    estop_alarm_ids: tuple[int, ...],
    error_status: bool = False,
    collision_flag: bool = False,
    reply_codes: tuple[int, ...] = (),
) -> RobotError | None:
    """The fault the controller's own state shows, most specific first, else None.

    1. an e-stop alarm id in ``GetErrorID()`` (``estop_alarm_ids``): RobotEStop, whatever
       single reply codes say (a latched e-stop may answer ``Stop()`` with 0);
    2. the robot mode (alarm, V4 collision, V4 power-off; :func:`mode_fault`), or the feedback's
       ErrorStatus byte: an alarm;
    3. what the other replies of the same diagnosis said: -3 (e-stop) turns an alarm into an
       e-stop, -4 (power off) an alarm or a disabled V3 arm (V3 has no power-off mode) into a
       power-off.

    ``alarms`` (None when ``GetErrorID()`` could not be read) are named in the message.
    """
    ids = "" if alarms is None or not alarms.any else f" (alarm ids: controller {list(alarms.controller)}, " \
        f"servos {[list(s) for s in alarms.servo]})"
    if alarms is not None and set(alarms.controller) & set(estop_alarm_ids):
        return RobotEStop(f"emergency stop: the controller reports e-stop alarm id(s) "
                          f"{sorted(set(alarms.controller) & set(estop_alarm_ids))}, robot mode {mode}{ids}")
    fault = mode_fault(mode, protocol, collision_flag=collision_flag)
    if fault is None and error_status:
        fault = RobotAlarm(f"robot mode {mode} with the ErrorStatus flag set: the controller is in alarm")
    if ERROR_ESTOP in reply_codes and (fault is None or isinstance(fault, RobotAlarm)):
        return RobotEStop(f"emergency stop: robot mode {mode} and commands rejected with ErrorID -3{ids}")
    if ERROR_POWER_OFF in reply_codes and (isinstance(fault, RobotAlarm)
                                           or (fault is None and mode == RobotMode.DISABLED)):
        return RobotPowerOff(f"the arm is powered off: robot mode {mode} and commands rejected with ErrorID -4{ids}")
    if fault is not None and ids:
        return type(fault)(f"{fault}{ids}")
    return fault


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


_ROBOT_MODES = frozenset(int(m) for m in RobotMode)
_LEN_BYTES = struct.pack("<H", FEEDBACK_PACKET_SIZE)
_TEST_VALUE_BYTES = struct.pack("<Q", FEEDBACK_TEST_VALUE)
# Every field the driver reads lies below this offset; a packet start after it cannot be seen
# inside one packet, but it also cannot have overwritten anything that is decoded.
_HEADER_END = _OFF_TEST_VALUE + len(_TEST_VALUE_BYTES)


def _packet_start(data: bytes | bytearray, begin: int) -> int:
    """Offset >= ``begin`` of the first packet header (``len`` field + TestValue 48 bytes on), or -1."""
    at = begin + _OFF_TEST_VALUE
    while (at := data.find(_TEST_VALUE_BYTES, at)) >= 0:
        start = at - _OFF_TEST_VALUE
        if data[start : start + len(_LEN_BYTES)] == _LEN_BYTES:
            return start
        at += 1
    return -1


def parse_feedback(packet: bytes, protocol: ProtocolVersion) -> Feedback:
    """Decode one 1440-byte feedback packet.

    Raises:
        ProtocolError: wrong size, ``len`` field != 1440, TestValue != 0x0123456789ABCDEF (the
            stream is misaligned or not a Dobot feed), the header of another packet inside this
            one (a packet cut short and spliced onto the next), a robot mode outside 1..11, or
            non-finite joints / TCP pose.
    """
    if len(packet) != FEEDBACK_PACKET_SIZE:
        raise ProtocolError(f"feedback packet is {len(packet)} bytes, expected {FEEDBACK_PACKET_SIZE}")
    (length,) = struct.unpack_from("<H", packet, _OFF_LEN)
    if length != FEEDBACK_PACKET_SIZE:
        raise ProtocolError(f"feedback packet len field is {length}, expected {FEEDBACK_PACKET_SIZE}")
    (test_value,) = struct.unpack_from("<Q", packet, _OFF_TEST_VALUE)
    if test_value != FEEDBACK_TEST_VALUE:
        raise ProtocolError(f"feedback TestValue is {test_value:#018x}, expected {FEEDBACK_TEST_VALUE:#018x}")
    if (inner := _packet_start(packet, 1)) >= 0:
        raise ProtocolError(f"feedback packet holds the start of another packet at byte {inner}: spliced stream")
    di, do, mode, stamp = struct.unpack_from("<4Q", packet, _OFF_DI)
    if mode not in _ROBOT_MODES:
        raise ProtocolError(f"feedback robot mode {mode} is not a RobotMode (1..11)")
    (speed_scaling,) = struct.unpack_from("<d", packet, _OFF_SPEED_SCALING)
    q_deg = np.frombuffer(packet, "<f8", 6, _OFF_Q_ACTUAL)
    qd_deg = np.frombuffer(packet, "<f8", 6, _OFF_QD_ACTUAL)
    tool = np.frombuffer(packet, "<f8", 6, _OFF_TOOL_VECTOR_ACTUAL)
    if not (np.all(np.isfinite(q_deg)) and np.all(np.isfinite(qd_deg)) and np.all(np.isfinite(tool))):
        raise ProtocolError("feedback joints or TCP pose are not finite")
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


@dataclass
class FeedbackFramer:
    """Cut the feedback byte stream into validated packets, resynchronising on bad data.

    ``feed(data)`` returns the packets completed by ``data``, in order.  A packet that fails
    :func:`parse_feedback` or whose time stamp goes backwards is dropped and counted, and the
    framer restarts at the next packet header in the buffer; bytes before a header are skipped.
    So a misaligned, spliced or corrupt stretch costs packets, never a bad state.

    Attributes:
        protocol: controller protocol of the stream.
        rejected: packets (or skipped stretches) dropped so far.
        last_reject: why the latest one was dropped.
    """

    protocol: ProtocolVersion
    rejected: int = 0
    last_reject: str = ""
    _buffer: bytearray = field(default_factory=bytearray)
    _last_stamp_ms: int | None = None

    def _reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_reject = reason

    def feed(self, data: bytes) -> list[Feedback]:
        buf = self._buffer
        buf.extend(data)
        packets: list[Feedback] = []
        while True:
            start = _packet_start(buf, 0)
            if start < 0:
                keep = _HEADER_END - 1  # a header may straddle the end of what has arrived
                if len(buf) > keep:
                    self._reject(f"{len(buf) - keep} bytes without a packet header")
                    del buf[: len(buf) - keep]
                return packets
            if start > 0:
                self._reject(f"misaligned stream: skipped {start} bytes to the next packet header")
                del buf[:start]
                continue
            if len(buf) < FEEDBACK_PACKET_SIZE:
                return packets
            try:
                fb = parse_feedback(bytes(buf[:FEEDBACK_PACKET_SIZE]), self.protocol)
            except ProtocolError as exc:
                self._reject(str(exc))
                del buf[: max(1, _packet_start(buf, 1))]
                continue
            del buf[:FEEDBACK_PACKET_SIZE]
            if self._last_stamp_ms is not None and fb.timestamp_ms < self._last_stamp_ms:
                self._reject(f"feedback time stamp went back from {self._last_stamp_ms} to {fb.timestamp_ms} ms")
                continue
            self._last_stamp_ms = fb.timestamp_ms
            packets.append(fb)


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
