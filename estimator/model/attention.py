"""Token embedding and fusion of grouped tokens into the seed feature.

* :func:`cylindrical_coordinates` / :class:`PositionalEmbedding`: paper Eq. 5-6,
  f_hat = f + Emb_pos(p'), with p' = (theta, r, d) (``cylreg``) or the Cartesian xyz.
* :class:`AlternatingAttention`: L rounds of local self-attention inside each group
  (overlap / ref / aux, shared weights, the groups told apart by a learned embedding) and
  seed cross-attention over the tokens of every group (paper Eq. 8, after VGGT's
  frame/global alternation).
* :class:`PooledFusion`: the ``altatt: false`` ablation, masked max-pooling of all tokens.

Token tensors are (B, M, G, K, D) with a (B, M, G, K) bool mask; seeds are (B, M, D).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["AlternatingAttention", "PooledFusion", "PositionalEmbedding", "cylindrical_coordinates"]

# Tokens attended at once by AlternatingAttention (256 seeds x 3 groups x 8 neighbours).
_TOKENS_PER_CHUNK = 6144


def cylindrical_coordinates(local: torch.Tensor, radius_m: float) -> torch.Tensor:
    """Gripper-frame (x, y, z) [m] (..., 3) -> (theta / pi, r / radius, d / radius) (..., 3),
    with theta = atan2(z, y), r = sqrt(y^2 + z^2), d = x: in-plane angle, half-width, depth."""
    x, y, z = local.unbind(dim=-1)
    theta = torch.atan2(z, y)
    r = torch.sqrt(y * y + z * z)
    return torch.stack([theta / math.pi, r / radius_m, x / radius_m], dim=-1)


class PositionalEmbedding(nn.Module):
    """Two-layer MLP on the (cylindrical or Cartesian, normalised) coordinates -> token_dim."""

    def __init__(self, token_dim: int, hidden_dim: int, radius_m: float, cylindrical: bool) -> None:
        super().__init__()
        self.radius_m = radius_m
        self.cylindrical = cylindrical
        self.mlp = nn.Sequential(nn.Linear(3, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, token_dim))

    def forward(self, local: torch.Tensor) -> torch.Tensor:
        """local (..., 3) gripper-frame coordinates [m] -> (..., token_dim)."""
        coords = cylindrical_coordinates(local, self.radius_m) if self.cylindrical else local / self.radius_m
        return self.mlp(coords)


class _AttentionBlock(nn.Module):
    """Pre-norm multi-head attention of queries over keys/values, then a feed-forward, both residual."""

    def __init__(self, dim: int, num_heads: int, ffn_ratio: float) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.norm_q = nn.LayerNorm(dim)
        self.norm_kv = nn.LayerNorm(dim)
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)
        hidden = max(1, int(round(dim * ffn_ratio)))
        self.norm_ffn = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor, context: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x (S, Q, D) attends to context (S, T, D) where mask (S, T) is true -> (S, Q, D).

        A row whose mask is all false attends to everything (its output is then ignored by
        the caller's masks); that keeps softmax finite.
        """
        S, Q, D = x.shape
        h = self.num_heads
        mask = mask | ~mask.any(dim=-1, keepdim=True)
        q = self.q(self.norm_q(x)).view(S, Q, h, D // h).transpose(1, 2)
        k, v = self.kv(self.norm_kv(context)).view(S, -1, 2, h, D // h).permute(2, 0, 3, 1, 4)
        att = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None, None, :])
        x = x + self.out(att.transpose(1, 2).reshape(S, Q, D))
        return x + self.ffn(self.norm_ffn(x))


class AlternatingAttention(nn.Module):
    """L rounds of (self-attention within each group, seed cross-attention over all groups)."""

    def __init__(self, dim: int, num_heads: int, num_rounds: int, num_groups: int, ffn_ratio: float) -> None:
        super().__init__()
        self.group_embedding = nn.Parameter(torch.zeros(num_groups, dim))
        nn.init.normal_(self.group_embedding, std=0.02)
        self.self_blocks = nn.ModuleList(_AttentionBlock(dim, num_heads, ffn_ratio) for _ in range(num_rounds))
        self.cross_blocks = nn.ModuleList(_AttentionBlock(dim, num_heads, ffn_ratio) for _ in range(num_rounds))

    def forward(self, seed: torch.Tensor, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """seed (B, M, D), tokens (B, M, G, K, D), mask (B, M, G, K) -> fused seed (B, M, D)."""
        B, M, G, K, D = tokens.shape
        seeds = seed.reshape(B * M, D)
        t_all = tokens.reshape(B * M, G, K, D)
        m_all = mask.reshape(B * M, G, K)
        # seeds are independent (no statistic crosses them): chunks of them bound the activations'
        # peak memory without changing the result
        step = max(1, _TOKENS_PER_CHUNK // (G * K))
        out = []
        for i in range(0, B * M, step):
            n = len(seeds[i : i + step])
            t = (t_all[i : i + step] + self.group_embedding[:, None, :]).reshape(n * G, K, D)
            local_mask = m_all[i : i + step].reshape(n * G, K)
            s = seeds[i : i + step, None]
            seed_mask = m_all[i : i + step].reshape(n, G * K)
            for self_block, cross_block in zip(self.self_blocks, self.cross_blocks):
                t = self_block(t, t, local_mask)
                s = cross_block(s, t.reshape(n, G * K, D), seed_mask)
            out.append(s)
        return torch.cat(out).reshape(B, M, D)


class PooledFusion(nn.Module):
    """Seed + MLP(masked max-pool of all grouped tokens) (the ``altatt: false`` ablation)."""

    def __init__(self, dim: int, ffn_ratio: float) -> None:
        super().__init__()
        hidden = max(1, int(round(dim * ffn_ratio)))
        self.mlp = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, seed: torch.Tensor, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """seed (B, M, D), tokens (B, M, G, K, D), mask (B, M, G, K) -> (B, M, D)."""
        B, M, G, K, D = tokens.shape
        # every seed has a valid token: its reference group contains the seed point itself
        t = tokens.reshape(B, M, G * K, D).masked_fill(~mask.reshape(B, M, G * K, 1), float("-inf"))
        return seed + self.mlp(t.max(dim=2).values)
