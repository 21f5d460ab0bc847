"""robot-check against the wire-level fake controller: a correct cell passes, a wrong tool frame fails."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from robot_app.backends.base import Camera, CameraIntrinsics, RGBDFrame
from robot_app.backends.dobot import AG95GripperConfig, DobotAG95Gripper, DobotCR5Robot
from robot_app.backends.factory import Devices, make_devices
from robot_app.kinematics import RobotModel
from robot_app.robot_check import CheckOptions, Status, main, run_checks
from tests.fakes.dobot_controller import MOTION_COMMANDS, FakeAG95, FakeDobotController, FakeKinematics, Fault
from tests.robot_app.app_helpers import REPO, app_config, cube_scene

# Loose rate and latency limits: the fake runs in this test process, which a loaded machine starves.
OPTIONS = CheckOptions(configurations=8, min_feedback_hz=0.01, max_latency_ms=5000.0, feedback_window_s=0.5,
                       latency_samples=5)
AG95 = AG95GripperConfig(speed_percent=100, poll_period_s=0.005, init_timeout_s=2.0, tool_power_settle_s=0.0)
WRONG_TOOL = FakeKinematics(tool_offset_mm=(0.0, 0.0, 5.0))


class _BlindCamera(Camera):
    """A camera whose depth is all invalid."""

    def __init__(self) -> None:
        self._connected = False
        self._k = CameraIntrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._k

    def read(self, timeout_s: float = 5.0) -> RGBDFrame:
        return RGBDFrame(np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.float32), self._k, 0.0)


@pytest.fixture
def cell(tmp_path, request):
    """(cfg, model, fake, devices) factory: the mock world's camera, the fake's arm and AG-95."""
    made = []

    def build(protocol: str = "v4", kinematics: FakeKinematics | None = None, camera: Camera | None = None):
        cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
        model = RobotModel.from_config(cfg.robot_config)
        mock = make_devices(cfg, model)  # looks at the one-cube table from home
        fake = FakeDobotController(protocol, q_deg=tuple(np.degrees(model.home_q)), enabled=True,
                                   joint_speed_deg_s=3000.0, kinematics=kinematics, gripper=FakeAG95()).start()
        made.append(fake)
        robot = DobotCR5Robot(fake.robot_config(execution="movj", speed_factor_percent=30))
        devices = Devices(robot, camera or mock.camera, DobotAG95Gripper(robot, AG95))
        return cfg, model, fake, devices

    yield build
    for fake in made:
        fake.stop()


def _by_name(report) -> dict:
    return {c.name: c for c in report.checks}


@pytest.mark.parametrize("protocol", ["v4", "v3"])
def test_robot_check_passes_against_the_fake(cell, protocol):
    cfg, model, fake, devices = cell(protocol)
    report = run_checks(cfg, model, devices, OPTIONS)
    checks = _by_name(report)
    assert report.ok and [c.status for c in report.checks] == [Status.PASS] * 4, report.to_dict()
    controller = checks["controller"].details
    assert (controller["mode"], controller["robot_type"], controller["alarm_ids"]["controller"]) == (5, 5, [])
    kin = checks["kinematics"]
    # The fake computes like the vendor's xacro (+-0.35 mm joint 3/4 offsets); the URDF drops them.
    assert 0.05 < kin.details["worst_mm"] < 0.75 and kin.details["worst_deg"] < 1e-3
    assert "sub-millimetre" in kin.summary
    sources = [s["source"] for s in kin.details["samples"]]
    assert sources == ["GetPose"] + [{"v4": "PositiveKin", "v3": "PositiveSolution"}[protocol]] * 8
    assert checks["gripper"].details["open_width_m"] == pytest.approx(0.095, abs=0.002)
    assert checks["camera"].details["valid_depth_fraction"] > 0.5
    assert not any(c.name in MOTION_COMMANDS for c in fake.commands())  # no motion without --move
    assert not (devices.robot.is_connected or devices.gripper.is_connected or devices.camera.is_connected)


def test_an_exact_controller_model_is_reported_as_agreeing(cell):
    cfg, model, _, devices = cell("v4", FakeKinematics(vendor_offsets=False), _BlindCamera())
    kin = _by_name(run_checks(cfg, model, devices, OPTIONS))["kinematics"]
    assert kin.status is Status.PASS and kin.details["worst_mm"] < 1e-3 and "agree" in kin.summary


def test_robot_check_fails_on_a_wrong_tool_offset(cell):
    cfg, model, fake, devices = cell("v4", WRONG_TOOL)
    report = run_checks(cfg, model, devices, dataclasses.replace(OPTIONS, move=True),
                        confirm=lambda prompt: True)
    checks = _by_name(report)
    kin = checks["kinematics"]
    assert not report.ok and kin.status is Status.FAIL
    assert 4.3 < kin.details["worst_mm"] < 5.7
    np.testing.assert_allclose(kin.details["constant_offset_in_flange_mm"], [0.0, 0.0, 5.0], atol=0.75)
    assert "tool 0 is not the bare flange" in kin.summary
    assert checks["motion"].status is Status.FAIL and "not run" in checks["motion"].summary
    assert not any(c.name in MOTION_COMMANDS for c in fake.commands())


def test_motion_check_visits_the_observation_poses_and_returns(cell):
    cfg, model, fake, devices = cell("v4", camera=_BlindCamera())
    options = dataclasses.replace(OPTIONS, move=True, skip=frozenset({"camera"}))
    prompts = []
    report = run_checks(cfg, model, devices, options, confirm=lambda prompt: prompts.append(prompt) or True)
    motion = _by_name(report)["motion"]
    assert report.ok and motion.status is Status.PASS, motion.summary
    assert [m["to"] for m in motion.details["moves"]] == ["home", "reference view", "auxiliary view", "home", "start"]
    assert "e-stop" in prompts[0] and "speed factor 30 %" in prompts[0]
    assert any(c.name == "movj" for c in fake.commands())
    np.testing.assert_allclose(np.radians(fake.q_deg), model.home_q, atol=2e-3)  # back at the start


def test_motion_needs_confirmation(cell):
    cfg, model, fake, devices = cell("v4", camera=_BlindCamera())
    options = dataclasses.replace(OPTIONS, move=True, skip=frozenset({"camera"}))
    motion = _by_name(run_checks(cfg, model, devices, options, confirm=lambda prompt: False))["motion"]
    assert motion.status is Status.FAIL and "not confirmed" in motion.summary
    assert not any(c.name in MOTION_COMMANDS for c in fake.commands())


def test_a_latched_estop_and_a_blind_camera_fail(cell):
    cfg, model, fake, devices = cell("v4", camera=_BlindCamera())
    fake.trigger(Fault.ESTOP)
    report = run_checks(cfg, model, devices, OPTIONS)
    checks = _by_name(report)
    assert not report.ok
    assert checks["controller"].status is Status.FAIL and "RobotEStop" in checks["controller"].summary
    assert checks["kinematics"].status is Status.SKIPPED and checks["gripper"].status is Status.SKIPPED
    assert checks["camera"].status is Status.FAIL and "0.0 % of the pixels" in checks["camera"].summary


def test_slow_feedback_and_replies_fail_the_controller_check(cell):
    cfg, model, _, devices = cell("v4", camera=_BlindCamera())
    options = dataclasses.replace(OPTIONS, min_feedback_hz=1e6, max_latency_ms=1e-6,
                                  skip=frozenset({"kinematics", "gripper", "camera"}))
    controller = _by_name(run_checks(cfg, model, devices, options))["controller"]
    assert controller.status is Status.FAIL
    assert "Hz < 1e+06 Hz" in controller.summary and "reply latency" in controller.summary


# --- command line -------------------------------------------------------------------------
def _lab_config(tmp_path: Path, fake: FakeDobotController) -> Path:
    robot = {"host": "127.0.0.1", "protocol": fake.protocol, "dashboard_port": fake.ports["dashboard"],
             "motion_port": fake.ports.get("motion", 30003), "feedback_port": fake.ports["feedback"],
             "execution": "movj",
             "reply_timeout_s": 2.0, "feedback_timeout_s": 3.0}
    data = {"robot_config": str(REPO / "configs" / "robot" / "cr5.yaml"), "backend": "real",
            "robot": {"type": "dobot", "settings": robot},
            "camera": {"type": "realsense", "config_file": str(REPO / "configs" / "camera" / "d435.yaml")},
            "gripper": {"type": "ag95", "settings": {"tool_power_settle_s": 0.0, "poll_period_s": 0.005}}}
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


LOOSE = ["--skip", "camera", "--min-feedback-hz", "0.01", "--max-latency-ms", "5000"]


@pytest.mark.parametrize(("kinematics", "code"), [(None, 0), (WRONG_TOOL, 1)])
def test_cli_exit_code_and_json(tmp_path, capsys, kinematics, code):
    home = tuple(np.degrees(RobotModel.from_config(REPO / "configs" / "robot" / "cr5.yaml").home_q))
    with FakeDobotController("v4", q_deg=home, enabled=True, kinematics=kinematics, gripper=FakeAG95()) as fake:
        assert main(["--config", str(_lab_config(tmp_path, fake)), "--json", *LOOSE]) == code
    report = json.loads(capsys.readouterr().out)
    statuses = {c["name"]: c["status"] for c in report["checks"]}
    assert report["ok"] is (code == 0)
    assert statuses == {"controller": "pass", "kinematics": "pass" if code == 0 else "fail", "gripper": "pass",
                        "camera": "skipped"}


def test_cli_text_report(tmp_path, capsys):
    home = tuple(np.degrees(RobotModel.from_config(REPO / "configs" / "robot" / "cr5.yaml").home_q))
    with FakeDobotController("v3", q_deg=home, enabled=True, gripper=FakeAG95()) as fake:
        assert main(["--config", str(_lab_config(tmp_path, fake)), *LOOSE]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("robot-check:") and "Dobot v3 at 127.0.0.1" in out[0]
    assert [line.split()[:2] for line in out[1:5]] == [["PASS", "controller"], ["PASS", "kinematics"],
                                                      ["PASS", "gripper"], ["SKIPPED", "camera"]]
    assert out[-1] == "robot-check: all 3 checks passed"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--config", "no/such.yaml"], "cannot read file"),
        (["--config", str(REPO / "configs" / "app" / "mock_demo.yaml")], "backend is 'mock'"),
        (["--config", str(REPO / "configs" / "app" / "cr5_d435.yaml"), "--tolerance-mm", "0"], "tolerance_mm"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(capsys, args, message):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("robot-check: ") and message in err[0]


def test_cli_rejects_an_unknown_check():
    with pytest.raises(SystemExit) as info:
        main(["--config", "x.yaml", "--skip", "motion"])
    assert info.value.code == 2
