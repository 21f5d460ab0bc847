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
        order = torch.rand(B, N, 1, device=points.device, dtype=points.dtype, generator=generator).view(B, 1, N)
    else:
        order = torch.arange(N, device=points.device, dtype=points.dtype).view(1, 1, N)
    indices, valids = [], []
    with torch.no_grad():
        # homogeneous points (B, 4, N): q = [R^T | -R^T c] [p; 1] for every (seed, point) pair is one GEMM,
        # laid out (B, seeds, 3, N) so that the selection below runs along contiguous rows of N
        points_h = torch.cat([points, points.new_ones(B, N, 1)], dim=2).transpose(1, 2)
        for s in range(0, M, step):
            Rt = rotations[:, s : s + step].transpose(2, 3)  # (B, m, 3, 3)
            m = Rt.shape[1]
            A = torch.cat([Rt, -(Rt @ centers[:, s : s + step].unsqueeze(-1))], dim=3).reshape(B, 3 * m, 4)
            qx, qy, qz = torch.bmm(A, points_h).view(B, m, 3, N).unbind(dim=2)  # each (B, m, N)
            radial = torch.addcmul(qy * qy, qz, qz)
            inside = (radial < cylinder.radius_m**2) & (qx > cylinder.hmin_m) & (qx < cylinder.hmax_m)
            if point_mask is not None:
                inside &= point_mask.unsqueeze(1)
            # |p - c|^2 = |q|^2: rotations keep distances
            key = torch.addcmul(radial, qx, qx) if selection == "nearest" else order
            value, index = torch.where(inside, key, float("inf")).topk(k, dim=2, largest=False, sorted=True)
            indices.append(index)
            valids.append(torch.isfinite(value))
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
