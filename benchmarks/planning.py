"""IK and grasp-planning speed, and how close joint moves come to their time-optimal bound.

    .venv/bin/python benchmarks/planning.py [--grasps 100] [--seed 0]

Draws top-down-ish grasps in a table workspace in front of the CR5 (x 0.3-0.6 m, y -0.2-0.2 m,
z 0.05 m, approach within 20 deg of straight down, random rotation about it) and, from the home
configuration, times one IK of the grasp TCP and one full ``plan_grasp`` (pre-grasp move,
approach line, lift line, place move) at the 8 ms and the 30 ms controller periods.  For every
joint move it divides the duration by the slowest joint's own analytic minimum time under its
velocity/acceleration/jerk limits, and checks every sample of every trajectory against all limits.
For a machine-independent figure, plan times are also given relative to a reference measured in
the same run: TOPP-RA on the robot-stack.md 6.2 test path (6 DoF, 20 random-walk waypoints,
automatic grid, sampled at 8 ms), interleaved with the plans.  Results go to the "planning" section of RESULTS.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

# Run as a script: its own folder gives _results, the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import write_section  # noqa: E402

from estimator.geometry import make_transform, viewpoint_to_rotation  # noqa: E402
from robot_app.kinematics import RobotModel  # noqa: E402
from robot_app.planning import GraspPlan, check_limits, min_joint_move_time_s, plan_grasp  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "robot" / "cr5.yaml"
PERIODS_S = (0.008, 0.030)
GOAL_PLAN_MS = 20.0
GOAL_RATIO = 1.05
REFERENCE_EVERY = 5


def random_grasps(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """n GraspNet-frame grasps (4, 4) in the base frame: table workspace, approach within 20 deg of -z."""
    grasps = []
    for _ in range(n):
        tilt, azimuth = rng.uniform(0.0, np.radians(20.0)), rng.uniform(0.0, 2 * np.pi)
        approach = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
        R = viewpoint_to_rotation(approach[None], rng.uniform(0.0, np.pi))[0]
        grasps.append(make_transform(R, [rng.uniform(0.3, 0.6), rng.uniform(-0.2, 0.2), 0.05]))
    return grasps


def toppra_reference_ms(way: np.ndarray) -> float:
    """Time [ms] of TOPP-RA on a robot-stack.md 6.2 path (20 waypoints, vmax 90 deg/s, amax 5 rad/s^2)."""
    vlim = np.tile([-np.pi / 2, np.pi / 2], (6, 1))
    alim = np.tile([-5.0, 5.0], (6, 1))
    t0 = time.perf_counter()
    path = toppra.SplineInterpolator(np.linspace(0, 1, len(way)), way)
    instance = toppra.algorithm.TOPPRA(
        [toppra.constraint.JointVelocityConstraint(vlim), toppra.constraint.JointAccelerationConstraint(alim)],
        path, parametrizer="ParametrizeConstAccel")
    jt = instance.compute_trajectory(0.0, 0.0)
    ts = np.arange(0.0, jt.duration, 0.008)
    jt(ts), jt(ts, 1), jt(ts, 2)
    return 1e3 * (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    model = RobotModel.from_config(CONFIG)
    drop_q = model.home_q.copy()
    drop_q[0] -= 1.2  # place beside the workspace
    rng = np.random.default_rng(args.seed)
    grasps = random_grasps(args.grasps, rng)
    plan_grasp(model, model.home_q, grasps[0], drop_q=drop_q)  # warm-up (imports, first ruckig call)

    ik_ms, ik_ok = [], 0
    for T in grasps:
        t0 = time.perf_counter()
        ik_ok += model.ik(model.grasp_to_tcp(T), model.home_q).success
        ik_ms.append(1e3 * (time.perf_counter() - t0))

    lines = [f"- workload: {args.grasps} grasps (x 0.3-0.6 m, y -0.2-0.2 m, z 0.05 m, approach within 20 deg "
             f"of -z, random rotation about it), from home, seed {args.seed}",
             f"- IK of the grasp TCP from home: median {statistics.median(ik_ms):.3f} ms, "
             f"solved {ik_ok}/{args.grasps}"]
    print(lines[-1])
    way = np.cumsum(np.random.default_rng(args.seed).normal(0.0, 0.2, (20, 6)), axis=0)
    all_ref_ms = []
    for period in PERIODS_S:
        plan_ms, ref_ms, ratios, worst, line_s, total_s, failures = [], [], [], [0.0] * 4, [], [], []
        for i, T in enumerate(grasps):
            if i % REFERENCE_EVERY == 0:  # interleaved, so both see the same machine load
                ref_ms.append(toppra_reference_ms(way))
            t0 = time.perf_counter()
            plan = plan_grasp(model, model.home_q, T, drop_q=drop_q, period_s=period)
            plan_ms.append(1e3 * (time.perf_counter() - t0))
            if not isinstance(plan, GraspPlan):
                failures.append(plan.status.name)
                continue
            total_s.append(plan.duration_s)
            line_s.extend([plan.approach.duration_s, plan.lift.duration_s])
            for traj in (plan.pregrasp, plan.place):
                bound = min_joint_move_time_s(traj.q_start, traj.q_goal, model)
                if bound > 0:
                    ratios.append(traj.duration_s / bound)
            for traj in plan.segments.values():
                r = check_limits(traj, model)
                worst = [max(w, v) for w, v in zip(worst, (r.position, r.velocity, r.acceleration, r.jerk))]
        median_ms = statistics.median(plan_ms)
        all_ref_ms += ref_ms
        lines += [
            f"- period {period * 1e3:.0f} ms: plan_grasp median {median_ms:.2f} ms (max {max(plan_ms):.2f} ms; "
            f"goal <= {GOAL_PLAN_MS:.0f} ms: {'met' if median_ms <= GOAL_PLAN_MS else 'NOT met'}), "
            f"= {median_ms / statistics.median(ref_ms):.2f} x the TOPP-RA reference; "
            f"planned {len(total_s)}/{args.grasps}"
            + (f" (failures: {', '.join(sorted(set(failures)))})" if failures else ""),
            f"  - joint moves, duration / slowest joint's minimum time: median {statistics.median(ratios):.4f}, "
            f"max {max(ratios):.4f} over {len(ratios)} moves (goal <= {GOAL_RATIO}: "
            f"{'met' if max(ratios) <= GOAL_RATIO else 'NOT met'})",
            f"  - lines (10 cm approach, 15 cm lift): median {statistics.median(line_s):.3f} s; whole pick "
            f"median {statistics.median(total_s):.2f} s",
            f"  - worst sample over all trajectories, ratio to limit: position {worst[0]:.3f}, velocity "
            f"{worst[1]:.4f}, acceleration {worst[2]:.4f}, jerk {worst[3]:.4f} (<= 1 + 1e-6 counts as within)",
        ]
        print("\n".join(lines[-4:]))
    lines.append(f"- reference: TOPP-RA on the robot-stack.md 6.2 path (20 random-walk waypoints, auto grid, sampled "
                 f"at 8 ms), run after every {REFERENCE_EVERY}th plan: median {statistics.median(all_ref_ms):.2f} ms")
    print(lines[-1])
    write_section("planning", lines)


if __name__ == "__main__":
    main()
