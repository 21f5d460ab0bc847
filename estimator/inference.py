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

from estimator.boxes import COLLISION_BOXES, gripper_boxes, lowest_finger_height, points_in_boxes
from estimator.geometry import transform_points
from estimator.grasp import GraspSet
from estimator.gripper import GripperConfig
from estimator.model.checkpoint import load_checkpoint, save_checkpoint
from estimator.model.config import CollisionConfig, EstimatorConfig, InferenceConfig
from estimator.model.network import CrossViewGraspNet, decode_grasps
from estimator.pointcloud import cloud_from_depth, fit_table_plane, sample_points, voxel_downsample

__all__ = [
    "GraspEstimator",
    "cloud_from_depth",
    "below_table_mask",
    "collision_mask",
    "load",
    "load_estimator",
    "sample_points",
    "voxel_downsample",
]


def collision_gripper(config: CollisionConfig, height_m: float) -> GripperConfig:
    """The gripper box model of :func:`collision_mask` (graspnet-baseline's ModelFreeCollisionDetector)
    as a :class:`GripperConfig`: fingers of length L and width f, a palm as thick as a finger, and an
    approach corridor of ``max(approach_dist, f)`` behind it."""
    f = config.finger_width_m
    return GripperConfig(name="model-free collision", max_width_m=1.0, min_width_m=0.0, height_m=height_m,
                         finger_width_m=f, finger_length_m=config.finger_length_m, palm_thickness_m=f,
                         approach_corridor_m=max(config.approach_dist_m, f))


def collision_mask(grasps: GraspSet, scene_points: NDArray, config: CollisionConfig) -> NDArray[np.bool_]:
    """(N,) bool, true where a grasp collides with the scene (ModelFreeCollisionDetector).

    The scene (voxel-downsampled) is counted inside the fingers, palm and approach corridor of
    :func:`collision_gripper` (``estimator.boxes.gripper_boxes``, each grasp at its own height);
    a grasp collides when count / (box volume / voxel^3) > collision_thresh.
    """
    n = len(grasps)
    scene = voxel_downsample(np.asarray(scene_points, dtype=np.float64), config.voxel_size_m)
    if n == 0 or len(scene) == 0:
        return np.zeros(n, dtype=bool)
    boxes = gripper_boxes(collision_gripper(config, 1.0), grasps.width, grasps.depth)[:, list(COLLISION_BOXES)]
    boxes[..., 2] *= grasps.height[:, None, None]  # the unit-height boxes at each grasp's height
    counts = points_in_boxes(scene, grasps.rotation, grasps.translation, boxes).sum(axis=1)
    volume = np.prod(boxes[:, :, 1] - boxes[:, :, 0], axis=-1).sum(axis=1) / config.voxel_size_m**3
    return counts / volume > config.collision_thresh


def below_table_mask(grasps: GraspSet, ref_points: NDArray, inference: InferenceConfig) -> NDArray[np.bool_]:
    """(N,) bool, true where a grasp's finger boxes (``collision_gripper``) reach below the table plane
    fitted to the reference cloud plus ``inference.table.clearance_m``; all false without a table."""
    cfg = inference.table
    plane = fit_table_plane(ref_points, cfg.distance_m, cfg.ransac_iterations, inference.seed)
    if plane is None:
        return np.zeros(len(grasps), dtype=bool)
    _, up, offset = plane
    boxes = gripper_boxes(collision_gripper(inference.collision, 1.0), grasps.width, grasps.depth)
    boxes[..., 2] *= grasps.height[:, None, None]  # the unit-height boxes at each grasp's height
    return lowest_finger_height(boxes, grasps.rotation, grasps.translation, up, offset) < cfg.clearance_m


def _cloud(name: str, points: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) point cloud, got shape {p.shape}")
    return p[np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2])]  # ~10x faster than all(axis=1)


class GraspEstimator:
    """The learned grasp estimator: a network, its config and a device.

    Satisfies the robot app's ``predict(ref, aux, T_ref_aux) -> GraspSet`` protocol.
    """

    def __init__(self, model: CrossViewGraspNet, config: EstimatorConfig, device: str | torch.device = "cpu",
                 source: str | None = None) -> None:
        if model.config != config.model:
            raise ValueError("model was built from a different ModelConfig than config.model")
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config
        self.source = source

    @property
    def name(self) -> str:
        """What ran, for run logs: the fusion mode and where the weights came from."""
        return f"cross_view_{self.config.model.fusion}:{self.source or 'random init'}"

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
        return GraspEstimator(self.model, config, self.device, self.source)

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
            ref_pts = ref_pts[inf.workspace.contains(ref_pts)]
            keep = inf.workspace.contains(aux_in_ref)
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
        if inf.table.enabled and len(grasps):
            # the plane from the network's sample of the reference view: the full cloud (1e5 points)
            # gives the same plane
            grasps = grasps[~below_table_mask(grasps, net_ref.numpy().astype(np.float64), inf)]
        if inf.nms.enabled:
            grasps = grasps.nms(inf.nms.translation_thresh_m, np.deg2rad(inf.nms.rotation_thresh_deg))
        return grasps.top_k(inf.top_k) if inf.top_k is not None else grasps.sorted()


def load(path: str | Path, device: str | torch.device = "cpu") -> GraspEstimator:
    """Load a checkpoint written by :meth:`GraspEstimator.save` (or ``save_checkpoint``)."""
    checkpoint = load_checkpoint(path, device)
    return GraspEstimator(checkpoint.model, checkpoint.config, device, source=str(path))


load_estimator = load
