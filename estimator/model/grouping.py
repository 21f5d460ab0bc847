"""Cylinder grouping around grasp seeds (GSNet CylinderQuery, pure torch) and GSNet's CloudCrop."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from estimator.model.config import CylinderConfig, NeighborSelection
from estimator.model.sampling import gather_points

__all__ = ["CloudCrop", "CylinderGroup", "SharedMLP", "cylinder_group"]

# Elements of the (B, seeds, N) inside-test evaluated at once; bounds the grouping's memory.
_CHUNK_ELEMENTS = 1 << 21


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
    k = min(num_neighbors, N)
    step = max(1, _CHUNK_ELEMENTS // max(1, B * N))
    if selection == "random":
        if generator is None:
            generator = torch.Generator(device=points.device).manual_seed(0)
        # one random rank per point: restricted to any cylinder it is a uniform permutation
        order = torch.rand(B, N, 1, device=points.device, dtype=points.dtype, generator=generator)
    else:
        order = torch.arange(N, device=points.device, dtype=points.dtype).view(1, N, 1)
    indices, valids = [], []
    with torch.no_grad():
        for s in range(0, M, step):
            R = rotations[:, s : s + step]  # (B, m, 3, 3)
            m = R.shape[1]
            # q = R^T (p - c) for every (point, seed) pair as one GEMM: p^T [R_1 | ... | R_m] - c^T R
            pq = torch.bmm(points, R.permute(0, 2, 1, 3).reshape(B, 3, 3 * m)).view(B, N, m, 3)
            q = pq - torch.matmul(centers[:, s : s + step].unsqueeze(2), R).view(B, 1, m, 3)
            radial = q[..., 1] ** 2 + q[..., 2] ** 2
            inside = (q[..., 0] > cylinder.hmin_m) & (q[..., 0] < cylinder.hmax_m) & (radial < cylinder.radius_m**2)
            if point_mask is not None:
                inside &= point_mask.unsqueeze(2)
            # |p - c|^2 = |q|^2: rotations keep distances
            key = radial + q[..., 0] ** 2 if selection == "nearest" else order.expand_as(inside)
            value, index = key.masked_fill(~inside, float("inf")).topk(k, dim=1, largest=False, sorted=True)
            indices.append(index.transpose(1, 2))
            valids.append(torch.isfinite(value).transpose(1, 2))
        index = torch.cat(indices, dim=1)
        valid = torch.cat(valids, dim=1)
        if k < num_neighbors:
            pad = num_neighbors - k
            index = torch.cat([index, index.new_zeros(B, M, pad)], dim=2)
            valid = torch.cat([valid, valid.new_zeros(B, M, pad)], dim=2)
        # empty slots take the first hit (slot 0, valid whenever the cylinder is not empty)
        index = torch.where(valid, index, index[..., :1] * valid[..., :1])
    local = torch.matmul(gather_points(points, index) - centers.unsqueeze(2), rotations)
    return CylinderGroup(index=index, valid=valid, local=local)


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
