"""Mock-world benchmark: render time of a 640x480 frame and grasp-analysis throughput.

Run::

    .venv/bin/python benchmarks/world.py

Goals (issue 3): a 640x480 frame of a 10-object scene in <= 40 ms on 2 cores; >= 100k grasps/s
for the friction label (``min_friction``) on a ~10k-triangle mesh.  Because the machine is
shared and noisy, each timing is also given as a ratio to a reference measured in the same run:
the bare Open3D ray cast of the same rays (the floor any renderer on Open3D pays).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh

# Run as a script: its own folder gives _results, the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import write_section  # noqa: E402

from estimator.analysis import AnalysisConfig, AnalysisScene, analyze, min_friction  # noqa: E402
from estimator.geometry import generate_views, viewpoint_to_rotation  # noqa: E402
from estimator.gripper import load_gripper  # noqa: E402
from sim import (  # noqa: E402
    ObjectLibrary,
    PinholeCamera,
    SceneConfig,
    World,
    generate_scene,
    load_noise_config,
    look_at,
)

ROOT = Path(__file__).resolve().parents[1]
RENDER_GOAL_MS = 40.0
MU_GOAL_PER_S = 100_000.0


def median_times(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and process-CPU time [s] of ``fn`` over ``repeats`` calls (after one warm-up).

    CPU time (all threads) hardly grows when other processes compete for the cores, so it brackets
    the wall time of a compute-bound call on an idle machine: CPU / cores <= wall <= CPU.
    """
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def bench_render(library: ObjectLibrary) -> list[str]:
    scene = generate_scene(library, SceneConfig(layout="pile", num_objects=10, object_split="all"), seed=0)
    world = World.from_scene(scene, library)
    camera = PinholeCamera.d435_640x480()
    T = look_at((0.0, -0.3, 0.45), (0.0, 0.0, 0.03))
    noise = load_noise_config(ROOT / "configs" / "world" / "noise_d435.yaml")
    triangles = sum(len(world.model(i).simplified.faces) for i in world.object_ids)
    load = os.getloadavg()[0]
    clean, clean_cpu = median_times(lambda: world.render(T, camera), 30)
    noisy, noisy_cpu = median_times(lambda: world.render(T, camera, noise=noise, rng=0), 30)
    # Reference: the bare ray cast of the same rays on the same (already built) scene.
    rc, _ = world._raycasting_scene()
    rays = np.empty((camera.height, camera.width, 6), dtype=np.float32)
    rays[..., :3] = T[:3, 3]
    rays[..., 3:] = camera.ray_directions() @ T[:3, :3].T.astype(np.float32)
    tensor = o3d.core.Tensor(rays)
    cast, cast_cpu = median_times(lambda: rc.cast_rays(tensor), 30)
    print(f"render 640x480, {len(world)} objects ({triangles} triangles + table): clean {1e3 * clean:.1f} ms "
          f"(CPU {1e3 * clean_cpu:.1f} ms), with D435 noise {1e3 * noisy:.1f} ms (CPU {1e3 * noisy_cpu:.1f} ms), "
          f"bare ray cast {1e3 * cast:.1f} ms (CPU {1e3 * cast_cpu:.1f} ms); load average {load:.1f}")
    cores = os.cpu_count() or 1
    return [
        f"- render 640x480, {len(world)}-object pile ({triangles} triangles + table), median of 30, "
        f"load average {load:.1f} on {cores} cores at the start:",
        f"  - clean: {1e3 * clean:.1f} ms wall (goal {RENDER_GOAL_MS:.0f} ms: {RENDER_GOAL_MS / (1e3 * clean):.2f}x "
        f"the goal speed); {clean / cast:.2f}x the bare Open3D ray cast in the same run ({1e3 * cast:.1f} ms); "
        f"CPU time {1e3 * clean_cpu:.1f} ms (all threads: on {cores} idle cores the wall time lies in "
        f"[{1e3 * clean_cpu / cores:.1f}, {1e3 * clean_cpu:.1f}] ms)",
        f"  - with D435 noise (configs/world/noise_d435.yaml): {1e3 * noisy:.1f} ms wall "
        f"({RENDER_GOAL_MS / (1e3 * noisy):.2f}x the goal speed; {noisy / cast:.2f}x the bare cast); "
        f"CPU time {1e3 * noisy_cpu:.1f} ms (idle {cores} cores: "
        f"[{1e3 * noisy_cpu / cores:.1f}, {1e3 * noisy_cpu:.1f}] ms)",
    ]


def bench_analysis() -> list[str]:
    library = ObjectLibrary(max_faces=10000)
    mesh = library.get(ObjectLibrary.id_of("025_mug")).simplified
    gripper = load_gripper("graspnet_eval")
    scene = AnalysisScene.single(mesh)
    rng = np.random.default_rng(0)
    n = 100_000
    # GraspNet-style label grasps: surface points x (view, in-plane angle, depth)
    t, _ = trimesh.sample.sample_surface(mesh, n, seed=rng)
    R = viewpoint_to_rotation(-generate_views(300)[rng.integers(0, 300, n)], rng.integers(0, 12, n) * np.pi / 12)
    depth = rng.choice([0.01, 0.02, 0.03, 0.04], n)
    lines = [f"- grasp analysis on 025_mug simplified to {len(mesh.faces)} triangles, "
             f"{n // 1000}k GraspNet-style grasps (surface points x 300 views x 12 angles x 4 depths), median of 3:"]
    for rays, label in ((3, "default: 3 rays per finger"), (1, "1 ray per finger (fingertip line)")):
        cfg = AnalysisConfig(finger_rays_x=rays)
        dt, _ = median_times(lambda cfg=cfg: min_friction(scene, R, t, gripper.max_width_m, depth, gripper, cfg), 3)
        rate = n / dt
        print(f"min_friction ({label}): {rate:,.0f} grasps/s")
        lines.append(f"  - min_friction, {label}: {rate:,.0f} grasps/s ({rate / MU_GOAL_PER_S:.2f}x the "
                     f"{MU_GOAL_PER_S / 1000:.0f}k grasps/s goal)")
    m = 10_000
    dt, _ = median_times(lambda: analyze(scene, R[:m], t[:m], gripper.max_width_m, depth[:m], gripper), 3)
    print(f"analyze (collision + contacts + mu): {m / dt:,.0f} grasps/s")
    lines.append(f"  - full analyze (box collision against {len(scene.points)} surface points + contacts + mu): "
                 f"{m / dt:,.0f} grasps/s (no goal)")
    return lines


def main() -> int:
    library = ObjectLibrary()
    lines = bench_render(library) + bench_analysis()
    lines.append(f"- Open3D threads: all {os.cpu_count()} cores; load average at the end: "
                 f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    write_section("world", lines, command="python benchmarks/world.py")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
