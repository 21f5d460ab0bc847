"""The safety layer: the one choke point every motion passes before any backend sees it.

``GuardedRobot`` wraps a backend ``Robot``; its ``execute`` first checks the whole trajectory,
sample by sample, and refuses it with a ``SafetyViolation`` naming the first problem:

* joint positions inside the limits, velocities and accelerations (stored samples *and* the
  finite differences of the positions, via ``robot_app.planning.check_limits``) inside the robot's
  limits scaled by ``limit_margin``;
* the TCP inside a box around the cell's workspace (``tcp_box_margin_m`` in x/y, up to
  ``tcp_box_height_m``) and above the table plane plus the cell's ``tcp_clearance_m``;
* the trajectory starting at the measured joint positions;
* a controller speed factor not above ``speed_factor_cap_percent``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimator.cell import Box
from robot_app.app_config import SafetyConfig
from robot_app.backends.base import Robot, RobotState
from robot_app.kinematics import RobotModel
from robot_app.planning import LIMIT_TOLERANCE, GraspPlan, check_limits
from robot_app.trajectory import Trajectory

__all__ = ["GuardedRobot", "SafetyLayer", "SafetyViolation", "check_speed_factor"]


class SafetyViolation(RuntimeError):
    """A motion was refused before it reached the robot."""


def check_speed_factor(percent: int, config: SafetyConfig) -> None:
    """Refuse a controller speed factor outside [1, speed_factor_cap_percent]."""
    if not 1 <= percent <= config.speed_factor_cap_percent:
        raise SafetyViolation(f"speed factor {percent} % refused (cap {config.speed_factor_cap_percent} %)")


class SafetyLayer:
    """Checks trajectories against joint, Cartesian and speed limits (see module docstring)."""

    def __init__(self, model: RobotModel, config: SafetyConfig) -> None:
        self.model = model
        self.config = config
        cell = model.cell
        area = cell.workspace_base(xy_margin_m=config.tcp_box_margin_m)
        z = cell.table_z_base_m
        # TCP box in the base frame: the grown workspace area, from the clearance to the height cap
        self.tcp_box = Box.of([*area.min_m[:2], z + cell.tcp_clearance_m],
                              [*area.max_m[:2], z + config.tcp_box_height_m])

    def violations(self, traj: Trajectory, q_now: NDArray | None = None) -> list[str]:
        """Every limit ``traj`` breaks (empty = safe).  ``q_now``: measured joints, if known."""
        problems = []
        if q_now is not None:
            gap = float(np.max(np.abs(traj.q[0] - np.asarray(q_now))))
            if gap > self.config.start_tolerance_rad:
                problems.append(f"starts {gap:.4f} rad away from the measured joints "
                                f"(tolerance {self.config.start_tolerance_rad} rad)")
        report = check_limits(traj, self.model)
        margin = self.config.limit_margin * (1.0 + LIMIT_TOLERANCE)
        if report.position > 1.0 + LIMIT_TOLERANCE:
            problems.append(f"joint position limit exceeded ({report.position:.3f} x half-range)")
        if report.velocity > margin:
            problems.append(f"joint velocity {report.velocity:.3f} x limit (allowed {self.config.limit_margin})")
        if report.acceleration > margin:
            problems.append(f"joint acceleration {report.acceleration:.3f} x limit "
                            f"(allowed {self.config.limit_margin})")
        p_tcp = self.model.fk_batch(traj.q, ["tcp"])[:, 0, :3, 3]
        outside = ~self.tcp_box.contains(p_tcp)
        if np.any(outside):
            i = int(np.argmax(outside))
            lo, hi = np.round(self.tcp_box.lo, 3).tolist(), np.round(self.tcp_box.hi, 3).tolist()
            problems.append(f"TCP leaves the safety box at sample {i}: {np.round(p_tcp[i], 4).tolist()} m "
                            f"not in [{lo}, {hi}]")
        return problems

    def violations_of_plan(self, plan: GraspPlan) -> list[str]:
        """Violations of every segment of a grasp plan, prefixed by the segment name."""
        return [f"{name}: {p}" for name, traj in plan.segments.items() for p in self.violations(traj)]

    def check(self, traj: Trajectory, q_now: NDArray | None = None) -> None:
        problems = self.violations(traj, q_now)
        if problems:
            raise SafetyViolation("motion refused: " + "; ".join(problems))


class GuardedRobot(Robot):
    """A ``Robot`` whose every trajectory passes the ``SafetyLayer`` before the wrapped backend sees it."""

    def __init__(self, inner: Robot, safety: SafetyLayer) -> None:
        self.inner = inner
        self.safety = safety

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    def joint_positions(self) -> NDArray[np.float64]:
        return self.inner.joint_positions()

    def state(self) -> RobotState:
        return self.inner.state()

    def execute(self, trajectory: Trajectory, timeout_s: float | None = None) -> None:
        self.safety.check(trajectory, self.inner.joint_positions())
        self.inner.execute(trajectory, timeout_s)

    def stop(self) -> None:
        self.inner.stop()

    def clear_errors(self) -> None:
        self.inner.clear_errors()
