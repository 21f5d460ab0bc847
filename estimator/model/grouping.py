"""Cylinder grouping around grasp seeds (GSNet CylinderQuery, pure torch) and GSNet's CloudCrop."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from estimator.model.config import CylinderConfig, NeighborSelection
from estimator.model.sampling import gather_points

__all__ = ["CloudCrop", "CylinderGroup", "SharedMLP", "cylinder_group"]

# Elements of the (B, seeds, N) inside-test evaluated at once; bounds the grouping's memory.
_CHUNK_ELEMENTS = 1 << 21
# Seeds x points from which CPU grouping tests blocks of neighbouring seeds only against the points
# near them, and the seeds per block: 64 gave 0.6x the one-pass test's CPU time at 256 x 4096 and
# 0.55x the former (2 reach)^3 grid cells' at 1024 x 15000 (the same groups).
_BLOCKED_MIN_PAIRS = 1 << 18
_SEEDS_PER_BLOCK = 64


@dataclass
class CylinderGroup:
    """K neighbours of each of M seeds.

    Attributes:
        index: (B, M, K) int64 into the grouped cloud; empty slots repeat the first hit (GSNet)
            or are 0 when the cylinder is empty.
        valid: (B, M, K) bool, false for empty slots.
        local: (B, M, K, 3) neighbour coordinates in the gripper frame of the seed,
            q = R^T (p - c) [m] (x approach, y closing, z height).
    """

    index: torch.Tensor
    valid: torch.Tensor
    local: torch.Tensor


def cylinder_group(
    points: torch.Tensor,
    centers: torch.Tensor,
    rotations: torch.Tensor,
    num_neighbors: int,
    cylinder: CylinderConfig,
    selection: NeighborSelection,
    point_mask: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
) -> CylinderGroup:
    """Group the points inside each seed's grasp cylinder.

    A point p is inside seed (c, R) when, with q = R^T (p - c), hmin < q_x < hmax and
    q_y^2 + q_z^2 < radius^2.  Of the points inside, ``num_neighbors`` are kept: a uniform random
    subset (``selection="random"``: the first hits in a random order of the cloud, GSNet's
    CylinderQuery on a shuffled cloud), the nearest to c (``"nearest"``, sorted by distance) or
    the first ones in index order (``"index_order"``).  Every point inside is returned when K is
    at least their number.

    Args:
        points: (B, N, 3) cloud, in the frame of the seeds.
        centers: (B, M, 3) seed positions.
        rotations: (B, M, 3, 3) gripper rotations (columns = gripper axes in that frame).
        num_neighbors: K.
        cylinder: radius and height range [m].
        selection: ``random``, ``nearest`` or ``index_order``.
        point_mask: (B, N) bool, points that may be grouped (all when None).
        generator: RNG of the ``random`` order (None: a generator seeded with 0, so inference
            is deterministic).

    Returns:
        CylinderGroup with (B, M, K) index/valid and (B, M, K, 3) local coordinates.
    """
    B, N, _ = points.shape
    M = centers.shape[1]
    if selection == "random":
        if generator is None:
            generator = torch.Generator(device=points.device).manual_seed(0)
        # one random rank per point: restricted to any cylinder it is a uniform permutation
        order = torch.rand(B, N, device=points.device, dtype=points.dtype, generator=generator)
    else:
        order = torch.arange(N, device=points.device, dtype=points.dtype).expand(B, N)
    # every point inside a seed's cylinder lies within `reach` of the seed
    reach = math.sqrt(cylinder.radius_m**2 + max(cylinder.hmin_m**2, cylinder.hmax_m**2))
    index = torch.zeros(B, M, num_neighbors, dtype=torch.long, device=points.device)
    valid = torch.zeros(B, M, num_neighbors, dtype=torch.bool, device=points.device)
    with torch.no_grad():
        for b in range(B):
            allowed = None if point_mask is None else point_mask[b]
            if points.device.type == "cpu" and M * N >= _BLOCKED_MIN_PAIRS:
                # large CPU problems: seeds in blocks of neighbours (strips along x, cut along y), each
                # block tested only against the points in its seeds' bounding box grown by `reach`;
                # small ones and GPUs test all points in one pass
                c = centers[b]
                strips = torch.argsort(c[:, 0]).tensor_split(max(1, round(math.sqrt(M / _SEEDS_PER_BLOCK))))
                blocks = []
                for strip in strips:
                    for seeds in strip[torch.argsort(c[strip, 1])].split(_SEEDS_PER_BLOCK):
                        lo, hi = c[seeds].min(dim=0).values - reach, c[seeds].max(dim=0).values + reach
                        near = ((points[b] >= lo) & (points[b] <= hi)).all(dim=1)
                        blocks.append((seeds, (near if allowed is None else near & allowed).nonzero().squeeze(1)))
            else:
                all_points = torch.arange(N, device=points.device)
                blocks = [(torch.arange(M, device=points.device),
                           all_points if allowed is None else all_points[allowed])]
            for seeds, cand in blocks:
                index[b, seeds], valid[b, seeds] = _select_in_cylinders(
                    points[b, cand], order[b, cand], centers[b, seeds], rotations[b, seeds], cylinder, selection,
                    cand, num_neighbors)
        # empty slots take the first hit (slot 0, valid whenever the cylinder is not empty)
        index = torch.where(valid, index, index[..., :1] * valid[..., :1])
    local = torch.matmul(gather_points(points, index) - centers.unsqueeze(2), rotations)
    return CylinderGroup(index=index, valid=valid, local=local)


def _select_in_cylinders(
    points: torch.Tensor, order: torch.Tensor, centers: torch.Tensor, rotations: torch.Tensor,
    cylinder: CylinderConfig, selection: NeighborSelection, point_ids: torch.Tensor, K: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The dense inside-test of m seeds against P candidate points of one cloud.

    points (P, 3), order (P,) selection rank, centers (m, 3), rotations (m, 3, 3), point_ids (P,)
    the candidates' indices in the cloud -> (index (m, K) cloud indices of the chosen points,
    valid (m, K)); slots past the hits are invalid with index 0.
    """
    P, m = len(points), len(centers)
    index_out = point_ids.new_zeros(m, K)
    valid_out = torch.zeros(m, K, dtype=torch.bool, device=points.device)
    if P == 0 or m == 0:
        return index_out, valid_out
    k = min(K, P)
    # homogeneous points (4, P): q = [R^T | -R^T c] [p; 1] for every (seed, point) pair is one GEMM,
    # laid out (seeds, 3, P) so that the selection runs along contiguous rows
    points_h = torch.cat([points, points.new_ones(P, 1)], dim=1).T
    step = max(1, _CHUNK_ELEMENTS // P)
    for s in range(0, m, step):
        Rt = rotations[s : s + step].transpose(1, 2)  # (m', 3, 3)
        A = torch.cat([Rt, -(Rt @ centers[s : s + step].unsqueeze(-1))], dim=2).reshape(-1, 4)
        qx, qy, qz = (A @ points_h).view(-1, 3, P).unbind(dim=1)  # each (m', P)
        radial = torch.addcmul(qy * qy, qz, qz)
        inside = (radial < cylinder.radius_m**2) & (qx > cylinder.hmin_m) & (qx < cylinder.hmax_m)
        # |p - c|^2 = |q|^2: rotations keep distances
        key = torch.addcmul(radial, qx, qx) if selection == "nearest" else order.expand_as(inside)
        value, slot = torch.where(inside, key, float("inf")).topk(k, dim=1, largest=False, sorted=True)
        index_out[s : s + step, :k] = point_ids[slot]
        valid_out[s : s + step, :k] = torch.isfinite(value)
    return index_out, valid_out


class SharedMLP(nn.Module):
    """Per-token Linear (no bias) + BatchNorm1d + ReLU layers (pointnet2 SharedMLP with bn=True)."""

    def __init__(self, dims: list[int]) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            nn.ModuleDict({"linear": nn.Linear(a, b, bias=False), "bn": nn.BatchNorm1d(b)})
            for a, b in zip(dims[:-1], dims[1:])
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., dims[0]) -> (..., dims[-1]); batch norm statistics over all leading axes."""
        shape = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for layer in self.layers:
            x = torch.relu(layer["bn"](layer["linear"](x)))
        return x.reshape(*shape, x.shape[-1])


class CloudCrop(nn.Module):
    """GSNet CloudCrop: group ``num_samples`` seeds (index order) in each seed's cylinder,
    concatenate the gripper-frame xyz / radius with the features (3 + C), SharedMLP, max-pool."""

    def __init__(self, feature_dim: int, num_samples: int, mlp_dims: tuple[int, ...], cylinder: CylinderConfig) -> None:
        super().__init__()
        self.num_samples = num_samples
        self.cylinder = cylinder
        self.mlp = SharedMLP([3 + feature_dim, *mlp_dims])

    @property
    def out_dim(self) -> int:
        return self.mlp.layers[-1]["linear"].out_features

    def forward(self, seed_xyz: torch.Tensor, seed_features: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
        """seed_xyz (B, M, 3), seed_features (B, M, C), rotations (B, M, 3, 3) -> (B, M, out_dim)."""
        group = cylinder_group(seed_xyz, seed_xyz, rotations, self.num_samples, self.cylinder, "index_order")
        grouped = torch.cat([group.local / self.cylinder.radius_m, gather_points(seed_features, group.index)], dim=-1)
        return self.mlp(grouped).max(dim=2).values
