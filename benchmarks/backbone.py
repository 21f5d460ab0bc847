"""ResUNet14 backbone speed on CPU against spconv 2.3.8 running the same network with the same weights.

    .venv/bin/python benchmarks/backbone.py [--points 15000] [--runs 5]

Builds a synthetic tabletop cloud (camera frame, metres), voxelizes it at 5 mm, and times: our forward, spconv's
CPU forward of the same MinkUNet14D (weights mapped, same BN modules), our forward+backward, and a plain
``torch.mm`` peak. Every timing is the median of ``--runs`` after one warm-up; each forward starts from raw
coordinates so kernel maps (ours) and index pairs (spconv) are rebuilt every time. GEMM FLOPs are counted from
our kernel maps (2 * pairs * C_in * C_out per convolution). Results go to the "backbone" section of RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import spconv.pytorch as spconv
import torch
from torch import nn

# Run as a script: its own folder gives _results (a site-packages "benchmarks" package shadows this one), the
# repository root gives estimator.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import median_times, write_section  # noqa: E402

from estimator.model.backbone import BasicBlock, ResUNet14, voxelize  # noqa: E402
from estimator.model.sparse import SparseConv3d, SparseConvTranspose3d, SparseTensor  # noqa: E402


def tabletop_cloud(num_points: int, seed: int) -> np.ndarray:
    """(num_points, 3) camera-frame points: a tilted table seen from 0.6 m with six boxes on it, metres."""
    rng = np.random.default_rng(seed)
    surfaces = [rng.uniform([-0.3, -0.25, 0.0], [0.3, 0.25, 0.0], (60000, 3))]
    for _ in range(6):
        size = rng.uniform(0.03, 0.1, 3)
        centre = np.append(rng.uniform([-0.2, -0.15], [0.2, 0.15]), size[2] / 2)
        faces = rng.uniform(-0.5, 0.5, (6000, 3)) * size
        axis = rng.integers(0, 3, 6000)
        faces[np.arange(6000), axis] = np.sign(rng.uniform(-1, 1, 6000)) * size[axis] / 2
        surfaces.append(faces + centre)
    table = np.concatenate(surfaces)
    tilt = np.deg2rad(35.0)
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    cloud = table @ rot.T + np.array([0.0, 0.05, 0.6])
    return cloud[rng.choice(len(cloud), num_points, replace=False)].astype(np.float32)


def _sp_weight(kernel: torch.Tensor, k: int) -> torch.Tensor:
    """ME kernel [k^3, in, out] -> spconv (out, k, k, k, in), axis 1 = x (as tests/estimator/test_sparse.py checks)."""
    return kernel.detach().reshape(k, k, k, kernel.shape[1], kernel.shape[2]).permute(4, 2, 1, 0, 3).contiguous()


class SpconvUNet14(nn.Module):
    """The MinkUNet14D wiring of :class:`ResUNet14` on spconv layers, sharing its weights and BN modules."""

    def __init__(self, net: ResUNet14):
        super().__init__()
        self.net = net
        self.layers = nn.ModuleDict()
        for name, m in net.named_modules():
            key = name.replace(".", "_")
            if isinstance(m, SparseConvTranspose3d):
                level = 8 - int(name.removeprefix("convtr")[0])  # convtrN inverts conv(8 - N)
                layer = spconv.SparseInverseConv3d(m.in_channels, m.out_channels, 2, indice_key=f"down{level}",
                                                   bias=False)
            elif isinstance(m, SparseConv3d) and m.stride == 2:
                level = int(name[4])  # convNp..s2 downsamples from level N - 1 to N
                layer = spconv.SparseConv3d(m.in_channels, m.out_channels, 2, stride=2, bias=False,
                                            indice_key=f"down{level}")
            elif isinstance(m, SparseConv3d) and m.kernel_size > 1:
                layer = spconv.SubMConv3d(m.in_channels, m.out_channels, m.kernel_size, bias=False,
                                          indice_key=f"subm{m.kernel_size}_{self._level(name)}")
            else:
                continue
            layer.weight.data.copy_(_sp_weight(m.kernel, m.kernel_size))
            self.layers[key] = layer

    @staticmethod
    def _level(name: str) -> int:
        if name.startswith("conv0"):
            return 0
        block = int(name.removeprefix("block")[0])
        return block if block <= 4 else 8 - block

    def _conv(self, name: str, x):
        return self.layers[name.replace(".", "_")](x)

    def _bn_relu(self, bn, x, relu: bool = True):
        f = bn.bn(x.features)
        return x.replace_feature(torch.relu(f) if relu else f)

    def _block(self, name: str, block: BasicBlock, x):
        out = self._bn_relu(block.norm1, self._conv(f"{name}.0.conv1", x))
        out = self._bn_relu(block.norm2, self._conv(f"{name}.0.conv2", out), relu=False)
        if block.downsample is None:
            res = x.features
        else:
            res = block.downsample[1].bn(x.features @ block.downsample[0].kernel)
        return out.replace_feature(torch.relu(out.features + res))

    def _stage(self, i: int, x):
        name = {1: "conv1p1s2", 2: "conv2p2s2", 3: "conv3p4s2", 4: "conv4p8s2"}[i]
        x = self._bn_relu(getattr(self.net, f"bn{i}"), self._conv(name, x))
        return self._block(f"block{i}", getattr(self.net, f"block{i}")[0], x)

    def _up(self, i: int, x, skip):
        name = {4: "convtr4p16s2", 5: "convtr5p8s2", 6: "convtr6p4s2", 7: "convtr7p2s2"}[i]
        x = self._bn_relu(getattr(self.net, f"bntr{i}"), self._conv(name, x))
        x = x.replace_feature(torch.cat([x.features, skip.features], dim=1))
        return self._block(f"block{i + 1}", getattr(self.net, f"block{i + 1}")[0], x)

    def forward(self, x):
        n = self.net
        p1 = self._bn_relu(n.bn0, self._conv("conv0p1s1", x))
        b1 = self._stage(1, p1)
        b2 = self._stage(2, b1)
        b3 = self._stage(3, b2)
        out = self._stage(4, b3)
        out = self._up(4, out, b3)
        out = self._up(5, out, b2)
        out = self._up(6, out, b1)
        out = self._up(7, out, p1)
        return torch.addmm(n.final.bias, out.features, n.final.kernel)


def gemm_flops(net: ResUNet14, x: SparseTensor) -> int:
    """GEMM FLOPs of one forward, 2 * pairs * C_in * C_out per convolution, from the kernel maps it uses."""
    total = 0

    def hook(module, inputs, _output):
        nonlocal total
        kmap = module.kernel_map(inputs[0])
        rows = inputs[0].feats.shape[0] if kmap is None else kmap.num_pairs
        total += 2 * rows * module.in_channels * module.out_channels

    handles = [m.register_forward_hook(hook) for m in net.modules()
               if isinstance(m, SparseConv3d | SparseConvTranspose3d)]
    with torch.no_grad():
        net(x)
    for h in handles:
        h.remove()
    return total


def timings(fns: dict, runs: int) -> dict[str, tuple[float, float]]:
    """Median (wall ms, process CPU ms) of each function (``median_times``: one warm-up each, then turns)."""
    return {name: (1e3 * t.wall_s, 1e3 * t.cpu_s) for name, t in median_times(fns, runs).items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=15000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    load_before = os.getloadavg()[0]

    points = torch.from_numpy(tabletop_cloud(args.points, seed=0))[None]
    x, _ = voxelize(points, 0.005)
    coords, feats = x.coords, x.feats
    net = ResUNet14()
    with torch.no_grad():  # realistic BN statistics for the eval-mode comparison
        for _ in range(2):
            net(SparseTensor(coords, feats))
    net.eval()

    origin = torch.div(coords[:, 1:].min(0).values, 16, rounding_mode="floor") * 16  # keeps every 2^k cell intact
    sp_idx = torch.cat([coords[:, :1], coords[:, 1:] - origin], dim=1).int()
    shape = ((sp_idx[:, 1:].max(0).values // 16 + 1) * 16).tolist()
    sp_net = SpconvUNet14(net).eval()
    fns = {"ours": lambda: net(SparseTensor(coords, feats)).feats,
           "spconv": lambda: sp_net(spconv.SparseConvTensor(feats, sp_idx, shape, 1))}
    weights = torch.randn(coords.shape[0], 512)

    def train_step():
        net.train()
        net.zero_grad(set_to_none=True)
        (net(SparseTensor(coords, feats)).feats * weights).sum().backward()
        net.eval()

    a, b = torch.randn(8192, 256), torch.randn(256, 256)
    peak_flop = 10 * 2 * 8192 * 256 * 256  # one "mm" job is ten products

    def no_grad(fn):
        def run():
            with torch.no_grad():
                return fn()
        return run

    # All four take turns in one loop, so the ratios and the peak see the same machine load.
    jobs = {"ours": no_grad(fns["ours"]), "spconv": no_grad(fns["spconv"]),
            "mm": lambda: [torch.mm(a, b) for _ in range(10)], "train": train_step}
    with torch.no_grad():
        ours_out = fns["ours"]()
        scale = ours_out.abs().max().item()
        err_multi = (fns["spconv"]() - ours_out).abs().max().item() / scale
        torch.set_num_threads(1)  # spconv's CPU strided convolution races with more threads
        err_single = (fns["spconv"]() - ours_out).abs().max().item() / scale
    one = timings(jobs, args.runs)
    torch.set_num_threads(threads)
    two = timings(jobs, args.runs)
    t_vox = timings({"voxelize": lambda: voxelize(points, 0.005)}, args.runs)["voxelize"][0]
    flops = gemm_flops(net, SparseTensor(coords, feats))
    load_after = os.getloadavg()[0]

    def rate(ms: float) -> float:
        return flops / ms / 1e6

    lines = [
        f"- input: {args.points} points of a synthetic tabletop cloud, voxel 5 mm -> {coords.shape[0]} voxels; "
        f"ResUNet14 width 1.0 (MinkUNet14D), float32; load average {load_before:.1f} before, {load_after:.1f} after "
        f"(shared machine: 1-thread CPU time is the robust comparison, wall time varies with the load)",
        f"- output vs spconv (same weights, eval BN), max abs diff / max abs output: {err_single:.1e} with spconv "
        f"on 1 thread; {err_multi:.1e} with spconv on {threads} threads (its CPU strided conv races there)",
        f"- forward, 1 thread, CPU time (no grad, kernel maps included): ours {one['ours'][1]:.1f} ms, spconv "
        f"{one['spconv'][1]:.1f} ms, ratio ours/spconv = {one['ours'][1] / one['spconv'][1]:.2f} (goal <= 1.0)",
        f"- forward, {threads} threads, wall time: ours {two['ours'][0]:.1f} ms, spconv {two['spconv'][0]:.1f} ms, "
        f"ratio = {two['ours'][0] / two['spconv'][0]:.2f}",
        f"- forward + backward (train mode): 1 thread {one['train'][1]:.1f} ms CPU, {threads} threads "
        f"{two['train'][0]:.1f} ms wall (spconv's CPU backward fails)",
        f"- voxelize: {t_vox:.1f} ms wall",
        f"- GEMM work {flops / 1e9:.2f} GFLOP per forward (2 * pairs * C_in * C_out from the kernel maps); "
        f"forward throughput vs torch.mm (8192x256 @ 256x256) timed in the same loop: 1 thread (CPU time) "
        f"{rate(one['ours'][1]):.0f} vs {peak_flop / one['mm'][1] / 1e6:.0f} MFLOP/ms "
        f"({rate(one['ours'][1]) * one['mm'][1] * 1e6 / peak_flop:.0%}); {threads} threads (wall) "
        f"{rate(two['ours'][0]):.0f} vs {peak_flop / two['mm'][0] / 1e6:.0f} MFLOP/ms "
        f"({rate(two['ours'][0]) * two['mm'][0] * 1e6 / peak_flop:.0%})",
        f"- timings: median of {args.runs} after one warm-up; ours, spconv, torch.mm and the training step take "
        f"turns",
    ]
    print("\n".join(lines))
    write_section("backbone", lines)


if __name__ == "__main__":
    main()
