"""ResUNet14: GSNet's MinkUNet14D sparse U-Net backbone (ME 0.5.4 layout and key names) and point voxelization.

``ResUNet14().load_state_dict({k[len("backbone."):]: v ...})`` loads the ``backbone.*`` part of a GSNet checkpoint
directly: module and parameter names and shapes follow MinkowskiEngine's (``conv0p1s1.kernel`` [125, 3, 32],
``bn0.bn.weight``, ``block2.0.downsample.0.kernel`` [32, 64], ``final.bias`` [1, 512], ...).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from estimator.model.sparse import (
    BATCH_LIMIT,
    COORD_LIMIT,
    CoordinateManager,
    SparseBatchNorm,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseTensor,
    cat,
    pack_keys,
    relu,
    unpack_keys,
)

INIT_DIM = 32
PLANES = (32, 64, 128, 256, 192, 192, 192, 192)


def voxelize(points: Tensor, voxel_size: float = 0.005) -> tuple[SparseTensor, Tensor]:
    """Quantize a batch of clouds into unique voxels per batch item, like GSNet's ``sparse_quantize``.

    Args:
        points: (B, N, 3) float, metres, each item in its own frame.
        voxel_size: voxel edge in metres; voxel coordinates are ``floor(xyz / voxel_size)``.

    Returns:
        (SparseTensor at stride 1 with all-ones features (M, 3) of ``points``' dtype, coords [b, x, y, z];
        inverse (B * N,) int64: the voxel row of point n of item b is ``inverse[b * N + n]``).
    """
    if points.dim() != 3 or points.shape[2] != 3 or points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"points must have shape (B, N, 3) with B, N >= 1, got {tuple(points.shape)}")
    if not points.is_floating_point():
        raise ValueError(f"points must be floating point metres, got {points.dtype}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
    if points.shape[0] >= BATCH_LIMIT:
        raise ValueError(f"at most {BATCH_LIMIT - 1} clouds per batch, got {points.shape[0]}")
    if not bool(torch.isfinite(points).all()):
        raise ValueError("points contain NaN or infinite values")
    b, n, _ = points.shape
    grid = torch.floor(points.reshape(-1, 3) / voxel_size)
    if bool((grid.abs() >= COORD_LIMIT).any()):
        raise ValueError(f"points beyond {COORD_LIMIT * voxel_size:.1f} m at voxel {voxel_size} m")
    batch = torch.arange(b, device=points.device).repeat_interleave(n)
    keys, inverse = torch.unique(pack_keys(batch, grid.long()), sorted=True, return_inverse=True)
    coords = unpack_keys(keys)
    manager = CoordinateManager(coords, stride=1)
    feats = torch.ones(coords.shape[0], 3, dtype=points.dtype, device=points.device)
    return SparseTensor(manager.coords(1), feats, 1, manager), inverse


class BasicBlock(nn.Module):
    """ME BasicBlock: conv3-BN-ReLU-conv3-BN plus the input (through a 1x1 conv + BN when channels change), ReLU."""

    def __init__(self, in_channels: int, channels: int):
        super().__init__()
        self.conv1 = SparseConv3d(in_channels, channels, kernel_size=3)
        self.norm1 = SparseBatchNorm(channels)
        self.conv2 = SparseConv3d(channels, channels, kernel_size=3)
        self.norm2 = SparseBatchNorm(channels)
        self.downsample = (
            nn.Sequential(SparseConv3d(in_channels, channels, kernel_size=1), SparseBatchNorm(channels))
            if in_channels != channels
            else None
        )

    def forward(self, x: SparseTensor) -> SparseTensor:
        out = self.norm2(self.conv2(relu(self.norm1(self.conv1(x)), inplace=True)))
        residual = x if self.downsample is None else self.downsample(x)
        return out.replace(torch.relu_(out.feats.add_(residual.feats)))  # out is BN's own output: safe in place


class ResUNet14(nn.Module):
    """MinkUNet14D: sparse residual U-Net, 4 strided levels (stride 16 at the bottom), output at stride 1.

    Args:
        in_channels: input feature channels (GSNet: 3, all ones).
        out_channels: output feature channels (GSNet: 512).
        width_multiplier: scales every internal channel count (32, 64, ... 256, 192) for cheaper configs; 1.0 is
            GSNet's network. Names and kernel shapes other than channel counts are unchanged.
        voxel_size: voxel edge in metres used by :meth:`forward_points`.
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 512, width_multiplier: float = 1.0,
                 voxel_size: float = 0.005):
        super().__init__()
        if not width_multiplier > 0:
            raise ValueError(f"width_multiplier must be > 0, got {width_multiplier}")
        if not voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
        self.in_channels, self.out_channels, self.voxel_size = in_channels, out_channels, voxel_size
        init = max(1, round(INIT_DIM * width_multiplier))
        p = [max(1, round(c * width_multiplier)) for c in PLANES]
        self.conv0p1s1 = SparseConv3d(in_channels, init, kernel_size=5)
        self.bn0 = SparseBatchNorm(init)
        self.conv1p1s2 = SparseConv3d(init, init, kernel_size=2, stride=2)
        self.bn1 = SparseBatchNorm(init)
        self.block1 = nn.Sequential(BasicBlock(init, p[0]))
        self.conv2p2s2 = SparseConv3d(p[0], p[0], kernel_size=2, stride=2)
        self.bn2 = SparseBatchNorm(p[0])
        self.block2 = nn.Sequential(BasicBlock(p[0], p[1]))
        self.conv3p4s2 = SparseConv3d(p[1], p[1], kernel_size=2, stride=2)
        self.bn3 = SparseBatchNorm(p[1])
        self.block3 = nn.Sequential(BasicBlock(p[1], p[2]))
        self.conv4p8s2 = SparseConv3d(p[2], p[2], kernel_size=2, stride=2)
        self.bn4 = SparseBatchNorm(p[2])
        self.block4 = nn.Sequential(BasicBlock(p[2], p[3]))
        self.convtr4p16s2 = SparseConvTranspose3d(p[3], p[4])
        self.bntr4 = SparseBatchNorm(p[4])
        self.block5 = nn.Sequential(BasicBlock(p[4] + p[2], p[4]))
        self.convtr5p8s2 = SparseConvTranspose3d(p[4], p[5])
        self.bntr5 = SparseBatchNorm(p[5])
        self.block6 = nn.Sequential(BasicBlock(p[5] + p[1], p[5]))
        self.convtr6p4s2 = SparseConvTranspose3d(p[5], p[6])
        self.bntr6 = SparseBatchNorm(p[6])
        self.block7 = nn.Sequential(BasicBlock(p[6] + p[0], p[6]))
        self.convtr7p2s2 = SparseConvTranspose3d(p[6], p[7])
        self.bntr7 = SparseBatchNorm(p[7])
        self.block8 = nn.Sequential(BasicBlock(p[7] + init, p[7]))
        self.final = SparseConv3d(p[7], out_channels, kernel_size=1, bias=True)
        self._init_weights()

    def _init_weights(self) -> None:
        # Like ME's MinkUNetBase: Kaiming-normal (fan_out, ReLU) for the convolutions, BN weight 1 and bias 0.
        for m in self.modules():
            if isinstance(m, SparseConv3d):
                fan_out = m.kernel_size**3 * m.out_channels
                nn.init.normal_(m.kernel, 0.0, (2.0 / fan_out) ** 0.5)
            elif isinstance(m, SparseBatchNorm):
                nn.init.ones_(m.bn.weight)
                nn.init.zeros_(m.bn.bias)

    def forward(self, x: SparseTensor) -> SparseTensor:
        """x: stride-1 SparseTensor with ``in_channels`` features -> (M, out_channels) on the same coordinates."""
        if x.stride != 1:
            raise ValueError(f"ResUNet14 expects a stride-1 input, got stride {x.stride}")
        out_p1 = relu(self.bn0(self.conv0p1s1(x)), inplace=True)
        out_b1p2 = self.block1(relu(self.bn1(self.conv1p1s2(out_p1)), inplace=True))
        out_b2p4 = self.block2(relu(self.bn2(self.conv2p2s2(out_b1p2)), inplace=True))
        out_b3p8 = self.block3(relu(self.bn3(self.conv3p4s2(out_b2p4)), inplace=True))
        out = self.block4(relu(self.bn4(self.conv4p8s2(out_b3p8)), inplace=True))
        out = self.block5(cat(relu(self.bntr4(self.convtr4p16s2(out)), inplace=True), out_b3p8))
        out = self.block6(cat(relu(self.bntr5(self.convtr5p8s2(out)), inplace=True), out_b2p4))
        out = self.block7(cat(relu(self.bntr6(self.convtr6p4s2(out)), inplace=True), out_b1p2))
        out = self.block8(cat(relu(self.bntr7(self.convtr7p2s2(out)), inplace=True), out_p1))
        return self.final(out)

    def forward_points(self, points: Tensor) -> Tensor:
        """Per-point features: points (B, N, 3) metres -> (B, N, out_channels), each point gets its voxel's feature.

        Voxel input features are all ones (``in_channels`` of them), as in GSNet. The B clouds are voxelized
        separately (each keeps its own frame) but share one forward pass, so batch-norm statistics in training mode
        are taken over all of them.
        """
        x, inverse = voxelize(points, self.voxel_size)
        x = x.replace(x.feats.new_ones(x.feats.shape[0], self.in_channels, dtype=self.final.kernel.dtype))
        feats = self(x).feats
        return feats.index_select(0, inverse).view(points.shape[0], points.shape[1], -1)
