"""Pinhole camera model, look-at poses and the ray-cast RGB-D render of a posed-mesh scene.

Camera convention: OpenCV (x right, y down, z forward); pixel (u, v) has its centre at integer
coordinates, so the ray of pixel (u, v) goes through ((u - cx) / fx, (v - cy) / fy, 1) in the camera
frame.  Rays are cast with that unnormalised direction (camera-z component 1), which makes Open3D's
``t_hit`` equal to the z-depth.

Image conventions of :class:`Render`:

* ``object_id``: the object id where a ray hits an object, :data:`TABLE_ID` (-1) on the table,
  :data:`BACKGROUND_ID` (-2) where the ray hits nothing.  :meth:`Render.graspnet_label` converts
  to GraspNet's label image (0 = background or table, else object id + 1).
* depth: float metres, 0 = no return; ``depth_mm`` is uint16 millimetres (a D435's format).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

from estimator.geometry import PinholeCamera, invert, look_at
from estimator.pointcloud import depth_image_points

__all__ = [
    "BACKGROUND_ID",
    "TABLE_ID",
    "CameraInsideObjectError",
    "PinholeCamera",
    "Render",
    "depth_to_points",
    "look_at",
    "object_colors",
]

TABLE_ID = -1
BACKGROUND_ID = -2
_TABLE_RGB = np.array([196, 170, 130], dtype=np.float32)
_BACKGROUND_RGB = np.array([30, 30, 34], dtype=np.float32)
_AMBIENT = 0.3


class CameraInsideObjectError(ValueError):
    """The camera origin lies inside an object or the table, so the render would be meaningless."""


def object_colors(object_ids: ArrayLike) -> NDArray[np.float32]:
    """Deterministic RGB base colours (..., 3) in [0, 255] for object ids (golden-ratio hues)."""
    ids = np.asarray(object_ids, dtype=np.float64)
    h = (ids * 0.6180339887 + 0.1) % 1.0
    s, v = 0.65, 0.95
    k = (np.stack([5.0 + h * 6.0, 3.0 + h * 6.0, 1.0 + h * 6.0], axis=-1)) % 6.0
    rgb = v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return (255.0 * rgb).astype(np.float32)


def depth_to_points(depth_m: NDArray[np.floating], camera: PinholeCamera) -> NDArray[np.float32]:
    """Back-project a depth image (H, W) [m] to camera-frame points (H, W, 3); 0 depth -> (0, 0, 0)."""
    if depth_m.shape != (camera.height, camera.width):
        raise ValueError(f"depth image is {depth_m.shape}, camera is {camera.height}x{camera.width}")
    return depth_image_points(depth_m, camera.K).astype(np.float32)


@dataclass(frozen=True, eq=False)
class Render:
    """One RGB-D frame of the world (module docstring has the conventions).

    Attributes:
        depth_m: (H, W) float32 z-depth [m] as the sensor reports it (noisy and quantised to the
            noise model's step when noise was requested, else exact); 0 = no return.
        depth_mm: (H, W) uint16 millimetres, ``round(depth_m * 1000)``.
        depth_true_m: (H, W) float32 noise-free z-depth [m]; 0 where no surface was hit.
        object_id: (H, W) int32 object id, TABLE_ID (-1) or BACKGROUND_ID (-2).
        normals: (H, W, 3) float32 unit surface normals in the camera frame, facing the camera;
            0 on background.
        color: (H, W, 3) uint8 RGB, Lambertian shading with a light at the camera.
        camera: the intrinsics used.
        T_table_camera: (4, 4) camera pose in the table frame.
    """

    depth_m: NDArray[np.float32]
    depth_mm: NDArray[np.uint16]
    depth_true_m: NDArray[np.float32]
    object_id: NDArray[np.int32]
    normals: NDArray[np.float32]
    color: NDArray[np.uint8]
    camera: PinholeCamera
    T_table_camera: NDArray[np.float64]

    def graspnet_label(self) -> NDArray[np.uint8]:
        """GraspNet label image (H, W) uint8: 0 = background/table, else object id + 1."""
        if self.object_id.max(initial=-1) >= 255:
            raise ValueError("object ids >= 255 do not fit GraspNet's uint8 label image")
        return np.where(self.object_id >= 0, self.object_id + 1, 0).astype(np.uint8)

    def points_camera(self) -> NDArray[np.float32]:
        """(H, W, 3) camera-frame points of ``depth_m`` (0 where invalid)."""
        return depth_to_points(self.depth_m, self.camera)


def check_pose(T: ArrayLike, name: str) -> NDArray[np.float64]:
    """Validate a rigid transform (4, 4): finite, orthonormal rotation, last row (0, 0, 0, 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be (4, 4), got {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError(f"{name} has non-finite entries")
    R = T[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(T[3], (0, 0, 0, 1))):
        raise ValueError(f"{name} is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
    return T


def cast_camera(
    scene: o3d.t.geometry.RaycastingScene,
    geometry_to_object: NDArray[np.int32],
    T_table_camera: NDArray[np.float64],
    camera: PinholeCamera,
) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.float32], NDArray[np.uint8]]:
    """Ray-cast ``scene`` (table frame) from a camera -> depth, object id, normals, colour images.

    ``geometry_to_object[g]`` is the object id (or TABLE_ID) of Open3D geometry id ``g``.

    Raises:
        CameraInsideObjectError: the camera origin is inside a closed mesh (object or table).
    """
    T_table_camera = check_pose(T_table_camera, "T_table_camera")
    R = T_table_camera[:3, :3].astype(np.float32)
    origin = T_table_camera[:3, 3].astype(np.float32)
    occupancy = scene.compute_occupancy(o3d.core.Tensor(origin[None]), nsamples=3).numpy()
    if occupancy[0] > 0:
        raise CameraInsideObjectError(f"camera origin {np.round(origin, 4).tolist()} is inside an object or the table")
    dirs_cam = camera.ray_directions()
    # Open3D puts pixel centres at (u + 0.5, v + 0.5): shifting the principal point by half a pixel
    # gives exactly the OpenCV rays of the module docstring (checked in the tests), built in C++.
    K = camera.K
    K[:2, 2] += 0.5
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(K), o3d.core.Tensor(invert(T_table_camera)), camera.width, camera.height)
    hit = scene.cast_rays(rays)
    depth = hit["t_hit"].numpy()
    valid = np.isfinite(depth)
    if float(np.min(depth, where=valid, initial=np.inf)) < 1e-4:
        raise CameraInsideObjectError("camera origin lies on a surface (a ray hit at ~0 m)")
    depth[~valid] = 0.0
    # Geometry id -> owner index; misses (INVALID_ID) map to the extra last entry (background).
    geom = np.minimum(hit["geometry_ids"].numpy(), len(geometry_to_object)).astype(np.intp)
    owner = np.append(geometry_to_object, BACKGROUND_ID).astype(np.int32)
    object_id = np.take(owner, geom)
    # Normals into the camera frame (n_cam = R^T n_table), flipped to face the camera; Open3D
    # returns zero normals for misses, which stay zero.
    normals = hit["primitive_normals"].numpy() @ R
    facing = np.einsum("hwk,hwk->hw", normals, dirs_cam)
    np.negative(normals, out=normals, where=(facing > 0)[..., None])
    palette = np.where((owner >= 0)[:, None], object_colors(np.maximum(owner, 0)), _TABLE_RGB)
    palette[-1] = _BACKGROUND_RGB
    # Lambertian shade with the light at the camera; background (facing = 0) keeps shade 1.
    shade = np.abs(facing)
    shade *= _inverse_ray_norm(camera)
    shade *= 1.0 - _AMBIENT
    shade += _AMBIENT
    shade[~valid] = 1.0
    color = (np.take(palette, geom, axis=0) * shade[..., None]).astype(np.uint8)
    return depth, object_id, normals, color


@lru_cache(maxsize=8)
def _inverse_ray_norm(camera: PinholeCamera) -> NDArray[np.float32]:
    inv = (1.0 / np.linalg.norm(camera.ray_directions(), axis=-1)).astype(np.float32)
    inv.setflags(write=False)
    return inv
