"""Physics step rate and wall time per simulated grasp (issue 17: goal <= 1 s per grasp on 2 cores).

Generates a settled scene, measures MuJoCo steps per second with every object resting and the hand
parked, then runs one scripted top-down grasp per object (over its centre, closing across its
narrower horizontal side) and times each :meth:`PhysicsWorld.execute_grasp`.  The grasps only
exercise the physics; they are not a grasp-quality measure.

Example:
    python -m sim.physics.benchmark --objects 8 --layout pile --seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from estimator.config import int_at_least
from estimator.geometry import make_transform, transform_points
from sim.objects import PROCEDURAL, ObjectLibrary, load_object_split
from sim.physics.config import DEFAULT_PHYSICS_CONFIG, load_physics_config
from sim.physics.scenes import PhysicsSceneConfig, build_physics_scene
from sim.physics.world import PhysicsWorld
from sim.scenes import SceneConfig


def _top_down_grasp(world: PhysicsWorld, object_id: int) -> np.ndarray:
    """Grasp frame over the object's centre, fingertips 2 cm below its top (or 5 mm above the table)."""
    T = world.object_poses()[object_id]
    verts = transform_points(T, world.library.get(object_id).simplified.vertices)
    centre = verts.mean(axis=0)
    xy = verts[:, :2] - centre[:2]
    _, vecs = np.linalg.eigh(xy.T @ xy)
    closing = np.r_[vecs[:, 0], 0.0]  # the narrower horizontal direction
    approach = np.array([0.0, 0.0, -1.0])
    R = np.column_stack([approach, closing, np.cross(approach, closing)])
    z_tip = max(float(verts[:, 2].max()) - 0.02, 0.005)
    return make_transform(R, (centre[0], centre[1], z_tip))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", type=int_at_least(1), default=8, help="objects dropped into the scene")
    parser.add_argument("--layout", choices=("pile", "packed"), default="pile")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pool", choices=("procedural", "seen", "novel"), default="procedural",
                        help="object pool (YCB splits need a CoACD run per concave object the first time)")
    parser.add_argument("--config", default=str(DEFAULT_PHYSICS_CONFIG))
    parser.add_argument("--steps", type=int_at_least(1), default=5000, help="steps timed for the rate")
    args = parser.parse_args(argv)

    library = ObjectLibrary()
    physics = load_physics_config(args.config)
    pool = sorted(PROCEDURAL) if args.pool == "procedural" else load_object_split().ids(args.pool)
    t0 = time.perf_counter()
    scene, world = build_physics_scene(library, SceneConfig(layout=args.layout, num_objects=args.objects),
                                       args.seed, physics=physics, config=PhysicsSceneConfig(), object_ids=pool)
    print(f"scene: {args.layout}, seed {args.seed}, {len(scene)} of {args.objects} objects kept, "
          f"{time.perf_counter() - t0:.2f} s wall (meshes, collision models, drops, settling) [s]")
    before, cpu0 = world.stats(), time.process_time()
    world.step(args.steps)
    after, cpu = world.stats(), time.process_time() - cpu0
    rate = (after.steps - before.steps) / (after.step_wall_s - before.step_wall_s)
    print(f"step rate: {rate:.0f} steps/s wall, {args.steps / cpu:.0f} steps/s of process CPU time, with "
          f"{len(scene)} objects at rest, hand parked (timestep {physics.timestep_s} s: "
          f"{rate * physics.timestep_s:.1f}x real time)")
    times, cpu_times, sim_times, ok = [], [], [], 0
    for i in list(world.object_ids):
        if i not in world.object_ids:
            continue
        cpu0 = time.process_time()
        outcome = world.execute_grasp(_top_down_grasp(world, i), world.gripper.max_width_m)
        cpu_times.append(time.process_time() - cpu0)
        times.append(outcome.wall_time_s)
        sim_times.append(outcome.sim_time_s)
        ok += outcome.success
        if outcome.success:
            world.remove_object(outcome.object_id)
        world.park_hand()
        world.settle(1.0)
    print(f"execute_grasp: {len(times)} grasps, {ok} held; wall {np.mean(times):.3f} +- {np.std(times):.3f} s "
          f"(max {np.max(times):.3f}), CPU {np.mean(cpu_times):.3f} s, per grasp for {np.mean(sim_times):.2f} s "
          "simulated [s]")
    print(f"overall: {world.step_rate_hz():.0f} steps/s over {world.stats().steps} steps")


if __name__ == "__main__":
    main()
