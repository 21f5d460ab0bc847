"""Training labels and losses of the cross-view grasp network.

Label flow (GSNet ``process_grasp_labels`` + ``match_grasp_view_and_label``):

1. The data pipeline gives, per scene, the objects' grasp labels as :class:`GraspTargets`
   (grasp points in the object frame, mu per (point, view, angle, depth), widths, the pose
   ``T_ref_object``) and per-point labels (objectness, graspness) of the clouds it feeds.
2. The trainer runs the network's seed stage, calls :func:`assign_seed_labels` once the
   seeds and their chosen views are known (each seed takes the labels of its nearest grasp
   point over all objects; template view i takes the object's view nearest to it after the
   pose rotation), and runs the grasp stage with the chosen view's label rotation
   R_pose R(-v_j, 0) as the cylinder rotation.
3. :func:`compute_loss` combines :class:`GraspLabels` (point labels + :class:`SeedLabels`)
   and, for the self-supervised terms, :class:`ViewPairs` (matches / non-matches between
   the reference and aux clouds).

Label conventions (graspnet.md 3.1): mu <= 0 means "no grasp" (invalid, or colliding when a
collision mask is given); view graspness counts 0 < mu <= 0.6 over the A x D cells / (A * D),
min-max normalised over the views per seed; the score label of the chosen view is
ln(u_max / mu) / (ln(u_max / u_min) + 1e-6) where mu > 0 and width <= max width, else 0,
with u_max / u_min over the whole batch (``loss.score_zero_mu`` fixes u_max and drops the grasps
needing more); the width label is in metres (the loss compares the prediction with width x 10).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import ArrayLike

from estimator.model.config import GraspGridConfig, LossConfig
from estimator.model.heads import template_rotations, template_views
from estimator.model.network import NetworkOutput

__all__ = [
    "GraspLabels",
    "LossTerms",
    "GraspTargets",
    "SeedLabels",
    "ViewPairs",
    "assign_seed_labels",
    "compute_loss",
    "consistency_loss",
    "distinction_loss",
]


@dataclass
class GraspTargets:
    """One object's grasp labels in a scene (numpy arrays or tensors).

    Attributes:
        points: (Np, 3) grasp points in the object frame [m].
        scores: (Np, V, A, D) minimal force-closure mu; <= 0 means no grasp.
        widths: (Np, V, A, D) grasp widths [m].
        pose: (4, 4) or (3, 4) T_ref_object, object frame -> reference camera frame.
        collision: (Np, V, A, D) bool, grasps colliding with the scene (they get mu 0); None
            when ``scores`` already has them zeroed.
    """

    points: ArrayLike
    scores: ArrayLike
    widths: ArrayLike
    pose: ArrayLike
    collision: ArrayLike | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.points)[0] if np.ndim(self.points) == 2 else -1
        if n < 0 or np.shape(self.points)[1] != 3:
            raise ValueError(f"GraspTargets.points must be (Np, 3), got {np.shape(self.points)}")
        grid = np.shape(self.scores)
        if len(grid) != 4 or grid[0] != n:
            raise ValueError(f"GraspTargets.scores must be (Np={n}, V, A, D), got {grid}")
        if np.shape(self.widths) != grid:
            raise ValueError(f"GraspTargets.widths must match scores {grid}, got {np.shape(self.widths)}")
        if self.collision is not None and np.shape(self.collision) != grid:
            raise ValueError(f"GraspTargets.collision must match scores {grid}, got {np.shape(self.collision)}")
        if np.shape(self.pose) not in ((4, 4), (3, 4)):
            raise ValueError(f"GraspTargets.pose must be (4, 4) or (3, 4), got {np.shape(self.pose)}")


@dataclass
class SeedLabels:
    """Per-seed labels for the chosen views.

    Attributes:
        view_graspness: (B, M, V) normalised view graspness.
        score: (B, M, A, D) score label in [0, 1] (0 = no grasp).
        width: (B, M, A, D) width label [m].
        rotation: (B, M, 3, 3) label rotation of the chosen view (cylinder rotation in training).
    """

    view_graspness: torch.Tensor
    score: torch.Tensor
    width: torch.Tensor
    rotation: torch.Tensor


@dataclass
class GraspLabels:
    """Everything the supervised loss compares against.

    Attributes:
        objectness: (B, Np) int64 in {0, 1} for the points the network scored
            (``NetworkOutput.points``: the reference cloud; in ``pre`` mode the reference
            cloud followed by the aux cloud).
        graspness: (B, Np) float point graspness (used on object points only).
        seeds: per-seed labels (:func:`assign_seed_labels` on the seed stage's seeds and views).
    """

    objectness: torch.Tensor
    graspness: torch.Tensor
    seeds: SeedLabels


@dataclass
class ViewPairs:
    """Cross-view point pairs for the self-supervised loss (from the data pipeline).

    Indices refer to the clouds fed to the network: ``ref`` (B, N, 3) and ``aux`` (B, N', 3).

    Attributes:
        matches: (P, 3) int64 rows [batch, ref_index, aux_index]: the same 3-D location.
        non_matches: (Q, 3) int64 rows [batch, ref_index, aux_index]: same object, different
            best approach directions.
        non_match_angle_rad: (Q,) angle theta between those directions [rad].
    """

    matches: torch.Tensor
    non_matches: torch.Tensor
    non_match_angle_rad: torch.Tensor

    def __post_init__(self) -> None:
        for name in ("matches", "non_matches"):
            shape = tuple(getattr(self, name).shape)
            if len(shape) != 2 or shape[1] != 3:
                raise ValueError(f"ViewPairs.{name} must be (P, 3) [batch, ref, aux], got {shape}")
        if tuple(self.non_match_angle_rad.shape) != (self.non_matches.shape[0],):
            raise ValueError(f"ViewPairs.non_match_angle_rad must be ({self.non_matches.shape[0]},), "
                             f"got {tuple(self.non_match_angle_rad.shape)}")


@dataclass
class LossTerms:
    """The weighted total and each unweighted term (scalar tensors)."""

    total: torch.Tensor
    objectness: torch.Tensor
    graspness: torch.Tensor
    view: torch.Tensor
    score: torch.Tensor
    width: torch.Tensor
    consistency: torch.Tensor
    distinction: torch.Tensor

    def as_floats(self) -> dict[str, float]:
        """Plain floats for logging."""
        return {f.name: float(getattr(self, f.name).detach()) for f in fields(self)}


def _tensor(x: ArrayLike, device: torch.device, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    return torch.as_tensor(x, dtype=dtype, device=device)


def assign_seed_labels(
    seed_xyz: torch.Tensor,
    view_index: torch.Tensor,
    grasps: Sequence[Sequence[GraspTargets]],
    grid: GraspGridConfig,
    view_mu_threshold: float = 0.6,
    score_zero_mu: float | None = None,
) -> SeedLabels:
    """Per-seed labels from per-object grasp labels and poses (GSNet label generation).

    Args:
        seed_xyz: (B, M, 3) seeds in the reference frame [m].
        view_index: (B, M) chosen template view per seed.
        grasps: per batch item, the objects' grasp labels (an empty list: no grasp anywhere).
        grid: V, A, D and the widest valid grasp.
        view_mu_threshold: mu bound of the view-graspness count (GSNet 0.6).
        score_zero_mu: grasps needing at least this friction get score 0, like no grasp, and it is
            u_max of the score label; None = GSNet's (u_max the largest mu of the batch).

    Returns:
        SeedLabels; score labels use u_min (and without ``score_zero_mu`` u_max) over the whole batch.
    """
    if len(grasps) != seed_xyz.shape[0]:
        raise ValueError(f"grasps has {len(grasps)} scenes for a batch of {seed_xyz.shape[0]}")
    device = seed_xyz.device
    B, M, _ = seed_xyz.shape
    V, A, D = grid.num_views, grid.num_angles, grid.num_depths
    views = template_views(V, device)
    rotations = template_rotations(V, device)
    view_graspness = torch.zeros(B, M, V, device=device)
    mu_top = torch.zeros(B, M, A, D, device=device)
    width_top = torch.zeros(B, M, A, D, device=device)
    rotation = rotations[view_index].clone()
    with torch.no_grad():
        for b, objects in enumerate(grasps):
            if not objects:
                continue
            poses = [_tensor(o.pose, device) for o in objects]
            points = [_tensor(o.points, device) @ T[:3, :3].T + T[:3, 3] for o, T in zip(objects, poses)]
            # template view i <- the object view j nearest to it once rotated by the pose
            view_maps = [torch.cdist(views, views @ T[:3, :3].T).argmin(dim=1) for T in poses]
            owner = torch.cat([torch.full((len(p),), i, device=device) for i, p in enumerate(points)])
            local = torch.cat([torch.arange(len(p), device=device) for p in points])
            nearest = torch.cdist(seed_xyz[b].detach(), torch.cat(points)).argmin(dim=1)
            for i, (obj, T, view_map) in enumerate(zip(objects, poses, view_maps)):
                seeds = torch.nonzero(owner[nearest] == i).squeeze(1)
                if len(seeds) == 0:
                    continue
                rows = local[nearest[seeds]]
                mu = _tensor(obj.scores, device)[rows][:, view_map]  # (m, V, A, D)
                if obj.collision is not None:
                    mu = mu.masked_fill(_tensor(obj.collision, device, torch.bool)[rows][:, view_map], 0.0)
                width = _tensor(obj.widths, device)[rows][:, view_map]
                counted = (mu > 0) & (mu <= view_mu_threshold)
                view_graspness[b, seeds] = counted.sum(dim=(-1, -2)).float() / (A * D)
                top = view_index[b, seeds]
                picked = torch.arange(len(seeds), device=device)
                mu_top[b, seeds] = mu[picked, top]
                width_top[b, seeds] = width[picked, top]
                rotation[b, seeds] = T[:3, :3] @ rotations[view_map[top]]
        lo = view_graspness.min(dim=-1, keepdim=True).values
        hi = view_graspness.max(dim=-1, keepdim=True).values
        view_graspness = (view_graspness - lo) / (hi - lo + 1e-5)
        positive = (mu_top > 0) & (width_top <= grid.max_width_m)
        if score_zero_mu is not None:
            positive &= mu_top < score_zero_mu
        score = torch.zeros_like(mu_top)
        if bool(positive.any()):
            u_max = mu_top[positive].max() if score_zero_mu is None else torch.tensor(score_zero_mu, device=device)
            u_min = mu_top[positive].min()
            score[positive] = torch.log(u_max / mu_top[positive]) / (torch.log(u_max / u_min) + 1e-6)
    return SeedLabels(view_graspness=view_graspness, score=score, width=width_top, rotation=rotation)


def consistency_loss(ref_features: torch.Tensor, aux_features: torch.Tensor, matches: torch.Tensor) -> torch.Tensor:
    """L_con: mean squared distance of L2-normalised features over the matches (P, 3).

    The paper writes both contrastive terms on raw features; we normalise them because the
    adaptive margin M = 1 - cos(theta) in [0, 2] is a distance between unit vectors, and raw
    features could satisfy the margin by growing in norm (and L_con by shrinking to 0)."""
    if len(matches) == 0:
        return ref_features.new_zeros(())
    f_ref = F.normalize(ref_features[matches[:, 0], matches[:, 1]], dim=-1)
    f_aux = F.normalize(aux_features[matches[:, 0], matches[:, 2]], dim=-1)
    return ((f_ref - f_aux) ** 2).sum(dim=-1).mean()


def distinction_loss(
    ref_features: torch.Tensor, aux_features: torch.Tensor, non_matches: torch.Tensor, angle_rad: torch.Tensor
) -> torch.Tensor:
    """L_dis: mean of max(0, M - |f_ref - f_aux|)^2 with the adaptive margin M = 1 - cos(theta),
    on L2-normalised features over the non-matches (Q, 3)."""
    if len(non_matches) == 0:
        return ref_features.new_zeros(())
    f_ref = F.normalize(ref_features[non_matches[:, 0], non_matches[:, 1]], dim=-1)
    f_aux = F.normalize(aux_features[non_matches[:, 0], non_matches[:, 2]], dim=-1)
    # the epsilon keeps the gradient finite for identical features
    distance = torch.sqrt(((f_ref - f_aux) ** 2).sum(dim=-1) + 1e-12)
    margin = 1.0 - torch.cos(angle_rad.to(distance.dtype))
    return F.relu(margin - distance).pow(2).mean()


def _regression(pred: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "l2":
        return F.mse_loss(pred, target, reduction="none")
    return F.smooth_l1_loss(pred, target, reduction="none")


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return values[mask].mean() if bool(mask.any()) else values.new_zeros(())


def compute_loss(
    output: NetworkOutput, labels: GraspLabels, config: LossConfig, pairs: ViewPairs | None = None
) -> LossTerms:
    """L = L_sup + lambda_self (L_con + L_dis) (paper Eq. 12; GSNet's supervised terms).

    Args:
        output: the network's output for the batch.
        labels: point labels for ``output.points`` and seed labels for ``output``'s seeds.
        config: weights, switches (spacon, dirdis) and the regression kind.
        pairs: matches / non-matches; needed when spacon or dirdis is on and the weight > 0
            (the network must then have been fed an aux view).

    Raises:
        ValueError: label shapes do not match the output, or pairs without aux features.
    """
    objectness_label = labels.objectness.long()
    if objectness_label.shape != output.objectness.shape[:2] or labels.graspness.shape != output.graspness.shape:
        raise ValueError(f"point labels {tuple(objectness_label.shape)} / {tuple(labels.graspness.shape)} do not "
                         f"match the scored points {tuple(output.graspness.shape)}")
    seeds = labels.seeds
    if seeds.score.shape != output.grasp_score.shape or seeds.view_graspness.shape != output.view_score.shape:
        raise ValueError(f"seed labels {tuple(seeds.score.shape)} / {tuple(seeds.view_graspness.shape)} do not match "
                         f"the predictions {tuple(output.grasp_score.shape)} / {tuple(output.view_score.shape)}")
    kind = config.regression
    objectness = F.cross_entropy(output.objectness.reshape(-1, 2), objectness_label.reshape(-1))
    graspness = _masked_mean(_regression(output.graspness, labels.graspness.float(), kind), objectness_label == 1)
    view = _regression(output.view_score, seeds.view_graspness, kind).mean()
    score = _regression(output.grasp_score, seeds.score, kind).mean()
    width = _masked_mean(_regression(output.grasp_width, 10.0 * seeds.width, kind), seeds.score > 0)
    consistency = objectness.new_zeros(())
    distinction = objectness.new_zeros(())
    if (config.spacon or config.dirdis) and config.self_weight > 0:
        if pairs is None or output.aux_features is None:
            raise ValueError("loss.spacon/dirdis need ViewPairs and a forward pass with an aux view")
        if config.spacon:
            consistency = consistency_loss(output.ref_features, output.aux_features, pairs.matches)
        if config.dirdis:
            distinction = distinction_loss(output.ref_features, output.aux_features, pairs.non_matches,
                                           pairs.non_match_angle_rad)
    total = (
        config.objectness_weight * objectness
        + config.graspness_weight * graspness
        + config.view_weight * view
        + config.score_weight * score
        + config.width_weight * width
        + config.self_weight * (consistency + distinction)
    )
    return LossTerms(total=total, objectness=objectness, graspness=graspness, view=view, score=score, width=width,
                     consistency=consistency, distinction=distinction)
