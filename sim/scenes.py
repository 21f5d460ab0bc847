"""Seeded, deterministic tabletop scenes: "packed" (upright, apart) and "pile" (dropped on each other).

Frames: poses are ``T_table_object`` in the table frame (z up, table surface z = 0); the
workspace is an axis-aligned rectangle on the table (default 0.3 m x 0.3 m centred at the origin).

* packed (VGN's packed scenes): each object stands in the stable pose nearest its shipped
  orientation ("upright"), random yaw, its footprint inside the workspace, at least
  ``clearance_m`` from every other object, resting on the table.
* pile (VGN's pile scenes, without physics): each object takes a random stable pose (drawn by its
  probability) and random yaw above a random point of the central ``pile_spread`` part of the
  workspace and is lowered along -z until its first contact with the table or an object already
  placed (vertical ray casting both ways), stopping ``gap_m`` short; of ``pile_candidates`` such
  drops the lowest is kept, so objects cover the table first and pile up when crowded (a cheap
  stand-in for VGN's physics settling; there is no balance check).

Either way a placement is accepted only if no surface sample (4 mm spacing plus the vertices) of
the new object is inside another object or, for packed scenes, within ``clearance_m`` of another
object's samples, and no sample of the others is inside the new one: objects never interpenetrate.  An object
that cannot be placed in ``attempts_per_object`` tries is skipped and the next one of the pool is
drawn, so a scene can end with fewer objects than asked (as in VGN; the shortfall is logged).

Object count: ``num_objects`` (default 5, the evaluation protocol) or, when null,
Poisson(``poisson_lambda`` = 4) + 1 (VGN/GIGA's training protocol).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from estimator.cell import default_cell
from estimator.config import check, load_config
from estimator.geometry import rot_z
from sim.objects import ObjectLibrary, ObjectModel, ObjectSplit, load_object_split

__all__ = ["Scene", "SceneConfig", "draw_object_count", "generate_scene", "load_scene_config"]

log = logging.getLogger(__name__)
SCENE_FORMAT_VERSION = 1
_SURFACE_SPACING_M = 0.004


@dataclass(frozen=True)
class SceneConfig:
    """How to generate a scene (module docstring).

    Attributes:
        layout: ``"packed"`` or ``"pile"``.
        num_objects: objects per scene; null = Poisson(poisson_lambda) + 1.
        poisson_lambda: mean of the Poisson part of the training count.
        object_split: which split the objects come from: ``"seen"``, ``"novel"`` or ``"all"``.
        workspace_size_m: workspace extent (x, y) on the table [m]; by default the lab cell's
            (``configs/cell/cr5_table.yaml``), so training scenes cover the area the robot clears.
        workspace_center_m: workspace centre (x, y) in the table frame [m].
        clearance_m: packed: minimum gap between objects [m].
        pile_spread: pile: drop points are drawn in this central fraction of the workspace.
        pile_candidates: pile: drops tried per attempt; the lowest resting one is kept.
        gap_m: placed objects float this far above their support [m] (avoids touching faces that
            round-off could turn into overlaps).
        attempts_per_object: placement tries before an object is skipped.
    """

    layout: Literal["packed", "pile"] = "packed"
    num_objects: int | None = 5
    poisson_lambda: float = 4.0
    object_split: Literal["seen", "novel", "all"] = "seen"
    workspace_size_m: tuple[float, float] = field(default_factory=lambda: default_cell().workspace_size_m)
    workspace_center_m: tuple[float, float] = (0.0, 0.0)
    clearance_m: float = 0.005
    pile_spread: float = 0.6
    pile_candidates: int = 6
    gap_m: float = 0.0005
    attempts_per_object: int = 20

    def __post_init__(self) -> None:
        check(self.num_objects is None or self.num_objects >= 1, "num_objects",
              f"must be >= 1 or null, got {self.num_objects}")
        check(self.poisson_lambda >= 0, "poisson_lambda", f"must be >= 0, got {self.poisson_lambda}")
        check(min(self.workspace_size_m) > 0, "workspace_size_m", f"must be > 0, got {self.workspace_size_m}")
        check(self.clearance_m >= 0, "clearance_m", f"must be >= 0, got {self.clearance_m}")
        check(0 < self.pile_spread <= 1, "pile_spread", f"must be in (0, 1], got {self.pile_spread}")
        check(self.pile_candidates >= 1, "pile_candidates", f"must be >= 1, got {self.pile_candidates}")
        check(self.gap_m >= 0, "gap_m", f"must be >= 0, got {self.gap_m}")
        check(self.attempts_per_object >= 1, "attempts_per_object", f"must be >= 1, got {self.attempts_per_object}")


def load_scene_config(path: str | Path) -> SceneConfig:
    """Load a scene YAML (``configs/world/scene_*.yaml``)."""
    return load_config(path, SceneConfig)


@dataclass(frozen=True, eq=False)
class Scene:
    """Objects and their resting poses on the table.

    Attributes:
        seed: the seed it was generated from (-1 if made by hand).
        layout: ``"packed"``, ``"pile"`` or a free-form tag.
        object_ids: (N,) int64 library ids (distinct).
        poses: (N, 4, 4) ``T_table_object``.
    """

    seed: int
    layout: str
    object_ids: NDArray[np.int64]
    poses: NDArray[np.float64]

    def __post_init__(self) -> None:
        ids = np.asarray(self.object_ids, dtype=np.int64).reshape(-1)
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.size != 16 * len(ids):
            raise ValueError(f"scene has {len(ids)} object ids but poses of shape {poses.shape}, "
                             f"expected ({len(ids)}, 4, 4)")
        poses = poses.reshape(len(ids), 4, 4)
        if len(set(ids.tolist())) != len(ids):
            raise ValueError(f"scene object ids must be distinct, got {ids.tolist()}")
        object.__setattr__(self, "object_ids", ids)
        object.__setattr__(self, "poses", poses)

    def __len__(self) -> int:
        return len(self.object_ids)

    def to_dict(self) -> dict:
        """JSON-able dict (names are included for readability and checked on load)."""
        return {
            "format_version": SCENE_FORMAT_VERSION,
            "seed": int(self.seed),
            "layout": self.layout,
            "objects": [
                {"id": int(i), "name": ObjectLibrary.name(int(i)), "T_table_object": T.tolist()}
                for i, T in zip(self.object_ids, self.poses)
            ],
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> Scene:
        """Inverse of :meth:`to_dict`; a wrong version, unknown id or name mismatch -> ValueError."""
        if data.get("format_version") != SCENE_FORMAT_VERSION:
            raise ValueError(f"{source}: scene format_version {data.get('format_version')!r}, "
                             f"expected {SCENE_FORMAT_VERSION}")
        ids, poses = [], []
        for k, obj in enumerate(data["objects"]):
            name = ObjectLibrary.name(int(obj["id"]))
            if obj.get("name", name) != name:
                raise ValueError(f"{source}: objects[{k}] id {obj['id']} is {name!r}, file says {obj['name']!r}")
            ids.append(int(obj["id"]))
            poses.append(np.asarray(obj["T_table_object"], dtype=np.float64))
        return cls(int(data["seed"]), str(data["layout"]), np.array(ids, dtype=np.int64),
                   np.array(poses).reshape(len(ids), 4, 4))

    def save(self, path: str | Path) -> None:
        """Write the scene as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a scene JSON written by :meth:`save`."""
        return cls.from_dict(json.loads(Path(path).read_text()), source=str(path))


# --------------------------------------------------------------------------- placement geometry


class _Placed:
    """Meshes placed so far: a ray-casting scene, their surface samples and bounding boxes."""

    def __init__(self) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.points = np.zeros((0, 3))
        self.boxes: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []

    def add(self, verts: NDArray[np.float64], faces: NDArray[np.int64], surface: NDArray[np.float64]) -> None:
        self.scene.add_triangles(o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
        self.points = np.vstack([self.points, surface])
        self.boxes.append((verts.min(axis=0), verts.max(axis=0)))

    @property
    def top_z(self) -> float:
        return max((hi[2] for _, hi in self.boxes), default=0.0)

    def clear_of(self, verts: NDArray[np.float64], faces: NDArray[np.int64], surface: NDArray[np.float64],
                 min_gap: float) -> bool:
        """No surface sample of the new mesh inside a placed mesh or within ``min_gap`` of a placed
        sample, and no placed sample inside the new mesh."""
        lo, hi = verts.min(axis=0) - min_gap, verts.max(axis=0) + min_gap
        if not any(np.all(lo <= bhi) and np.all(blo <= hi) for blo, bhi in self.boxes):
            return True  # bounding boxes apart: nothing to test
        near = self.points[np.all((self.points >= lo) & (self.points <= hi), axis=1)]
        if min_gap > 0 and len(near):
            dist, _ = cKDTree(near).query(surface, distance_upper_bound=min_gap)
            if np.isfinite(dist).any():
                return False
        if _occupied(self.scene, surface).any():
            return False
        return not (len(near) and _occupied(_mesh_scene(verts, faces), near).any())


def _mesh_scene(verts: NDArray[np.float64], faces: NDArray[np.int64]) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    return scene


def _occupied(scene: o3d.t.geometry.RaycastingScene, points: NDArray[np.float64]) -> NDArray[np.bool_]:
    # Ray-parity occupancy (majority of 3 rays); much faster than Open3D's distance queries.
    return scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32)), nsamples=3).numpy() > 0


def _vertical_gap(scene: o3d.t.geometry.RaycastingScene, points: NDArray[np.float64], up: bool) -> float:
    """Smallest distance from ``points`` to ``scene`` along +z (up) or -z; inf if nothing is hit."""
    rays = np.zeros((len(points), 6), dtype=np.float32)
    rays[:, :3] = points
    rays[:, 5] = 1.0 if up else -1.0
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return float(t.min()) if len(t) else np.inf


def _surface(model: ObjectModel, rng: np.random.Generator) -> NDArray[np.float64]:
    mesh = model.simplified
    count = int(np.ceil(mesh.area / _SURFACE_SPACING_M**2))
    sampled, _ = trimesh.sample.sample_surface(mesh, count, seed=rng)
    return np.vstack([mesh.vertices, sampled])


def _upright_index(model: ObjectModel) -> int:
    # The stable pose that keeps the object's z axis closest to the table's z (yaw is free).
    return int(np.argmax(model.stable_poses[:, 2, 2]))


def _transform(T: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    return p @ T[:3, :3].T + T[:3, 3]


def _packed_candidate(model: ObjectModel, config: SceneConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """Upright, random yaw, footprint inside the workspace, resting on the table."""
    T = np.eye(4)
    T[:3, :3] = rot_z(rng.uniform(-np.pi, np.pi)) @ model.stable_poses[_upright_index(model)][:3, :3]
    verts = _transform(T, model.simplified.vertices)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    half = 0.5 * np.asarray(config.workspace_size_m)
    slack = np.maximum(half - 0.5 * (hi - lo)[:2], 0.0)  # range of the footprint centre
    xy = np.asarray(config.workspace_center_m) + rng.uniform(-slack, slack) - 0.5 * (lo + hi)[:2]
    T[:3, 3] = (xy[0], xy[1], config.gap_m - lo[2])
    return T


def _pile_candidate(model: ObjectModel, surface_obj: NDArray[np.float64], placed: _Placed, config: SceneConfig,
                    rng: np.random.Generator) -> NDArray[np.float64]:
    """Random stable pose and yaw over the central workspace, lowered to its first contact."""
    T = np.eye(4)
    T_rest = model.stable_poses[rng.choice(len(model.stable_poses), p=model.stable_probabilities)]
    T[:3, :3] = rot_z(rng.uniform(-np.pi, np.pi)) @ T_rest[:3, :3]
    lo = _transform(T, model.simplified.vertices).min(axis=0)
    half = 0.5 * np.asarray(config.workspace_size_m) * config.pile_spread
    xy = np.asarray(config.workspace_center_m) + rng.uniform(-half, half)
    T[:3, 3] = (xy[0], xy[1], placed.top_z + 0.05 - lo[2])  # start 5 cm above everything
    surface = _transform(T, surface_obj)
    drop = float(surface[:, 2].min())  # down to the table plane z = 0
    if placed.boxes:
        drop = min(drop, _vertical_gap(placed.scene, surface, up=False))
        own = _mesh_scene(_transform(T, model.simplified.vertices), model.simplified.faces)
        drop = min(drop, _vertical_gap(own, placed.points, up=True))
    T[2, 3] -= drop - config.gap_m
    return T


def _place(
    model: ObjectModel, placed: _Placed, config: SceneConfig, rng: np.random.Generator
) -> NDArray[np.float64] | None:
    """Place one object (module docstring) -> ``T_table_object``, or None after all attempts fail."""
    surface_obj = _surface(model, rng)
    faces = model.simplified.faces
    for _ in range(config.attempts_per_object):
        if config.layout == "packed":
            candidates = [_packed_candidate(model, config, rng)]
            min_gap = config.clearance_m
        else:
            # The lowest of several drops: objects fill the table first and pile up when crowded.
            candidates = [_pile_candidate(model, surface_obj, placed, config, rng)
                          for _ in range(config.pile_candidates)]
            candidates.sort(key=lambda T: T[2, 3])
            min_gap = 0.0
        for T in candidates:
            verts = _transform(T, model.simplified.vertices)
            surface = _transform(T, surface_obj)
            if placed.clear_of(verts, faces, surface, min_gap):
                placed.add(verts, faces, surface)
                return T
    return None


def draw_object_count(config: SceneConfig, rng: np.random.Generator) -> int:
    """``config.num_objects``, or Poisson(``poisson_lambda``) + 1 when it is null."""
    if config.num_objects is not None:
        return config.num_objects
    return int(rng.poisson(config.poisson_lambda)) + 1


def generate_scene(
    library: ObjectLibrary,
    config: SceneConfig | None = None,
    seed: int = 0,
    *,
    object_ids: ArrayLike | None = None,
    split: ObjectSplit | None = None,
) -> Scene:
    """Generate a deterministic scene from ``seed`` (module docstring).

    Args:
        library: object meshes.
        config: layout, count, workspace; default :class:`SceneConfig` (packed, 5 objects).
        seed: the scene seed; the same seed and config give the same scene.
        object_ids: the pool to draw from, in order of preference after shuffling (default: the
            ids of ``config.object_split`` in ``split``).
        split: the object split (default ``configs/world/objects.yaml``).

    Raises:
        ValueError: an empty pool.
        KeyError: an unknown object id in ``object_ids``.
    """
    config = config or SceneConfig()
    rng = np.random.default_rng(seed)
    if object_ids is None:
        split = split or load_object_split()
        pool = np.array(split.ids(config.object_split), dtype=np.int64)
    else:
        pool = np.unique(np.asarray(object_ids, dtype=np.int64).reshape(-1))
        for i in pool:
            library.name(int(i))
    if len(pool) == 0:
        raise ValueError("generate_scene needs at least one object id to draw from")
    wanted = min(draw_object_count(config, rng), len(pool))
    placed = _Placed()
    ids, poses = [], []
    for object_id in rng.permutation(pool):
        if len(ids) == wanted:
            break
        T = _place(library.get(int(object_id)), placed, config, rng)
        if T is not None:
            ids.append(int(object_id))
            poses.append(T)
    if config.num_objects is not None and len(ids) < config.num_objects:
        # an explicit count the scene cannot hold is the user's to know; a Poisson draw is not
        log.warning("scene seed %d (%s): num_objects is %d, but only %d could be placed (%d objects to draw from)",
                    seed, config.layout, config.num_objects, len(ids), len(pool))
    elif len(ids) < wanted:
        log.info("scene seed %d (%s): placed %d of %d objects", seed, config.layout, len(ids), wanted)
    return Scene(seed, config.layout, np.array(ids, dtype=np.int64), np.array(poses).reshape(len(ids), 4, 4))
