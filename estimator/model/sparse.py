"""Sparse 3-D convolution in plain PyTorch, following MinkowskiEngine (ME) 0.5.4 conventions.

A :class:`SparseTensor` holds the active voxels of a batch: ``coords`` (M, 4) int64 = [batch, x, y, z] and
``feats`` (M, C). As in ME, coordinates stay in units of the finest voxel at every tensor stride s (each spatial
coordinate is a multiple of s). All tensors derived from one input share a :class:`CoordinateManager`, which builds
each stride's coordinates and each kernel map once and hands them to every layer that asks.

Convolutions are gather-GEMM-scatter: for each kernel offset, gather the input rows that have an output partner,
multiply by that offset's weight and add the product into the output rows. Weights are ``[kernel_volume, in, out]``
in ME's offset order: ``k = ix + K*iy + K**2*iz`` (x fastest), offset ``(i - K//2) * s`` per axis for odd K and
``i * s`` for K = 2, and the output at p reads the input at ``p + offset(k)`` (cross-correlation, like torch).
A kernel of size 1 is a plain linear map with weight ``[in, out]``. Everything is device-agnostic torch code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

FIELD_BITS = 17  # bits per spatial axis in a packed coordinate key
BATCH_LIMIT = 1 << (63 - 3 * FIELD_BITS)  # batch indices must lie in [0, BATCH_LIMIT)
COORD_LIMIT = 1 << (FIELD_BITS - 2)  # |grid coordinate| must stay below this; the rest is headroom for offsets
_HALF = 1 << (FIELD_BITS - 1)
_MASK = (1 << FIELD_BITS) - 1
_GROUP_FLOATS = 1 << 20  # gathered rows + products per gather-GEMM-scatter group (4 MB of float32)
_QUERY_BUDGET = 1 << 23  # neighbour candidates per chunk of query voxels (bounds memory for large clouds)


def pack_keys(batch: Tensor, grid: Tensor) -> Tensor:
    """Pack batch (M,) and grid coordinates (M, 3) int64 into sortable int64 keys (M,).

    Fields are biased to be non-negative, so adding ``_offset_key(d)`` to a key gives the key of ``grid + d``.
    """
    g = grid + _HALF
    return (((batch << FIELD_BITS | g[:, 0]) << FIELD_BITS | g[:, 1]) << FIELD_BITS) | g[:, 2]


def unpack_keys(keys: Tensor) -> Tensor:
    """Inverse of :func:`pack_keys`: keys (M,) -> [batch, x, y, z] (M, 4) int64 grid coordinates."""
    z = (keys & _MASK) - _HALF
    y = ((keys >> FIELD_BITS) & _MASK) - _HALF
    x = ((keys >> (2 * FIELD_BITS)) & _MASK) - _HALF
    return torch.stack([keys >> (3 * FIELD_BITS), x, y, z], dim=1)


def _offset_key(dx: int, dy: int, dz: int) -> int:
    return (dx << (2 * FIELD_BITS)) + (dy << FIELD_BITS) + dz


def _floor_div(a: Tensor, b: int) -> Tensor:
    return torch.div(a, b, rounding_mode="floor")


@dataclass(frozen=True, eq=False)
class KernelMap:
    """Row pairs (input row, output row) of one convolution, grouped by kernel offset.

    Offset k owns ``in_idx[s:e]``/``out_idx[s:e]`` with s, e = ``sum(counts[:k])``, ``sum(counts[:k+1])``; the output
    row reads the input row through weight k. ``identity`` is the kernel offset (if any) whose pairs are (i, i) for
    every row; they are left out of the index arrays and applied as one dense matmul. ``out_once``/``in_once`` say
    that every output/input row occurs exactly once over all pairs, so a scatter there is a plain copy.
    """

    in_idx: Tensor
    out_idx: Tensor
    counts: tuple[int, ...]
    num_in: int
    num_out: int
    identity: int | None = None
    in_once: bool = False
    out_once: bool = False

    @property
    def num_pairs(self) -> int:
        """Number of (input, output) pairs, identity pairs included (each costs one row GEMM)."""
        return int(self.in_idx.numel()) + (self.num_out if self.identity is not None else 0)

    def transposed(self) -> KernelMap:
        """The same pairs read in the other direction (output rows become input rows)."""
        return KernelMap(self.out_idx, self.in_idx, self.counts, self.num_out, self.num_in, self.identity,
                         in_once=self.out_once, out_once=self.in_once)


@dataclass(eq=False)
class _Level:
    """Active voxels at one tensor stride: coords (M, 4) and their packed grid keys, sorted, with the sorting order."""

    coords: Tensor
    keys: Tensor
    order: Tensor | None  # row of keys[j] is order[j]; None when coords are already in key order

    def rows(self, sorted_positions: Tensor) -> Tensor:
        return sorted_positions if self.order is None else self.order[sorted_positions]


class CoordinateManager:
    """Coordinates per tensor stride and kernel maps for one batch of sparse inputs, each computed once.

    Args:
        coords: (M, 4) integer [batch, x, y, z] at tensor ``stride`` (finest-voxel units, multiples of ``stride``),
            without duplicates. Coarser strides are derived from it by ``floor(coord / (2 s)) * 2 s``.
        stride: tensor stride of ``coords``.
    """

    def __init__(self, coords: Tensor, stride: int = 1):
        if coords.dim() != 2 or coords.shape[1] != 4:
            raise ValueError(f"coords must have shape (M, 4) = [batch, x, y, z], got {tuple(coords.shape)}")
        if coords.dtype not in (torch.int32, torch.int64):
            raise ValueError(f"coords must be int32 or int64, got {coords.dtype}")
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if coords.shape[0] == 0:
            raise ValueError("coords must hold at least one voxel")
        coords = coords.long()
        grid = coords[:, 1:]
        if bool((grid % stride != 0).any()):
            raise ValueError(f"coords at tensor stride {stride} must be multiples of {stride}")
        grid = _floor_div(grid, stride)
        if bool((grid.abs() >= COORD_LIMIT).any()):
            raise ValueError(f"grid coordinates must satisfy |coord / stride| < {COORD_LIMIT}")
        if bool(((coords[:, 0] < 0) | (coords[:, 0] >= BATCH_LIMIT)).any()):
            raise ValueError(f"batch indices must lie in [0, {BATCH_LIMIT})")
        keys = pack_keys(coords[:, 0], grid)
        order = None
        if keys.numel() > 1 and not bool((keys[1:] > keys[:-1]).all()):
            keys, order = torch.sort(keys)
            if bool((keys[1:] == keys[:-1]).any()):
                raise ValueError("coords contain duplicate voxels")
        self.base_stride = stride
        self._levels: dict[int, _Level] = {stride: _Level(coords, keys, order)}
        self._downsample: dict[int, KernelMap] = {}
        self._submanifold: dict[tuple[int, int], KernelMap] = {}

    def coords(self, stride: int) -> Tensor:
        """Active coordinates (M_s, 4) at tensor ``stride`` (base stride times a power of two), built on demand."""
        return self._level(stride).coords

    def _level(self, stride: int) -> _Level:
        if stride not in self._levels:
            if stride <= self.base_stride or stride % (2 * self.base_stride) != 0:
                raise ValueError(f"tensor stride {stride} is not reachable from base stride {self.base_stride}")
            self.downsample_map(stride // 2)
        return self._levels[stride]

    def downsample_map(self, stride: int) -> KernelMap:
        """Map of the kernel-2 stride-2 convolution from ``stride`` to ``2 * stride`` (each input row once)."""
        if stride not in self._downsample:
            fine = self._level(stride)
            coarse_stride = 2 * stride
            grid = _floor_div(fine.coords[:, 1:], stride)
            coarse_grid = _floor_div(grid, 2)
            ukeys, parent = torch.unique(pack_keys(fine.coords[:, 0], coarse_grid), sorted=True, return_inverse=True)
            coarse = unpack_keys(ukeys)
            coarse[:, 1:] *= coarse_stride
            self._levels[coarse_stride] = _Level(coarse, ukeys, None)
            bits = grid - 2 * coarse_grid  # which corner of its 2x2x2 cell each fine voxel sits in: input = out + bit*s
            k = bits[:, 0] + 2 * bits[:, 1] + 4 * bits[:, 2]
            order = torch.argsort(k, stable=True)
            counts = tuple(int(c) for c in torch.bincount(k, minlength=8).tolist())
            self._downsample[stride] = KernelMap(order, parent[order], counts, fine.coords.shape[0],
                                                 coarse.shape[0], in_once=True)
        return self._downsample[stride]

    def upsample_map(self, stride: int) -> KernelMap:
        """Map of the kernel-2 stride-2 transposed convolution from ``stride`` onto the existing ``stride // 2``."""
        if stride % 2 != 0 or stride // 2 not in self._levels:
            raise ValueError(f"no finer coordinates at stride {stride // 2} to upsample stride {stride} onto")
        return self.downsample_map(stride // 2).transposed()

    def submanifold_map(self, stride: int, kernel_size: int) -> KernelMap:
        """Map of a stride-1 convolution with odd ``kernel_size`` whose outputs are the inputs' coordinates."""
        if kernel_size % 2 != 1:
            raise ValueError(f"submanifold kernels must have odd size, got {kernel_size}")
        key = (stride, kernel_size)
        if key not in self._submanifold:
            larger = [size for s, size in self._submanifold if s == stride and size > kernel_size]
            self._submanifold[key] = (_crop(self._submanifold[(stride, min(larger))], kernel_size) if larger
                                      else self._build_submanifold(self._level(stride), kernel_size))
        return self._submanifold[key]

    def _build_submanifold(self, level: _Level, kernel_size: int) -> KernelMap:
        # Offsets k and volume-1-k are mirror images: the pairs of one are the pairs of the other read backwards,
        # so only one of each mirror pair is searched (see _half_neighbours) and the other is its reverse.
        keys, volume = level.keys, kernel_size**3
        m = keys.numel()
        chunk = max(1, _QUERY_BUDGET // volume)
        parts = [_half_neighbours(keys, first, min(first + chunk, m), kernel_size) for first in range(0, m, chunk)]
        k, out_sorted, in_sorted = (torch.cat(t) for t in zip(*parts))
        if len(parts) > 1:  # each chunk is grouped by offset; regroup the whole
            order = torch.argsort(k, stable=True)
            k, out_sorted, in_sorted = k[order], out_sorted[order], in_sorted[order]
        searched, centre = _half_offsets(kernel_size), volume // 2
        sizes = torch.bincount(k, minlength=volume)[searched].tolist()
        segments = {}  # kernel offset -> (input rows, output rows)
        for k, rows_in, rows_out in zip(searched, torch.split(level.rows(in_sorted), sizes),
                                        torch.split(level.rows(out_sorted), sizes)):
            segments[k] = (rows_in, rows_out)
            segments[volume - 1 - k] = (rows_out, rows_in)
        ordered = [segments[k] for k in range(volume) if k != centre]
        counts = tuple(0 if k == centre else int(segments[k][0].numel()) for k in range(volume))
        return KernelMap(torch.cat([a for a, _ in ordered]), torch.cat([b for _, b in ordered]), counts, m, m,
                         identity=centre)


def _crop(kmap: KernelMap, size: int) -> KernelMap:
    """The submanifold map of a smaller odd kernel, taken from ``kmap``'s segments (its offsets are a subset)."""
    big = round(len(kmap.counts) ** (1 / 3))
    starts = [0]
    for n in kmap.counts:
        starts.append(starts[-1] + n)
    shift = (big - size) // 2
    picked = [(dx + shift) + big * (dy + shift) + big**2 * (dz + shift)
              for dz in range(size) for dy in range(size) for dx in range(size)]
    return KernelMap(torch.cat([kmap.in_idx[starts[k]:starts[k + 1]] for k in picked]),
                     torch.cat([kmap.out_idx[starts[k]:starts[k + 1]] for k in picked]),
                     tuple(kmap.counts[k] for k in picked), kmap.num_in, kmap.num_out, identity=size**3 // 2)


def _half_offsets(size: int) -> list[int]:
    """Kernel offsets (ME order) searched for an odd cubic kernel: every dz in the columns (dx, dy) before the
    centre column, and dz < 0 in the centre column. Their mirrors are exactly the other non-centre offsets."""
    centre_column = size**2 // 2
    return sorted(c + size**2 * iz for iz in range(size) for c in range(size**2)
                  if c < centre_column or (c == centre_column and iz < size // 2))


def _half_neighbours(keys: Tensor, first: int, last: int, size: int) -> tuple[Tensor, Tensor, Tensor]:
    """Neighbours of the voxels ``keys[first:last]`` at the :func:`_half_offsets` of an odd cubic kernel.

    ``keys`` are sorted and unique. Returns (k, j, pos) per found pair: kernel offset k, the query's position j and
    the neighbour's position in ``keys``; grouped by k ascending. z is the lowest key field, so one (batch, x, y)
    column's voxels are consecutive in key order: one binary search per column offset (dx, dy) finds where that
    column would hold the query's z, and every neighbour at z + dz, |dz| <= size // 2, then sits within size // 2
    places of it (keys are unique integers); a window of keys around that place shows which are present.
    """
    r, m, plane = size // 2, keys.numel(), size**2
    query = keys[first:last]
    own = torch.arange(first, last, device=keys.device)
    columns = [(c % size - r, c // size - r) for c in range(plane // 2)]
    offsets = torch.tensor([_offset_key(dx, dy, 0) for dx, dy in columns], dtype=torch.int64, device=keys.device)
    base = torch.cat([query[None, :] + offsets[:, None], query[None, :]])  # (C + 1, Q): the columns, then its own
    start = torch.cat([torch.searchsorted(keys, base[:-1]), own[None, :]])
    window = start[:, None, :] + torch.arange(-r, r + 1, device=keys.device)[None, :, None]  # (C + 1, 2r + 1, Q)
    inside = (window >= 0) & (window < m)
    window.clamp_(0, m - 1)
    dz = keys[window] - base[:, None, :]
    hit = inside & (dz >= -r) & (dz <= r)
    hit[-1] &= dz[-1] < 0  # in its own column only the voxels below are searched; those above are their mirrors
    flat = hit.view(-1).nonzero().squeeze(1)  # flat index (c * (2r + 1) + w) * Q + i
    column_k = torch.tensor([*range(len(columns)), plane // 2], device=keys.device)  # offset index at dz = -r
    k = column_k.index_select(0, flat // window[0].numel()) + plane * (dz.view(-1).index_select(0, flat) + r)
    k, order = torch.sort(k, stable=True)
    flat = flat.index_select(0, order)
    return k, own.index_select(0, flat % own.numel()), window.view(-1).index_select(0, flat)


class SparseTensor:
    """Features on active voxels.

    Args:
        coords: (M, 4) int [batch, x, y, z] at tensor ``stride``, in finest-voxel units (multiples of ``stride``).
        feats: (M, C) floating features, row i belonging to coords[i].
        stride: tensor stride of this level.
        manager: the coordinate manager these coords come from; a new one is made from ``coords`` when None.
            When given, ``coords`` must be ``manager.coords(stride)`` itself.
    """

    __slots__ = ("coords", "feats", "stride", "manager")

    def __init__(self, coords: Tensor, feats: Tensor, stride: int = 1, manager: CoordinateManager | None = None):
        if manager is None:
            manager = CoordinateManager(coords, stride)
            coords = manager.coords(stride)
        elif manager.coords(stride) is not coords:
            raise ValueError("coords must be the manager's own coordinates at this stride (use SparseTensor.replace)")
        if feats.dim() != 2 or feats.shape[0] != coords.shape[0]:
            raise ValueError(f"feats must have shape ({coords.shape[0]}, C), got {tuple(feats.shape)}")
        if not feats.is_floating_point():
            raise ValueError(f"feats must be floating point, got {feats.dtype}")
        if feats.device != coords.device:
            raise ValueError(f"feats on {feats.device} but coords on {coords.device}")
        self.coords = coords
        self.feats = feats
        self.stride = stride
        self.manager = manager

    def replace(self, feats: Tensor) -> SparseTensor:
        """A tensor on the same coordinates with new features (M, C')."""
        return SparseTensor(self.coords, feats, self.stride, self.manager)

    def __repr__(self) -> str:
        return f"SparseTensor(M={self.coords.shape[0]}, C={self.feats.shape[1]}, stride={self.stride})"


def cat(*tensors: SparseTensor) -> SparseTensor:
    """Concatenate features (in the given order) of tensors on the same coordinates, like ``ME.cat``."""
    first = tensors[0]
    for t in tensors[1:]:
        if t.manager is not first.manager or t.stride != first.stride:
            raise ValueError("cat needs tensors on the same coordinates (same manager and stride)")
    return first.replace(torch.cat([t.feats for t in tensors], dim=1))


def relu(x: SparseTensor, inplace: bool = False) -> SparseTensor:
    """Elementwise ReLU of the features; ``inplace`` overwrites ``x.feats`` (for tensors nothing else reads)."""
    return x.replace(torch.relu_(x.feats) if inplace else torch.relu(x.feats))


def _groups(counts: tuple[int, ...], row_floats: int):
    """Runs of consecutive kernel offsets with about ``_GROUP_FLOATS`` floats of rows each (one offset may exceed it).

    Yields (start, end, offsets, sizes): the group's pair slice, its non-empty kernel offsets and their pair counts.
    Grouping cuts the number of gather/scatter calls (per-call overhead is large next to small GEMMs, more so when
    the cores are shared) while a group's rows still fit in cache.
    """
    budget = max(1, _GROUP_FLOATS // row_floats)
    start = end = 0
    offsets: list[int] = []
    sizes: list[int] = []
    for k, n in enumerate(counts):
        if n == 0:
            continue
        if offsets and end + n - start > budget:
            yield start, end, offsets, sizes
            start, offsets, sizes = end, [], []
        offsets.append(k)
        sizes.append(n)
        end += n
    if offsets:
        yield start, end, offsets, sizes


def _gather_gemm_scatter(src: Tensor, weight: Tensor, kmap: KernelMap, produce: bool = True,
                         weight_grad: tuple[Tensor, Tensor] | None = None) -> Tensor | None:
    """out[out_idx] += src[in_idx] @ weight[k] for every offset k: src (num_in, C_in), weight (K, C_in, C_out).

    Run over the transposed map with src = grad_out and the transposed weight, this is the backward pass for the
    features; ``weight_grad`` = (feats, grad_weight) then also fills grad_weight[k] = feats[out_idx]^T @
    src[in_idx] from the same gathered rows. ``produce=False`` skips the output (weight gradient only).
    """
    num_out, c_out = kmap.num_out, weight.shape[2]
    weights = weight.unbind(0)
    out = None
    if produce and kmap.identity is not None:
        out = torch.mm(src, weights[kmap.identity])
    elif produce:
        out = src.new_empty(num_out, c_out) if kmap.out_once else src.new_zeros(num_out, c_out)
    if weight_grad is not None:
        partner_feats, grads = weight_grad[0], weight_grad[1].unbind(0)
        if kmap.identity is not None:
            torch.mm(partner_feats.t(), src, out=grads[kmap.identity])
    groups = list(_groups(kmap.counts, src.shape[1] + c_out))
    rows = max((end - start for start, end, _, _ in groups), default=0)
    # One workspace per call, reused by every group: fresh multi-MB buffers per group cost page faults.
    gathered_ws = src.new_empty(rows, src.shape[1])
    product_ws = src.new_empty(rows, c_out) if out is not None else None
    partner_ws = src.new_empty(rows, partner_feats.shape[1]) if weight_grad is not None else None
    for start, end, offsets, sizes in groups:
        gathered = torch.index_select(src, 0, kmap.in_idx[start:end], out=gathered_ws[: end - start])
        pieces = gathered.split(sizes)
        if weight_grad is not None:
            partners = torch.index_select(partner_feats, 0, kmap.out_idx[start:end], out=partner_ws[: end - start])
            for k, a, b in zip(offsets, partners.split(sizes), pieces):
                torch.mm(a.t(), b, out=grads[k])
        if out is None:
            continue
        product = product_ws[: end - start]
        for k, a, p in zip(offsets, pieces, product.split(sizes)):
            torch.mm(a, weights[k], out=p)
        if kmap.out_once:
            out.index_copy_(0, kmap.out_idx[start:end], product)
        else:
            out.index_add_(0, kmap.out_idx[start:end], product)
    return out


class _SparseConvFunction(torch.autograd.Function):
    """Sparse convolution with a hand-written backward that regathers rows instead of storing them."""

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(feats, weight)
        return _gather_gemm_scatter(feats, weight, kmap)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        feats, weight = ctx.saved_tensors
        need_feats, need_weight = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad_weight = torch.zeros_like(weight) if need_weight else None  # offsets without pairs stay 0
        grad_feats = _gather_gemm_scatter(grad_out.contiguous(), weight.transpose(1, 2), ctx.kmap.transposed(),
                                          produce=need_feats,
                                          weight_grad=(feats, grad_weight) if need_weight else None)
        return grad_feats, grad_weight, None


def sparse_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """Apply ``weight`` (K, C_in, C_out) over ``kmap``: feats (num_in, C_in) -> (num_out, C_out), differentiable."""
    if weight.dim() != 3 or weight.shape[0] != len(kmap.counts) or weight.shape[1] != feats.shape[1]:
        raise ValueError(f"weight {tuple(weight.shape)} does not fit {len(kmap.counts)} offsets and "
                         f"{feats.shape[1]} input channels")
    if feats.shape[0] != kmap.num_in:
        raise ValueError(f"feats have {feats.shape[0]} rows, kernel map expects {kmap.num_in}")
    return _SparseConvFunction.apply(feats, weight, kmap)


class _SparseConvBase(nn.Module):
    """Holds ``kernel`` ([K, in, out], or [in, out] for kernel size 1) and an optional ``bias`` [1, out]."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, bias: bool):
        super().__init__()
        if in_channels < 1 or out_channels < 1:
            raise ValueError(f"channels must be >= 1, got in={in_channels} out={out_channels}")
        self.in_channels, self.out_channels, self.kernel_size = in_channels, out_channels, kernel_size
        volume = kernel_size**3
        shape = (in_channels, out_channels) if volume == 1 else (volume, in_channels, out_channels)
        self.kernel = nn.Parameter(torch.empty(shape))
        self.bias = nn.Parameter(torch.empty(1, out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Uniform in +-1/sqrt(kernel_volume * in), like ME's default."""
        bound = 1.0 / math.sqrt(self.kernel_size**3 * self.in_channels)
        nn.init.uniform_(self.kernel, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def kernel_map(self, x: SparseTensor) -> KernelMap | None:
        """The (cached) kernel map this layer uses on ``x``; None for a kernel-1 linear layer."""
        raise NotImplementedError

    def output_stride(self, x: SparseTensor) -> int:
        raise NotImplementedError

    def forward(self, x: SparseTensor) -> SparseTensor:
        if x.feats.shape[1] != self.in_channels:
            raise ValueError(f"{type(self).__name__} expects {self.in_channels} channels, got {x.feats.shape[1]}")
        kmap = self.kernel_map(x)
        if kmap is None and self.bias is None:
            feats = torch.mm(x.feats, self.kernel)
        elif kmap is None:
            feats = torch.addmm(self.bias, x.feats, self.kernel)
        else:
            feats = sparse_conv(x.feats, self.kernel, kmap)
            if self.bias is not None:
                feats = feats + self.bias
        stride = self.output_stride(x)
        return SparseTensor(x.manager.coords(stride), feats, stride, x.manager)

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, bias={self.bias is not None}"


class SparseConv3d(_SparseConvBase):
    """ME ``MinkowskiConvolution``: odd kernel with stride 1 (outputs on the input coordinates; kernel 1 is a
    linear map with weight [in, out]) or kernel 2 with stride 2 (outputs at ``floor(coord / 2s) * 2s``)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1, bias: bool = False):
        if not ((stride == 1 and kernel_size % 2 == 1) or (stride == 2 and kernel_size == 2)):
            raise ValueError(f"supported: odd kernel with stride 1, or kernel 2 with stride 2; got kernel "
                             f"{kernel_size} stride {stride}")
        self.stride = stride
        super().__init__(in_channels, out_channels, kernel_size, bias)

    def kernel_map(self, x: SparseTensor) -> KernelMap | None:
        if self.stride == 2:
            return x.manager.downsample_map(x.stride)
        return None if self.kernel_size == 1 else x.manager.submanifold_map(x.stride, self.kernel_size)

    def output_stride(self, x: SparseTensor) -> int:
        return x.stride * self.stride

    def extra_repr(self) -> str:
        return super().extra_repr() + f", stride={self.stride}"


class SparseConvTranspose3d(_SparseConvBase):
    """ME ``MinkowskiConvolutionTranspose`` with kernel 2, stride 2, onto the existing finer coordinates: the
    output at p (stride s/2) reads the input at ``floor(p / s) * s`` through weight k of ``p`` - that input."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 2, stride: int = 2, bias: bool = False):
        if kernel_size != 2 or stride != 2:
            raise ValueError(f"supported: kernel 2 with stride 2; got kernel {kernel_size} stride {stride}")
        super().__init__(in_channels, out_channels, kernel_size, bias)

    def reset_parameters(self) -> None:
        """Uniform in +-1/sqrt(kernel_volume * out), like ME's default for transposed convolutions."""
        bound = 1.0 / math.sqrt(self.kernel_size**3 * self.out_channels)
        nn.init.uniform_(self.kernel, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def kernel_map(self, x: SparseTensor) -> KernelMap:
        return x.manager.upsample_map(x.stride)

    def output_stride(self, x: SparseTensor) -> int:
        return x.stride // 2


class SparseBatchNorm(nn.Module):
    """ME ``MinkowskiBatchNorm``: ``nn.BatchNorm1d`` over all active voxels of the batch, stored as ``.bn``."""

    def __init__(self, num_features: int, eps: float = 1e-5, momentum: float = 0.1):
        super().__init__()
        self.bn = nn.BatchNorm1d(num_features, eps=eps, momentum=momentum)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(self.bn(x.feats))
