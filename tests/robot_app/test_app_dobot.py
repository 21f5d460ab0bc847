"""The state machine driving the real Dobot driver against the wire-level fake controller.

Faults (alarm, e-stop, dropped connection) are injected as the machine enters each motion state;
every run must end in SAFE_STOP with a non-zero exit, no motion command accepted after the fault
(the one already in flight is refused by the controller, which is how the driver learns of it),
and an ``events.jsonl`` that parses to its last event.
"""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.app_config import StopConfig
from robot_app.backends.dobot import AG95GripperConfig, DobotAG95Gripper, DobotCR5Robot
from robot_app.backends.factory import Devices, make_devices
from robot_app.backends.mock import MockCamera
from robot_app.backends.mock.devices import MockWorld
from robot_app.kinematics import RobotModel
from robot_app.runlog import RunLog, read_events
from robot_app.session import open_session
from tests.fakes.dobot_controller import MOTION_COMMANDS, FakeAG95, FakeDobotController, Fault
from tests.robot_app.app_helpers import TopObjectEstimator, app_config, cube_scene

MOTION_STATES = ["HOME", "MOVE_REF", "MOVE_AUX", "PREGRASP", "APPROACH", "LIFT", "PLACE"]


class JointSyncedCamera(MockCamera):
    """The mock camera rendering from wherever the (fake) controller says the arm is."""

    def __init__(self, shared: MockWorld, robot: DobotCR5Robot) -> None:
        super().__init__(shared)
        self.robot = robot

    def read(self, timeout_s: float = 5.0):
        self.shared.q = self.robot.joint_positions()
        return super().read(timeout_s)


def run_against_fake(tmp_path, protocol: str, fault: Fault | None, state: str | None):
    # The fake gripper never takes the cube off the mock table: one attempt per run.
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"), stop=StopConfig(max_attempts=1))
    model = RobotModel.from_config(cfg.robot_config)
    mock = make_devices(cfg, model)
    # The arm starts 15 deg of base rotation away from home, so HOME is a real motion: from home itself
    # its one MovJ could finish before a fault scheduled on it lands, which then showed in MOVE_REF.
    start_deg = tuple(np.rad2deg(model.home_q) + np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    with FakeDobotController(protocol, q_deg=start_deg, enabled=True, joint_speed_deg_s=3000.0,
                             gripper=FakeAG95(object_width_m=0.05)) as fake:
        robot = DobotCR5Robot(fake.robot_config(execution="movj"))
        gripper = DobotAG95Gripper(robot, AG95GripperConfig(init_timeout_s=2.0, poll_period_s=0.005))
        devices = Devices(robot, JointSyncedCamera(mock.mock_world, robot), gripper)
        with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator(), devices=devices) as session:
            if fault is not None:
                log_event = RunLog.event

                def inject(self, kind, **fields):
                    if kind == "state" and fields.get("state") == state:
                        fake.schedule(fault, after_motion_commands=1)
                    return log_event(self, kind, **fields)

                session.runlog.event = inject.__get__(session.runlog)
            summary = session.run()
        return summary, fake, read_events(tmp_path / "run" / "events.jsonl")


@pytest.mark.parametrize("protocol", ["v4", "v3"])
def test_a_full_cycle_runs_on_the_dobot_driver(tmp_path, protocol):
    summary, fake, events = run_against_fake(tmp_path, protocol, None, None)
    assert summary.stop_reason == "ATTEMPT_LIMIT" and summary.attempts == 1 and summary.successes == 1, summary
    assert any(c.name in MOTION_COMMANDS for c in fake.commands())
    assert events[-1]["kind"] == "summary"


@pytest.mark.parametrize("fault", [Fault.ALARM, Fault.ESTOP, Fault.DROP])
@pytest.mark.parametrize("state", MOTION_STATES)
def test_fault_in_each_motion_state_ends_in_safe_stop(tmp_path, fault, state):
    summary, fake, events = run_against_fake(tmp_path, "v4", fault, state)
    assert summary.final_state == "SAFE_STOP" and summary.exit_code == 1, summary
    assert f"in {state}:" in summary.fault
    # The driver learns of the fault from the controller: at most the one motion command in flight
    # meets it (and is refused); nothing is accepted or sent after that.
    motion_after = [c for c in fake.commands()[fake.fault_index:] if c.name in MOTION_COMMANDS]
    assert len(motion_after) <= 1 and all(c.code != 0 for c in motion_after), motion_after
    assert events[-1]["kind"] == "summary" and events[-1]["final_state"] == "SAFE_STOP"
    seq = [e["state"] for e in events if e["kind"] == "state"]
    assert seq[-2:] == [state, "SAFE_STOP"]
