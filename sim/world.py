"""The mock world: posed object meshes on a table, rendered like a RealSense, analysed for grasps.

Frames: everything is in the table frame (z up, table surface at z = 0, origin at the table
centre).  ``T_table_object`` poses place each object's (simplified) mesh; the camera pose is
``T_table_camera`` (OpenCV camera axes).  The table is a box of ``TableConfig.size_m`` with its top
face at z = 0, larger than the workspace so the camera sees a table.

Example:
    >>> from sim import ObjectLibrary, PinholeCamera, World, generate_scene, look_at
    >>> lib = ObjectLibrary()
    >>> world = World.from_scene(generate_scene(lib, seed=0), lib)              # doctest: +SKIP
    >>> frame = world.render(look_at((0.0, -0.4, 0.5), (0, 0, 0)), PinholeCamera.d435_640x480())  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray

from estimator.analysis import AnalysisScene
from estimator.config import check
from sim.noise import DepthNoiseConfig, apply_depth_noise
from sim.objects import ObjectLibrary, ObjectModel
from sim.render import TABLE_ID, PinholeCamera, Render, cast_camera, check_pose
from sim.scenes import Scene

__all__ = ["TableConfig", "World"]


@dataclass(frozen=True)
class TableConfig:
    """The table: a box centred at the table origin, top face at z = 0.

    Attributes:
        size_m: table extent along x and y [m].
        thickness_m: table thickness [m] (the box spans z in [-thickness, 0]).
    """

    size_m: tuple[float, float] = (1.0, 1.0)
    thickness_m: float = 0.02

    def __post_init__(self) -> None:
        check(min(self.size_m) > 0, "size_m", f"must be > 0, got {self.size_m}")
        check(self.thickness_m > 0, "thickness_m", f"must be > 0, got {self.thickness_m}")

    def mesh(self) -> trimesh.Trimesh:
        """The table box in the table frame."""
        box = trimesh.creation.box(extents=(self.size_m[0], self.size_m[1], self.thickness_m))
        box.apply_translation((0.0, 0.0, -0.5 * self.thickness_m))
        return box


def _to_tensor_mesh(mesh: trimesh.Trimesh, T: NDArray[np.float64]) -> tuple[o3d.core.Tensor, o3d.core.Tensor]:
    verts = (mesh.vertices @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return o3d.core.Tensor(verts), o3d.core.Tensor(mesh.faces.astype(np.uint32))


class World:
    """Objects (by library id) posed on a table; render RGB-D frames and analyse grasps.

    The Open3D ray-casting scene and the analysis scene are rebuilt lazily after any change
    (add / remove / move), so a sequence of renders between changes costs only the ray casting.

    Args:
        library: where the object meshes come from (default: a new :class:`ObjectLibrary`).
        table: the table geometry.
    """

    def __init__(self, library: ObjectLibrary | None = None, table: TableConfig | None = None) -> None:
        self.library = library if library is not None else ObjectLibrary()
        self.table = table if table is not None else TableConfig()
        self._poses: dict[int, NDArray[np.float64]] = {}
        self._raycasting: tuple[o3d.t.geometry.RaycastingScene, NDArray[np.int32]] | None = None
        self._analysis: dict[bool, AnalysisScene] = {}

    @classmethod
    def from_scene(cls, scene: Scene, library: ObjectLibrary | None = None, table: TableConfig | None = None) -> World:
        """A world holding ``scene``'s objects at their poses."""
        world = cls(library, table)
        for object_id, T in zip(scene.object_ids, scene.poses):
            world.add_object(int(object_id), T)
        return world

    # ------------------------------------------------------------------ objects and poses

    @property
    def object_ids(self) -> tuple[int, ...]:
        """Ids of the objects in the world, in insertion order."""
        return tuple(self._poses)

    def __len__(self) -> int:
        return len(self._poses)

    def __contains__(self, object_id: object) -> bool:
        return object_id in self._poses

    def _require(self, object_id: int) -> int:
        object_id = int(object_id)
        if object_id not in self._poses:
            raise KeyError(f"object {object_id} is not in the world (present: {list(self._poses)})")
        return object_id

    def _changed(self) -> None:
        self._raycasting = None
        self._analysis.clear()

    def add_object(self, object_id: int, T_table_object: ArrayLike) -> None:
        """Place library object ``object_id`` at ``T_table_object`` (4, 4).

        Raises:
            KeyError: unknown library id.
            ValueError: the object is already in the world, or the pose is not rigid.
        """
        object_id = int(object_id)
        self.library.name(object_id)  # KeyError for unknown ids before anything changes
        if object_id in self._poses:
            raise ValueError(f"object {object_id} is already in the world; use move_object")
        self._poses[object_id] = check_pose(T_table_object, f"pose of object {object_id}").copy()
        self._changed()

    def remove_object(self, object_id: int) -> NDArray[np.float64]:
        """Remove an object (e.g. carried away by the gripper); returns the pose it had."""
        object_id = self._require(object_id)
        T = self._poses.pop(object_id)
        self._changed()
        return T

    def move_object(self, object_id: int, T_table_object: ArrayLike) -> None:
        """Set the pose of an object already in the world."""
        object_id = self._require(object_id)
        self._poses[object_id] = check_pose(T_table_object, f"pose of object {object_id}").copy()
        self._changed()

    def pose(self, object_id: int) -> NDArray[np.float64]:
        """(4, 4) ``T_table_object`` of an object in the world (a copy)."""
        return self._poses[self._require(object_id)].copy()

    def poses(self) -> dict[int, NDArray[np.float64]]:
        """All poses by object id (copies)."""
        return {i: T.copy() for i, T in self._poses.items()}

    def model(self, object_id: int) -> ObjectModel:
        """The library model of an object in the world."""
        return self.library.get(self._require(object_id))

    def posed_mesh(self, object_id: int) -> trimesh.Trimesh:
        """The simplified mesh of an object in the table frame (a new mesh)."""
        mesh = self.model(object_id).simplified.copy()
        mesh.apply_transform(self._poses[int(object_id)])
        return mesh

    # ------------------------------------------------------------------ rendering

    def _raycasting_scene(self) -> tuple[o3d.t.geometry.RaycastingScene, NDArray[np.int32]]:
        if self._raycasting is None:
            scene = o3d.t.geometry.RaycastingScene()
            owners = []
            for object_id, T in self._poses.items():
                scene.add_triangles(*_to_tensor_mesh(self.library.get(object_id).simplified, T))
                owners.append(object_id)
            scene.add_triangles(*_to_tensor_mesh(self.table.mesh(), np.eye(4)))
            owners.append(TABLE_ID)
            self._raycasting = (scene, np.array(owners, dtype=np.int32))
        return self._raycasting

    def render(
        self,
        T_table_camera: ArrayLike,
        camera: PinholeCamera,
        *,
        noise: DepthNoiseConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> Render:
        """Render an RGB-D frame from camera pose ``T_table_camera`` (4, 4), OpenCV axes.

        Args:
            T_table_camera: camera pose in the table frame.
            camera: image size and intrinsics.
            noise: depth noise model; None = exact depth.
            rng: seed or generator for the noise (required when ``noise`` is given).

        Raises:
            CameraInsideObjectError: the camera is inside an object or the table.
            ValueError: bad pose, or noise without an rng.
        """
        if noise is not None and rng is None:
            raise ValueError("render with noise needs rng (a seed or numpy Generator) for reproducibility")
        T = check_pose(T_table_camera, "T_table_camera")
        scene, owners = self._raycasting_scene()
        depth_true, object_id, normals, color = cast_camera(scene, owners, T, camera)
        if noise is None:
            depth = depth_true
        else:
            depth = apply_depth_noise(depth_true, noise, np.random.default_rng(rng))
        depth_mm = (np.minimum(depth * 1000.0, 65535.0) + 0.5).astype(np.uint16)  # depth >= 0: +0.5 rounds
        return Render(depth, depth_mm, depth_true, object_id, normals, color, camera, T.copy())

    # ------------------------------------------------------------------ grasp analysis

    def analysis_scene(self, *, include_table: bool = True) -> AnalysisScene:
        """The :class:`~estimator.analysis.AnalysisScene` of the current world (cached until a change).

        Raises:
            ValueError: the world has no objects.
        """
        if include_table not in self._analysis:
            if not self._poses:
                raise ValueError("the world has no objects to analyse grasps against")
            ids = list(self._poses)
            self._analysis[include_table] = AnalysisScene(
                [self.library.get(i).simplified for i in ids], ids, np.array([self._poses[i] for i in ids]),
                table_z_m=0.0 if include_table else None,
            )
        return self._analysis[include_table]

    def occupied(self, points: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where table-frame points (N, 3) lie inside an object or the table."""
        p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        scene, _ = self._raycasting_scene()
        return scene.compute_occupancy(o3d.core.Tensor(p), nsamples=3).numpy() > 0
