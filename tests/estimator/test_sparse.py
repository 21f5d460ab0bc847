"""Sparse convolutions against dense torch convolutions, spconv 2.3.8's CPU forward, and gradcheck."""

from __future__ import annotations

import itertools

import pytest
import spconv.pytorch as spconv
import torch
import torch.nn.functional as F

from estimator.model.sparse import (
    CoordinateManager,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseTensor,
    cat,
    sparse_conv,
)


def me_to_torch_conv(w: torch.Tensor, k: int) -> torch.Tensor:
    """ME kernel [k^3, in, out] -> conv3d weight (out, in, k, k, k) over (x, y, z), offset index ix + k*iy + k^2*iz."""
    out = torch.empty(w.shape[2], w.shape[1], k, k, k, dtype=w.dtype)
    for ix, iy, iz in itertools.product(range(k), repeat=3):
        out[:, :, ix, iy, iz] = w[ix + k * iy + k * k * iz].t()
    return out


def me_to_torch_conv_transpose(w: torch.Tensor) -> torch.Tensor:
    """ME kernel [8, in, out] -> conv_transpose3d weight (in, out, 2, 2, 2)."""
    out = torch.empty(w.shape[1], w.shape[2], 2, 2, 2, dtype=w.dtype)
    for ix, iy, iz in itertools.product(range(2), repeat=3):
        out[:, :, ix, iy, iz] = w[ix + 2 * iy + 4 * iz]
    return out


def me_to_spconv(w: torch.Tensor, k: int) -> torch.Tensor:
    """ME kernel [k^3, in, out] -> spconv 2.x weight (out, k, k, k, in); found empirically (one-hot probes)."""
    out = torch.empty(w.shape[2], k, k, k, w.shape[1], dtype=w.dtype)
    for ix, iy, iz in itertools.product(range(k), repeat=3):
        out[:, ix, iy, iz, :] = w[ix + k * iy + k * k * iz].t()
    return out


@pytest.fixture
def one_thread():
    """spconv 2.3.8's CPU strided convolution races when torch runs more than one thread (its results then vary
    from call to call); references are computed single-threaded."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


ORIGIN = -2  # dense grid index = coord - ORIGIN; negative coordinates exercise floor division


def full_grid(batch: int, size: int) -> torch.Tensor:
    """coords (batch * size^3, 4) of a fully occupied grid starting at ORIGIN."""
    rows = [(b, x, y, z) for b in range(batch) for x, y, z in itertools.product(range(size), repeat=3)]
    coords = torch.tensor(rows, dtype=torch.int64)
    coords[:, 1:] += ORIGIN
    return coords


def to_dense(coords: torch.Tensor, feats: torch.Tensor, batch: int, size: int, stride: int = 1) -> torch.Tensor:
    dense = torch.zeros(batch, feats.shape[1], size, size, size, dtype=feats.dtype)
    g = torch.div(coords[:, 1:] - ORIGIN, stride, rounding_mode="floor")
    dense[coords[:, 0], :, g[:, 0], g[:, 1], g[:, 2]] = feats
    return dense


@pytest.mark.parametrize("k", [3, 5])
def test_submanifold_matches_dense_conv3d(k):
    coords = full_grid(2, 5)
    feats = torch.randn(len(coords), 3, dtype=torch.float64)
    conv = SparseConv3d(3, 4, kernel_size=k).double()
    out = conv(SparseTensor(coords, feats))
    assert out.stride == 1 and torch.equal(out.coords, coords)
    ref = F.conv3d(to_dense(coords, feats, 2, 5), me_to_torch_conv(conv.kernel.detach(), k), padding=k // 2)
    torch.testing.assert_close(to_dense(out.coords, out.feats.detach(), 2, 5), ref)


def test_strided_matches_dense_conv3d():
    coords = full_grid(2, 4)
    feats = torch.randn(len(coords), 3, dtype=torch.float64)
    conv = SparseConv3d(3, 4, kernel_size=2, stride=2).double()
    out = conv(SparseTensor(coords, feats))
    assert out.stride == 2 and len(out.coords) == 2 * 8
    assert bool((out.coords[:, 1:] % 2 == 0).all())
    ref = F.conv3d(to_dense(coords, feats, 2, 4), me_to_torch_conv(conv.kernel.detach(), 2), stride=2)
    torch.testing.assert_close(to_dense(out.coords, out.feats.detach(), 2, 2, stride=2), ref)


def test_transposed_matches_dense_conv_transpose3d():
    fine = SparseTensor(full_grid(2, 4), torch.zeros(2 * 64, 1, dtype=torch.float64))
    coarse_coords = fine.manager.coords(2)
    coarse = SparseTensor(coarse_coords, torch.randn(len(coarse_coords), 3, dtype=torch.float64), 2, fine.manager)
    conv = SparseConvTranspose3d(3, 4).double()
    out = conv(coarse)
    assert out.stride == 1 and out.coords is fine.coords
    ref = F.conv_transpose3d(to_dense(coarse.coords, coarse.feats, 2, 2, stride=2),
                             me_to_torch_conv_transpose(conv.kernel.detach()), stride=2)
    torch.testing.assert_close(to_dense(out.coords, out.feats.detach(), 2, 4), ref)


def random_cloud(gen: torch.Generator, batch: int = 2, count: int = 400, size: int = 16) -> torch.Tensor:
    """Unique random coords (M, 4) in [0, size)^3, in random row order."""
    rows = torch.cat([torch.randint(0, batch, (count, 1), generator=gen),
                      torch.randint(0, size, (count, 3), generator=gen)], dim=1)
    rows = torch.unique(rows, dim=0)
    return rows[torch.randperm(len(rows), generator=gen)]


def rows_by_coords(coords: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
    """Features reordered by lexicographic [b, x, y, z] so two implementations can be compared row by row."""
    key = ((coords[:, 0] * 1000 + coords[:, 1]) * 1000 + coords[:, 2]) * 1000 + coords[:, 3]
    return feats[torch.argsort(key)]


@pytest.mark.parametrize("k", [3, 5])
def test_submanifold_matches_spconv(k, one_thread):
    gen = torch.Generator().manual_seed(1)
    coords = random_cloud(gen)
    feats = torch.randn(len(coords), 3, generator=gen)
    conv = SparseConv3d(3, 5, kernel_size=k)
    ours = conv(SparseTensor(coords, feats))
    ref_conv = spconv.SubMConv3d(3, 5, k, bias=False)
    ref_conv.weight.data.copy_(me_to_spconv(conv.kernel.detach(), k))
    ref = ref_conv(spconv.SparseConvTensor(feats, coords.int(), [16, 16, 16], 2))
    assert torch.equal(ref.indices.long(), coords)
    torch.testing.assert_close(ours.feats.detach(), ref.features, atol=1e-5, rtol=1e-5)


def test_strided_and_inverse_match_spconv(one_thread):
    gen = torch.Generator().manual_seed(2)
    coords = random_cloud(gen)
    feats = torch.randn(len(coords), 3, generator=gen)
    down, up = SparseConv3d(3, 5, kernel_size=2, stride=2), SparseConvTranspose3d(5, 4)
    ours_down = down(SparseTensor(coords, feats))
    ours_up = up(ours_down)

    ref_down = spconv.SparseConv3d(3, 5, 2, stride=2, bias=False, indice_key="s1")
    ref_down.weight.data.copy_(me_to_spconv(down.kernel.detach(), 2))
    ref_up = spconv.SparseInverseConv3d(5, 4, 2, indice_key="s1", bias=False)
    ref_up.weight.data.copy_(me_to_spconv(up.kernel.detach(), 2))
    x = spconv.SparseConvTensor(feats, coords.int(), [16, 16, 16], 2)
    y = ref_down(x)
    z = ref_up(y)

    ref_coarse = y.indices.long().clone()
    ref_coarse[:, 1:] *= 2  # spconv indexes the coarse grid; ME keeps finest-voxel units
    assert len(ref_coarse) == len(ours_down.coords)
    torch.testing.assert_close(rows_by_coords(ours_down.coords, ours_down.feats.detach()),
                               rows_by_coords(ref_coarse, y.features), atol=1e-5, rtol=1e-5)
    assert torch.equal(z.indices.long(), coords)
    torch.testing.assert_close(ours_up.feats.detach(), z.features, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("kind", ["submanifold3", "downsample", "upsample"])
def test_gradcheck(kind):
    gen = torch.Generator().manual_seed(3)
    manager = CoordinateManager(random_cloud(gen, batch=2, count=30, size=4))
    if kind == "submanifold3":
        kmap = manager.submanifold_map(1, 3)
    elif kind == "downsample":
        kmap = manager.downsample_map(1)
    else:
        kmap = manager.upsample_map(2)
    feats = torch.randn(kmap.num_in, 2, dtype=torch.float64, generator=gen, requires_grad=True)
    weight = torch.randn(len(kmap.counts), 2, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f, w: sparse_conv(f, w, kmap), (feats, weight))


def test_kernel_maps_are_cached_and_coarse_coords_follow_floor():
    gen = torch.Generator().manual_seed(4)
    coords = random_cloud(gen)
    coords[:, 1:] -= 8  # negative coordinates: floor, not truncation
    x = SparseTensor(coords, torch.ones(len(coords), 1))
    m = x.manager
    assert m.submanifold_map(1, 3) is m.submanifold_map(1, 3)
    assert m.downsample_map(1) is m.downsample_map(1)
    expected = {(b, 2 * (cx // 2), 2 * (cy // 2), 2 * (cz // 2)) for b, cx, cy, cz in coords.tolist()}
    assert {tuple(r) for r in m.coords(2).tolist()} == expected
    expected4 = {(b, 4 * (cx // 4), 4 * (cy // 4), 4 * (cz // 4)) for b, cx, cy, cz in coords.tolist()}
    assert {tuple(r) for r in m.coords(4).tolist()} == expected4


def test_submanifold_map_pairs_are_exact_neighbours():
    gen = torch.Generator().manual_seed(5)
    coords = random_cloud(gen, count=200, size=8)
    kmap = CoordinateManager(coords).submanifold_map(1, 3)
    lookup = {tuple(r): i for i, r in enumerate(coords.tolist())}
    expected = set()
    for i, (b, cx, cy, cz) in enumerate(coords.tolist()):
        for k, (dx, dy, dz) in enumerate(itertools.product([-1, 0, 1], repeat=3)):
            j = lookup.get((b, cx + dz, cy + dy, cz + dx))  # product varies the last item fastest: that is x
            if j is not None and k != 13:
                expected.add((k, j, i))
    got, start = set(), 0
    for k, n in enumerate(kmap.counts):
        ins, outs = kmap.in_idx[start:start + n].tolist(), kmap.out_idx[start:start + n].tolist()
        got.update((k, a, b) for a, b in zip(ins, outs))
        start += n
    assert kmap.identity == 13
    assert got == expected


def test_smaller_kernel_map_cropped_from_larger_equals_direct_search():
    gen = torch.Generator().manual_seed(7)
    coords = random_cloud(gen, count=300, size=8)
    shared = CoordinateManager(coords)
    shared.submanifold_map(1, 5)
    cropped = shared.submanifold_map(1, 3)
    direct = CoordinateManager(coords).submanifold_map(1, 3)
    assert cropped.counts == direct.counts and cropped.identity == direct.identity == 13
    start = 0
    for n in direct.counts:
        a = set(zip(cropped.in_idx[start:start + n].tolist(), cropped.out_idx[start:start + n].tolist()))
        b = set(zip(direct.in_idx[start:start + n].tolist(), direct.out_idx[start:start + n].tolist()))
        assert a == b
        start += n


def test_row_order_does_not_change_results():
    gen = torch.Generator().manual_seed(6)
    coords = random_cloud(gen)
    feats = torch.randn(len(coords), 3, generator=gen)
    perm = torch.randperm(len(coords), generator=gen)
    down = SparseConv3d(3, 4, kernel_size=2, stride=2)
    sub = SparseConv3d(4, 4, kernel_size=3)
    up = SparseConvTranspose3d(4, 2)

    def run(c, f):
        x = SparseTensor(c, f)
        return up(sub(down(x))).feats.detach()

    torch.testing.assert_close(run(coords, feats)[perm], run(coords[perm], feats[perm]))


def test_linear_kernel_and_cat():
    x = SparseTensor(full_grid(1, 2), torch.randn(8, 3))
    lin = SparseConv3d(3, 2, kernel_size=1, bias=True)
    assert lin.kernel.shape == (3, 2) and lin.bias.shape == (1, 2)
    y = lin(x)
    torch.testing.assert_close(y.feats, x.feats @ lin.kernel + lin.bias)
    both = cat(y, x)
    assert both.feats.shape == (8, 5) and both.coords is x.coords


def test_bad_inputs_are_rejected():
    coords = full_grid(1, 2)
    with pytest.raises(ValueError, match="duplicate"):
        CoordinateManager(torch.cat([coords, coords[:1]]))
    with pytest.raises(ValueError, match="multiples"):
        CoordinateManager(coords, stride=2)
    with pytest.raises(ValueError, match="shape"):
        CoordinateManager(coords[:, :3])
    with pytest.raises(ValueError, match="at least one"):
        CoordinateManager(coords[:0])
    with pytest.raises(ValueError, match="channels"):
        SparseConv3d(4, 2, kernel_size=3)(SparseTensor(coords, torch.ones(8, 3)))
    with pytest.raises(ValueError, match="supported"):
        SparseConv3d(3, 2, kernel_size=3, stride=2)
    with pytest.raises(ValueError, match="finer"):
        SparseConvTranspose3d(3, 2)(SparseTensor(coords * 2, torch.ones(8, 3), stride=2))
    with pytest.raises(ValueError, match="same coordinates"):
        cat(SparseTensor(coords, torch.ones(8, 1)), SparseTensor(coords, torch.ones(8, 1)))
