"""Tabletop scenes generated the VGN way, with physics (``vgn/simulation.py``; simulation.md 2.3).

* pile: the drop box's walls go up around the workspace centre; each object is dropped with a
  uniformly random rotation, its lowest point ``drop_height_m`` above the table (or
  ``drop_clearance_m`` above the pile when the pile is higher), above a random
  point of the central ``drop_area_fraction`` of the workspace (moved in as far as needed for the
  rotated object to fit inside the box), and the world runs until it rests
  (at most ``drop_rest_s``); then the walls go, the world settles, and objects outside the
  workspace are removed, settling and pruning again until nothing leaves.
* packed: at most ``packed_attempts`` tries; each places the next object of the queue upright (its
  most upright stable pose), at a random yaw and a random point where its footprint lies
  ``packed_margin_m`` inside the workspace, ``packed_lift_m`` above the table; if after one physics
  step it touches an object already placed, the world goes back to its state before the try and
  the object goes to the back of the queue (VGN draws each try from the whole set).  Then settle
  and prune.

Object count, split and workspace come from :class:`sim.scenes.SceneConfig` (its layout-specific
fields for the analytic generator are not used).  Unlike VGN the objects are not rescaled: a
library id is one fixed mesh.  A round can end with fewer objects than asked (logged), as in VGN.

Reproducible: the scene, the friction draw and MuJoCo's stepping depend only on the seed and the
configs, so a seed gives the same poses bit for bit on the same machine and library.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from estimator.cell import Box
from estimator.config import check
from estimator.geometry import make_transform, rot_z
from estimator.gripper import GripperConfig
from sim.objects import ObjectLibrary, ObjectSplit, load_object_split
from sim.physics.config import PhysicsConfig
from sim.physics.model import BoxWalls
from sim.physics.world import PhysicsWorld
from sim.scenes import Scene, SceneConfig, draw_object_count
from sim.world import TableConfig

__all__ = ["PhysicsSceneConfig", "build_physics_scene", "generate_physics_scene"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PhysicsSceneConfig:
    """Physics-specific scene settings (module docstring; VGN's values where it has one).

    Attributes:
        drop_height_m: pile: lowest point of a dropped object above the table [m] (VGN: 0.2).
        drop_clearance_m: pile: ... or this far above the pile's top when the pile is higher [m]
            (a drop must never start inside an object).
        drop_area_fraction: pile: drop points lie in this central fraction of the workspace
            (VGN: the middle third).
        box_inner_m: pile: inner side of the drop box [m] (VGN's box.urdf is not at hand; 0.2 m
            keeps a 5-object pile mostly inside the 0.3 m workspace).
        box_height_m: pile: wall height [m].
        drop_rest_s: pile: longest wait for rest after each drop [s] (VGN: 1).
        settle_s: longest final settling [s].
        speed_tol_m_s: at rest = every object slower than this [m/s] (VGN: 0.01).
        packed_attempts: packed: placement tries (VGN: 12 with its objects scaled by 0.7-0.9;
            ours are full-size YCB meshes, so twice as many tries: 5-object rounds then hold 4.1
            objects on average over seeds 0-9, against 3.2 with VGN's 12 tries and centre inset).
        packed_margin_m: packed: object footprints stay this far inside the workspace edge [m]
            (VGN keeps the centres 0.08 of 0.3 m inside, whatever the object's size).
        packed_lift_m: packed: gap below a placed object [m] (VGN: 0.002).
        workspace_height_m: objects above this (or below -0.05 m) are pruned [m].
    """

    drop_height_m: float = 0.2
    drop_clearance_m: float = 0.02
    drop_area_fraction: float = 1.0 / 3.0
    box_inner_m: float = 0.2
    box_height_m: float = 0.25
    drop_rest_s: float = 1.0
    settle_s: float = 3.0
    speed_tol_m_s: float = 0.01
    packed_attempts: int = 24
    packed_margin_m: float = 0.02
    packed_lift_m: float = 0.002
    workspace_height_m: float = 0.3

    def __post_init__(self) -> None:
        check(self.drop_height_m > 0, "drop_height_m", f"must be > 0, got {self.drop_height_m}")
        check(self.drop_clearance_m >= 0, "drop_clearance_m", f"must be >= 0, got {self.drop_clearance_m}")
        check(0 < self.drop_area_fraction <= 1, "drop_area_fraction",
              f"must be in (0, 1], got {self.drop_area_fraction}")
        check(self.box_inner_m > 0, "box_inner_m", f"must be > 0, got {self.box_inner_m}")
        check(self.box_height_m > 0, "box_height_m", f"must be > 0, got {self.box_height_m}")
        check(self.drop_rest_s > 0, "drop_rest_s", f"must be > 0, got {self.drop_rest_s}")
        check(self.settle_s > 0, "settle_s", f"must be > 0, got {self.settle_s}")
        check(self.speed_tol_m_s > 0, "speed_tol_m_s", f"must be > 0, got {self.speed_tol_m_s}")
        check(self.packed_attempts >= 1, "packed_attempts", f"must be >= 1, got {self.packed_attempts}")
        check(self.packed_margin_m >= 0, "packed_margin_m", f"must be >= 0, got {self.packed_margin_m}")
        check(self.packed_lift_m >= 0, "packed_lift_m", f"must be >= 0, got {self.packed_lift_m}")
        check(self.workspace_height_m > 0, "workspace_height_m", f"must be > 0, got {self.workspace_height_m}")


def _top_z(world: PhysicsWorld) -> float:
    """Highest point of the objects in the world (table height 0 if none)."""
    tops = [float((world.library.get(i).simplified.vertices @ T[:3, :3].T)[:, 2].max() + T[2, 3])
            for i, T in world.object_poses().items()]
    return max(tops, default=0.0)


def _workspace_box(scene: SceneConfig, config: PhysicsSceneConfig) -> Box:
    c, half = np.asarray(scene.workspace_center_m), 0.5 * np.asarray(scene.workspace_size_m)
    return Box.of(np.r_[c - half, -0.05], np.r_[c + half, config.workspace_height_m])


def _settle_and_prune(world: PhysicsWorld, box: Box, config: PhysicsSceneConfig) -> None:
    while True:
        world.settle(config.settle_s, config.speed_tol_m_s)
        if not world.prune(box):
            return


def _pile(world: PhysicsWorld, ids: list[int], scene: SceneConfig, config: PhysicsSceneConfig,
          rng: np.random.Generator) -> None:
    world.set_walls(True)
    center, half = np.asarray(scene.workspace_center_m), 0.5 * np.asarray(scene.workspace_size_m)
    for i in ids:
        R = Rotation.random(random_state=rng).as_matrix()
        xy = center + rng.uniform(-1.0, 1.0, 2) * half * config.drop_area_fraction
        model = world.library.get(i)
        verts = model.simplified.vertices @ R.T
        # keep the rotated footprint inside the box: an object dropped across a wall is shot out
        room = 0.5 * config.box_inner_m - 0.002
        lo, hi = center - room - verts[:, :2].min(axis=0), center + room - verts[:, :2].max(axis=0)
        xy = np.where(lo <= hi, np.clip(xy, lo, hi), 0.5 * (lo + hi))
        z_low = max(config.drop_height_m, _top_z(world) + config.drop_clearance_m)
        world.place_object(i, make_transform(R, (xy[0], xy[1], z_low - float(verts[:, 2].min()))))
        world.settle(config.drop_rest_s, config.speed_tol_m_s)
    world.set_walls(False)


def _packed(world: PhysicsWorld, pool: list[int], count: int, scene: SceneConfig, config: PhysicsSceneConfig,
            rng: np.random.Generator) -> None:
    center, half = np.asarray(scene.workspace_center_m), 0.5 * np.asarray(scene.workspace_size_m)
    placed, queue = 0, list(pool)
    for _ in range(config.packed_attempts):
        if placed == count or not queue:
            break
        i = queue.pop(0)
        model = world.library.get(i)
        upright = model.stable_poses[int(np.argmax(model.stable_poses[:, 2, 2]))][:3, :3]
        R = rot_z(rng.uniform(-np.pi, np.pi)) @ upright
        verts = model.simplified.vertices @ R.T
        # the rotated footprint stays packed_margin_m inside the workspace edge
        lo = center - half + config.packed_margin_m - verts[:, :2].min(axis=0)
        hi = center + half - config.packed_margin_m - verts[:, :2].max(axis=0)
        xy = np.where(lo <= hi, rng.uniform(np.minimum(lo, hi), np.maximum(lo, hi)), 0.5 * (lo + hi))
        state = world.save_state()
        world.place_object(i, make_transform(R, (xy[0], xy[1], config.packed_lift_m - float(verts[:, 2].min()))))
        world.step()
        if world.objects_touching(i):
            world.restore_state(state)
            queue.append(i)  # VGN draws every attempt from the whole set: a rejected object may come back
        else:
            placed += 1


def build_physics_scene(
    library: ObjectLibrary,
    scene_config: SceneConfig | None = None,
    seed: int = 0,
    *,
    physics: PhysicsConfig | None = None,
    gripper: GripperConfig | None = None,
    table: TableConfig | None = None,
    config: PhysicsSceneConfig | None = None,
    object_ids: ArrayLike | None = None,
    split: ObjectSplit | None = None,
) -> tuple[Scene, PhysicsWorld]:
    """Generate a settled "pile" or "packed" scene (module docstring) and the world it settled in.

    Args:
        library: object meshes.
        scene_config: layout (``"pile"`` or ``"packed"``), object count, split and workspace.
        seed: scene seed: object choice, drop poses, friction.
        physics: physics settings; ``gripper`` and ``table`` as for :meth:`PhysicsWorld.create`.
        config: physics scene settings (default :class:`PhysicsSceneConfig`).
        object_ids: the pool to draw from (default: ``scene_config.object_split`` of ``split``).
        split: the object split (default ``configs/world/objects.yaml``).

    Returns:
        The scene (poses after settling, layout and seed set) and the world, hand parked, ready
        for grasps.

    Raises:
        ValueError: an empty pool.
    """
    scene_config = scene_config or SceneConfig()
    config = config or PhysicsSceneConfig()
    rng = np.random.default_rng(seed)
    if object_ids is None:
        pool = np.array((split or load_object_split()).ids(scene_config.object_split), dtype=np.int64)
    else:
        pool = np.unique(np.asarray(object_ids, dtype=np.int64).reshape(-1))
    if len(pool) == 0:
        raise ValueError("a physics scene needs at least one object id to draw from")
    wanted = min(draw_object_count(scene_config, rng), len(pool))
    order = [int(i) for i in rng.permutation(pool)]
    candidates = order[:wanted] if scene_config.layout == "pile" else order[:config.packed_attempts]
    walls = BoxWalls(tuple(scene_config.workspace_center_m), config.box_inner_m, config.box_height_m)
    world = PhysicsWorld.create(library, candidates, physics, gripper, seed, table=table, walls=walls)
    if scene_config.layout == "pile":
        _pile(world, candidates, scene_config, config, rng)
    else:
        _packed(world, candidates, wanted, scene_config, config, rng)
    box = _workspace_box(scene_config, config)
    _settle_and_prune(world, box, config)
    scene = world.to_scene(scene_config.layout, seed)
    if len(scene) < wanted:
        log.info("physics scene seed %d (%s): %d of %d objects", seed, scene_config.layout, len(scene), wanted)
    return scene, world


def generate_physics_scene(library: ObjectLibrary, scene_config: SceneConfig | None = None, seed: int = 0,
                           **kwargs) -> Scene:
    """:func:`build_physics_scene` without the world (the scene serialises like any other)."""
    return build_physics_scene(library, scene_config, seed, **kwargs)[0]
