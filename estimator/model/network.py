"""The cross-view grasp network (paper Sec. 3.2) and GSNet-style decoding into a GraspSet.

Pipeline for a reference cloud (and optionally an aux cloud with ``T_ref_aux``):
ResUNet14 per-point features -> graspable head on the reference points -> FPS seeds among
the graspable ones -> approach head over the template views -> per-seed feature from either

* ``fusion: post``: :class:`~estimator.model.fusion.CrossViewFusion` (cylinder groups in both
  views, alignment, coordinate embedding, alternating attention), or
* ``fusion: none | pre``: GSNet's :class:`~estimator.model.grouping.CloudCrop` (``pre``
  first appends the aux cloud, moved into the reference frame, to the reference cloud),

-> grasp head: score and width x 10 for 12 angles x 4 depths.  Everything is in the
reference camera frame except the aux cloud, which the backbone encodes in its own frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from estimator.grasp import GraspSet
from estimator.model.backbone import ResUNet14
from estimator.model.config import InferenceConfig, ModelConfig
from estimator.model.fusion import CrossViewFusion
from estimator.model.grouping import CloudCrop
from estimator.model.heads import ApproachHead, GraspableHead, GraspHead
from estimator.model.sampling import farthest_point_sample, gather_points

__all__ = ["CrossViewGraspNet", "NetworkOutput", "SeedStage", "decode_grasps"]


@dataclass
class SeedStage:
    """The first stage of a forward pass: features, graspable points, seeds and their views.

    Attributes (B scenes, Np scored points, M seeds):
        points: (B, Np, 3) the points the graspable head scored, reference frame [m]
            (the reference cloud; ``pre``: reference cloud then aux cloud moved into it).
        objectness: (B, Np, 2) logits (index 1 = object).
        graspness: (B, Np) predicted point graspness.
        ref: (B, N, 3) reference cloud [m].
        ref_features: (B, N, C) backbone features of the reference points.
        aux_in_ref: (B, N', 3) aux cloud moved into the reference frame, None without aux.
        aux_features: (B, N', C) backbone features of the aux points, None without aux.
        seed_index: (B, M) int64 seeds' indices into ``points``.
        seed_valid: (B, M) bool, false for padding (fewer graspable points than M).
        seed_xyz: (B, M, 3) seed positions [m].
        seed_features: (B, M, C) the approach head's seed features.
        view_score: (B, M, V) predicted view graspness.
        view_index: (B, M) chosen view.
        view_rotation: (B, M, 3, 3) the chosen template view's gripper rotation (angle 0).
    """

    points: torch.Tensor
    objectness: torch.Tensor
    graspness: torch.Tensor
    ref: torch.Tensor
    ref_features: torch.Tensor
    aux_in_ref: torch.Tensor | None
    aux_features: torch.Tensor | None
    seed_index: torch.Tensor
    seed_valid: torch.Tensor
    seed_xyz: torch.Tensor
    seed_features: torch.Tensor
    view_score: torch.Tensor
    view_index: torch.Tensor
    view_rotation: torch.Tensor


@dataclass
class NetworkOutput:
    """Everything one forward pass produces (B scenes, Np scored points, M seeds).

    Attributes:
        points: (B, Np, 3) the points the graspable head scored, reference frame [m]
            (the reference cloud; ``pre``: reference cloud then aux cloud moved into it).
        objectness: (B, Np, 2) logits (index 1 = object).
        graspness: (B, Np) predicted point graspness.
        ref_features: (B, N, C) backbone features of the reference points.
        aux_features: (B, N', C) backbone features of the aux points, None without aux.
        seed_index: (B, M) int64 seeds' indices into ``points``.
        seed_valid: (B, M) bool, false for padding (fewer graspable points than M).
        seed_xyz: (B, M, 3) seed positions [m].
        view_score: (B, M, V) predicted view graspness.
        view_index: (B, M) chosen view.
        rotation: (B, M, 3, 3) cylinder (crop) rotation of each seed: the chosen template view
            with angle 0, or in training the label rotation the trainer passed.
        grasp_score: (B, M, A, D) predicted grasp scores.
        grasp_width: (B, M, A, D) predicted width x 10 (i.e. in units of 0.1 m).
    """

    points: torch.Tensor
    objectness: torch.Tensor
    graspness: torch.Tensor
    ref_features: torch.Tensor
    aux_features: torch.Tensor | None
    seed_index: torch.Tensor
    seed_valid: torch.Tensor
    seed_xyz: torch.Tensor
    view_score: torch.Tensor
    view_index: torch.Tensor
    rotation: torch.Tensor
    grasp_score: torch.Tensor
    grasp_width: torch.Tensor


def _check_cloud(name: str, cloud: torch.Tensor) -> None:
    if cloud.dim() != 3 or cloud.shape[-1] != 3 or cloud.shape[1] == 0:
        raise ValueError(f"{name} must be a (B, N, 3) float cloud with N >= 1, got {tuple(cloud.shape)}")


class CrossViewGraspNet(nn.Module):
    """The estimator network; build it from a :class:`ModelConfig`.

    Submodules: ``backbone`` (ResUNet14), ``graspable``, ``approach``, then ``crop``
    (fusion none/pre) or ``fusion`` (post), and ``grasp_head``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        C = config.backbone.feature_dim
        self.backbone = ResUNet14(in_channels=3, out_channels=C, width_multiplier=config.backbone.width_multiplier,
                                  voxel_size=config.backbone.voxel_size_m)
        self.graspable = GraspableHead(C)
        self.approach = ApproachHead(C, config.grid.num_views)
        if config.fusion == "post":
            self.fusion = CrossViewFusion(C, config.cross_view, config.cylinder)
            head_in = self.fusion.out_dim
        else:
            self.crop = CloudCrop(C, config.crop.num_samples, config.crop.mlp_dims, config.cylinder)
            head_in = self.crop.out_dim
        self.grasp_head = GraspHead(head_in, config.grid.head_dim, config.grid.num_angles, config.grid.num_depths)

    def _encode(self, ref: torch.Tensor, aux: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Backbone features of both views: on a GPU one batched pass when the clouds have equal size
        (throughput); on the CPU one view after the other, which takes the same time and half the peak
        memory of the batched pass."""
        if aux is None:
            return self.backbone.forward_points(ref), None
        if aux.shape == ref.shape and ref.device.type != "cpu":
            feats = self.backbone.forward_points(torch.cat([ref, aux], dim=0))
            return feats[: len(ref)], feats[len(ref) :]
        return self.backbone.forward_points(ref), self.backbone.forward_points(aux)

    def forward(
        self,
        ref: torch.Tensor,
        aux: torch.Tensor | None = None,
        T_ref_aux: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> NetworkOutput:
        """Both stages with the chosen template views as cylinder rotations (inference).

        See :meth:`seed_stage` for the arguments; training runs the two stages itself and
        passes the label rotations in between (:meth:`grasp_stage`).
        """
        return self.grasp_stage(self.seed_stage(ref, aux, T_ref_aux, generator), None, generator)

    def seed_stage(
        self,
        ref: torch.Tensor,
        aux: torch.Tensor | None = None,
        T_ref_aux: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> SeedStage:
        """Backbone, graspable head, FPS seeds and approach views.

        Args:
            ref: (B, N, 3) reference clouds in the reference camera frame [m].
            aux: (B, N', 3) aux clouds in the aux camera frame [m], or None.  With
                ``fusion: none`` the aux view is only encoded (for the self-supervised loss).
            T_ref_aux: (B, 4, 4) or (4, 4) aux -> reference transforms; required with ``aux``.
            generator: RNG for the training-time view sampling.
        """
        _check_cloud("ref", ref)
        B, N, _ = ref.shape
        aux_in_ref = None
        if aux is not None:
            _check_cloud("aux", aux)
            if T_ref_aux is None:
                raise ValueError("an aux cloud needs T_ref_aux")
            T = T_ref_aux.to(ref).expand(B, 4, 4) if T_ref_aux.dim() == 2 else T_ref_aux.to(ref)
            if T.shape != (B, 4, 4) or aux.shape[0] != B:
                raise ValueError(f"need aux (B={B}, N', 3) and T_ref_aux (B, 4, 4) or (4, 4), "
                                 f"got {tuple(aux.shape)} and {tuple(T_ref_aux.shape)}")
            aux_in_ref = aux @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]

        if self.config.fusion == "pre" and aux_in_ref is not None:
            points = torch.cat([ref, aux_in_ref], dim=1)
            feats = self.backbone.forward_points(points)
            ref_features, aux_features, point_features = feats[:, :N], feats[:, N:], feats
        else:
            points = ref
            ref_features, aux_features = self._encode(ref, aux)
            point_features = ref_features

        objectness, graspness = self.graspable(point_features)
        mask = GraspableHead.graspable_mask(objectness, graspness, self.config.seeds.graspness_threshold)
        if self.training:
            # a scene without graspable points still trains: seed it from all its points
            mask = mask | ~mask.any(dim=1, keepdim=True)
        seed_index, seed_valid = farthest_point_sample(points, mask, self.config.seeds.num_seeds)
        seed_xyz = gather_points(points, seed_index)
        approach = self.approach(gather_points(point_features, seed_index), generator=generator)
        return SeedStage(
            points=points, objectness=objectness, graspness=graspness, ref=ref, ref_features=ref_features,
            aux_in_ref=aux_in_ref, aux_features=aux_features, seed_index=seed_index, seed_valid=seed_valid,
            seed_xyz=seed_xyz, seed_features=approach.features, view_score=approach.view_score,
            view_index=approach.view_index, view_rotation=approach.rotation,
        )

    def grasp_stage(
        self, stage: SeedStage, rotation: torch.Tensor | None = None, generator: torch.Generator | None = None
    ) -> NetworkOutput:
        """Group around each seed in its cylinder (rotation: (B, M, 3, 3), default the chosen
        template views), fuse, and score the A x D grasps."""
        rotation = stage.view_rotation if rotation is None else rotation
        if self.config.fusion == "post":
            use_aux = self.config.cross_view.aux_view and stage.aux_in_ref is not None
            seed_features = self.fusion(stage.seed_xyz, stage.seed_features, rotation, stage.ref, stage.ref_features,
                                        stage.aux_in_ref if use_aux else None,
                                        stage.aux_features if use_aux else None, generator=generator)
        else:
            seed_features = self.crop(stage.seed_xyz, stage.seed_features, rotation)
        grasp_score, grasp_width = self.grasp_head(seed_features)
        return NetworkOutput(
            points=stage.points,
            objectness=stage.objectness,
            graspness=stage.graspness,
            ref_features=stage.ref_features,
            aux_features=stage.aux_features,
            seed_index=stage.seed_index,
            seed_valid=stage.seed_valid,
            seed_xyz=stage.seed_xyz,
            view_score=stage.view_score,
            view_index=stage.view_index,
            rotation=rotation,
            grasp_score=grasp_score,
            grasp_width=grasp_width,
        )


def decode_grasps(output: NetworkOutput, model: ModelConfig, inference: InferenceConfig) -> list[GraspSet]:
    """GSNet ``pred_decode``: one grasp per valid seed, per scene, in the reference frame.

    The best of the A x D cells gives the score, angle a * pi / A, depth (d + 1) * depth_step
    and width width_scale * pred / 10 clamped to [0, max_width]; the rotation is the seed's
    cylinder rotation times Rx(angle) (= R(approach, angle) for template views); the
    translation is the seed.  Padding seeds are dropped.
    """
    grid = model.grid
    A, D = grid.num_angles, grid.num_depths
    B, M = output.seed_valid.shape
    score, cell = output.grasp_score.detach().reshape(B, M, A * D).max(dim=-1)
    width = torch.gather(output.grasp_width.detach().reshape(B, M, A * D), 2, cell.unsqueeze(-1)).squeeze(-1)
    width = (inference.width_scale * width / 10.0).clamp(0.0, grid.max_width_m)
    angle = (cell // D).to(score.dtype) * (np.pi / A)
    depth = ((cell % D) + 1).to(score.dtype) * grid.depth_step_m
    c, s = torch.cos(angle), torch.sin(angle)
    rx = torch.zeros(B, M, 3, 3, dtype=score.dtype, device=score.device)
    rx[..., 0, 0] = 1.0
    rx[..., 1, 1], rx[..., 1, 2], rx[..., 2, 1], rx[..., 2, 2] = c, -s, s, c
    rotation = output.rotation.detach().to(score.dtype) @ rx
    sets = []
    for b in range(B):
        keep = output.seed_valid[b]
        sets.append(GraspSet.create(
            score=score[b][keep].double().cpu().numpy(),
            width=width[b][keep].double().cpu().numpy(),
            depth=depth[b][keep].double().cpu().numpy(),
            height=inference.grasp_height_m,
            rotation=rotation[b][keep].double().cpu().numpy(),
            translation=output.seed_xyz[b][keep].detach().double().cpu().numpy(),
        ))
    return sets
