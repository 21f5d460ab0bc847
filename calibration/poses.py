"""Calibration pose sets: camera poses around the board, and the subset the robot can safely reach.

``generate_camera_poses`` orbits the camera about the board centre: each pose tilts the start view about an
axis in the start image plane (a different direction each pose, golden-angle spaced), rolls it about the
optical axis, and shifts it a little (sideways and in distance), always looking back at the board centre.
So consecutive motions rotate about many non-parallel axes, which AX = XB needs.

``plan_pose_sequence`` keeps the poses that pass IK (camera frame of the configured mount), a joint-jump
check, planning, the planner's limit check and an optional safety check, in visiting order.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimator.config import check
from estimator.geometry import make_transform
from robot_app.kinematics import RobotModel
from robot_app.planning import check_limits, plan_joint_move
from robot_app.trajectory import Trajectory

__all__ = [
    "PlannedPose",
    "PoseRejection",
    "PoseSetConfig",
    "PoseSetPlan",
    "RejectReason",
    "SafetyCheck",
    "generate_camera_poses",
    "plan_pose_sequence",
]

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True)
class PoseSetConfig:
    """How the pose set is drawn.

    Attributes:
        num_poses: candidate poses, the start pose included (15-20 recommended).
        tilt_deg: largest tilt of the view about the board centre (15-30 deg recommended).
        min_tilt_fraction: tilts are drawn in [min_tilt_fraction, 1] * tilt_deg.
        roll_deg: largest rotation about the optical axis.
        shift_m: largest sideways shift and change of distance to the board [m].
        max_joint_step_rad: a pose whose IK solution is this far from the start joints (any joint) is dropped,
            so the arm never swings to another IK branch next to the board.
        seed: seed of the random draws.
    """

    num_poses: int = 18
    tilt_deg: float = 25.0
    min_tilt_fraction: float = 0.6
    roll_deg: float = 20.0
    shift_m: float = 0.03
    max_joint_step_rad: float = 1.2
    seed: int = 0

    def __post_init__(self) -> None:
        check(3 <= self.num_poses <= 100, "num_poses", f"must be in [3, 100], got {self.num_poses}")
        check(5.0 <= self.tilt_deg <= 45.0, "tilt_deg", f"must be in [5, 45] deg, got {self.tilt_deg}")
        check(0.0 <= self.min_tilt_fraction <= 1.0, "min_tilt_fraction", "must be in [0, 1]")
        check(0.0 <= self.roll_deg <= 90.0, "roll_deg", f"must be in [0, 90] deg, got {self.roll_deg}")
        check(0.0 <= self.shift_m <= 0.2, "shift_m", f"must be in [0, 0.2] m, got {self.shift_m}")
        check(self.max_joint_step_rad > 0, "max_joint_step_rad", "must be > 0")


def _axis_angle(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """Rodrigues: (3, 3) rotation by ``angle`` [rad] about the unit ``axis``."""
    k = axis / np.linalg.norm(axis)
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * Kx + (1.0 - np.cos(angle)) * Kx @ Kx


def _aim(R: NDArray[np.float64], eye: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate ``R`` minimally so that its z axis points from ``eye`` to ``target``."""
    z_new = (target - eye) / np.linalg.norm(target - eye)
    z_old = R[:, 2]
    axis = np.cross(z_old, z_new)
    s, c = np.linalg.norm(axis), float(z_old @ z_new)
    if s < 1e-12:
        return R
    return _axis_angle(axis, np.arctan2(s, c)) @ R


def generate_camera_poses(
    T_base_camera_start: ArrayLike, target_base: ArrayLike, config: PoseSetConfig
) -> NDArray[np.float64]:
    """Camera poses ``T_base_camera`` (num_poses, 4, 4) looking at ``target_base`` (3,); pose 0 is the start.

    Raises:
        ValueError: the start camera does not look roughly at the target (its optical axis misses it by
            more than 30 deg), or the target is not in front of it.
    """
    T0 = np.asarray(T_base_camera_start, dtype=np.float64)
    target = np.asarray(target_base, dtype=np.float64)
    R0, p0 = T0[:3, :3], T0[:3, 3]
    to_target = target - p0
    distance = float(np.linalg.norm(to_target))
    if distance < 0.05:
        raise ValueError(f"generate_camera_poses: target is only {distance:.3f} m from the camera")
    off_axis = np.degrees(np.arccos(np.clip(R0[:, 2] @ to_target / distance, -1.0, 1.0)))
    if off_axis > 30.0:
        raise ValueError(f"generate_camera_poses: the start camera looks {off_axis:.1f} deg away from the board "
                         "centre; start from a pose facing the board")
    rng = np.random.default_rng(config.seed)
    poses = [make_transform(_aim(R0, p0, target), p0)]
    phase = rng.uniform(0.0, 2.0 * np.pi)
    for k in range(1, config.num_poses):
        direction = phase + k * _GOLDEN_ANGLE
        in_plane = R0 @ np.array([np.cos(direction), np.sin(direction), 0.0])
        tilt = np.radians(config.tilt_deg) * rng.uniform(config.min_tilt_fraction, 1.0)
        R_orbit = _axis_angle(in_plane, tilt)
        scale = 1.0 + rng.uniform(-1.0, 1.0) * config.shift_m / distance
        eye = target + R_orbit @ (p0 - target) * scale
        R = R_orbit @ R0
        sideways = rng.uniform(-1.0, 1.0, 2) * config.shift_m
        eye = eye + R[:, 0] * sideways[0] + R[:, 1] * sideways[1]
        R = _aim(R, eye, target)
        # Alternate the roll's sign so that roll motions between neighbours are large, not only the tilts.
        roll = np.radians(config.roll_deg) * rng.uniform(0.3, 1.0) * (1.0 if k % 2 else -1.0)
        R = R @ _axis_angle(np.array([0.0, 0.0, 1.0]), roll)
        poses.append(make_transform(R, eye))
    return np.stack(poses)


class RejectReason(enum.Enum):
    """Why a candidate pose was dropped."""

    IK_FAILED = "ik_failed"
    JOINT_JUMP = "joint_jump"
    LIMITS = "limits"
    SAFETY = "safety"


@dataclass(frozen=True)
class PoseRejection:
    """A dropped candidate: its index in the generated set, the reason, and a detail for the log."""

    index: int
    reason: RejectReason
    detail: str


@dataclass(frozen=True)
class PlannedPose:
    """A kept candidate: index in the generated set, target ``T_base_camera``, joints ``q`` (6,) and the
    trajectory that reaches it from the previous kept pose (or the start)."""

    index: int
    T_base_camera: NDArray[np.float64]
    q: NDArray[np.float64]
    trajectory: Trajectory


@dataclass(frozen=True)
class PoseSetPlan:
    """Kept poses in visiting order, the dropped ones, and the move back to the start joints."""

    poses: tuple[PlannedPose, ...]
    rejected: tuple[PoseRejection, ...]
    return_trajectory: Trajectory | None


SafetyCheck = Callable[[Trajectory], list[str]]
"""Returns the safety violations of a trajectory (empty: allowed)."""


def plan_pose_sequence(
    model: RobotModel,
    q_start: ArrayLike,
    camera_poses: ArrayLike,
    config: PoseSetConfig,
    *,
    period_s: float,
    safety_check: SafetyCheck | None = None,
) -> PoseSetPlan:
    """Plan joint moves through ``camera_poses`` (N, 4, 4) from ``q_start``, dropping poses that fail a check.

    IK targets the ``camera`` frame of ``model`` (its configured mount), seeded from ``q_start`` (every pose is
    a small change of the start view, so its solution lies near the start joints).  Each move is checked by
    ``check_limits`` and then ``safety_check``; a dropped pose leaves the next move starting from the last
    kept one.  Finally a move back to ``q_start`` is planned and checked the same way
    (None when it fails: the caller decides).
    """
    q_start = np.asarray(q_start, dtype=np.float64)
    q_prev = q_start
    kept, rejected = [], []

    def problems(traj: Trajectory) -> tuple[RejectReason, str] | None:
        report = check_limits(traj, model)
        if not report.within():
            return RejectReason.LIMITS, str(report)
        violations = safety_check(traj) if safety_check is not None else []
        return (RejectReason.SAFETY, "; ".join(violations)) if violations else None

    for index, T in enumerate(np.asarray(camera_poses, dtype=np.float64)):
        ik = model.ik(T, q_start, frame="camera")
        if not ik.success:
            detail = f"pos err {1000 * ik.pos_err_m:.2f} mm, rot err {np.degrees(ik.rot_err_rad):.2f} deg"
            rejected.append(PoseRejection(index, RejectReason.IK_FAILED, detail))
            continue
        step = float(np.max(np.abs(ik.q - q_start)))
        if step > config.max_joint_step_rad:
            rejected.append(PoseRejection(index, RejectReason.JOINT_JUMP,
                                          f"a joint is {step:.2f} rad from the start joints"))
            continue
        traj = plan_joint_move(q_prev, ik.q, model, period_s)
        problem = problems(traj)
        if problem is not None:
            rejected.append(PoseRejection(index, *problem))
            continue
        kept.append(PlannedPose(index, T, ik.q, traj))
        q_prev = ik.q
    back = plan_joint_move(q_prev, q_start, model, period_s)
    return PoseSetPlan(tuple(kept), tuple(rejected), None if problems(back) else back)
