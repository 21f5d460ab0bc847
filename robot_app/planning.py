"""Motion planning for one grasp: jerk-limited joint moves (ruckig) and straight TCP lines (toppra).

Every trajectory is sampled at the controller period and verified sample by sample with
:func:`check_limits`: positions, velocities, accelerations and jerks (stored values *and* finite
differences of the positions) never exceed the model's limits.  Joint moves are jerk-limited by
construction (ruckig).  TOPP-RA limits velocity and acceleration only at its grid points and
knows no jerk, so the line planner measures the sampled trajectory and stretches time until
every sample is within all limits.

Expected failures (unreachable pose, limits, collision) are returned as :class:`PlanFailure`
values; bad input (wrong shapes, non-finite numbers) raises ``ValueError``.

Example:
    >>> plan = plan_grasp(model, q, T_base_grasp, drop_q=model.home_q)  # doctest: +SKIP
    >>> if plan.status is PlanStatus.OK: robot.execute(plan.pregrasp)  # doctest: +SKIP
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np
import ruckig
import toppra
import toppra.algorithm
import toppra.constraint
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from estimator.boxes import BOX_CORRIDOR, BOX_LEFT, BOX_PALM, BOX_RIGHT, gripper_boxes, points_in_boxes
from estimator.geometry import invert, make_transform, rot_z, transform_points
from robot_app.kinematics import DOF, RobotModel
from robot_app.trajectory import Trajectory

__all__ = [
    "GraspPlan",
    "LimitReport",
    "PlanFailure",
    "PlanStatus",
    "check_limits",
    "gripper_box_tcp",
    "min_joint_move_time_s",
    "plan_cartesian_line",
    "plan_grasp",
    "plan_joint_move",
]

# Ratios up to 1 + LIMIT_TOLERANCE count as within the limits (float round-off of exact limits).
LIMIT_TOLERANCE = 1e-6
# Line planning: at most this many time stretches before giving up with LIMITS.
_MAX_STRETCHES = 8
_STRETCH_MARGIN = 1.002
# TOPP-RA grid on lines: one point per this many IK samples (5 cm at the default step), at least _MIN_GRID.
_SAMPLES_PER_GRID = 10
_MIN_GRID = 5


class PlanStatus(enum.Enum):
    """Outcome of a planning call."""

    OK = "ok"
    IK_FAILED = "ik_failed"  # a pose (or a line sample) has no IK solution, or the line jumps/flips branch
    LIMITS = "limits"  # a configuration or a trajectory cannot respect the joint limits
    COLLISION = "collision"  # the robot, gripper or TCP would go below the table, or sweep scene points


@dataclass(frozen=True)
class PlanFailure:
    """An expected planning failure: ``status`` (never OK) and a human-readable ``reason``."""

    status: PlanStatus
    reason: str


@dataclass(frozen=True)
class LimitReport:
    """Worst ratio to its limit of each quantity over all samples and joints (<= 1 is within).

    Velocity, acceleration and jerk take the larger of the stored samples and the finite
    differences of the positions (forward, second and third differences over the period).

    Attributes:
        position: max |q - mid| / half-range (mid, half-range of each joint's limits).
        velocity: max |qd| / max_velocity.
        acceleration: max |qdd| / max_acceleration.
        jerk: max |d qdd / dt| / max_jerk.
        velocity_consistency: max |dq - dt (qd_i + qd_i+1) / 2 - dt^2 (qdd_i - qdd_i+1) / 12| / (max_velocity dt):
            how far the position steps are from the Hermite integral of the stored qd, qdd.
        acceleration_consistency: max |dqd - dt (qdd_i + qdd_i+1) / 2| / (max_acceleration dt).
    """

    position: float
    velocity: float
    acceleration: float
    jerk: float
    velocity_consistency: float
    acceleration_consistency: float

    def within(self, *, jerk: bool = True) -> bool:
        """True when position, velocity, acceleration (and jerk, if asked) are within the limits."""
        worst = max(self.position, self.velocity, self.acceleration, self.jerk if jerk else 0.0)
        return worst <= 1.0 + LIMIT_TOLERANCE


def check_limits(traj: Trajectory, model: RobotModel) -> LimitReport:
    """Measure ``traj`` against ``model``'s limits, sample by sample (see :class:`LimitReport`)."""
    dt = traj.period_s
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    mid = 0.5 * (model.upper_limits + model.lower_limits)
    half = 0.5 * (model.upper_limits - model.lower_limits)
    vmax, amax, jmax = model.max_velocity, model.max_acceleration, model.max_jerk

    def worst(x: NDArray[np.float64], scale: NDArray[np.float64]) -> float:
        return float(np.max(np.abs(x) / scale)) if x.size else 0.0

    dq = np.diff(q, axis=0)
    velocity = max(worst(qd, vmax), worst(dq / dt, vmax))
    acceleration = max(worst(qdd, amax), worst(np.diff(q, 2, axis=0) / dt**2, amax))
    jerk = max(worst(np.diff(qdd, axis=0) / dt, jmax), worst(np.diff(q, 3, axis=0) / dt**3, jmax))
    hermite = dq - 0.5 * dt * (qd[1:] + qd[:-1]) - dt**2 / 12.0 * (qdd[:-1] - qdd[1:])
    trapezoid = np.diff(qd, axis=0) - 0.5 * dt * (qdd[1:] + qdd[:-1])
    return LimitReport(
        position=worst(q - mid, half),
        velocity=velocity,
        acceleration=acceleration,
        jerk=jerk,
        velocity_consistency=worst(hermite, vmax * dt),
        acceleration_consistency=worst(trapezoid, amax * dt),
    )


def _joint_vector(q: ArrayLike, name: str) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (DOF,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be 6 finite joint angles [rad], got {q!r}")
    return q


def _outside_limits(q: NDArray[np.float64], model: RobotModel, name: str) -> PlanFailure | None:
    bad = np.flatnonzero((q < model.lower_limits - 1e-9) | (q > model.upper_limits + 1e-9))
    if bad.size == 0:
        return None
    i = int(bad[0])
    return PlanFailure(PlanStatus.LIMITS, f"{name}[{i}] = {q[i]:.4f} rad is outside "
                                          f"[{model.lower_limits[i]:.4f}, {model.upper_limits[i]:.4f}]")


def _period(period_s: float | None, model: RobotModel) -> float:
    period = model.controller_period_s if period_s is None else float(period_s)
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"period_s must be > 0, got {period_s}")
    return period


def plan_joint_move(q_from: ArrayLike, q_to: ArrayLike, model: RobotModel, period_s: float | None = None) -> Trajectory:
    """Time-optimal, jerk-limited, time-synchronized rest-to-rest joint move (ruckig, offline).

    The duration is a whole number of periods (ruckig's discrete duration), so the last sample
    is exactly ``q_to`` at rest.  ``period_s`` defaults to the model's controller period.

    Raises:
        ValueError: malformed input, or ``q_from`` / ``q_to`` outside the position limits
            (rest-to-rest moves between in-limit configurations stay in limits).
    """
    q_from, q_to = _joint_vector(q_from, "q_from"), _joint_vector(q_to, "q_to")
    period = _period(period_s, model)
    for q, name in ((q_from, "q_from"), (q_to, "q_to")):
        failure = _outside_limits(q, model, name)
        if failure is not None:
            raise ValueError(failure.reason)
    otg = ruckig.Ruckig(DOF, period)
    inp = ruckig.InputParameter(DOF)
    inp.current_position = q_from.tolist()
    inp.target_position = q_to.tolist()
    inp.max_velocity = model.max_velocity.tolist()
    inp.max_acceleration = model.max_acceleration.tolist()
    inp.max_jerk = model.max_jerk.tolist()
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj = ruckig.Trajectory(DOF)
    result = otg.calculate(inp, traj)
    if result != ruckig.Result.Working:
        raise RuntimeError(f"ruckig failed on a rest-to-rest move: {result}")
    n = int(round(traj.duration / period))
    samples = [traj.at_time(i * period) for i in range(n + 1)]
    q, qd, qdd = (np.array([s[k] for s in samples]) for k in range(3))
    q[-1], qd[-1], qdd[-1] = q_to, 0.0, 0.0
    return Trajectory(period, q, qd, qdd)


def _min_rest_to_rest_s(distance: float, v: float, a: float, j: float) -> float:
    """Minimum time [s] of a single-joint rest-to-rest move under velocity/acceleration/jerk limits."""
    d = abs(distance)
    if d == 0.0:
        return 0.0

    def accel_phase_s(vp: float) -> float:  # time from rest to velocity vp (symmetric jerk profile)
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)

    if v * accel_phase_s(v) <= d:  # cruise at v; each ramp covers vp * t_acc / 2
        return 2.0 * accel_phase_s(v) + (d - v * accel_phase_s(v)) / v
    vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * d / a))  # peak velocity reaching a
    if vp < a * a / j:
        vp = (0.5 * d * math.sqrt(j)) ** (2.0 / 3.0)  # a is never reached
    return 2.0 * accel_phase_s(vp)


def min_joint_move_time_s(q_from: ArrayLike, q_to: ArrayLike, model: RobotModel) -> float:
    """Lower bound [s] on any rest-to-rest move: the slowest joint's own minimum time (analytic)."""
    dq = _joint_vector(q_to, "q_to") - _joint_vector(q_from, "q_from")
    return max(_min_rest_to_rest_s(float(d), float(v), float(a), float(j)) for d, v, a, j in
               zip(dq, model.max_velocity, model.max_acceleration, model.max_jerk))


def _line_poses(T0: NDArray[np.float64], T1: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """(n + 1, 4, 4) poses from T0 to T1: linear position, slerp orientation."""
    s = np.linspace(0.0, 1.0, n + 1)
    rotvec = Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).as_rotvec()
    R = T0[:3, :3] @ Rotation.from_rotvec(s[:, None] * rotvec).as_matrix()
    return make_transform(R, T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3]))


def _branch(q: NDArray[np.float64]) -> tuple[bool, bool]:
    """Elbow (sign of q3) and wrist (sign of sin q5) branch of a UR-like arm."""
    return bool(q[2] >= 0.0), bool(math.sin(q[4]) >= 0.0)


def plan_cartesian_line(
    q_start: ArrayLike,
    T_base_tcp_goal: ArrayLike,
    model: RobotModel,
    period_s: float | None = None,
    *,
    step_m: float = 0.005,
    step_rad: float = 0.05,
    max_joint_step_rad: float = 0.2,
    frame: str = "tcp",
) -> Trajectory | PlanFailure:
    """Straight-line motion of ``frame`` from its pose at ``q_start`` to ``T_base_tcp_goal``.

    The line is sampled every ``step_m`` (and ``step_rad`` of slerped rotation), each sample is
    solved by IK seeded with the previous one, and the joint path must be continuous: no joint
    step above ``max_joint_step_rad`` between samples and no elbow/wrist branch flip.  TOPP-RA
    then time-parameterizes the joint spline under the velocity and acceleration limits; the
    result is sampled every ``period_s`` and stretched in time until every sample is within the
    velocity, acceleration and jerk limits.

    Returns:
        the trajectory (last sample = the line's end, at rest), or a PlanFailure with
        IK_FAILED (unreachable sample, jump or branch flip) or LIMITS.
    """
    q_start = _joint_vector(q_start, "q_start")
    period = _period(period_s, model)
    T_goal = np.asarray(T_base_tcp_goal, dtype=np.float64)
    if T_goal.shape != (4, 4) or not np.all(np.isfinite(T_goal)):
        raise ValueError(f"T_base_tcp_goal must be a finite (4, 4) transform, got shape {T_goal.shape}")
    if not (step_m > 0 and step_rad > 0 and max_joint_step_rad > 0):
        raise ValueError("step_m, step_rad and max_joint_step_rad must be > 0")
    failure = _outside_limits(q_start, model, "q_start")
    if failure is not None:
        return failure
    T_start = model.fk(q_start, frame)
    length = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    angle = float(np.linalg.norm(Rotation.from_matrix(T_start[:3, :3].T @ T_goal[:3, :3]).as_rotvec()))
    n = max(2, math.ceil(max(length / step_m, angle / step_rad)))
    poses = _line_poses(T_start, T_goal, n)

    path_q = np.empty((n + 1, DOF))
    path_q[0] = q_start
    branch = _branch(q_start)
    for k in range(1, n + 1):
        result = model.ik(poses[k], path_q[k - 1], frame, num_attempts=1)
        if not result.success:
            return PlanFailure(PlanStatus.IK_FAILED, f"line sample {k}/{n} unreachable "
                                                     f"(error {result.pos_err_m * 1e3:.2f} mm)")
        jump = float(np.max(np.abs(result.q - path_q[k - 1])))
        if jump > max_joint_step_rad:
            return PlanFailure(PlanStatus.IK_FAILED, f"line sample {k}/{n}: joint jump {jump:.3f} rad "
                                                     f"> {max_joint_step_rad} rad (near a singularity)")
        if _branch(result.q) != branch:
            return PlanFailure(PlanStatus.IK_FAILED, f"line sample {k}/{n}: elbow/wrist branch flip")
        path_q[k] = result.q
    return _time_parameterize(path_q, model, period)


@functools.lru_cache(maxsize=8)
def _toppra_constraints(vmax: tuple[float, ...], amax: tuple[float, ...]) -> list:
    """Joint velocity/acceleration constraints, built once per limit set (their checks format arrays, slowly)."""
    v, a = np.array(vmax), np.array(amax)
    return [toppra.constraint.JointVelocityConstraint(np.stack([-v, v], axis=1)),
            toppra.constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1))]


def _time_parameterize(path_q: NDArray[np.float64], model: RobotModel, period: float) -> Trajectory | PlanFailure:
    """TOPP-RA over the joint waypoints, then sample at ``period`` and stretch time until within all limits."""
    # Path parameter proportional to joint-space arc length, so the grid is even along the path.
    seg = np.linalg.norm(np.diff(path_q, axis=0), axis=1)
    if seg.sum() < 1e-12:
        return Trajectory(period, path_q[:1].copy(), np.zeros((1, DOF)), np.zeros((1, DOF)))
    ss = np.concatenate(([0.0], np.cumsum(np.maximum(seg, 1e-9))))
    ss /= ss[-1]
    path = toppra.SplineInterpolator(ss, path_q)
    # A coarse grid: the time law below smooths TOPP-RA's bang-bang accelerations over one grid
    # interval, so fewer points mean less jerk (a 5-point grid on a 10 cm line costs ~5 % over
    # the jerk-free optimum); the overshoot between grid points is removed by the stretch below.
    grid = np.linspace(0.0, 1.0, max(_MIN_GRID, (len(path_q) - 1) // _SAMPLES_PER_GRID + 1))
    instance = toppra.algorithm.TOPPRA(
        _toppra_constraints(tuple(model.max_velocity), tuple(model.max_acceleration)), path, gridpoints=grid)
    _, sd, _ = instance.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        return PlanFailure(PlanStatus.LIMITS, "TOPP-RA found no feasible parameterization of the line")
    sd = np.maximum(sd, 0.0)
    t_grid = np.concatenate(([0.0], np.cumsum(2.0 * np.diff(grid) / np.maximum(sd[1:] + sd[:-1], 1e-12))))
    # Time law s(t): cubic spline through the grid times, at rest at both ends.  q = path(s(t))
    # stays on the joint path, and q, qd, qdd are one C2 motion (finite differences agree).
    s_of_t = CubicSpline(t_grid, grid, bc_type="clamped")
    duration = float(t_grid[-1])
    stretch = 1.0
    for _ in range(_MAX_STRETCHES):
        n = max(1, math.ceil(stretch * duration / period - 1e-9))
        stretch = n * period / duration  # whole periods: the last sample is the goal
        t = np.arange(n + 1) * period / stretch
        s = np.clip(s_of_t(t), 0.0, 1.0)
        sd, sdd = s_of_t(t, 1) / stretch, s_of_t(t, 2) / stretch**2
        dq_ds = path(s, 1)
        q, qd, qdd = path(s), dq_ds * sd[:, None], path(s, 2) * sd[:, None] ** 2 + dq_ds * sdd[:, None]
        q[-1], qd[-1] = path_q[-1], 0.0
        traj = Trajectory(period, q, qd, qdd)
        report = check_limits(traj, model)
        if report.position > 1.0 + LIMIT_TOLERANCE:
            return PlanFailure(PlanStatus.LIMITS, f"line leaves the position limits (ratio {report.position:.3f})")
        if report.within():
            return traj
        # velocity scales with 1/stretch, acceleration with 1/stretch^2, jerk with 1/stretch^3
        stretch *= max(report.velocity, math.sqrt(report.acceleration), report.jerk ** (1 / 3)) * _STRETCH_MARGIN
    return PlanFailure(PlanStatus.LIMITS, f"line still exceeds the limits after {_MAX_STRETCHES} time stretches")


def _hand_extent(model: RobotModel) -> tuple[float, float, float, float, float]:
    """Open hand in the grasp frame (x approach, y closing, z height), fingertips at the TCP's x [m].

    Returns (x_tip, x_finger_base, x_palm_back, half_opening, half_height).
    """
    g = model.gripper
    x_tip = float(g.T_grasp_tcp[0, 3])
    x_base = x_tip + float(g.finger_base_x(0.0))
    return x_tip, x_base, x_base - g.palm_thickness_m, 0.5 * g.max_width_m, 0.5 * g.height_m


def gripper_box_tcp(model: RobotModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axis-aligned box (min (3,), max (3,)) around the open gripper (fingers + palm) in the TCP frame [m].

    Box model of the gripper config at full opening with the fingertips at the TCP.
    """
    x_tip, _, x_back, half_w, half_z = _hand_extent(model)
    half_y = half_w + model.gripper.finger_width_m
    corners_grasp = _box_corners(np.array([x_back, -half_y, -half_z]), np.array([x_tip, half_y, half_z]))
    corners_tcp = transform_points(invert(model.gripper.T_grasp_tcp), corners_grasp)
    return corners_tcp.min(axis=0), corners_tcp.max(axis=0)


def _box_corners(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _pose_below_table(T_base_tcp: NDArray[np.float64], model: RobotModel) -> PlanFailure | None:
    """The TCP or the gripper box at a TCP pose below the table plane + clearance."""
    lo, hi = gripper_box_tcp(model)
    z = min(T_base_tcp[2, 3], float(np.min(transform_points(T_base_tcp, _box_corners(lo, hi))[:, 2])))
    limit = model.table_z_m + model.table_clearance_m
    if z >= limit:
        return None
    return PlanFailure(PlanStatus.COLLISION, f"grasp: the gripper reaches z = {z:.4f} m, below the table "
                                             f"plane + clearance ({limit:.4f} m)")


def _table_collision(q: NDArray[np.float64], model: RobotModel, name: str) -> PlanFailure | None:
    """Every moving link origin, the camera, the TCP and the gripper box corners stay above the table."""
    frames = [*model.link_names[1:], "camera", "tcp"]
    T = model.fk_batch(q, frames)
    lo, hi = gripper_box_tcp(model)
    corners = _box_corners(lo, hi)
    z_points = T[:, :, 2, 3]
    z_box = np.einsum("nj,kj->nk", T[:, -1, 2, :3], corners) + T[:, -1, 2, 3, None]
    limit = model.table_z_m + model.table_clearance_m
    z = np.concatenate((z_points, z_box), axis=1)
    if np.min(z) >= limit:
        return None
    i, j = np.unravel_index(np.argmin(z), z.shape)
    what = frames[j] if j < len(frames) else "gripper box"
    return PlanFailure(PlanStatus.COLLISION, f"{name}: {what} at z = {z[i, j]:.4f} m is below the table "
                                             f"plane + clearance ({limit:.4f} m) at sample {i}")


def _sweep_collision(points_base: NDArray[np.float64], T_base_tcp: NDArray[np.float64], model: RobotModel,
                     offset_m: float, open_width_m: float) -> PlanFailure | None:
    """Scene points inside the fingers, palm or approach corridor (``estimator.boxes.gripper_boxes``,
    opened to ``open_width_m``, fingertips at the TCP) swept along the approach from the pre-grasp."""
    T_base_grasp = T_base_tcp @ invert(model.gripper.T_grasp_tcp)
    boxes = gripper_boxes(model.gripper, open_width_m, 0.0)[:, [BOX_LEFT, BOX_RIGHT, BOX_PALM, BOX_CORRIDOR]]
    boxes[:, :, 0, 0] -= offset_m  # each box swept back along the approach by the pre-grasp offset
    counts = points_in_boxes(points_base, T_base_grasp[None, :3, :3], T_base_grasp[None, :3, 3], boxes)
    hits = int(counts.sum())
    if hits == 0:
        return None
    return PlanFailure(PlanStatus.COLLISION, f"{hits} scene points in the gripper's approach sweep")


@dataclass(frozen=True)
class GraspPlan:
    """A planned pick: four trajectories and the key configurations.

    Execution order: ``pregrasp`` (joint move), ``approach`` (TCP line along the approach),
    close the gripper, ``lift`` (TCP line straight up, +z base), ``place`` (joint move to the drop
    configuration).  Every sample of every trajectory is within all the model's limits.

    Attributes:
        pregrasp, approach, lift, place: the trajectories, each starting where the previous ends.
        q_start, q_pregrasp, q_grasp, q_lift, q_drop: (6,) key configurations [rad].
        T_base_tcp: (4, 4) TCP pose at the grasp (possibly the gripper-symmetric twin of the input).
    """

    pregrasp: Trajectory
    approach: Trajectory
    lift: Trajectory
    place: Trajectory
    q_start: NDArray[np.float64]
    q_pregrasp: NDArray[np.float64]
    q_grasp: NDArray[np.float64]
    q_lift: NDArray[np.float64]
    q_drop: NDArray[np.float64]
    T_base_tcp: NDArray[np.float64]

    @property
    def status(self) -> PlanStatus:
        return PlanStatus.OK

    @property
    def segments(self) -> dict[str, Trajectory]:
        """The trajectories by name, in execution order."""
        return {"pregrasp": self.pregrasp, "approach": self.approach, "lift": self.lift, "place": self.place}

    @property
    def duration_s(self) -> float:
        return sum(t.duration_s for t in self.segments.values())


def plan_grasp(
    model: RobotModel,
    q_start: ArrayLike,
    T_base_grasp: ArrayLike,
    *,
    drop_q: ArrayLike,
    period_s: float | None = None,
    pregrasp_offset_m: float = 0.1,
    lift_m: float = 0.15,
    scene_points_base: ArrayLike | None = None,
    open_width_m: float | None = None,
    symmetric: bool = True,
) -> GraspPlan | PlanFailure:
    """Plan pre-grasp move, approach line, lift line and place move for one grasp.

    Args:
        model: the robot.
        q_start: (6,) current configuration [rad].
        T_base_grasp: (4, 4) grasp in the base frame, GraspNet gripper frame (x = approach,
            y = closing); converted to the TCP with the gripper config's ``T_grasp_tcp``.
        drop_q: (6,) configuration to place the object at [rad].
        period_s: sampling period [s]; defaults to the model's controller period.
        pregrasp_offset_m: the pre-grasp TCP is backed off this far along the approach [m].
        lift_m: lift height along +z base after closing [m].
        scene_points_base: optional (N, 3) scene points [m]; none may lie in the volume the open
            gripper's fingers, palm and approach corridor sweep along the approach (the object sits
            between the fingers).
        open_width_m: the opening the gripper approaches with [m]; None = fully open.
        symmetric: also consider the grasp turned by pi about the approach (a parallel gripper is
            symmetric) and keep the reachable one needing the smaller pre-grasp joint move.

    Returns:
        GraspPlan, or PlanFailure: IK_FAILED (pre-grasp, grasp or a line sample unreachable),
        LIMITS (q_start/drop_q outside the limits, or a line cannot respect them), COLLISION
        (link origins, camera, TCP or gripper box below ``table_z_m`` + clearance on any sample,
        or scene points in the approach sweep).
    """
    q_start, drop_q = _joint_vector(q_start, "q_start"), _joint_vector(drop_q, "drop_q")
    period = _period(period_s, model)
    T_grasp = np.asarray(T_base_grasp, dtype=np.float64)
    if T_grasp.shape != (4, 4) or not np.all(np.isfinite(T_grasp)):
        raise ValueError(f"T_base_grasp must be a finite (4, 4) transform, got shape {T_grasp.shape}")
    if not (pregrasp_offset_m >= 0 and lift_m >= 0):
        raise ValueError("pregrasp_offset_m and lift_m must be >= 0")
    for q, name in ((q_start, "q_start"), (drop_q, "drop_q")):
        failure = _outside_limits(q, model, name)
        if failure is not None:
            return failure
    points = None
    if scene_points_base is not None:
        points = np.asarray(scene_points_base, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"scene_points_base must be (N, 3), got shape {points.shape}")

    open_width = model.gripper.opening_for(open_width_m)
    T_tcp = model.grasp_to_tcp(T_grasp)
    failure = _pose_below_table(T_tcp, model)
    if failure is not None:
        return failure
    candidates = [T_tcp, T_tcp @ make_transform(rot_z(math.pi))] if symmetric else [T_tcp]
    failures: list[PlanFailure] = []
    options = []
    for T in candidates:
        T_pre = T.copy()
        T_pre[:3, 3] -= pregrasp_offset_m * T[:3, 2]
        ik = model.ik(T_pre, q_start)
        if ik.success:
            options.append((float(np.max(np.abs(ik.q - q_start) / model.max_velocity)), T, ik.q))
        else:
            failures.append(PlanFailure(PlanStatus.IK_FAILED, f"pre-grasp pose unreachable "
                                                              f"(error {ik.pos_err_m * 1e3:.1f} mm)"))
    for _, T, q_pre in sorted(options, key=lambda o: o[0]):
        plan = _plan_from_pregrasp(model, q_start, q_pre, T, drop_q, period, lift_m, pregrasp_offset_m, points,
                                   open_width)
        if isinstance(plan, GraspPlan):
            return plan
        failures.append(plan)
    # Report the most informative failure: collisions and limits say more than unreachable.
    order = [PlanStatus.COLLISION, PlanStatus.LIMITS, PlanStatus.IK_FAILED]
    return min(failures, key=lambda f: order.index(f.status))


def _plan_from_pregrasp(model: RobotModel, q_start: NDArray[np.float64], q_pre: NDArray[np.float64],
                        T_tcp: NDArray[np.float64], drop_q: NDArray[np.float64], period: float, lift_m: float,
                        offset_m: float, points: NDArray[np.float64] | None, open_width_m: float
                        ) -> GraspPlan | PlanFailure:
    """Plan the four segments for one TCP grasp pose whose pre-grasp IK is ``q_pre``."""
    # Cheap checks of the key poses first: the grasp itself below the table, or in the scene.
    failure = _table_collision(q_pre[None], model, "pre-grasp")
    if failure is not None:
        return failure
    if points is not None:
        failure = _sweep_collision(points, T_tcp, model, offset_m, open_width_m)
        if failure is not None:
            return failure
    approach = plan_cartesian_line(q_pre, T_tcp, model, period)
    if isinstance(approach, PlanFailure):
        return PlanFailure(approach.status, f"approach: {approach.reason}")
    q_grasp = approach.q_goal
    T_lift = T_tcp.copy()
    T_lift[2, 3] += lift_m
    lift = plan_cartesian_line(q_grasp, T_lift, model, period)
    if isinstance(lift, PlanFailure):
        return PlanFailure(lift.status, f"lift: {lift.reason}")
    q_lift = lift.q_goal
    pregrasp = plan_joint_move(q_start, q_pre, model, period)
    place = plan_joint_move(q_lift, drop_q, model, period)
    for name, traj in (("pregrasp", pregrasp), ("approach", approach), ("lift", lift), ("place", place)):
        failure = _table_collision(traj.q, model, name)
        if failure is not None:
            return failure
    return GraspPlan(pregrasp=pregrasp, approach=approach, lift=lift, place=place, q_start=q_start,
                     q_pregrasp=q_pre, q_grasp=q_grasp, q_lift=q_lift, q_drop=drop_q, T_base_tcp=T_tcp)
