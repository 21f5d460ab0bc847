"""ResUNet14 (MinkUNet14D) key names and shapes, voxelization, per-point features and gradients."""

from __future__ import annotations

import pytest
import torch

from estimator.model.backbone import ResUNet14, voxelize

# MinkUNet14D per graspnet.md 2.2: (name, kernel volume, in, out) of every convolution; k1 kernels are 2-D.
STRIDED = [("conv0p1s1", 125, 3, 32), ("conv1p1s2", 8, 32, 32), ("conv2p2s2", 8, 32, 32), ("conv3p4s2", 8, 64, 64),
           ("conv4p8s2", 8, 128, 128), ("convtr4p16s2", 8, 256, 192), ("convtr5p8s2", 8, 192, 192),
           ("convtr6p4s2", 8, 192, 192), ("convtr7p2s2", 8, 192, 192)]
BLOCKS = [(1, 32, 32), (2, 32, 64), (3, 64, 128), (4, 128, 256), (5, 320, 192), (6, 256, 192), (7, 224, 192),
          (8, 224, 192)]
BNS = ["bn0", "bn1", "bn2", "bn3", "bn4", "bntr4", "bntr5", "bntr6", "bntr7"]
BN_KEYS = ["weight", "bias", "running_mean", "running_var", "num_batches_tracked"]


def expected_shapes() -> dict[str, tuple[int, ...]]:
    shapes = {f"{name}.kernel": (k, i, o) for name, k, i, o in STRIDED}
    bn_width = dict(zip(BNS, [32, 32, 32, 64, 128, 192, 192, 192, 192]))
    for b, i, o in BLOCKS:
        p = f"block{b}.0"
        shapes[f"{p}.conv1.kernel"] = (27, i, o)
        shapes[f"{p}.conv2.kernel"] = (27, o, o)
        bn_width[f"{p}.norm1"] = bn_width[f"{p}.norm2"] = o
        if i != o:
            shapes[f"{p}.downsample.0.kernel"] = (i, o)
            bn_width[f"{p}.downsample.1"] = o
    for name, width in bn_width.items():
        for key in BN_KEYS:
            shapes[f"{name}.bn.{key}"] = () if key == "num_batches_tracked" else (width,)
    shapes["final.kernel"] = (192, 512)
    shapes["final.bias"] = (1, 512)
    return shapes


def test_state_dict_matches_minkunet14d_keys_and_shapes():
    got = {k: tuple(v.shape) for k, v in ResUNet14().state_dict().items()}
    assert got == expected_shapes()


def test_gsnet_prefixed_state_dict_loads_strictly():
    source = ResUNet14()
    checkpoint = {f"backbone.{k}": v.clone() for k, v in source.state_dict().items()}
    target = ResUNet14()
    target.load_state_dict({k.removeprefix("backbone."): v for k, v in checkpoint.items()}, strict=True)
    assert torch.equal(target.block5[0].conv1.kernel, checkpoint["backbone.block5.0.conv1.kernel"])


def test_width_multiplier_scales_internal_channels_only():
    net = ResUNet14(width_multiplier=0.25)
    shapes = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert shapes.keys() == expected_shapes().keys()
    assert shapes["conv0p1s1.kernel"] == (125, 3, 8)
    assert shapes["block5.0.conv1.kernel"] == (27, 80, 48)
    assert shapes["final.kernel"] == (48, 512)


def test_forward_points_feeds_ones_of_in_channels():
    net = ResUNet14(in_channels=1, out_channels=4, width_multiplier=0.125).eval()
    gen = torch.Generator().manual_seed(4)
    with torch.no_grad():
        feats = net.forward_points(tabletop(gen, 300)[None])
    assert net.conv0p1s1.kernel.shape == (125, 1, 4)
    assert feats.shape == (1, 300, 4) and bool(torch.isfinite(feats).all())


def test_voxelize_floors_and_deduplicates_per_batch_item():
    points = torch.tensor([[[0.001, 0.002, 0.003], [0.004, 0.0, 0.0], [-0.001, 0.011, 0.0]],
                           [[0.001, 0.002, 0.003], [0.0151, -0.0049, 0.0], [0.0152, -0.0001, 0.0]]])
    x, inverse = voxelize(points, voxel_size=0.005)
    rows = [tuple(r) for r in x.coords.tolist()]
    assert sorted(rows) == [(0, -1, 2, 0), (0, 0, 0, 0), (1, 0, 0, 0), (1, 3, -1, 0)]
    expected = [(0, 0, 0, 0), (0, 0, 0, 0), (0, -1, 2, 0), (1, 0, 0, 0), (1, 3, -1, 0), (1, 3, -1, 0)]
    assert [rows[i] for i in inverse.tolist()] == expected
    assert torch.equal(x.feats, torch.ones(4, 3))


def test_voxelize_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        voxelize(torch.zeros(10, 3))
    with pytest.raises(ValueError, match="NaN"):
        voxelize(torch.full((1, 2, 3), float("nan")))
    with pytest.raises(ValueError, match="voxel_size"):
        voxelize(torch.zeros(1, 2, 3), voxel_size=0.0)


def tabletop(gen: torch.Generator, n: int) -> torch.Tensor:
    """(n, 3) points: a table patch plus a box on it, metres."""
    table = torch.rand(n // 2, 3, generator=gen) * torch.tensor([0.3, 0.3, 0.0])
    box = torch.rand(n - n // 2, 3, generator=gen) * torch.tensor([0.06, 0.06, 0.08]) + torch.tensor([0.1, 0.1, 0.0])
    return torch.cat([table, box]) + torch.tensor([-0.15, -0.15, 0.5])


@pytest.fixture(scope="module")
def small_net() -> ResUNet14:
    torch.manual_seed(0)
    net = ResUNet14(width_multiplier=0.25, out_channels=16)
    net.train()
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():  # settle the running statistics so eval mode gives non-degenerate features
        net.forward_points(torch.stack([tabletop(gen, 2000) for _ in range(2)]))
    return net.eval()


def test_forward_points_batched_equals_separate_and_shares_voxel_features(small_net):
    gen = torch.Generator().manual_seed(1)
    views = torch.stack([tabletop(gen, 1500), tabletop(gen, 1500)])
    with torch.no_grad():
        both = small_net.forward_points(views)
        first = small_net.forward_points(views[:1])
        second = small_net.forward_points(views[1:])
    assert both.shape == (2, 1500, 16)
    torch.testing.assert_close(both, torch.cat([first, second]), atol=1e-5, rtol=1e-5)
    voxel = torch.floor(views[0] / 0.005)
    same = (voxel[:, None] == voxel[None]).all(-1) & ~torch.eye(1500, dtype=torch.bool)
    i, j = same.nonzero()[0]
    torch.testing.assert_close(both[0, i], both[0, j])


def test_translation_by_coarsest_cell_gives_same_features(small_net):
    gen = torch.Generator().manual_seed(2)
    cloud = tabletop(gen, 1500)[None]
    shift = torch.tensor([16 * 0.005 * 3, -16 * 0.005 * 5, 16 * 0.005])  # whole stride-16 cells
    with torch.no_grad():
        a = small_net.forward_points(cloud)
        b = small_net.forward_points(cloud + shift)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    assert a.std() > 1e-3


def test_training_step_reaches_every_parameter():
    torch.manual_seed(0)
    net = ResUNet14(width_multiplier=0.125, out_channels=8)
    gen = torch.Generator().manual_seed(3)
    feats = net.forward_points(torch.stack([tabletop(gen, 800), tabletop(gen, 800)]))
    (feats * torch.randn(feats.shape, generator=gen)).sum().backward()
    missing = [name for name, p in net.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert missing == []
