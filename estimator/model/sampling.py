"""Farthest point sampling of grasp seeds among the graspable points (pure torch, any device)."""

from __future__ import annotations

import torch

__all__ = ["farthest_point_sample", "gather_points"]


def farthest_point_sample(xyz: torch.Tensor, mask: torch.Tensor, num_samples: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pick ``num_samples`` points per batch item by FPS among the points where ``mask`` is true.

    The first pick is the first candidate in index order (as the CUDA FPS of pointnet2), each
    next pick the candidate farthest from those picked.  An item with c < num_samples
    candidates gets its c distinct picks repeated cyclically; one with no candidate gets
    index 0 everywhere.

    Args:
        xyz: (B, N, 3) points.
        mask: (B, N) bool candidates.
        num_samples: M.

    Returns:
        index (B, M) int64 into N, and valid (B, M) bool: true for the distinct picks, false for
        the padding.
    """
    if xyz.dim() != 3 or xyz.shape[-1] != 3 or mask.shape != xyz.shape[:2]:
        raise ValueError(f"need xyz (B, N, 3) and mask (B, N), got {tuple(xyz.shape)} and {tuple(mask.shape)}")
    B, N, _ = xyz.shape
    # one (B, N) tensor per axis: the loop runs many tiny ops, and (B, N) tensors stay below
    # torch's intra-op parallel grain far more often than (B, N, 3), which avoids a thread
    # hand-off per op (40x slower on a loaded 2-core CPU)
    x, y, z = (c.contiguous() for c in xyz.detach().unbind(dim=-1))
    count = mask.sum(dim=1)
    rows = torch.arange(B, device=xyz.device)
    # picked and non-candidate points sit at -1, below every real distance
    dist = torch.full((B, N), -1.0, dtype=xyz.dtype, device=xyz.device).masked_fill(mask, float("inf"))
    current = mask.to(torch.int8).argmax(dim=1)
    index = torch.empty(B, num_samples, dtype=torch.long, device=xyz.device)
    for i in range(min(num_samples, N)):
        index[:, i] = current
        dist[rows, current] = -1.0
        d = (x - x[rows, current, None]) ** 2 + (y - y[rows, current, None]) ** 2 + (z - z[rows, current, None]) ** 2
        torch.minimum(dist, d, out=dist)
        current = dist.argmax(dim=1)
    slot = torch.arange(num_samples, device=xyz.device).unsqueeze(0)
    valid = slot < count.unsqueeze(1)
    if num_samples > N or not bool(valid.all()):
        # repeat the distinct picks cyclically (slot i -> pick i mod c); no candidate -> index 0
        source = torch.remainder(slot.expand(B, -1), count.clamp(min=1).unsqueeze(1))
        picks = index[:, : min(num_samples, N)]
        index = torch.where(count.unsqueeze(1) > 0, torch.gather(picks, 1, source), torch.zeros_like(source))
    return index, valid


def gather_points(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values (B, N, ...) gathered at index (B, ...) over N -> (B, ..., *values.shape[2:])."""
    B = values.shape[0]
    flat = index.reshape(B, -1)
    out = values[torch.arange(B, device=values.device).unsqueeze(1), flat]
    return out.reshape(*index.shape, *values.shape[2:])
