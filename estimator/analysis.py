"""Vectorised parallel-jaw grasp analysis: collision, finger contacts, force closure, emptiness.

One module serves label generation (grasps against a single object mesh in its own frame),
evaluation and the mock gripper (grasps against all objects of a world plus the table).

Grasps are arrays in the scene frame: ``R`` (N, 3, 3) with the gripper axes as columns
(x = approach, y = closing direction, z = finger height), ``t`` (N, 3) the grasp centre [m],
``width`` (N,) the opening [m], ``depth`` (N,) how far the fingertips reach past ``t`` along x [m].
Scalars broadcast for width and depth.

Gripper geometry is the box model of :class:`estimator.gripper.GripperConfig`;
:func:`estimator.boxes.gripper_boxes` is its one implementation, used by both the mesh analysis and
the GraspNet-style point-cloud collision check (:func:`graspnet_collision`).

Contacts (:func:`close_fingers`): each finger starts at its inner face (y = -w/2 or +w/2) and
closes toward the centre (y = 0) along rays on a grid across the finger pad: ``finger_rays_x``
lines from the fingertip (x = depth, Dex-Net/GraspNet's line of action) toward the finger base and
``finger_rays_z`` rows over the finger height.  The finger's contact is the centroid of the hits
within ``contact_patch_tolerance_m`` of its first hit (a flat pad touches a flat face over a
patch), with their mean outward surface normal.  A first hit on a back face means the finger
started inside an object (a collision).

Force closure (antipodal test, GraspNet/Dex-Net convention): with contacts c0, c1 and outward
normals n0, n1, the grasp holds with friction mu if the angle between each inward normal and the
contact line is at most atan(mu).  The label is the smallest mu of ``mu_grid`` (default 0.1, 0.2,
..., 1.2) that holds, or -1 if none does, or if the grasp is invalid (a finger touches nothing,
the fingers touch different objects, the width does not fit the gripper).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from estimator.boxes import BOX_INNER, COLLISION_BOXES, any_point_in_boxes, gripper_boxes, points_in_boxes
from estimator.config import check
from estimator.gripper import GripperConfig
from estimator.sdf import SignedDistanceField

__all__ = [
    "AnalysisConfig",
    "AnalysisScene",
    "FingerContacts",
    "GraspAnalysis",
    "SdfContacts",
    "analyze",
    "close_fingers",
    "force_closure_mu",
    "graspnet_collision",
    "min_friction",
    "sdf_close_fingers",
    "sdf_force_closure_mu",
    "sdf_min_friction",
    "table_grid_points",
]



@dataclass(frozen=True)
class AnalysisConfig:
    """Settings of the grasp analysis (module docstring).

    Attributes:
        mu_grid: friction coefficients tried, ascending.
        finger_rays_x: contact rays along the finger length (1 = fingertip line only).
        finger_rays_z: contact rays across the finger height.
        contact_patch_tolerance_m: hits this close to a finger's first hit form its contact patch [m].
        angle_tolerance_rad: slack on the friction-cone test for float32 ray-casting round-off [rad].
    """

    mu_grid: tuple[float, ...] = tuple(round(0.1 * k, 1) for k in range(1, 13))
    finger_rays_x: int = 3
    finger_rays_z: int = 1
    contact_patch_tolerance_m: float = 0.001
    angle_tolerance_rad: float = 1e-5

    def __post_init__(self) -> None:
        grid = np.asarray(self.mu_grid, dtype=np.float64)
        check(grid.size > 0 and bool(np.all(grid > 0)), "mu_grid", f"must be positive values, got {self.mu_grid}")
        check(bool(np.all(np.diff(grid) > 0)), "mu_grid", f"must be strictly ascending, got {self.mu_grid}")
        check(self.finger_rays_x >= 1, "finger_rays_x", f"must be >= 1, got {self.finger_rays_x}")
        check(self.finger_rays_z >= 1, "finger_rays_z", f"must be >= 1, got {self.finger_rays_z}")
        check(self.contact_patch_tolerance_m >= 0, "contact_patch_tolerance_m",
              f"must be >= 0, got {self.contact_patch_tolerance_m}")
        check(self.angle_tolerance_rad >= 0, "angle_tolerance_rad", f"must be >= 0, got {self.angle_tolerance_rad}")


# --------------------------------------------------------------------------- inputs and boxes


def _grasp_arrays(
    R: ArrayLike, t: ArrayLike, width: ArrayLike, depth: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"R must be (N, 3, 3), got {R.shape}")
    n = len(R)
    if t.shape != (n, 3):
        raise ValueError(f"t must be ({n}, 3) to match R, got {t.shape}")
    try:
        w = np.broadcast_to(np.asarray(width, dtype=np.float64), (n,)).copy()
        d = np.broadcast_to(np.asarray(depth, dtype=np.float64), (n,)).copy()
    except ValueError as exc:
        raise ValueError(f"width and depth must be scalars or ({n},) arrays") from exc
    if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(w).all() and np.isfinite(d).all()):
        raise ValueError("grasp arrays contain non-finite values")
    if (w <= 0).any():
        raise ValueError(f"grasp widths must be > 0, got min {w.min()}")
    return R, t, w, d


# --------------------------------------------------------------------------- scene


class AnalysisScene:
    """Posed watertight meshes (+ an optional table plane) prepared for grasp analysis.

    Args:
        meshes: object meshes in their object frames.
        object_ids: the id reported for each mesh.
        poses: (N, 4, 4) ``T_scene_object`` per mesh; None = identity (meshes already in the scene frame).
        table_z_m: the table is the half-space z < table_z_m; None = no table (single-object analysis).
        point_spacing_m: surface sampling for the box collision test: area / spacing^2 uniform
            random samples per mesh [m].
        seed: seed of the surface sampling.

    Raises:
        ValueError: no meshes, or lengths that do not match.
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        object_ids: Sequence[int],
        poses: ArrayLike | None = None,
        *,
        table_z_m: float | None = 0.0,
        point_spacing_m: float = 0.003,
        seed: int = 0,
    ) -> None:
        if len(meshes) == 0:
            raise ValueError("AnalysisScene needs at least one object mesh")
        if len(object_ids) != len(meshes):
            raise ValueError(f"{len(meshes)} meshes but {len(object_ids)} object ids")
        if point_spacing_m <= 0:
            raise ValueError(f"point_spacing_m must be > 0, got {point_spacing_m}")
        T = np.broadcast_to(np.eye(4), (len(meshes), 4, 4)) if poses is None else np.asarray(poses, dtype=np.float64)
        if T.shape != (len(meshes), 4, 4):
            raise ValueError(f"poses must be ({len(meshes)}, 4, 4), got {T.shape}")
        self.object_ids = np.asarray(object_ids, dtype=np.int64)
        self.table_z_m = table_z_m
        self._scene = o3d.t.geometry.RaycastingScene()
        rng = np.random.default_rng(seed)
        points, owners = [], []
        for mesh, Ti, object_id in zip(meshes, T, self.object_ids):
            verts = mesh.vertices @ Ti[:3, :3].T + Ti[:3, 3]
            self._scene.add_triangles(o3d.core.Tensor(verts.astype(np.float32)),
                                      o3d.core.Tensor(mesh.faces.astype(np.uint32)))
            count = int(np.ceil(mesh.area / point_spacing_m**2))
            sampled, _ = trimesh.sample.sample_surface(mesh, count, seed=rng)
            p = sampled @ Ti[:3, :3].T + Ti[:3, 3]
            points.append(p)
            owners.append(np.full(len(p), object_id, dtype=np.int64))
        self.points = np.vstack(points)
        self.point_object_ids = np.concatenate(owners)
        self.tree = cKDTree(self.points)

    @classmethod
    def single(cls, mesh: trimesh.Trimesh, object_id: int = 0, **kwargs) -> AnalysisScene:
        """One mesh in its own frame and no table (per-object label generation)."""
        kwargs.setdefault("table_z_m", None)
        return cls([mesh], [object_id], None, **kwargs)

    def cast(
        self, origins: NDArray[np.float64], directions: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
        """Cast rays (M, 3) + (M, 3) unit directions -> t_hit (inf on miss), object id (-1), normals (M, 3)."""
        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        out = self._scene.cast_rays(o3d.core.Tensor(rays))
        t_hit = out["t_hit"].numpy().astype(np.float64)
        geom = out["geometry_ids"].numpy()
        hit = np.isfinite(t_hit)
        obj = np.full(len(t_hit), -1, dtype=np.int64)
        obj[hit] = self.object_ids[geom[hit]]
        return t_hit, obj, out["primitive_normals"].numpy().astype(np.float64)

    def occupied(self, points: ArrayLike) -> NDArray[np.bool_]:
        """(M,) True where points (M, 3) lie inside an object (not the table)."""
        p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        return self._scene.compute_occupancy(o3d.core.Tensor(p), nsamples=3).numpy() > 0


# --------------------------------------------------------------------------- contacts and friction


@dataclass(frozen=True, eq=False)
class FingerContacts:
    """Where each finger stops when closing (finger 0 starts at y = -w/2, finger 1 at y = +w/2).

    Attributes:
        points: (N, 2, 3) contact points in the scene frame (nan where no hit).
        normals: (N, 2, 3) outward unit surface normals at the contacts (nan where no hit).
        hit: (N, 2) the finger touched a surface before reaching the centre.
        object_id: (N, 2) the touched object (-1 where no hit).
        start_inside: (N, 2) the finger started inside an object.
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    hit: NDArray[np.bool_]
    object_id: NDArray[np.int64]
    start_inside: NDArray[np.bool_]

    @property
    def same_object(self) -> NDArray[np.bool_]:
        """(N,) both fingers touch the same object from outside."""
        both = self.hit.all(axis=1) & ~self.start_inside.any(axis=1)
        return both & (self.object_id[:, 0] == self.object_id[:, 1])

    @property
    def width(self) -> NDArray[np.float64]:
        """(N,) distance between the two contacts [m] (nan unless both fingers hit)."""
        return np.linalg.norm(self.points[:, 1] - self.points[:, 0], axis=1)


def close_fingers(
    scene: AnalysisScene,
    R: ArrayLike,
    t: ArrayLike,
    width: ArrayLike,
    depth: ArrayLike,
    gripper: GripperConfig,
    config: AnalysisConfig | None = None,
) -> FingerContacts:
    """Close both fingers from +-width/2 toward the centre by ray casting (module docstring)."""
    config = config or AnalysisConfig()
    R, t, w, d = _grasp_arrays(R, t, width, depth)
    n, kx, kz = len(R), config.finger_rays_x, config.finger_rays_z
    xb = gripper.finger_base_x(d)
    x = d[:, None] - (d - xb)[:, None] * (np.arange(kx) / kx)[None, :]  # (N, kx), fingertip first
    z = ((np.arange(kz) + 0.5) / kz - 0.5) * gripper.height_m if kz > 1 else np.zeros(1)
    side = np.array([-1.0, 1.0])  # finger 0 at -y, finger 1 at +y
    ax, ay, az = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    # origins (N, 2, kx, kz, 3) = t + x ax + side w/2 ay + z az
    origins = (t[:, None, None, None, :]
               + x[:, None, :, None, None] * ax[:, None, None, None, :]
               + (side[None, :] * 0.5 * w[:, None])[:, :, None, None, None] * ay[:, None, None, None, :]
               + z[None, None, None, :, None] * az[:, None, None, None, :])
    dirs = np.broadcast_to(-side[None, :, None, None, None] * ay[:, None, None, None, :], origins.shape)
    k = kx * kz
    t_hit, obj, nrm = scene.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3))
    t_hit, obj, nrm = t_hit.reshape(n, 2, k), obj.reshape(n, 2, k), nrm.reshape(n, 2, k, 3)
    o, dv = origins.reshape(n, 2, k, 3), dirs.reshape(n, 2, k, 3)
    reach = 0.5 * w[:, None, None] + 1e-9
    ray_hit = t_hit <= reach
    travel = np.where(ray_hit, t_hit, np.inf)
    first = np.argmin(travel, axis=2)  # (N, 2)
    first_t = np.take_along_axis(travel, first[..., None], axis=2)[..., 0]
    first_obj = np.take_along_axis(obj, first[..., None], axis=2)[..., 0]
    facing = np.einsum("nfkc,nfkc->nfk", nrm, dv)
    first_facing = np.take_along_axis(facing, first[..., None], axis=2)[..., 0]
    hit = np.isfinite(first_t)
    start_inside = hit & (first_facing > 0)
    patch = ray_hit & (travel <= first_t[..., None] + config.contact_patch_tolerance_m)
    patch &= (obj == first_obj[..., None]) & (facing < 0)
    count = patch.sum(axis=2)
    ok = hit & ~start_inside & (count > 0)
    safe = np.maximum(count, 1)[..., None]
    pts = np.einsum("nfk,nfkc->nfc", patch, o + np.where(ray_hit, t_hit, 0.0)[..., None] * dv) / safe
    nsum = np.einsum("nfk,nfkc->nfc", patch, nrm)
    normals = nsum / np.maximum(np.linalg.norm(nsum, axis=-1, keepdims=True), 1e-12)
    pts[~ok] = np.nan
    normals[~ok] = np.nan
    return FingerContacts(pts, normals, hit, np.where(hit, first_obj, -1), start_inside)


def force_closure_mu(
    contacts: FingerContacts, config: AnalysisConfig | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Antipodal friction test -> (mu label on the grid or -1, continuous required mu or inf), (N,) each."""
    config = config or AnalysisConfig()
    c0, c1 = contacts.points[:, 0], contacts.points[:, 1]
    n0, n1 = contacts.normals[:, 0], contacts.normals[:, 1]
    line = c1 - c0
    length = np.linalg.norm(line, axis=1)
    valid = contacts.same_object & (length > 1e-6)
    u = line / np.where(valid, length, 1.0)[:, None]
    # Finger 0 pushes along +u into the object at c0 (inward normal -n0); finger 1 along -u at c1.
    cos = np.minimum(np.einsum("ij,ij->i", -n0, u), np.einsum("ij,ij->i", n1, u))
    angle = np.arccos(np.clip(np.where(valid, cos, -1.0), -1.0, 1.0))
    required = np.where(valid & (angle < np.pi / 2), np.tan(np.minimum(angle, np.pi / 2 - 1e-12)), np.inf)
    grid = np.asarray(config.mu_grid, dtype=np.float64)
    k = np.searchsorted(np.arctan(grid), angle - config.angle_tolerance_rad, side="left")
    mu = np.where(valid & (k < len(grid)), grid[np.minimum(k, len(grid) - 1)], -1.0)
    return mu, required


def _width_fits(gripper: GripperConfig, w: NDArray[np.float64]) -> NDArray[np.bool_]:
    return (w <= gripper.max_width_m + 1e-9) & (w >= gripper.min_width_m)


def min_friction(
    scene: AnalysisScene,
    R: ArrayLike,
    t: ArrayLike,
    width: ArrayLike,
    depth: ArrayLike,
    gripper: GripperConfig,
    config: AnalysisConfig | None = None,
) -> NDArray[np.float64]:
    """(N,) smallest mu of the grid giving force closure, -1 if none (no collision test; fast path)."""
    R, t, w, d = _grasp_arrays(R, t, width, depth)
    contacts = close_fingers(scene, R, t, w, d, gripper, config)
    mu, _ = force_closure_mu(contacts, config)
    return np.where(_width_fits(gripper, w), mu, -1.0)


@dataclass(frozen=True, eq=False)
class GraspAnalysis:
    """Per-grasp analysis results, (N,) arrays unless noted.

    Attributes:
        collision: the open gripper (fingers, palm, approach corridor) intersects an object or the table.
        empty: no finger ray touches anything between the fingers.
        mu: smallest grid mu giving force closure; -1 if none or invalid (module docstring).
        mu_required: continuous mu needed (tan of the larger cone angle); inf if invalid.
        object_id: the object both fingers touch (the object the grasp takes); -1 if none.
        contacts: (N, 2, 3) finger contact points (nan where a finger touches nothing).
        normals: (N, 2, 3) outward surface normals at the contacts (nan where none).
        width_fits: min_width_m <= width <= max_width_m of the gripper.
        contact_width: distance between the two contacts [m] (the closed opening; nan if not both).
    """

    collision: NDArray[np.bool_]
    empty: NDArray[np.bool_]
    mu: NDArray[np.float64]
    mu_required: NDArray[np.float64]
    object_id: NDArray[np.int64]
    contacts: NDArray[np.float64]
    normals: NDArray[np.float64]
    width_fits: NDArray[np.bool_]
    contact_width: NDArray[np.float64]

    def good(self, mu_max: float = 1.2) -> NDArray[np.bool_]:
        """(N,) collision-free, non-empty, fitting grasps taking an object with 0 < mu <= mu_max."""
        return (~self.collision & ~self.empty & self.width_fits & (self.object_id >= 0)
                & (self.mu > 0) & (self.mu <= mu_max + 1e-9))


def _collision(
    scene: AnalysisScene, R: NDArray[np.float64], t: NDArray[np.float64], boxes: NDArray[np.float64]
) -> NDArray[np.bool_]:
    b = boxes[:, list(COLLISION_BOXES)]
    hit = any_point_in_boxes(scene.points, R, t, b, scene.tree)
    lo, hi = b[:, :, 0], b[:, :, 1]
    solid = np.all(hi > lo, axis=-1)
    centres = t[:, None, :] + np.einsum("nij,nbj->nbi", R, 0.5 * (lo + hi))
    # A box wholly inside an object holds no surface point: test the box centres' occupancy too.
    hit |= (scene.occupied(centres.reshape(-1, 3)).reshape(solid.shape) & solid).any(axis=1)
    if scene.table_z_m is not None:
        half_z = np.einsum("nk,nbk->nb", np.abs(R[:, 2, :]), 0.5 * (hi - lo))
        hit |= (solid & (centres[:, :, 2] - half_z < scene.table_z_m)).any(axis=1)
    return hit


def analyze(
    scene: AnalysisScene,
    R: ArrayLike,
    t: ArrayLike,
    width: ArrayLike,
    depth: ArrayLike,
    gripper: GripperConfig,
    config: AnalysisConfig | None = None,
) -> GraspAnalysis:
    """Full analysis of N grasps against ``scene`` (collision, contacts, mu, emptiness, object)."""
    R, t, w, d = _grasp_arrays(R, t, width, depth)
    contacts = close_fingers(scene, R, t, w, d, gripper, config)
    mu, required = force_closure_mu(contacts, config)
    fits = _width_fits(gripper, w)
    mu = np.where(fits, mu, -1.0)
    collision = _collision(scene, R, t, gripper_boxes(gripper, w, d)) | contacts.start_inside.any(axis=1)
    same = contacts.same_object
    return GraspAnalysis(
        collision=collision,
        empty=~contacts.hit.any(axis=1),
        mu=mu,
        mu_required=np.where(fits, required, np.inf),
        object_id=np.where(same, contacts.object_id[:, 0], -1),
        contacts=contacts.points,
        normals=contacts.normals,
        width_fits=fits,
        contact_width=np.where(same, contacts.width, np.nan),
    )


# --------------------------------------------------------------------------- GraspNet evaluation model


def graspnet_collision(
    points: ArrayLike,
    R: ArrayLike,
    t: ArrayLike,
    width: ArrayLike,
    depth: ArrayLike,
    gripper: GripperConfig,
    empty_thresh: int = 10,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """graspnetAPI's evaluation collision model on a point cloud -> (collision, empty), (N,) each.

    ``points`` (M, 3) are the scene points in the grasps' frame (posed model points, voxel-sampled,
    plus :func:`table_grid_points`).  A grasp collides if any point lies in a finger, the palm or
    the approach corridor box (:func:`gripper_boxes`; with ``configs/gripper/graspnet_eval.yaml``
    these are graspnetAPI's boxes); it is empty if fewer than ``empty_thresh`` points lie in the
    inner box.  graspnetAPI's ``collision_mask`` is ``collision | empty``.
    """
    R, t, w, d = _grasp_arrays(R, t, width, depth)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    boxes = gripper_boxes(gripper, w, d)
    tree = cKDTree(p)
    collision = any_point_in_boxes(p, R, t, boxes[:, list(COLLISION_BOXES)], tree)
    inner = points_in_boxes(p, R, t, boxes[:, [BOX_INNER]], tree)[:, 0]
    return collision, inner < empty_thresh


def table_grid_points(
    size_m: tuple[float, float] = (1.0, 1.0), thickness_m: float = 0.05, grid_m: float = 0.008
) -> NDArray[np.float64]:
    """graspnetAPI's table point grid in the table frame: x, y centred, z in [-thickness, 0]; (M, 3)."""
    axes = [np.linspace(-0.5 * size_m[0], 0.5 * size_m[0], int(size_m[0] / grid_m)),
            np.linspace(-0.5 * size_m[1], 0.5 * size_m[1], int(size_m[1] / grid_m)),
            np.linspace(-thickness_m, 0.0, int(thickness_m / grid_m))]
    return np.stack(np.meshgrid(*axes, indexing="xy"), axis=-1).reshape(-1, 3)


# --------------------------------------------------------------------------- Dex-Net's SDF contacts (evaluation)

_DEXNET_SAMPLES_PER_CELL = 2  # Grasp.samples_per_grid: line-of-action samples per cell of the full opening
_DEXNET_NORMAL_RADIUS = 1.5  # Sdf3D.surface_normal: radius of the tangent-plane stencil [cells]
_DEXNET_FLAT = 1e-10  # Sdf3D.find_zero_crossing_quadratic: |quadratic coefficient| below this -> no crossing
_DEXNET_ROOT_MAX = 10.0  # ... roots searched in [0, 10] along the fitted line [cells]
_DEXNET_CROSSING_EPS = 1.0  # ... a crossing further than 1 cell from the first sample is refused
# The 27 stencil offsets in Dex-Net's loop order (x outer, z inner), the 26 non-zero ones scaled to the radius.
_STENCIL = np.stack(np.meshgrid(*[np.array([-1.0, 0.0, 1.0])] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
_STENCIL = np.where(np.any(_STENCIL != 0, axis=1, keepdims=True),
                    _STENCIL / np.maximum(np.linalg.norm(_STENCIL, axis=1, keepdims=True), 1e-300), 0.0)
_STENCIL = _STENCIL * _DEXNET_NORMAL_RADIUS


def _f32(x: NDArray) -> NDArray[np.float64]:
    """Dex-Net casts every point to float32 before a grid transform (autolab PointCloud)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


@dataclass(frozen=True, eq=False)
class SdfContacts:
    """Dex-Net's finger contacts on an object SDF (finger 0 closes along +axis, finger 1 along -axis).

    Attributes:
        points: (N, 2, 3) contact points in the object frame [m] (nan where not found).
        normals: (N, 2, 3) unit surface normals from the SDF's tangent plane, oriented outward
            (nan where not found).
        found: (N, 2) the finger found a zero crossing whose point lies on the surface band.
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    found: NDArray[np.bool_]


def _zero_crossing(
    x1: NDArray, x2: NDArray, x3: NDArray, y: NDArray, accept_flat: bool
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Dex-Net's quadratic zero crossing of the SDF through three samples on a line, vectorised.

    ``x1, x2, x3`` (M, 3) grid points, ``y`` (M, 3) their values.  A parabola is fitted in the
    distance t along the line from x1; the crossing is the last real root in [0, 10] in
    ``np.roots`` order, else the vertex; it is refused (ok False) when the parabola is flat
    (|a| < 1e-10; with ``accept_flat`` the line's root is taken instead) or |t| > 1.
    """
    m = len(x1)
    points = np.full((m, 3), np.nan)
    ok = np.zeros(m, dtype=bool)
    if m == 0:
        return points, ok
    d2, d3 = x2 - x1, x3 - x1
    norm = np.linalg.norm(d2, axis=1)
    good = norm > 0
    v = np.where(good[:, None], d2 / np.where(good, norm, 1.0)[:, None], 0.0)
    k = np.argmax(v != 0, axis=1)
    rows = np.arange(m)
    vk = np.where(good, v[rows, k], 1.0)
    t2, t3 = d2[rows, k] / vk, d3[rows, k] / vk
    good &= (t2 != 0) & (t3 != 0) & (t2 != t3) & np.isfinite(t2) & np.isfinite(t3)
    idx = np.flatnonzero(good)
    X = np.zeros((len(idx), 3, 3))
    X[:, 0] = (0.0, 0.0, 1.0)
    X[:, 1] = np.stack([t2[idx] ** 2, t2[idx], np.ones(len(idx))], axis=1)
    X[:, 2] = np.stack([t3[idx] ** 2, t3[idx], np.ones(len(idx))], axis=1)
    w = np.linalg.solve(X, y[idx][..., None])[..., 0]
    a, b, c = w[:, 0], w[:, 1], w[:, 2]
    flat = np.abs(a) < _DEXNET_FLAT
    safe_a = np.where(flat, 1.0, a)
    companion = np.zeros((len(idx), 2, 2))
    companion[:, 0, 0] = -b / safe_a
    companion[:, 0, 1] = -c / safe_a
    companion[:, 1, 0] = 1.0
    roots = np.linalg.eigvals(companion)  # np.roots' order
    real = np.imag(roots) == 0
    re = np.real(roots)
    qualifies = real & (re >= 0) & (re <= _DEXNET_ROOT_MAX)
    t_zc = np.where(qualifies[:, 1], re[:, 1], np.where(qualifies[:, 0], re[:, 0], -b / (2 * safe_a)))
    t_zc = np.where(c == 0, 0.0, t_zc)  # np.roots strips a trailing zero and appends the root 0 last
    accepted = ~flat
    if accept_flat:
        line = flat & (b != 0)
        t_zc = np.where(line, -c / np.where(b != 0, b, 1.0), t_zc)
        accepted |= line
    accepted &= (t_zc >= -_DEXNET_CROSSING_EPS) & (t_zc <= _DEXNET_CROSSING_EPS)
    ok[idx] = accepted
    points[idx] = x1[idx] + t_zc[:, None] * v[idx]
    return points, ok


def _sdf_normals(sdf: SignedDistanceField, coords: NDArray[np.float64]) -> NDArray[np.float64]:
    """Dex-Net's SDF surface normal at grid points (M, 3): the normal of the plane fitted (SVD) to
    the on-surface points of a 27-point stencil of radius 1.5 cells, turned toward increasing
    distance (its own sign test 0.01 cells along it); grid basis, unit length."""
    m = len(coords)
    if m == 0:
        return np.zeros((0, 3))
    pts = coords[:, None, :] + _STENCIL[None]  # (M, 27, 3)
    values = sdf.interpolate(pts)
    keep = np.abs(values) < sdf.surface_threshold
    order = np.argsort(np.where(keep, values, np.inf), axis=1, kind="stable")
    pts = np.take_along_axis(pts, order[..., None], axis=1)
    keep = np.take_along_axis(keep, order, axis=1)
    mean = (pts * keep[..., None]).sum(axis=1) / np.maximum(keep.sum(axis=1), 1)[:, None]
    A = (pts - mean[:, None, :]) * keep[..., None]
    U, _, _ = np.linalg.svd(np.swapaxes(A, 1, 2))
    n = U[:, :, 2]
    flip = sdf.interpolate(coords + 0.01 * n) < sdf.interpolate(coords)
    return np.where(flip[:, None], -n, n)


def sdf_close_fingers(
    sdf: SignedDistanceField, center: ArrayLike, axis: ArrayLike, width: ArrayLike, *,
    accept_flat_crossings: bool = False,
) -> SdfContacts:
    """Dex-Net's ``close_fingers`` (no approach check) on ``sdf``, vectorised over N grasps.

    Each jaw starts at center -+ width/2 axis and marches to the centre in int(width / dx) (>= 3)
    evenly spaced samples; its contact is the zero crossing (:func:`_zero_crossing`) at the first
    sample on the surface band (|value| < dx sqrt(2)/2) whose crossing is accepted and, except at
    the last sample, whose next sample is not closer to the surface; the contact must lie on the
    band again, where its normal is taken.  Points are in the SDF's (object) frame [m].

    Args:
        center: (N, 3) the fingertips' mid point [m].
        axis: (N, 3) closing direction (normalised here).
        width: (N,) opening [m], > 0.
        accept_flat_crossings: departure from Dex-Net (off by default): take the linear root where
            the SDF is linear along the jaw (a flat face, most of all one aligned with the grid),
            which Dex-Net refuses.
    """
    c = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    ax = np.asarray(axis, dtype=np.float64).reshape(-1, 3)
    ax = ax / np.linalg.norm(ax, axis=1, keepdims=True)
    w = np.broadcast_to(np.asarray(width, dtype=np.float64), (len(c),))
    n = len(c)
    count = np.maximum(np.floor(_DEXNET_SAMPLES_PER_CELL * (w * (1.0 / sdf.resolution)) / 2).astype(np.int64), 3)
    s = int(count.max()) if n else 3
    k = np.arange(s)
    half = w / 2.0
    step = half / (count - 1)
    along = np.where(k[None, :] == (count - 1)[:, None], half[:, None], k[None, :] * step[:, None])  # (N, S)
    valid = k[None, :] < count[:, None]
    side = np.array([1.0, -1.0])  # finger 0 from c - w/2 ax along +ax; finger 1 from c + w/2 ax along -ax
    start = c[:, None, :] - (side[None, :, None] * half[:, None, None]) * ax[:, None, :]  # (N, 2, 3)
    direction = side[None, :, None] * ax[:, None, :]
    line = start[:, :, None, :] + along[:, None, :, None] * direction[:, :, None, :]  # (N, 2, S, 3)
    grid = sdf.to_grid(_f32(line.reshape(-1, 3))).reshape(n, 2, s, 3)
    values = np.where(valid[:, None, :], sdf.interpolate(np.where(valid[:, None, :, None], grid, 0.0)), np.inf)
    on = np.abs(values) < sdf.surface_threshold
    g, f, i = np.nonzero(on)
    last = count[g] - 1
    first = np.where(i == 0, 0, np.where(i == last, last - 2, i - 1))
    trio = first[:, None] + np.arange(3)[None, :]
    xs = grid[g[:, None], f[:, None], trio]  # (M, 3, 3)
    ys = values[g[:, None], f[:, None], trio]
    zc, ok = _zero_crossing(xs[:, 0], xs[:, 1], xs[:, 2], ys, accept_flat_crossings)
    after = np.where(i == last, i, i + 1)
    ok &= (i == last) | ~(np.abs(values[g, f, after]) < np.abs(values[g, f, i]))
    # the first accepted sample of each finger ends its search
    hit = np.full((n, 2), s, dtype=np.int64)
    np.minimum.at(hit, (g[ok], f[ok]), i[ok])
    chosen = ok & (i == hit[g, f])
    points = np.full((n, 2, 3), np.nan)
    normals = np.full((n, 2, 3), np.nan)
    found = np.zeros((n, 2), dtype=bool)
    if chosen.any():
        gc, fc = g[chosen], f[chosen]
        world = sdf.resolution * _f32(zc[chosen]) + sdf.origin
        as_grid = sdf.to_grid(_f32(world))
        on_band = np.abs(sdf.interpolate(as_grid)) < sdf.surface_threshold
        nrm = _sdf_normals(sdf, as_grid)
        inward = grid[gc, fc, count[gc] - 1] - grid[gc, fc, 0]
        inward = _f32(inward / np.linalg.norm(inward, axis=1, keepdims=True))
        nrm = np.where((np.einsum("mi,mi->m", inward, nrm) > 0)[:, None], -nrm, nrm)
        points[gc, fc] = world
        normals[gc, fc] = _f32(nrm)
        found[gc, fc] = on_band
        points[~found] = np.nan
        normals[~found] = np.nan
    return SdfContacts(points, normals, found)


def sdf_force_closure_mu(contacts: SdfContacts, frictions: Sequence[float]) -> NDArray[np.float64]:
    """(N,) smallest of ``frictions`` with Dex-Net's two-contact force closure, -1 if none.

    Dex-Net's ``force_closure`` (antipodality with unsigned normals): at each contact the angle
    between the normal's line and the line to the other contact must be at most atan(mu); both
    contacts must be found and distinct.  An angle that is NaN (a cosine rounded above 1) fails
    no test, as in Dex-Net.
    """
    grid = np.sort(np.asarray(frictions, dtype=np.float64))
    p1, p2 = contacts.points[:, 0], contacts.points[:, 1]
    ok = contacts.found.all(axis=1) & ~np.all(p1 == p2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        angles = []
        for normal, here, other in ((-contacts.normals[:, 0], p1, p2), (-contacts.normals[:, 1], p2, p1)):
            diff = other - here
            proj = np.abs(np.einsum("ni,ni->n", normal, diff)) / np.linalg.norm(normal, axis=1)
            angles.append(np.arccos(proj / np.linalg.norm(diff, axis=1)))
        fails = (angles[0][:, None] > np.arctan(grid)[None, :]) | (angles[1][:, None] > np.arctan(grid)[None, :])
    holds = ok[:, None] & ~fails  # (N, F), monotone in mu
    first = np.argmax(holds, axis=1)
    return np.where(holds.any(axis=1), grid[first], -1.0)


def sdf_min_friction(
    sdf: SignedDistanceField, R: ArrayLike, t: ArrayLike, width: ArrayLike, depth: ArrayLike,
    frictions: Sequence[float], *, accept_flat_crossings: bool = False,
) -> NDArray[np.float64]:
    """graspnetAPI's force-closure verdict of N grasps in the SDF's (object) frame -> (N,) mu or -1.

    Dex-Net's grasp: contact centre t + R [depth, 0, 0], closing axis R[:, 1], opening ``width``
    (:func:`sdf_close_fingers`, :func:`sdf_force_closure_mu`).
    """
    R, t, w, d = _grasp_arrays(R, t, width, depth)
    contacts = sdf_close_fingers(sdf, t + R[:, :, 0] * d[:, None], R[:, :, 1], w,
                                 accept_flat_crossings=accept_flat_crossings)
    return sdf_force_closure_mu(contacts, frictions)
