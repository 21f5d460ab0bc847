"""Tool-flange grippers (AG-95 over tool RS-485 Modbus, digital outputs) against the fake controller."""

from __future__ import annotations

import time

import pytest

from robot_app.backends.base import DeviceNotConnectedError, GripperError, RobotCommandError
from robot_app.backends.dobot import (
    AG95GripperConfig,
    DigitalGripperConfig,
    DobotAG95Gripper,
    DobotCR5Robot,
    DobotDigitalGripper,
)
from tests.fakes.dobot_controller import FakeAG95, FakeDobotController

PROTOCOLS = ["v4", "v3"]
AG95 = AG95GripperConfig(speed_percent=100, poll_period_s=0.005, init_timeout_s=1.0, tool_power_settle_s=0.0)
# Bus set-up commands per controller version, in order (robot-stack.md section 3: tool mode, tool
# power, line settings, Modbus master; V3 guide for SetTerminal485/ModbusCreate).
SETUP = {
    "v4": ["settoolmode", "settoolpower", "settool485", "modbusrtucreate"],
    "v3": ["settoolmode", "settoolpower", "setterminal485", "modbuscreate"],
}
# String parameters as the guides write them, double-quoted.
LINE_SETTINGS = {"v4": 'SetTool485(115200,"N",1)', "v3": 'SetTerminal485(115200,8,"N",1)'}


def _connected(protocol: str, gripper: FakeAG95 | None = None):
    fake = FakeDobotController(protocol, gripper=gripper).start()
    robot = DobotCR5Robot(fake.robot_config())
    robot.connect()
    return fake, robot


@pytest.fixture(params=PROTOCOLS)
def protocol(request):
    return request.param


@pytest.fixture
def rig(request, protocol):
    """(fake, robot) with an AG-95 that meets an object ``request.param`` metres wide (None: no object)."""
    object_width_m = getattr(request, "param", None)
    fake, robot = _connected(protocol, FakeAG95(object_width_m=object_width_m))
    yield fake, robot
    robot.disconnect()
    fake.stop()


# --- AG-95 --------------------------------------------------------------------------------
@pytest.mark.parametrize("rig", [0.04], indirect=True)
def test_ag95_initialises_and_detects_an_object(rig, protocol):
    fake, robot = rig
    with DobotAG95Gripper(robot, AG95) as gripper:
        names = [c.name for c in fake.commands("dashboard")]
        start = names.index(SETUP[protocol][0])
        assert names[start : start + len(SETUP[protocol])] == SETUP[protocol]
        assert fake.gripper.init_count == 1
        assert fake.gripper.registers[FakeAG95.FORCE] == AG95.force_percent
        assert gripper.width() == pytest.approx(AG95.max_width_m)  # initialisation ends open
        result = gripper.close()
        assert result.object_detected
        assert result.width_m == pytest.approx(0.04, abs=0.001)
        assert gripper.width() == pytest.approx(0.04, abs=0.001)
        gripper.open()
        assert gripper.width() == pytest.approx(AG95.max_width_m, abs=0.001)
    assert not any(c.name == "modbusclose" and c.code != 0 for c in fake.commands())
    assert fake.commands()[-1].name == "modbusclose"


def test_ag95_powers_the_tool_port_in_order_with_quoted_strings(rig, protocol):
    # Issue 14 item 2 (V3 never powered the tool port) and item 7 (strings unquoted).
    fake, robot = rig
    with DobotAG95Gripper(robot, AG95) as gripper:
        gripper.close()
    sent = fake.commands("dashboard")
    names = [c.name for c in sent]
    start = names.index("settoolmode")
    setup = sent[start : start + len(SETUP[protocol])]
    assert [c.name for c in setup] == SETUP[protocol] and all(c.code == 0 for c in setup)
    assert setup[0].text == "SetToolMode(1,0)" and setup[1].text == "SetToolPower(1)"
    assert setup[1].at_s - setup[0].at_s >= 0.004 and setup[2].at_s - setup[1].at_s >= 0.004
    assert setup[2].text == LINE_SETTINGS[protocol]
    writes = [c for c in sent if c.name == "setholdregs"]
    assert writes and all(c.text.endswith(',"U16")') and c.code == 0 for c in writes)
    assert all(c.text.endswith(',"U16")') for c in sent if c.name == "getholdregs")


def test_the_fake_rejects_unquoted_strings(robot_only, protocol):
    fake, robot = robot_only
    command, position = ("SetTool485(115200,N,1)", 2) if protocol == "v4" else ("SetTerminal485(115200,8,N,1)", 3)
    with pytest.raises(RobotCommandError) as info:
        robot.command(command)
    assert info.value.code == -30000 - position  # a type error of the string parameter


def test_ag95_close_on_nothing_is_not_detected(rig):
    fake, robot = rig
    with DobotAG95Gripper(robot, AG95) as gripper:
        result = gripper.close()
    assert not result.object_detected
    assert result.width_m == pytest.approx(0.0, abs=AG95.position_tolerance_permille / 1000 * AG95.max_width_m)


def test_ag95_skips_initialisation_when_already_initialised(rig):
    fake, robot = rig
    with DobotAG95Gripper(robot, AG95):
        pass
    with DobotAG95Gripper(robot, AG95) as gripper:
        gripper.close()
    assert fake.gripper.init_count == 1


def test_ag95_move_timeout_raises_gripper_error(rig):
    fake, robot = rig
    with DobotAG95Gripper(robot, AG95) as gripper:
        fake.gripper.stuck = True
        t0 = time.monotonic()
        with pytest.raises(GripperError, match="did not finish within 0.2"):
            gripper.close(timeout_s=0.2)
        assert time.monotonic() - t0 < 1.0


def test_ag95_initialisation_timeout_closes_the_master(protocol):
    fake, robot = _connected(protocol, FakeAG95(init_time_s=10.0))
    try:
        with pytest.raises(GripperError, match="initialisation"):
            DobotAG95Gripper(robot, AG95GripperConfig(init_timeout_s=0.2, tool_power_settle_s=0.0)).connect()
        assert fake.commands()[-1].name == "modbusclose" and fake.commands()[-1].code == 0
    finally:
        robot.disconnect()
        fake.stop()


@pytest.mark.parametrize("bus", ["wrong-slave", "no-gripper"])
def test_ag95_without_an_answer_on_the_bus(protocol, bus):
    fake, robot = _connected(protocol, FakeAG95(slave_id=2) if bus == "wrong-slave" else None)
    try:
        with pytest.raises(GripperError, match="ErrorID -1"):
            DobotAG95Gripper(robot, AG95).connect()
    finally:
        robot.disconnect()
        fake.stop()


def test_grippers_need_a_connected_robot():
    with FakeDobotController("v4") as fake:
        robot = DobotCR5Robot(fake.robot_config())
        with pytest.raises(DeviceNotConnectedError):
            DobotAG95Gripper(robot, AG95).connect()
        with pytest.raises(DeviceNotConnectedError):
            DobotDigitalGripper(robot, DigitalGripperConfig(close_output=1)).connect()
        assert not fake.commands()


# --- digital outputs ----------------------------------------------------------------------
@pytest.fixture
def robot_only(protocol):
    fake, robot = _connected(protocol)
    yield fake, robot
    robot.disconnect()
    fake.stop()


IMMEDIATE = {"v4": "tooldoinstant", "v3": "tooldoexecute"}


def test_digital_single_output(robot_only, protocol):
    fake, robot = robot_only
    cfg = DigitalGripperConfig(close_output=1, level=1, settle_s=0.01)
    with DobotDigitalGripper(robot, cfg) as gripper:
        assert not gripper.senses_objects
        result = gripper.close()
        assert fake.tool_do == {1: 1, 2: 0}
        assert (result.object_detected, result.width_m) == (False, cfg.closed_width_m)
        assert gripper.width() == cfg.closed_width_m
        gripper.open()
        assert fake.tool_do == {1: 0, 2: 0}
        assert gripper.width() == cfg.open_width_m
    assert [c.name for c in fake.commands()[-2:]] == [IMMEDIATE[protocol]] * 2


def test_digital_double_valve_releases_the_other_side_first(robot_only):
    fake, robot = robot_only
    cfg = DigitalGripperConfig(close_output=2, open_output=1, level=0, settle_s=0.0)
    with DobotDigitalGripper(robot, cfg) as gripper:
        gripper.close()
        assert fake.tool_do == {1: 1, 2: 0}  # active low: close side low, open side high
        assert [c.text[-4:] for c in fake.commands()[-2:]] == ["1,1)", "2,0)"]
        gripper.open()
        assert fake.tool_do == {1: 0, 2: 1}
        assert [c.text[-4:] for c in fake.commands()[-2:]] == ["2,1)", "1,0)"]


def test_digital_queued_outputs_switch_through_the_motion_queue(robot_only):
    fake, robot = robot_only
    with DobotDigitalGripper(robot, DigitalGripperConfig(close_output=1, queued=True, settle_s=0.05)) as gripper:
        gripper.close()
    assert fake.commands()[-1].name == "tooldo"
    assert fake.tool_do[1] == 1


@pytest.mark.parametrize(("level", "detected"), [(1, True), (0, False)])
def test_digital_object_input(robot_only, level, detected):
    fake, robot = robot_only
    fake.tool_di[2] = level
    cfg = DigitalGripperConfig(close_output=1, object_input=2, object_level=1, settle_s=0.0)
    with DobotDigitalGripper(robot, cfg) as gripper:
        assert gripper.senses_objects
        assert gripper.close().object_detected is detected
    assert fake.commands()[-1].text == "ToolDI(2)"
