"""Similarity-based alignment of the reference and auxiliary groups (paper Eq. 4)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = ["AlignedGroup", "similarity_align"]


@dataclass
class AlignedGroup:
    """K overlap tokens per seed: each reference neighbour averaged with its best aux match.

    Attributes:
        local: (B, M, K, 3) averaged gripper-frame coordinates [m].
        features: (B, M, K, C') averaged values: the point features, or the values passed for them.
        valid: (B, M, K) bool: both slots are valid and the pair passed the overlap gate
            (within the distance bound and, when asked, a mutual best match).
        match: (B, M, K) int64, the aux slot matched to each reference slot.
    """

    local: torch.Tensor
    features: torch.Tensor
    valid: torch.Tensor
    match: torch.Tensor


def similarity_align(
    ref_local: torch.Tensor,
    ref_features: torch.Tensor,
    ref_valid: torch.Tensor,
    aux_local: torch.Tensor,
    aux_features: torch.Tensor,
    aux_valid: torch.Tensor,
    lambda_feat: float,
    length_scale_m: float,
    max_distance_m: float = float("inf"),
    mutual: bool = False,
    ref_values: torch.Tensor | None = None,
    aux_values: torch.Tensor | None = None,
) -> AlignedGroup:
    """Match every reference neighbour i to the aux neighbour j maximising

        S_ij = -|p_i - p_j|^2 / length_scale^2 + lambda_feat <f_i / |f_i|, f_j / |f_j|>

    among the valid aux slots, and average the matched pairs' coordinates and features.
    Coordinates are divided by ``length_scale_m`` (the cylinder radius) so that both terms are
    O(1).  The argmax is not differentiated; gradients reach both views through the average.
    A match is an overlap only when its points lie within ``max_distance_m`` and, with
    ``mutual``, the aux slot's own best reference match is i; the other slots are masked, so
    views that do not overlap inside a cylinder give no overlap tokens.

    Args:
        ref_local, aux_local: (B, M, K, 3) gripper-frame coordinates [m].
        ref_features, aux_features: (B, M, K, C) point features.
        ref_valid, aux_valid: (B, M, K) bool slot masks.
        lambda_feat: weight of the feature term.
        length_scale_m: coordinate scale [m].
        max_distance_m: largest distance of an overlap pair [m].
        mutual: keep mutual best matches only.
        ref_values, aux_values: (B, M, K, C') what is averaged in place of the features (both or
            neither).  The average is affine, so the features' token projections give the projection
            of the averaged features at a fraction of the cost (C' = token width < C).
    """
    with torch.no_grad():
        d2 = torch.cdist(ref_local / length_scale_m, aux_local / length_scale_m) ** 2  # (B, M, K, K)
        cos = F.normalize(ref_features, dim=-1) @ F.normalize(aux_features, dim=-1).transpose(-1, -2)
        pair_ok = ref_valid.unsqueeze(-1) & aux_valid.unsqueeze(-2)
        score = (lambda_feat * cos - d2).masked_fill(~pair_ok, float("-inf"))
        match = score.argmax(dim=-1)
        best = torch.gather(score, 3, match.unsqueeze(-1)).squeeze(-1)
        near = torch.gather(d2, 3, match.unsqueeze(-1)).squeeze(-1) <= (max_distance_m / length_scale_m) ** 2
        valid = ref_valid & torch.isfinite(best) & near
        if mutual:
            back = score.argmax(dim=-2)  # (B, M, K): each aux slot's best reference slot
            slot = torch.arange(ref_local.shape[2], device=match.device)
            valid &= torch.gather(back, 2, match) == slot
    if (ref_values is None) != (aux_values is None):
        raise ValueError("pass both ref_values and aux_values or neither")
    if ref_values is None:
        ref_values, aux_values = ref_features, aux_features
    aux_v = torch.gather(aux_values, 2, match.unsqueeze(-1).expand_as(ref_values))
    aux_p = torch.gather(aux_local, 2, match.unsqueeze(-1).expand_as(ref_local))
    return AlignedGroup(
        local=0.5 * (ref_local + aux_p),
        features=0.5 * (ref_values + aux_v),
        valid=valid,
        match=match,
    )
