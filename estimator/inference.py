"""Run the grasp network on point clouds: ``GraspEstimator.predict(ref, aux, T_ref_aux) -> GraspSet``.

Example:
    >>> import estimator
    >>> est = estimator.load("runs/cpu_small/best.pt")  # doctest: +SKIP
    >>> grasps = est.predict(ref_points, aux_points, T_ref_aux)  # doctest: +SKIP

``predict`` crops both clouds to the configured workspace (a box in the reference camera
frame), samples N points per view (seeded), runs the network under ``torch.inference_mode``,
decodes one grasp per seed (GSNet ``pred_decode``), removes grasps colliding with the
scene points of both views (graspnet-baseline's ModelFreeCollisionDetector), applies NMS,
a score floor and top-k.  All grasps are in the reference camera frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from estimator.geometry import transform_points
from estimator.grasp import GraspSet
from estimator.model.checkpoint import load_checkpoint, save_checkpoint
from estimator.model.config import CollisionConfig, EstimatorConfig, WorkspaceBox
from estimator.model.network import CrossViewGraspNet, decode_grasps

__all__ = [
    "GraspEstimator",
    "cloud_from_depth",
    "collision_mask",
    "in_box",
    "load",
    "load_estimator",
    "sample_points",
    "voxel_downsample",
]


def in_box(points: NDArray, box: WorkspaceBox, T_box_points: ArrayLike | None = None) -> NDArray[np.bool_]:
    """(N,) bool: points (N, 3), moved into the box frame by ``T_box_points`` (identity when
    None), lie inside ``box`` (bounds inclusive)."""
    p = points if T_box_points is None else transform_points(T_box_points, points)
    return np.all((p >= np.asarray(box.min_m)) & (p <= np.asarray(box.max_m)), axis=1)


def cloud_from_depth(
    depth_m: ArrayLike,
    K: ArrayLike,
    workspace: WorkspaceBox | None = None,
    T_box_camera: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Back-project a depth image into a camera-frame cloud.

    Args:
        depth_m: (H, W) float depth [m]; 0, negative or non-finite pixels have no measurement.
        K: (3, 3) intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
        workspace: keep only points inside this box (None keeps all).
        T_box_camera: (4, 4) camera -> box frame, when the box is not in the camera frame.

    Returns:
        (N, 3) float64 points in the camera frame [m], in row-major pixel order.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be an (H, W) image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth_m must be float metres, got {depth.dtype} (millimetres? divide by 1000)")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a (3, 3) intrinsic matrix with fx, fy > 0, got {K.tolist()}")
    v, u = np.indices(depth.shape)
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    z = z[valid]
    x = (u[valid] - K[0, 2]) * z / K[0, 0]
    y = (v[valid] - K[1, 2]) * z / K[1, 1]
    points = np.stack([x, y, z], axis=1)
    if workspace is not None:
        points = points[in_box(points, workspace, T_box_camera)]
    return points


def sample_points(points: NDArray, num_points: int, rng: np.random.Generator) -> NDArray:
    """Exactly ``num_points`` rows: a random subset, or (GSNet) all rows plus random repeats."""
    n = len(points)
    if n >= num_points:
        index = rng.choice(n, num_points, replace=False)
    else:
        index = np.concatenate([np.arange(n), rng.choice(n, num_points - n, replace=True)])
    return points[index]


def voxel_downsample(points: NDArray, voxel_size_m: float) -> NDArray[np.float64]:
    """(P, 3) centroids of the occupied voxels of ``points`` (N, 3)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    cells = np.floor(points / voxel_size_m).astype(np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    keys = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]  # 1-D keys: much faster than axis=0
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(3)], axis=1)
    return sums / counts[:, None]


def collision_mask(grasps: GraspSet, scene_points: NDArray, config: CollisionConfig) -> NDArray[np.bool_]:
    """(N,) bool, true where a grasp collides with the scene (ModelFreeCollisionDetector).

    In each grasp's frame (q = R^T (p - t); d depth, w width, h height, L finger length, f
    finger width, a = max(approach_dist, f)), the scene (voxel-downsampled) counts inside
    the fingers x in (d - L, d), w/2 < |y| < w/2 + f; the palm x in (d - L - f, d - L]; the
    approach corridor x in (d - L - f - a, d - L - f], |y| < w/2 + f for both; all with
    |z| < h/2.  A grasp collides when count / (box volume / voxel^3) > collision_thresh.
    """
    n = len(grasps)
    scene = voxel_downsample(np.asarray(scene_points, dtype=np.float64), config.voxel_size_m)
    if n == 0 or len(scene) == 0:
        return np.zeros(n, dtype=bool)
    L, f = config.finger_length_m, config.finger_width_m
    a = max(config.approach_dist_m, f)
    d, w, h = grasps.depth, grasps.width, grasps.height
    # candidates: scene points within the sphere around each grasp's gripper bounding box
    back = L + f + a
    centre = grasps.translation + grasps.approach * (d - back / 2.0)[:, None]
    radius = np.sqrt((back / 2.0) ** 2 + (w / 2.0 + f) ** 2 + (h / 2.0) ** 2)
    lists = cKDTree(scene).query_ball_point(centre, radius)
    owner = np.repeat(np.arange(n), [len(c) for c in lists])
    if len(owner) == 0:
        return np.zeros(n, dtype=bool)
    cand = np.concatenate([np.asarray(c, dtype=np.int64) for c in lists])
    q = np.einsum("kj,kji->ki", scene[cand] - grasps.translation[owner], grasps.rotation[owner])
    d, w, h = d[owner], w[owner], h[owner]
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    in_z = np.abs(z) < h / 2.0
    finger = (x > d - L) & (x < d) & (np.abs(y) > w / 2.0) & (np.abs(y) < w / 2.0 + f)
    behind = (x <= d - L) & (x > d - L - f - a) & (np.abs(y) < w / 2.0 + f)
    count = np.bincount(owner[in_z & (finger | behind)], minlength=n)
    volume = (grasps.height * L * f * 2 + grasps.height * (grasps.width + 2 * f) * (f + a)) / config.voxel_size_m**3
    return count / volume > config.collision_thresh


def _cloud(name: str, points: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) point cloud, got shape {p.shape}")
    return p[np.all(np.isfinite(p), axis=1)]


class GraspEstimator:
    """The learned grasp estimator: a network, its config and a device.

    Satisfies the robot app's ``predict(ref, aux, T_ref_aux) -> GraspSet`` protocol.
    """

    def __init__(self, model: CrossViewGraspNet, config: EstimatorConfig, device: str | torch.device = "cpu") -> None:
        if model.config != config.model:
            raise ValueError("model was built from a different ModelConfig than config.model")
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config

    @classmethod
    def from_config(cls, config: EstimatorConfig, seed: int = 0, device: str | torch.device = "cpu") -> GraspEstimator:
        """A randomly initialised estimator; the same seed gives the same weights."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = CrossViewGraspNet(config.model)
        return cls(model, config, device)

    def save(self, path: str | Path, metadata: dict[str, Any] | None = None) -> Path:
        """Write a checkpoint that :func:`load` reads back."""
        return save_checkpoint(path, self.model, self.config, metadata)

    def with_inference(self, **changes: Any) -> GraspEstimator:
        """The same network with some ``inference`` settings replaced (e.g. ``top_k=10``)."""
        config = dataclasses.replace(self.config, inference=dataclasses.replace(self.config.inference, **changes))
        return GraspEstimator(self.model, config, self.device)

    def predict(self, ref: ArrayLike, aux: ArrayLike | None = None, T_ref_aux: ArrayLike | None = None) -> GraspSet:
        """Grasps in the reference camera frame, best first.

        Args:
            ref: (N, 3) reference-view cloud in the reference camera frame [m].
            aux: (N', 3) aux-view cloud in the aux camera frame [m], or None.
            T_ref_aux: (4, 4) aux -> reference camera transform; required with ``aux``.

        Returns:
            GraspSet (empty when no point survives the crop or no point is graspable).
            Non-finite points are dropped.  A ``fusion: none`` network ignores the aux view
            except for collision filtering.
        """
        inf = self.config.inference
        ref_pts = _cloud("ref", ref)
        aux_pts = aux_in_ref = np.zeros((0, 3))
        if aux is not None:
            if T_ref_aux is None:
                raise ValueError("an aux cloud needs T_ref_aux (aux camera -> reference camera)")
            T = np.asarray(T_ref_aux, dtype=np.float64)
            if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
                raise ValueError(f"T_ref_aux must be a (4, 4) rigid transform, got {T.tolist()}")
            aux_pts = _cloud("aux", aux)
            aux_in_ref = transform_points(T, aux_pts)
        if inf.workspace is not None:
            ref_pts = ref_pts[in_box(ref_pts, inf.workspace)]
            keep = in_box(aux_in_ref, inf.workspace)
            aux_pts, aux_in_ref = aux_pts[keep], aux_in_ref[keep]
        if len(ref_pts) == 0:
            return GraspSet.empty()

        rng = np.random.default_rng(inf.seed)
        net_ref = torch.as_tensor(sample_points(ref_pts, inf.num_points, rng), dtype=torch.float32)
        net_aux = net_T = None
        feeds_aux = self.config.model.uses_aux_in_network and len(aux_pts) > 0
        if feeds_aux:
            net_aux = torch.as_tensor(sample_points(aux_pts, inf.num_points, rng), dtype=torch.float32)
            net_aux = net_aux[None].to(self.device)
            net_T = torch.as_tensor(T, dtype=torch.float32, device=self.device)
        with torch.inference_mode():
            output = self.model(net_ref[None].to(self.device), net_aux, net_T)
            grasps = decode_grasps(output, self.config.model, inf)[0]

        if inf.min_score is not None:
            grasps = grasps[grasps.score >= inf.min_score]
        if inf.collision.enabled and len(grasps):
            grasps = grasps[~collision_mask(grasps, np.concatenate([ref_pts, aux_in_ref]), inf.collision)]
        if inf.nms.enabled:
            grasps = grasps.nms(inf.nms.translation_thresh_m, np.deg2rad(inf.nms.rotation_thresh_deg))
        return grasps.top_k(inf.top_k) if inf.top_k is not None else grasps.sorted()


def load(path: str | Path, device: str | torch.device = "cpu") -> GraspEstimator:
    """Load a checkpoint written by :meth:`GraspEstimator.save` (or ``save_checkpoint``)."""
    checkpoint = load_checkpoint(path, device)
    return GraspEstimator(checkpoint.model, checkpoint.config, device)


load_estimator = load
