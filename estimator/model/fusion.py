"""Cross-view-aligned cylinder integration (paper Sec. 3.2.3): grouping in both views,
similarity alignment, coordinate embedding and alternating attention into each seed."""

from __future__ import annotations

import torch
from torch import nn

from estimator.model.alignment import similarity_align
from estimator.model.attention import AlternatingAttention, PooledFusion, PositionalEmbedding
from estimator.model.config import CrossViewConfig, CylinderConfig
from estimator.model.grouping import cylinder_group
from estimator.model.sampling import gather_points

__all__ = ["CrossViewFusion"]


class CrossViewFusion(nn.Module):
    """Fuse the K-neighbour groups of the reference view, the aux view (moved into the
    reference frame) and their overlap into each seed feature.

    Groups, in token order: overlap (``simali`` with ``aux_view``), reference, aux
    (``aux_view``).  Tokens are ``Linear(C -> D)(f) + Emb_pos(p')``, the seed token
    ``Linear(C -> D)(f_s)``; the output is the fused seed feature (B, M, D).
    """

    def __init__(self, feature_dim: int, config: CrossViewConfig, cylinder: CylinderConfig) -> None:
        super().__init__()
        self.config = config
        self.cylinder = cylinder
        self.use_overlap = config.simali and config.aux_view
        num_groups = 1 + int(config.aux_view) + int(self.use_overlap)
        D = config.token_dim
        self.token_proj = nn.Linear(feature_dim, D)
        self.seed_proj = nn.Linear(feature_dim, D)
        self.pos_embed = PositionalEmbedding(D, config.pos_hidden_dim, cylinder.radius_m, config.cylreg)
        if config.altatt:
            self.mixer = AlternatingAttention(D, config.num_heads, config.num_rounds, num_groups, config.ffn_ratio)
        else:
            self.mixer = PooledFusion(D, config.ffn_ratio)

    @property
    def out_dim(self) -> int:
        return self.config.token_dim

    def _group(
        self, xyz: torch.Tensor, features: torch.Tensor, seed_xyz: torch.Tensor, rotations: torch.Tensor,
        generator: torch.Generator | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(local (B, M, K, 3), features (B, M, K, C), valid (B, M, K)) of one view's cylinder groups."""
        group = cylinder_group(xyz, seed_xyz, rotations, self.config.num_neighbors, self.cylinder,
                               self.config.selection, generator=generator)
        return group.local, gather_points(features, group.index), group.valid

    def forward(
        self,
        seed_xyz: torch.Tensor,
        seed_features: torch.Tensor,
        rotations: torch.Tensor,
        ref_xyz: torch.Tensor,
        ref_features: torch.Tensor,
        aux_xyz: torch.Tensor | None = None,
        aux_features: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Fuse the views into the seeds.

        Args:
            seed_xyz: (B, M, 3) seeds in the reference frame [m].
            seed_features: (B, M, C).
            rotations: (B, M, 3, 3) gripper rotations of the seeds' cylinders.
            ref_xyz, ref_features: (B, N, 3), (B, N, C) reference cloud.
            aux_xyz, aux_features: (B, N', 3) aux cloud *in the reference frame* and its
                (B, N', C) features; None when no aux view is available (its groups are then
                empty and masked).
            generator: RNG of the ``random`` neighbour selection (None: fixed seed).

        Returns:
            (B, M, token_dim) fused seed features.
        """
        # (local, tokens, valid) per group; features go to the token width as soon as they are grouped, so no
        # (B, M, K, C) tensor is held past its projection (C = 512 at the paper's size)
        ref_local, ref_feats, ref_valid = self._group(ref_xyz, ref_features, seed_xyz, rotations, generator)
        ref = (ref_local, self.token_proj(ref_feats), ref_valid)
        groups = [ref]
        if self.config.aux_view:
            if aux_xyz is None:  # no aux view: empty, masked aux and overlap groups
                aux = ovl = (torch.zeros_like(ref[0]), torch.zeros_like(ref[1]), torch.zeros_like(ref[2]))
            else:
                aux_local, aux_feats, aux_valid = self._group(aux_xyz, aux_features, seed_xyz, rotations, generator)
                aux = (aux_local, self.token_proj(aux_feats), aux_valid)
                if self.use_overlap:
                    # matched on the features; the projection is affine, so an overlap token's projection
                    # is the average of its pair's projections
                    aligned = similarity_align(ref_local, ref_feats, ref_valid, aux_local, aux_feats, aux_valid,
                                               self.config.lambda_feat, self.cylinder.radius_m,
                                               self.config.overlap_max_distance_m, self.config.overlap_mutual,
                                               ref_values=ref[1], aux_values=aux[1])
                    ovl = (aligned.local, aligned.features, aligned.valid)
            groups = ([ovl] if self.use_overlap else []) + [ref, aux]
        tokens = torch.stack([proj + self.pos_embed(local) for local, proj, _ in groups], dim=2)
        mask = torch.stack([valid for _, _, valid in groups], dim=2)  # (B, M, G, K)
        return self.mixer(self.seed_proj(seed_features), tokens, mask)
