"""The mock world: object library, tabletop scenes, RealSense-like rendering.

Public API (see each module's docstring):

* :mod:`~sim.objects`: :class:`ObjectLibrary`, :class:`ObjectModel`,
  :class:`ObjectSplit`, :func:`load_object_split`;
* :mod:`~sim.scenes`: :class:`Scene`, :class:`SceneConfig`, :func:`generate_scene`;
* :mod:`~sim.render`: :class:`PinholeCamera`, :class:`Render`, :func:`look_at`,
  :data:`TABLE_ID`, :data:`BACKGROUND_ID`, :class:`CameraInsideObjectError`;
* :mod:`~sim.noise`: :class:`DepthNoiseConfig`, :func:`apply_depth_noise`;
* :mod:`~sim.world`: :class:`World`, :class:`TableConfig`.

Grasp analysis lives in :mod:`estimator.analysis`.
"""

from sim.noise import DepthNoiseConfig, apply_depth_noise, load_noise_config
from sim.objects import ObjectLibrary, ObjectModel, ObjectSplit, load_object_split
from sim.render import (
    BACKGROUND_ID,
    TABLE_ID,
    CameraInsideObjectError,
    PinholeCamera,
    Render,
    depth_to_points,
    look_at,
)
from sim.scenes import Scene, SceneConfig, generate_scene, load_scene_config
from sim.world import TableConfig, World

__all__ = [
    "BACKGROUND_ID",
    "TABLE_ID",
    "CameraInsideObjectError",
    "DepthNoiseConfig",
    "ObjectLibrary",
    "ObjectModel",
    "ObjectSplit",
    "PinholeCamera",
    "Render",
    "Scene",
    "SceneConfig",
    "TableConfig",
    "World",
    "apply_depth_noise",
    "depth_to_points",
    "generate_scene",
    "load_noise_config",
    "load_object_split",
    "load_scene_config",
    "look_at",
]
