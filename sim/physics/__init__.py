"""The physics world (MuJoCo): settled piles, grasps decided by contact (issue 17).

Public API:

* :class:`PhysicsWorld` (:mod:`sim.physics.world`): library objects on the table and a
  parallel-jaw hand driven along TCP poses; :meth:`~PhysicsWorld.execute_grasp` runs VGN's grasp
  sequence and returns a :class:`GraspOutcome`;
* :class:`PhysicsConfig` and :func:`load_physics_config` (:mod:`sim.physics.config`,
  ``configs/world/physics.yaml``);
* :func:`generate_physics_scene` (:mod:`sim.physics.scenes`): VGN's "pile" and "packed" scenes
  with physics, returned as :class:`sim.scenes.Scene`;
* :func:`convex_parts` (:mod:`sim.physics.collision`): CoACD collision models, cached on disk.

Example:
    >>> from sim import ObjectLibrary, SceneConfig
    >>> from sim.physics import PhysicsWorld, generate_physics_scene
    >>> lib = ObjectLibrary()
    >>> scene = generate_physics_scene(lib, SceneConfig(layout="pile"), seed=0)   # doctest: +SKIP
    >>> world = PhysicsWorld.from_scene(scene, lib, seed=0)                     # doctest: +SKIP
"""

from sim.physics.collision import convex_parts
from sim.physics.config import (
    DEFAULT_PHYSICS_CONFIG,
    DecompositionConfig,
    GraspSequenceConfig,
    PhysicsConfig,
    load_physics_config,
)
from sim.physics.model import BoxWalls
from sim.physics.scenes import PhysicsSceneConfig, build_physics_scene, generate_physics_scene
from sim.physics.world import GraspOutcome, GraspStatus, PhysicsWorld, StepStats

__all__ = [
    "DEFAULT_PHYSICS_CONFIG",
    "BoxWalls",
    "DecompositionConfig",
    "GraspOutcome",
    "GraspSequenceConfig",
    "GraspStatus",
    "PhysicsConfig",
    "PhysicsSceneConfig",
    "PhysicsWorld",
    "StepStats",
    "build_physics_scene",
    "convex_parts",
    "generate_physics_scene",
    "load_physics_config",
]
