"""``robot-check``: the first command on a new cell; proves the set-up before the first grasp.

Examples::

    robot-check --config configs/app/cr5_d435.yaml
    robot-check --config configs/app/cr5_d435.yaml --move          # also drives the observation poses
    robot-check --config configs/app/cr5_d435.yaml --json > check.json

Checks, in order (nothing moves unless ``--move`` is given and confirmed):

* **controller**: connects; reports the robot mode, the ``GetErrorID()`` alarm ids, the robot type,
  the feedback rate and the reply latency.  Passes without a fault, at the feedback and latency limits.
* **kinematics**: the project's model (``RobotModel.fk`` of the flange) against the controller's own:
  ``GetPose`` at the current joints and ``PositiveKin`` / ``PositiveSolution`` at a set of joint
  configurations (tool 0, user 0; no motion).  Reports the worst difference in mm and deg.  The
  CR5 URDF omits the +-0.35 mm joint 3/4 y offsets of Dobot's xacro, so up to 0.7 mm is expected
  and passes as such; a wrong URDF, tool frame or flange convention fails here.
* **gripper**: opens, closes on nothing, reads the width (the fingers move: keep them empty).
* **camera**: one frame; intrinsics, image sizes and the depth range.
* **motion** (``--move``, after confirmation): home, the reference and the auxiliary observation
  poses, home and back to the start, each planned with the model's limits and passed through the
  safety layer (joint, TCP-box and speed-factor caps) before the arm sees it.

Exit codes: 0 every check that ran passed, 1 a check failed, 2 bad command line or config.
``--json`` prints the whole report as one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import enum
import json
import logging
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from estimator.config import ConfigError, check
from robot_app.app_config import AppConfig
from robot_app.backends.base import BackendError, Camera, Gripper
from robot_app.backends.dobot import DobotCR5Robot, DobotDigitalGripper, RobotMode
from robot_app.backends.factory import Devices
from robot_app.clutter import ObservationUnreachable, plan_observation_poses
from robot_app.kinematics import RobotModel
from robot_app.planning import plan_joint_move
from robot_app.safety import GuardedRobot, SafetyLayer, SafetyViolation, check_speed_factor

__all__ = ["CheckOptions", "CheckReport", "CheckResult", "Status", "main", "reference_configurations", "run_checks"]

log = logging.getLogger(__name__)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
SKIPPABLE = ("kinematics", "gripper", "camera")
# Feedback robot type byte (offset 1031): robot-stack.md 2.7.
ROBOT_TYPES = {5: "CR5", 115: "CR5A"}
# Differences this small are numerical noise: the model and the controller agree exactly.
_EXACT_MM, _EXACT_DEG = 0.05, 0.01
_XACRO_NOTE = ("sub-millimetre, as expected: the CR5 URDF omits the +-0.35 mm joint 3/4 y offsets of Dobot's "
               "xacro (up to 0.7 mm)")


class Status(str, enum.Enum):
    PASS = "pass"
    FAIL = "fail"
    SKIPPED = "skipped"


@dataclass
class CheckResult:
    """One check: its status, a one-line summary, and machine-readable details (SI or named units)."""

    name: str
    status: Status
    summary: str
    details: dict = field(default_factory=dict)


@dataclass
class CheckReport:
    """Every check of one run; ``ok`` when none failed."""

    checks: list[CheckResult]

    @property
    def ok(self) -> bool:
        return all(c.status is not Status.FAIL for c in self.checks)

    def to_dict(self) -> dict:
        return {"ok": self.ok, "checks": [{**dataclasses.asdict(c), "status": c.status.value} for c in self.checks]}


@dataclass(frozen=True)
class CheckOptions:
    """What robot-check runs and its pass limits.

    Attributes:
        move: run the motion check (still asks ``confirm`` first).
        skip: checks not to run (``kinematics``, ``gripper``, ``camera``).
        tolerance_mm / tolerance_deg: worst model-vs-controller difference that passes [mm, deg].
        configurations: joint configurations compared through PositiveKin, besides GetPose.
        min_feedback_hz: slowest acceptable feedback packet rate (the 30004 port sends 125 Hz) [Hz].
        max_latency_ms: largest acceptable median reply latency of ``RobotMode()`` [ms].
        feedback_window_s: how long the feedback rate is measured [s].
        latency_samples: ``RobotMode()`` round trips timed.
        min_valid_depth: smallest acceptable fraction of pixels with a depth reading.
        depth_range_m: the median valid depth must lie in this range [m] (D435: from ~0.11 m).
        camera_timeout_s: wait for the camera frame [s].
    """

    move: bool = False
    skip: frozenset[str] = frozenset()
    tolerance_mm: float = 1.0
    tolerance_deg: float = 0.1
    configurations: int = 12
    min_feedback_hz: float = 100.0
    max_latency_ms: float = 50.0
    feedback_window_s: float = 1.0
    latency_samples: int = 20
    min_valid_depth: float = 0.2
    depth_range_m: tuple[float, float] = (0.11, 3.0)
    camera_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        unknown = sorted(set(self.skip) - set(SKIPPABLE))
        check(not unknown, "skip", f"unknown check(s) {unknown} (known: {', '.join(SKIPPABLE)})")
        for key in ("tolerance_mm", "tolerance_deg", "min_feedback_hz", "max_latency_ms", "feedback_window_s",
                    "camera_timeout_s"):
            value = getattr(self, key)
            check(math.isfinite(value) and value > 0, key, f"must be finite and > 0, got {value}")
        check(self.configurations >= 1, "configurations", f"must be >= 1, got {self.configurations}")
        check(self.latency_samples >= 1, "latency_samples", f"must be >= 1, got {self.latency_samples}")
        check(0 <= self.min_valid_depth <= 1, "min_valid_depth", f"must be in [0, 1], got {self.min_valid_depth}")
        lo, hi = self.depth_range_m
        check(0 <= lo < hi, "depth_range_m", f"must be 0 <= low < high, got {self.depth_range_m}")


# --- joint configurations -----------------------------------------------------------------------
def reference_configurations(model: RobotModel, cfg: AppConfig, count: int, seed: int = 0) -> NDArray[np.float64]:
    """(N, 6) joint configurations [rad] for the kinematics comparison, inside the model's limits.

    Home, the drop pose, the V3 guide's PositiveSolution example (0, 0, -90, 0, 90, 0 deg), then
    ``count - 3`` seeded uniform samples: ``max(count, 3)`` rows.
    """
    fixed = [model.home_q, np.asarray(cfg.drop_q_rad, dtype=np.float64), np.radians([0.0, 0.0, -90.0, 0.0, 90.0, 0.0])]
    rng = np.random.default_rng(seed)
    random = rng.uniform(model.lower_limits, model.upper_limits, size=(max(0, count - len(fixed)), 6))
    return np.vstack([np.clip(fixed, model.lower_limits, model.upper_limits), random])


# --- the checks ---------------------------------------------------------------------------------
def _mode_name(mode: int, protocol: str) -> str:
    if protocol == "v3" and mode in (8, 11):
        return {8: "RECORDING", 11: "JOG"}[mode]
    try:
        return RobotMode(mode).name
    except ValueError:
        return "unknown"


def _check_controller(robot: DobotCR5Robot, options: CheckOptions) -> CheckResult:
    t0 = time.monotonic()
    try:
        robot.connect()
    except BackendError as exc:
        return CheckResult("controller", Status.FAIL, f"cannot connect: {type(exc).__name__}: {exc}")
    connect_s = time.monotonic() - t0
    cfg = robot.config
    try:
        status = robot.diagnose()
        received0, rejected0 = robot.feedback_stats()
        t0 = time.monotonic()
        time.sleep(options.feedback_window_s)
        received1, rejected1 = robot.feedback_stats()
        rate_hz = (received1 - received0) / (time.monotonic() - t0)
        latencies_ms = []
        for _ in range(options.latency_samples):
            t0 = time.perf_counter()
            robot.command("RobotMode()")
            latencies_ms.append(1000.0 * (time.perf_counter() - t0))
    except BackendError as exc:
        return CheckResult("controller", Status.FAIL, f"connected, then lost the controller: {type(exc).__name__}: "
                           f"{exc}")
    latency_ms = statistics.median(latencies_ms)
    robot_type = status.feedback.robot_type
    type_name = ROBOT_TYPES.get(robot_type, "unknown code: the kinematics check decides")
    alarms = status.alarms
    details = {
        "protocol": cfg.protocol,
        "host": cfg.host,
        "connect_s": round(connect_s, 3),
        "mode": status.mode,
        "mode_name": _mode_name(status.mode, cfg.protocol),
        "enabled": status.feedback.enabled,
        "alarm_ids": None if alarms is None else {"controller": list(alarms.controller),
                                                  "servo": [list(s) for s in alarms.servo]},
        "robot_type": robot_type,
        "robot_type_name": type_name,
        "feedback_hz": round(rate_hz, 1),
        "feedback_rejected": rejected1,
        "reply_latency_ms": {"median": round(latency_ms, 2), "max": round(max(latencies_ms), 2)},
    }
    problems = []
    if status.fault is not None:
        problems.append(f"{type(status.fault).__name__}: {status.fault}")
    if alarms is None:
        problems.append("GetErrorID() was not answered")
    if rate_hz < options.min_feedback_hz:
        problems.append(f"feedback {rate_hz:.1f} Hz < {options.min_feedback_hz:g} Hz")
    if rejected1 > rejected0:
        problems.append(f"{rejected1 - rejected0} bad feedback packet(s) during the measurement")
    if latency_ms > options.max_latency_ms:
        problems.append(f"reply latency {latency_ms:.1f} ms > {options.max_latency_ms:g} ms")
    alarm_text = "no alarms" if alarms is not None and not alarms.any else f"alarm ids {details['alarm_ids']}"
    summary = (f"mode {status.mode} ({details['mode_name']}), {alarm_text}, robot type {robot_type} ({type_name}), "
               f"feedback {rate_hz:.1f} Hz, reply latency {latency_ms:.1f} ms median / {max(latencies_ms):.1f} ms max")
    if problems:
        return CheckResult("controller", Status.FAIL, "; ".join(problems) + f" ({summary})", details)
    return CheckResult("controller", Status.PASS, summary, details)


def _pose_difference(T_model: NDArray[np.float64], pose_ctrl: NDArray[np.float64]) -> tuple[float, float, NDArray]:
    """(position [mm], rotation [deg], controller-minus-model position in the model's flange frame [mm])."""
    R_ctrl = Rotation.from_euler("xyz", pose_ctrl[3:]).as_matrix()  # Dobot: fixed-axis X->Y->Z
    delta = pose_ctrl[:3] - T_model[:3, 3]
    angle = Rotation.from_matrix(R_ctrl.T @ T_model[:3, :3]).magnitude()
    return 1000.0 * float(np.linalg.norm(delta)), math.degrees(angle), 1000.0 * (T_model[:3, :3].T @ delta)


def _check_kinematics(robot: DobotCR5Robot, model: RobotModel, cfg: AppConfig, options: CheckOptions) -> CheckResult:
    samples: list[tuple[str, NDArray, NDArray]] = []  # (source, q, controller pose)
    try:
        q_now = robot.joint_positions()
        samples.append(("GetPose", q_now, robot.controller_pose()))
        name = "PositiveKin" if robot.protocol == "v4" else "PositiveSolution"
        for q in reference_configurations(model, cfg, options.configurations):
            samples.append((name, q, robot.controller_fk(q)))
    except BackendError as exc:
        return CheckResult("kinematics", Status.FAIL, f"the controller did not compute its pose: {exc}")
    rows, offsets = [], []
    for source, q, pose in samples:
        d_mm, d_deg, offset = _pose_difference(model.fk(q, "flange"), pose)
        offsets.append(offset)
        rows.append({"source": source, "q_deg": np.round(np.degrees(q), 3).tolist(), "position_mm": round(d_mm, 4),
                     "rotation_deg": round(d_deg, 5)})
    worst_mm = max(r["position_mm"] for r in rows)
    worst_deg = max(r["rotation_deg"] for r in rows)
    worst = max(rows, key=lambda r: r["position_mm"] / options.tolerance_mm + r["rotation_deg"] / options.tolerance_deg)
    details = {"frame": "flange (tool 0, user 0) vs RobotModel.fk(q, 'flange')", "worst_mm": worst_mm,
               "worst_deg": worst_deg, "tolerance_mm": options.tolerance_mm, "tolerance_deg": options.tolerance_deg,
               "samples": rows}
    counts = f"GetPose + {len(rows) - 1} {samples[-1][0]}"
    if worst_mm <= _EXACT_MM and worst_deg <= _EXACT_DEG:
        return CheckResult("kinematics", Status.PASS,
                           f"model and controller agree: worst {worst_mm:.3f} mm / {worst_deg:.4f} deg over {counts}",
                           details)
    if worst_mm <= options.tolerance_mm and worst_deg <= options.tolerance_deg:
        note = _XACRO_NOTE if worst_mm > _EXACT_MM else "within tolerance"
        return CheckResult("kinematics", Status.PASS,
                           f"worst {worst_mm:.3f} mm / {worst_deg:.4f} deg over {counts}: {note}", details)
    mean_offset = np.mean(offsets, axis=0)
    spread_mm = float(np.max(np.linalg.norm(np.asarray(offsets) - mean_offset, axis=1)))
    hint = ""
    if worst_deg <= options.tolerance_deg and spread_mm <= options.tolerance_mm:
        details["constant_offset_in_flange_mm"] = np.round(mean_offset, 3).tolist()
        hint = (f"; the difference is a constant {np.round(mean_offset, 2).tolist()} mm in the flange frame: "
                "the controller's tool 0 is not the bare flange, or the flange (Link6) convention differs")
    return CheckResult(
        "kinematics", Status.FAIL,
        f"model and controller disagree: worst {worst_mm:.3f} mm / {worst_deg:.4f} deg (tolerance "
        f"{options.tolerance_mm:g} mm / {options.tolerance_deg:g} deg), worst at {worst['source']} q = "
        f"{worst['q_deg']} deg{hint}; check the URDF (robot_config), the controller's tool/user frames and the "
        "flange convention before any grasp", details)


def _check_gripper(gripper: Gripper, model: RobotModel, stack: contextlib.ExitStack) -> CheckResult:
    measured = not isinstance(gripper, DobotDigitalGripper)
    max_w = model.gripper.max_width_m
    try:
        stack.enter_context(gripper)
        gripper.open()
        open_m = gripper.width()
        grasp = gripper.close()
        closed_m = gripper.width()
        gripper.open()
    except BackendError as exc:
        return CheckResult("gripper", Status.FAIL, f"{type(exc).__name__}: {exc}")
    details = {"type": type(gripper).__name__, "measured": measured, "open_width_m": round(open_m, 4),
               "closed_width_m": round(closed_m, 4), "object_detected": grasp.object_detected, "max_width_m": max_w}
    summary = (f"open {1000 * open_m:.1f} mm, closed {1000 * closed_m:.1f} mm "
               f"({'measured' if measured else 'nominal: this gripper cannot measure'}), left open")
    problems = []
    if grasp.object_detected:
        problems.append(f"the fingers closed on something at {1000 * grasp.width_m:.1f} mm: empty them")
    if measured and open_m < 0.9 * max_w:
        problems.append(f"opened only to {1000 * open_m:.1f} mm of {1000 * max_w:.1f} mm")
    if measured and closed_m > 0.1 * max_w:
        problems.append(f"closed only to {1000 * closed_m:.1f} mm")
    if problems:
        return CheckResult("gripper", Status.FAIL, "; ".join(problems), details)
    return CheckResult("gripper", Status.PASS, summary, details)


def _check_camera(camera: Camera, options: CheckOptions, stack: contextlib.ExitStack) -> CheckResult:
    try:
        stack.enter_context(camera)
        K = camera.intrinsics
        frame = camera.read(timeout_s=options.camera_timeout_s)
    except BackendError as exc:
        return CheckResult("camera", Status.FAIL, f"{type(exc).__name__}: {exc}")
    depth = np.asarray(frame.depth_m)
    valid = depth[np.isfinite(depth) & (depth > 0)]
    fraction = valid.size / max(1, depth.size)
    details = {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy,
               "color_shape": list(frame.color.shape), "depth_shape": list(depth.shape),
               "valid_depth_fraction": round(fraction, 4)}
    problems = []
    if frame.color.shape != (K.height, K.width, 3) or depth.shape != (K.height, K.width):
        problems.append(f"frame sizes {frame.color.shape} / {depth.shape} do not match the intrinsics "
                        f"{K.width}x{K.height}")
    if not (K.fx > 0 and K.fy > 0 and 0 < K.cx < K.width and 0 < K.cy < K.height):
        problems.append(f"implausible intrinsics fx {K.fx:.1f}, fy {K.fy:.1f}, cx {K.cx:.1f}, cy {K.cy:.1f}")
    depth_text = "no valid depth"
    if valid.size:
        lo, med, hi = (float(v) for v in np.percentile(valid, [1, 50, 99]))
        details["depth_m"] = {"p1": round(lo, 4), "median": round(med, 4), "p99": round(hi, 4)}
        depth_text = f"depth {lo:.3f} .. {hi:.3f} m (median {med:.3f} m, 1st-99th percentile)"
        if not options.depth_range_m[0] <= med <= options.depth_range_m[1]:
            problems.append(f"median depth {med:.3f} m outside {list(options.depth_range_m)} m")
    if fraction < options.min_valid_depth:
        need = 100 * options.min_valid_depth
        problems.append(f"only {100 * fraction:.1f} % of the pixels have depth (need {need:g} %)")
    summary = (f"{K.width}x{K.height}, fx {K.fx:.1f} fy {K.fy:.1f} cx {K.cx:.1f} cy {K.cy:.1f} px, "
               f"{100 * fraction:.1f} % valid depth, {depth_text}")
    if problems:
        return CheckResult("camera", Status.FAIL, "; ".join(problems) + f" ({summary})", details)
    return CheckResult("camera", Status.PASS, summary, details)


def _check_motion(robot: DobotCR5Robot, model: RobotModel, cfg: AppConfig,
                  confirm: Callable[[str], bool]) -> CheckResult:
    try:
        check_speed_factor(robot.config.speed_factor_percent, cfg.safety)
        poses = plan_observation_poses(dataclasses.replace(cfg.observation, use_aux=True), model)
    except (SafetyViolation, ObservationUnreachable) as exc:
        return CheckResult("motion", Status.FAIL, str(exc))
    q_start = robot.joint_positions()
    goals = [("home", model.home_q), ("reference view", poses.q_ref),
             *(("auxiliary view" + (f" {k}" if len(poses.aux) > 1 else ""), q) for k, (_, q) in enumerate(poses.aux)),
             ("home", model.home_q),
             ("start", q_start)]
    prompt = (f"robot-check will move the arm: {' -> '.join(name for name, _ in goals)}, at speed factor "
              f"{robot.config.speed_factor_percent} % (cap {cfg.safety.speed_factor_cap_percent} %), every move "
              "checked by the safety layer.  Clear the workspace and keep the e-stop at hand.")
    if not confirm(prompt):
        return CheckResult("motion", Status.FAIL, "not confirmed: the arm did not move")
    guarded = GuardedRobot(robot, SafetyLayer(model, cfg.safety))
    rows = []
    for name, q_goal in goals:
        q_from = robot.joint_positions()
        if float(np.max(np.abs(q_goal - q_from))) < robot.config.settle_tolerance_rad:
            rows.append({"to": name, "duration_s": 0.0, "final_error_rad": 0.0})
            continue
        try:
            traj = plan_joint_move(q_from, q_goal, model)
            t0 = time.monotonic()
            guarded.execute(traj)
        except (SafetyViolation, BackendError, ValueError) as exc:
            return CheckResult("motion", Status.FAIL, f"move to {name}: {type(exc).__name__}: {exc}", {"moves": rows})
        error = float(np.max(np.abs(robot.joint_positions() - q_goal)))
        rows.append({"to": name, "duration_s": round(time.monotonic() - t0, 3), "final_error_rad": round(error, 5)})
    summary = ", ".join(f"{r['to']} {r['duration_s']:.1f} s" for r in rows) + ": every move reached its goal"
    return CheckResult("motion", Status.PASS, summary, {"moves": rows})


def run_checks(cfg: AppConfig, model: RobotModel, devices: Devices, options: CheckOptions | None = None,
               confirm: Callable[[str], bool] = lambda prompt: False) -> CheckReport:
    """Run every check on ``devices`` (not yet connected; all are disconnected again at the end).

    ``confirm(prompt)`` must return True before the motion check moves the arm.
    """
    options = options or CheckOptions()
    robot = devices.robot
    if not isinstance(robot, DobotCR5Robot):
        raise TypeError(f"robot-check needs the Dobot backend, got {type(robot).__name__}")
    results: list[CheckResult] = []
    with contextlib.ExitStack() as stack:
        stack.callback(robot.disconnect)
        controller = _check_controller(robot, options)
        results.append(controller)
        robot_ok = controller.status is Status.PASS
        not_run = "not run: the controller check failed"
        if "kinematics" in options.skip:
            results.append(CheckResult("kinematics", Status.SKIPPED, "--skip kinematics"))
        elif not robot_ok:
            results.append(CheckResult("kinematics", Status.SKIPPED, not_run))
        else:
            results.append(_check_kinematics(robot, model, cfg, options))
        kinematics_ok = results[-1].status is Status.PASS
        if "gripper" in options.skip:
            results.append(CheckResult("gripper", Status.SKIPPED, "--skip gripper"))
        elif not robot_ok:
            results.append(CheckResult("gripper", Status.SKIPPED, not_run + " (the gripper rides on its tool port)"))
        else:
            results.append(_check_gripper(devices.gripper, model, stack))
        if "camera" in options.skip:
            results.append(CheckResult("camera", Status.SKIPPED, "--skip camera"))
        else:
            results.append(_check_camera(devices.camera, options, stack))
        if options.move:
            if robot_ok and kinematics_ok:
                results.append(_check_motion(robot, model, cfg, confirm))
            else:
                results.append(CheckResult("motion", Status.FAIL, "not run: the arm moves only after the controller "
                                           "and kinematics checks passed"))
    return CheckReport(results)


# --- command line -------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robot-check", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Run it first on a new cell, before hand-eye calibration and clutter-removal.")
    p.add_argument("--config", required=True, type=Path, help="app YAML of the lab robot (backend: real)")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.add_argument("--move", action="store_true", help="also drive home and the observation poses (asks first)")
    p.add_argument("--yes", action="store_true", help="do not ask before moving (with --move)")
    p.add_argument("--skip", action="append", default=[], choices=SKIPPABLE, help="a check not to run (repeatable)")
    p.add_argument("--tolerance-mm", type=float, default=CheckOptions.tolerance_mm,
                   help="worst model-vs-controller position difference that passes [mm]")
    p.add_argument("--tolerance-deg", type=float, default=CheckOptions.tolerance_deg,
                   help="worst model-vs-controller rotation difference that passes [deg]")
    p.add_argument("--min-feedback-hz", type=float, default=CheckOptions.min_feedback_hz,
                   help="slowest acceptable feedback rate [Hz]")
    p.add_argument("--max-latency-ms", type=float, default=CheckOptions.max_latency_ms,
                   help="largest acceptable median reply latency [ms]")
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _ask(prompt: str) -> bool:
    """Ask on stderr/stdin (stdout may carry the JSON report); only the answer ``move`` confirms."""
    sys.stderr.write(f"{prompt}\nType 'move' to continue: ")
    sys.stderr.flush()
    answer = sys.stdin.readline()
    return answer.strip().lower() == "move"


def _print_text(report: CheckReport, header: str) -> None:
    print(header)
    for c in report.checks:
        print(f"{c.status.value.upper():7s} {c.name:10s} {c.summary}")
    failed = sum(c.status is Status.FAIL for c in report.checks)
    ran = sum(c.status is not Status.SKIPPED for c in report.checks)
    print(f"robot-check: {'all ' + str(ran) + ' checks passed' if not failed else f'{failed} of {ran} checks failed'}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    from robot_app.app_config import load_app_config
    from robot_app.backends.factory import make_devices

    try:
        options = CheckOptions(move=args.move, skip=frozenset(args.skip), tolerance_mm=args.tolerance_mm,
                               tolerance_deg=args.tolerance_deg, min_feedback_hz=args.min_feedback_hz,
                               max_latency_ms=args.max_latency_ms)
        cfg = load_app_config(args.config)
        if cfg.backend != "real":
            raise ConfigError(f"backend is {cfg.backend!r}: robot-check talks to the lab controller "
                              "(e.g. configs/app/cr5_d435.yaml)", source=str(args.config), key="backend")
        model = RobotModel.from_config(cfg.robot_config)
        devices = make_devices(cfg, model)
    except (ConfigError, SafetyViolation, ImportError) as exc:
        print(f"robot-check: {exc}", file=sys.stderr)
        return EXIT_USAGE
    report = run_checks(cfg, model, devices, options, confirm=(lambda prompt: True) if args.yes else _ask)
    if args.json:
        print(json.dumps({"config": str(args.config), **report.to_dict()}, indent=2))
    else:
        robot = devices.robot
        _print_text(report, f"robot-check: {args.config} (Dobot {robot.config.protocol} at {robot.config.host})")
    return EXIT_OK if report.ok else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
