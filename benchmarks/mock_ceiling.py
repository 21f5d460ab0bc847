"""Mock grasp ceiling: which objects of the app benchmark's scenes can the analytic mock hold at all?

    python benchmarks/mock_ceiling.py [--config configs/app/mock_demo.yaml] [--seeds 10-29]

For every object of every seed's scene (the world ``benchmarks/app.py`` runs with that seed), a
dense grid of grasps is judged by the mock itself (``MockWorld.analytic_grasps``): fingertip lines
at ``--points`` even samples of the object's surface (trimesh's rejection sampler returns fewer on
small or thin meshes and says so), pushed 1, 2 and 3 cm past the sample along
the approach; every GraspNet view within the app's ``selection.max_tilt_deg`` of straight down;
6 in-plane angles (30 deg apart: a parallel grasp repeats after 180 deg); the gripper's full
opening and 5 cm.  An object is graspable *alone* when one of its grasps holds with the object
alone on the table, and *in the scene* when one holds with every object of the scene present.

What the numbers bound: the analytic mock never moves an object it does not hold, so clearing
neighbours only removes collisions.  The declutter rate of any estimator is therefore at most the
fraction graspable alone, before IK, planning and what the cameras see cost anything more; the
objects graspable in the scene are those a perfect estimator can clear in any order.  A grid
misses grasps between its samples, so an object with no held grasp here may still have a few.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import trimesh

# Run as a script: its own folder gives _results, the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import write_section  # noqa: E402

from estimator.geometry import generate_views, viewpoint_to_rotation  # noqa: E402
from robot_app.app_config import load_app_config  # noqa: E402
from robot_app.backends.mock.devices import MockWorld  # noqa: E402
from robot_app.backends.registry import parse_mock  # noqa: E402
from robot_app.clutter_bench import parse_seeds  # noqa: E402
from robot_app.kinematics import RobotModel  # noqa: E402
from sim import ObjectLibrary, World  # noqa: E402

TIP_PAST_SURFACE_M = (0.01, 0.02, 0.03)
ANGLES_RAD = np.arange(6) * np.pi / 6
SMALL_OPENING_M = 0.05


def grasp_grid(points: np.ndarray, max_tilt_deg: float) -> np.ndarray:
    """(P * V * A * D, 4, 4) fingertip poses in the table frame for surface points (P, 3)."""
    approach = -generate_views()
    approach = approach[-approach[:, 2] >= np.cos(np.deg2rad(max_tilt_deg))]
    R = viewpoint_to_rotation(np.repeat(approach, len(ANGLES_RAD), axis=0),
                              np.tile(ANGLES_RAD, len(approach)))  # (V * A, 3, 3)
    past = np.asarray(TIP_PAST_SURFACE_M)
    tips = points[:, None, None] + past[None, None, :, None] * R[None, :, None, :, 0]  # (P, VA, D, 3)
    T = np.broadcast_to(np.eye(4), tips.shape[:3] + (4, 4)).copy()
    T[..., :3, :3] = R[None, :, None]
    T[..., :3, 3] = tips
    return T.reshape(-1, 4, 4)


def held_fraction(shared: MockWorld, object_id: int, T_table_tip: np.ndarray, openings: tuple[float, ...]) -> float:
    """Fraction of (grasp, opening) pairs that hold ``object_id`` in ``shared``'s current world."""
    held = 0
    for opening in openings:
        holds, result = shared.analytic_grasps(T_table_tip, opening)
        held += int(np.count_nonzero(holds & (result.object_id == object_id)))
    return held / (len(T_table_tip) * len(openings))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/app/mock_demo.yaml")
    parser.add_argument("--seeds", default="10-29", help="e.g. 10-29 or 1,4,7")
    parser.add_argument("--points", type=int, default=60, help="surface samples per object")
    args = parser.parse_args()
    cfg = load_app_config(args.config)
    model = RobotModel.from_config(cfg.robot_config)
    mock = parse_mock(cfg.mock)
    if mock.physics != "none":
        parser.error("the ceiling is the analytic mock's (mock.physics: none)")
    library = ObjectLibrary()
    openings = (model.gripper.max_width_m, SMALL_OPENING_M)
    per_name: dict[str, list[tuple[float, float]]] = defaultdict(list)  # name -> [(alone, in scene)]
    t0 = time.perf_counter()
    for seed in parse_seeds(args.seeds):
        shared = MockWorld.create(dataclasses.replace(mock, seed=seed), model, library, cfg.base_dir)
        for object_id in shared.world.object_ids:
            mesh = shared.world.posed_mesh(object_id)
            points, _ = trimesh.sample.sample_surface_even(mesh, args.points, seed=seed)
            T = grasp_grid(np.asarray(points), cfg.selection.max_tilt_deg)
            in_scene = held_fraction(shared, object_id, T, openings)
            # the same mock with a world of this object only: the verdict reads the world it is given
            lone = dataclasses.replace(shared, world=World(library))
            lone.world.add_object(object_id, shared.world.pose(object_id))
            alone = held_fraction(lone, object_id, T, openings)
            name = shared.world.model(object_id).name
            per_name[name].append((alone, in_scene))
            print(f"seed {seed} {name}: held {100 * alone:.3f} % alone, {100 * in_scene:.3f} % in the scene",
                  flush=True)
    rows = [(name, np.array(v)) for name, v in per_name.items()]
    rows.sort(key=lambda r: (np.mean(r[1][:, 0] > 0), np.median(r[1][:, 0])))
    total = sum(len(v) for _, v in rows)
    alone_n = sum(int(np.count_nonzero(v[:, 0] > 0)) for _, v in rows)
    scene_n = sum(int(np.count_nonzero(v[:, 1] > 0)) for _, v in rows)
    lines = [
        f"- mock: scene {mock.scene.layout} x {mock.scene.num_objects} ({mock.scene.object_split} objects), "
        f"friction mu {mock.friction_mu}, seeds {args.seeds}; grid per object: {args.points} surface points x "
        f"views within {cfg.selection.max_tilt_deg:g} deg of down x {len(ANGLES_RAD)} angles x "
        f"{len(TIP_PAST_SURFACE_M)} tip depths x openings {', '.join(f'{o * 100:g}' for o in openings)} cm",
        f"- graspable alone: **{alone_n}/{total} objects ({100 * alone_n / total:.0f} %)**, the declutter-rate "
        f"ceiling of any estimator; graspable with the whole scene present: {scene_n}/{total} "
        f"({100 * scene_n / total:.0f} %); {time.perf_counter() - t0:.0f} s wall",
        "",
        "| object | in scenes | graspable alone | graspable in the scene | median held fraction alone [%] |",
        "|---|---|---|---|---|",
        *(f"| {name} | {len(v)} | {int(np.count_nonzero(v[:, 0] > 0))} | {int(np.count_nonzero(v[:, 1] > 0))} "
          f"| {100 * np.median(v[:, 0]):.3f} |" for name, v in rows),
    ]
    print("\n".join(lines))
    write_section("mock_ceiling", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
