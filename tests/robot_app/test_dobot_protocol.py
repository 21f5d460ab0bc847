"""Dobot wire protocol: command text, reply parsing and framing, ErrorIDs, feedback packets, configs."""

from __future__ import annotations

import socket
import struct
import threading

import numpy as np
import pytest

from estimator.config import ConfigError, from_dict
from robot_app.backends.base import (
    RobotAlarm,
    RobotCollision,
    RobotCommandError,
    RobotConnectionError,
    RobotEStop,
    RobotPowerOff,
    RobotTimeout,
)
from robot_app.backends.dobot.config import AG95GripperConfig, DigitalGripperConfig, DobotConfig
from robot_app.backends.dobot.protocol import (
    AlarmIds,
    Feedback,
    FeedbackFramer,
    ProtocolError,
    ReplyFramer,
    build_feedback,
    classify_fault,
    describe_error,
    error_for_code,
    format_command,
    get_pose_command,
    mode_fault,
    movj_joint_command,
    parse_error_ids,
    parse_feedback,
    parse_pose,
    parse_reply,
    positive_kin_command,
    servoj_command,
    stop_command,
    tool_do_command,
)
from robot_app.backends.dobot.transport import CommandChannel

Q_DEG = np.array([10.0, -20.0, 30.0, 0.0, 90.0, -45.0])


# --- requests -----------------------------------------------------------------------------
def test_format_command_numbers_sequences_and_named():
    assert format_command("EnableRobot") == "EnableRobot()"
    assert format_command("SpeedFactor", 30) == "SpeedFactor(30)"
    assert format_command("X", 1.5, -0.25, 2.0, 1e-9) == "X(1.5,-0.25,2,0)"
    assert format_command("MovJ", joint=[1, 2.5]) == "MovJ(joint={1,2.5})"


def test_format_command_quotes_strings_as_the_guides_show():
    # Issue 14 item 7: the guides write SetHoldRegs(...,"U16"), SetTool485(115200,"N",1).
    assert format_command("SetHoldRegs", 0, 259, 1, [500], "U16") == 'SetHoldRegs(0,259,1,{500},"U16")'
    assert format_command("SetTerminal485", 115200, 8, "N", 1) == 'SetTerminal485(115200,8,"N",1)'
    assert format_command("ModbusCreate", "127.0.0.1", 60000, 1, 1) == 'ModbusCreate("127.0.0.1",60000,1,1)'
    for bad in ('a"b', "x)", "tab\t", "é"):
        with pytest.raises(ValueError, match="string parameter"):
            format_command("X", bad)


def test_format_command_rejects_bad_input():
    with pytest.raises(ValueError, match="non-finite"):
        format_command("X", float("nan"))
    with pytest.raises(ValueError, match="invalid command name"):
        format_command("Mov J", 1)


def test_servoj_syntax_differs_between_v4_and_v3():
    q = np.radians(Q_DEG)
    assert servoj_command(q, 0.03, 50, 500, "v4") == "ServoJ(10,-20,30,0,90,-45,t=0.03,aheadtime=50,gain=500)"
    assert servoj_command(q, 0.03, 50, 500, "v3") == "ServoJ(10,-20,30,0,90,-45,0.03,50,500)"
    with pytest.raises(ValueError, match="6 joint"):
        servoj_command(q[:5], 0.03, 50, 500, "v4")


def test_joint_movj_stop_and_tool_do_per_version():
    q = np.radians(Q_DEG)
    assert movj_joint_command(q, "v4") == "MovJ(joint={10,-20,30,0,90,-45})"
    assert movj_joint_command(q, "v3") == "JointMovJ(10,-20,30,0,90,-45)"
    assert (stop_command("v4"), stop_command("v3")) == ("Stop()", "ResetRobot()")
    assert tool_do_command(1, 1, queued=False, protocol="v4") == "ToolDOInstant(1,1)"
    assert tool_do_command(2, 0, queued=False, protocol="v3") == "ToolDOExecute(2,0)"
    assert tool_do_command(1, 0, queued=True, protocol="v4") == "ToolDO(1,0)"


def test_kinematics_queries_per_version():
    q = np.radians(Q_DEG)
    assert get_pose_command("v4") == "GetPose(user=0,tool=0)"
    assert get_pose_command("v3") == "GetPose(0,0)"
    assert positive_kin_command(q, "v4") == "PositiveKin(10,-20,30,0,90,-45,user=0,tool=0)"
    assert positive_kin_command(q, "v3") == "PositiveSolution(10,-20,30,0,90,-45,0,0)"
    # The V3 guide's example reply for PositiveSolution(0,0,-90,0,90,0,...).
    pose = parse_pose(parse_reply("0,{473.000000,-141.000000,469.000000,-180.000000,-0.000000,-90.000000},X()"))
    np.testing.assert_allclose(pose, [0.473, -0.141, 0.469, -np.pi, 0.0, -np.pi / 2])
    with pytest.raises(ProtocolError, match="6-value pose"):
        parse_pose(parse_reply("0,{1,2,3},GetPose()"))


# --- replies and framing ------------------------------------------------------------------
def test_parse_reply_values_and_echo():
    reply = parse_reply("0,{0.5,-1,90},GetAngle()")
    assert reply.ok and reply.echo == "GetAngle()"
    assert reply.floats() == (0.5, -1.0, 90.0)
    assert parse_reply(" -10000,{},Mov(1,2)").code == -10000
    assert parse_reply("0,{},EnableRobot()").values == ()
    assert parse_reply("0,{7}").ints() == (7,)
    nested = parse_reply("0,{[[-2],[],[]]},GetErrorID()")
    assert nested.values == ("[[-2],[],[]]",) and nested.echo == "GetErrorID()"
    with pytest.raises(ProtocolError, match="non-integer"):
        parse_reply("0,{1.5},X()").ints()


@pytest.mark.parametrize("text", ["", "ok", "0,EnableRobot()", "0,{1,2", "x,{},A()"])
def test_parse_reply_rejects_malformed(text):
    with pytest.raises(ProtocolError):
        parse_reply(text)


def test_framer_joins_split_replies_and_separates_concatenated_ones():
    framer = ReplyFramer()
    framer.feed(b"0,{1,2")
    assert framer.pop() is None
    framer.feed(b"},GetA")
    framer.feed(b"ngle();0,{},A();\r\n-2,{},B();0,")
    assert [framer.pop(), framer.pop(), framer.pop(), framer.pop()] == [
        "0,{1,2},GetAngle()",
        "0,{},A()",
        "-2,{},B()",
        None,
    ]
    framer.feed(b"{},C();")
    assert framer.pop() == "0,{},C()"


def test_framer_rejects_non_protocol_streams():
    with pytest.raises(ProtocolError, match="no ';'"):
        ReplyFramer(max_pending_bytes=64).feed(b"x" * 100)
    with pytest.raises(ProtocolError, match="non-ASCII"):
        ReplyFramer().feed(b"\xff\xfe;")


class _ScriptedPeer:
    """A raw socket peer that answers each received request with scripted bytes."""

    def __init__(self, answers: list[bytes]) -> None:
        self.client, self._server = socket.socketpair()
        self.requests: list[bytes] = []
        self._thread = threading.Thread(target=self._run, args=(answers,), daemon=True)
        self._thread.start()

    def _run(self, answers: list[bytes]) -> None:
        for answer in answers:
            data = self._server.recv(4096)
            if not data:
                return
            self.requests.append(data)
            self._server.sendall(answer)

    def close(self) -> None:
        self._server.shutdown(socket.SHUT_RDWR)  # wakes the recv() above with b""
        self._thread.join(1.0)
        self._server.close()


def test_channel_handles_two_replies_in_one_recv():
    # The peer answers the first request with both replies in one write; the second request
    # must be served from the buffered bytes.
    peer = _ScriptedPeer([b"0,{},EnableRobot();0,{3},RobotMode();"])
    channel = CommandChannel(peer.client, "dashboard", reply_timeout_s=1.0)
    try:
        assert channel.request("EnableRobot()").echo == "EnableRobot()"
        assert channel.request("RobotMode()").ints() == (3,)
    finally:
        channel.close()
        peer.close()


def test_channel_raises_typed_errors_and_breaks_on_timeout():
    peer = _ScriptedPeer([b"-2,{},MovJ(joint={0,0,0,0,0,0});", b""])
    channel = CommandChannel(peer.client, "dashboard", reply_timeout_s=0.2)
    try:
        with pytest.raises(RobotAlarm, match="ErrorID -2"):
            channel.request("MovJ(joint={0,0,0,0,0,0})")
        with pytest.raises(RobotTimeout):
            channel.request("RobotMode()")  # the peer sends nothing back
        assert channel.broken
        with pytest.raises(RobotConnectionError, match="broken"):
            channel.request("RobotMode()")
    finally:
        channel.close()
        peer.close()


def test_channel_reports_a_closed_peer():
    peer = _ScriptedPeer([])
    channel = CommandChannel(peer.client, "motion", reply_timeout_s=1.0)
    peer.close()
    with pytest.raises(RobotConnectionError):
        channel.request("Sync()")
    channel.close()


# --- error codes --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("code", "kind", "meaning"),
    [
        (-1, RobotCommandError, "queue is full"),
        (-2, RobotAlarm, "alarm"),
        (-3, RobotEStop, "emergency stop"),
        (-4, RobotPowerOff, "powered off"),
        (-5, RobotCommandError, "script is running"),
        (-6, RobotCommandError, "MoveJog"),
        (-7, RobotCommandError, "script paused"),
        (-8, RobotCommandError, "license"),
        (-10000, RobotCommandError, "unknown command"),
        (-20000, RobotCommandError, "number of parameters"),
        (-30003, RobotCommandError, "type error in parameter 3"),
        (-40001, RobotCommandError, "range error in parameter 1"),
        (-40012, RobotCommandError, "range error in parameter 12"),
        (-50002, RobotCommandError, "optional-parameter error in parameter 2"),
        (-99, RobotCommandError, "undocumented"),
    ],
)
def test_error_codes_map_to_typed_faults(code, kind, meaning):
    err = error_for_code("Cmd(1)", code)
    assert type(err) is kind
    assert meaning in describe_error(code)
    assert "Cmd(1)" in str(err) and str(code) in str(err)
    if kind is RobotCommandError:
        assert (err.command, err.code) == ("Cmd(1)", code)


def test_error_ids_parse_controller_and_servo_lists():
    ids = parse_error_ids(parse_reply("0,{[[1537,22],[],[],[5],[],[],[]]},GetErrorID()"))
    assert ids == AlarmIds((1537, 22), ((), (), (5,), (), (), ()))
    assert ids.any
    assert parse_error_ids(parse_reply("0,{[1537,2048]},GetErrorID()")) == AlarmIds((1537, 2048))
    none = parse_error_ids(parse_reply("0,{[[],[],[],[],[],[],[]]},GetErrorID()"))
    assert not none.any and parse_error_ids(parse_reply("0,{},GetErrorID()")) == AlarmIds(())
    for text in ("0,{[[1],x]},GetErrorID()", "0,{7},GetErrorID()", "0,{[[1.5]]},GetErrorID()"):
        with pytest.raises(ProtocolError, match="GetErrorID"):
            parse_error_ids(parse_reply(text))


ESTOP_IDS = (1537,)


@pytest.mark.parametrize(
    ("mode", "alarms", "codes", "protocol", "kind"),
    [
        # Issue 14 item 1: an e-stop alarm id decides, even if every reply said 0.
        (9, AlarmIds((1537,)), (), "v4", RobotEStop),
        (9, AlarmIds((1537,)), (), "v3", RobotEStop),
        (9, AlarmIds((48,)), (), "v4", RobotAlarm),
        (9, None, (-3,), "v4", RobotEStop),  # no ids readable: a -3 among the replies
        (9, AlarmIds(()), (-4,), "v4", RobotPowerOff),
        (3, AlarmIds(()), (), "v4", RobotPowerOff),
        (4, AlarmIds(()), (-4,), "v3", RobotPowerOff),  # V3 has no power-off mode
        (11, AlarmIds(()), (), "v4", RobotCollision),
        (5, AlarmIds(()), (), "v4", type(None)),
        (4, AlarmIds(()), (), "v3", type(None)),
    ],
)
def test_classify_fault_decides_from_the_controller_state(mode, alarms, codes, protocol, kind):
    fault = classify_fault(mode, protocol, alarms=alarms, estop_alarm_ids=ESTOP_IDS, reply_codes=codes)
    assert type(fault) is kind


def test_classify_fault_uses_the_error_status_byte_and_names_the_ids():
    fault = classify_fault(5, "v4", alarms=AlarmIds((48,), ((), (7,))), estop_alarm_ids=ESTOP_IDS, error_status=True)
    assert isinstance(fault, RobotAlarm) and "[48]" in str(fault) and "[7]" in str(fault)


def test_mode_faults_per_version():
    assert isinstance(mode_fault(9, "v4"), RobotAlarm)
    assert isinstance(mode_fault(9, "v3"), RobotAlarm)
    assert isinstance(mode_fault(11, "v4"), RobotCollision)
    assert isinstance(mode_fault(5, "v4", collision_flag=True), RobotCollision)
    assert isinstance(mode_fault(3, "v4"), RobotPowerOff)
    assert mode_fault(11, "v3") is None  # JOG on V3
    assert mode_fault(3, "v3") is None  # reserved on V3
    assert all(mode_fault(m, "v4") is None for m in (4, 5, 7, 10))


# --- feedback packet ----------------------------------------------------------------------
def _hand_packet(*, length=1440, test_value=0x0123456789ABCDEF, mode=7, stamp=123456, q_deg=Q_DEG) -> bytes:
    """A packet written straight from the V4 guide's offset table."""
    buf = bytearray(1440)
    struct.pack_into("<H", buf, 0, length)
    struct.pack_into("<QQQQ", buf, 8, 0b101, 0b10, mode, stamp)
    struct.pack_into("<Q", buf, 48, test_value)
    struct.pack_into("<d", buf, 64, 0.5)
    struct.pack_into("<6d", buf, 432, *q_deg)
    struct.pack_into("<6d", buf, 480, 180.0, 0, 0, 0, 0, -90.0)
    struct.pack_into("<6d", buf, 624, 500.0, -100.0, 250.0, 180.0, 0.0, 90.0)
    buf[1026], buf[1029], buf[1031], buf[1038] = 1, 0, 115, 1
    struct.pack_into("<Q", buf, 1112, 42)
    return bytes(buf)


def test_parse_hand_built_packet_converts_units():
    fb = parse_feedback(_hand_packet(), "v4")
    np.testing.assert_allclose(fb.q_rad, np.radians(Q_DEG))
    np.testing.assert_allclose(fb.qd_rad_s, [np.pi, 0, 0, 0, 0, -np.pi / 2])
    np.testing.assert_allclose(fb.tcp_pose, [0.5, -0.1, 0.25, np.pi, 0.0, np.pi / 2])
    assert (fb.mode, fb.timestamp_ms, fb.digital_inputs, fb.digital_outputs) == (7, 123456, 5, 2)
    assert (fb.enabled, fb.error, fb.robot_type, fb.collision, fb.current_command_id) == (True, False, 115, True, 42)
    assert fb.speed_scaling == 0.5


def test_v3_ignores_v4_only_fields():
    fb = parse_feedback(_hand_packet(), "v3")
    assert fb.current_command_id is None and fb.collision is False
    np.testing.assert_allclose(fb.q_rad, np.radians(Q_DEG))


def test_build_writes_documented_offsets_and_round_trips():
    rng = np.random.default_rng(3)
    fb = Feedback(
        mode=5,
        q_rad=rng.uniform(-3, 3, 6),
        qd_rad_s=rng.uniform(-1, 1, 6),
        tcp_pose=np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.uniform(-3, 3, 3)]),
        timestamp_ms=99,
        digital_inputs=3,
        enabled=True,
        error=True,
        collision=True,
        current_command_id=17,
    )
    packet = build_feedback(fb, "v4")
    assert len(packet) == 1440
    assert struct.unpack_from("<H", packet, 0) == (1440,)
    assert struct.unpack_from("<Q", packet, 48) == (0x0123456789ABCDEF,)
    assert struct.unpack_from("<Q", packet, 24) == (5,)
    np.testing.assert_allclose(struct.unpack_from("<6d", packet, 432), np.degrees(fb.q_rad))
    np.testing.assert_allclose(struct.unpack_from("<3d", packet, 624), fb.tcp_pose[:3] * 1000.0)
    assert struct.unpack_from("<Q", packet, 1112) == (17,)
    back = parse_feedback(packet, "v4")
    for name in ("q_rad", "qd_rad_s", "tcp_pose"):
        np.testing.assert_allclose(getattr(back, name), getattr(fb, name), rtol=0, atol=1e-12)
    assert (back.mode, back.timestamp_ms, back.digital_inputs, back.enabled, back.error) == (5, 99, 3, True, True)
    assert (back.collision, back.current_command_id) == (True, 17)


@pytest.mark.parametrize(
    ("packet", "message"),
    [
        (_hand_packet()[:1439], "1439 bytes"),
        (_hand_packet() + b"\0", "1441 bytes"),
        (_hand_packet(length=1400), "len field is 1400"),
        (_hand_packet(test_value=0), "TestValue"),
        (_hand_packet()[:720] + _hand_packet(stamp=123464)[:720], "start of another packet at byte 720"),
        (_hand_packet(mode=0), "robot mode 0"),
        (_hand_packet(mode=12), "robot mode 12"),
        (_hand_packet(q_deg=(np.nan, 0, 0, 0, 0, 0)), "not finite"),
    ],
)
def test_parse_rejects_invalid_packets(packet, message):
    with pytest.raises(ProtocolError, match=message):
        parse_feedback(packet, "v4")


def _stream(*stamps: int) -> list[bytes]:
    return [_hand_packet(stamp=s, q_deg=(s / 1000.0, 0, 0, 0, 0, 0)) for s in stamps]


def test_feedback_framer_passes_good_packets_in_any_chunking():
    data = b"".join(_stream(8, 16, 24))
    framer = FeedbackFramer("v4")
    got = [fb.timestamp_ms for i in range(0, len(data), 333) for fb in framer.feed(data[i : i + 333])]
    assert got == [8, 16, 24] and framer.rejected == 0


def test_feedback_framer_drops_a_spliced_packet_and_resynchronises():
    # Issue 14 item 6: the first 720 bytes of one packet, then the next packet from its start.
    a, b, c = _stream(8, 16, 24)
    framer = FeedbackFramer("v4")
    got = framer.feed(a[:720] + b + c)
    assert [fb.timestamp_ms for fb in got] == [16, 24]
    assert framer.rejected == 1 and "another packet" in framer.last_reject


def test_feedback_framer_skips_misaligned_bytes_and_stamps_going_back():
    a, b, c, d = _stream(8, 16, 24, 4)
    framer = FeedbackFramer("v4")
    got = framer.feed(b"\x00" * 100 + a + b[300:] + c + d)
    assert [fb.timestamp_ms for fb in got] == [8, 24]  # b is cut, d goes back in time
    assert framer.rejected == 3 and "went back" in framer.last_reject
    assert framer.feed(b"\xff" * 5000) == [] and framer.rejected == 4


# --- configs ------------------------------------------------------------------------------
def test_dobot_config_defaults_and_servoj_time():
    cfg = from_dict(DobotConfig, {"host": "192.168.5.1"})
    assert (cfg.protocol, cfg.dashboard_port, cfg.feedback_port, cfg.execution) == ("v4", 29999, 30004, "servoj")
    assert cfg.servoj_time_s == cfg.servo_period_s == 0.03
    assert from_dict(DobotConfig, {"host": "h", "servoj_t_s": 0.05}).servoj_time_s == 0.05


@pytest.mark.parametrize(
    ("cls", "data", "key"),
    [
        (DobotConfig, {"host": "h", "protocol": "v5"}, "protocol"),
        (DobotConfig, {"host": "h", "speed_factor_percent": 0}, "speed_factor_percent"),
        (DobotConfig, {"host": "h", "servoj_gain": 100.0}, "servoj_gain"),
        (DobotConfig, {"host": "h", "servo_period_s": 0.001}, "servo_period_s"),
        (DobotConfig, {"host": "h", "feedback_port": 70000}, "feedback_port"),
        (DobotConfig, {"host": " "}, "host"),
        (AG95GripperConfig, {"force_percent": 10}, "force_percent"),
        (DigitalGripperConfig, {"close_output": 1, "open_output": 1}, "open_output"),
        (DigitalGripperConfig, {"close_output": 3}, "close_output"),
    ],
)
def test_configs_reject_bad_values_naming_the_key(cls, data, key):
    with pytest.raises(ConfigError) as info:
        from_dict(cls, data, source="test.yaml")
    assert info.value.key == key and "test.yaml" in str(info.value)
