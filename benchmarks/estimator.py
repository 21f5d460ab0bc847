"""Two-view ``GraspEstimator.predict`` latency and peak memory at the paper and cpu_small sizes.

Usage:
    python benchmarks/estimator.py [--runs 3] [--no-write]

For each config (``configs/estimator/paper.yaml``, ``cpu_small.yaml``) and device (CPU, and
CUDA when available) a child process builds a randomly initialised estimator whose graspable
head is biased so that every point is a seed candidate (the full seed count: the realistic
worst case for a trained model) and its widths near 6 cm, then times ``predict(ref, aux, T_ref_aux)`` on a synthetic
tabletop seen from a top and a side view (after one warm-up call; median of ``--runs``) and
the network forward pass alone (wall time, default torch threads), and on CPU also the
process CPU time of ``predict`` on one thread, which hardly depends on the load of this
shared machine, and that time by stage (backbone, heads, FPS, grouping, alignment, token
embedding, attention or crop MLP, grasp head, decode, collision filter, the rest).  As a
same-run reference it also times the single-view network (``fusion: none``) of the same size and
the two-view network with two attention rounds (``post_L2``), all calls interleaved so that they
see the same machine load.  Memory, in a fresh process per network: the peak of one predict call
above the process with the model loaded (max RSS on CPU, ``torch.cuda.max_memory_allocated`` on
CUDA).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _results import median_times, write_section  # noqa: E402


def _look_at(eye, target) -> np.ndarray:
    """T_table_camera for a camera at ``eye`` looking at ``target`` (z forward, x right)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def tabletop(rng: np.random.Generator, points_per_view: int):
    """A 0.6 x 0.4 m table with 6 boxes; returns (ref (N, 3), aux (N, 3), T_ref_aux), each cloud in
    its own camera frame: ref 0.6 m above the centre, aux 0.4 m to the lower right (paper Sec. 4.3)."""
    parts = [np.column_stack([rng.uniform(-0.3, 0.3, 40000), rng.uniform(-0.2, 0.2, 40000), np.zeros(40000)])]
    for _ in range(6):
        c = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.12, 0.12), 0.0])
        size = rng.uniform(0.03, 0.09, 3)
        surface = rng.uniform(-0.5, 0.5, (6000, 3)) * size
        face = rng.integers(0, 3, 6000)
        surface[np.arange(6000), face] = np.sign(rng.uniform(-1, 1, 6000)) * size[face] / 2
        parts.append(surface + c + [0.0, 0.0, size[2] / 2])
    scene = np.concatenate(parts)
    T_table_ref = _look_at(np.array([0.0, 0.0, 0.6]), [0.0, 0.0, 0.0])
    T_table_aux = _look_at(np.array([0.28, -0.2, 0.22]), [0.0, 0.0, 0.0])
    views = []
    for T in (T_table_ref, T_table_aux):
        local = (scene - T[:3, 3]) @ T[:3, :3]
        views.append(local[rng.choice(len(local), 2 * points_per_view, replace=False)])
    return views[0], views[1], np.linalg.inv(T_table_ref) @ T_table_aux


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


# Networks timed per config: name -> (fusion, cross_view overrides).  ``post_L2`` is the two-view network with
# the configs' former two attention rounds (issue 12's "before"; the paper's Eq. 8 shows one SA + CA round).
NETWORKS = {"post": ("post", {}), "none": ("none", {}), "post_L2": ("post", {"num_rounds": 2})}


def _estimator(config_name: str, network: str, device: str):
    import torch

    from estimator.inference import GraspEstimator
    from estimator.model.config import load_estimator_config

    cfg = load_estimator_config(ROOT / "configs/estimator" / f"{config_name}.yaml")
    fusion, overrides = NETWORKS[network]
    model = dataclasses.replace(cfg.model, fusion=fusion,
                                cross_view=dataclasses.replace(cfg.model.cross_view, **overrides))
    cfg = dataclasses.replace(cfg, model=model)
    est = GraspEstimator.from_config(cfg, seed=0, device=device)
    with torch.no_grad():
        est.model.graspable.conv.bias.copy_(torch.tensor([-50.0, 50.0, 50.0]))
        cells = cfg.model.grid.num_angles * cfg.model.grid.num_depths
        est.model.grasp_head.conv_swad.bias[cells:] += 0.5  # width ~ 6 cm, so that not every grasp collides
    return est


def _time_child(config_name: str, device: str, runs: int, queue) -> None:
    """Median predict / forward times of the NETWORKS, calls interleaved so that all see the same
    machine load."""
    import torch

    ests = {f: _estimator(config_name, f, device) for f in NETWORKS}
    n = ests["post"].config.inference.num_points
    ref, aux, T = tabletop(np.random.default_rng(0), n)
    dev = torch.device(device)
    net_in = (torch.as_tensor(ref[:n], dtype=torch.float32, device=dev)[None],
              torch.as_tensor(aux[:n], dtype=torch.float32, device=dev)[None],
              torch.as_tensor(T, dtype=torch.float32, device=dev))
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)

    def forward(net: str, est) -> None:
        if NETWORKS[net][0] == "post":
            est.model(*net_in)
        else:
            est.model(net_in[0])
        sync()

    for est in ests.values():
        est.predict(ref, aux, T)  # warm-up
    with torch.inference_mode():
        # predict returns host arrays, so it ends synchronised; each forward waits for its kernels
        timed = median_times({key: fn for net, est in ests.items() for key, fn in (
            ((net, "predict"), lambda est=est: len(est.predict(ref, aux, T))),
            ((net, "forward"), lambda net=net, est=est: forward(net, est)))}, runs, warmup=False)
    if device == "cpu":
        # CPU time of one thread hardly depends on how many other processes share the cores
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        timed |= {(net, "cpu1"): t for net, t in median_times(
            {net: lambda est=est: est.predict(ref, aux, T) for net, est in ests.items()}, runs, warmup=False).items()}
        torch.set_num_threads(threads)
    queue.put({
        net: {
            "config": config_name, "device": device, "network": net, "points": n,
            "seeds": est.config.model.seeds.num_seeds,
            "params_m": sum(p.numel() for p in est.model.parameters()) / 1e6,
            "predict_s": timed[net, "predict"].wall_s,
            "forward_s": timed[net, "forward"].wall_s, "grasps": timed[net, "predict"].result,
            "predict_cpu1_s": timed[net, "cpu1"].cpu_s if device == "cpu" else None,
        } for net, est in ests.items()
    })


# Stages of predict timed by --breakdown: (stage, object path, function attribute wrapped); a module's
# forward is wrapped on the instance, a module-level function where its caller looks it up.
_STAGES = (
    ("backbone", "model.backbone", "forward_points"),
    ("graspable head", "model.graspable", "forward"),
    ("FPS seeds", "network", "farthest_point_sample"),
    ("approach head", "model.approach", "forward"),
    ("grouping", "fusion_module", "cylinder_group"),
    ("grouping", "grouping", "cylinder_group"),
    ("alignment", "fusion_module", "similarity_align"),
    ("token embedding", "model.fusion.token_proj", "forward"),
    ("token embedding", "model.fusion.pos_embed", "forward"),
    ("token embedding", "model.fusion.seed_proj", "forward"),
    ("attention", "model.fusion.mixer", "forward"),
    ("crop MLP", "model.crop.mlp", "forward"),
    ("grasp head", "model.grasp_head", "forward"),
    ("decode", "inference", "decode_grasps"),
    ("collision filter", "inference", "collision_mask"),
)


def _timed(acc: dict[str, float], stage: str, fn):
    """``fn`` that adds its process time to ``acc[stage]``."""
    def wrapper(*args, **kwargs):
        t = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[stage] = acc.get(stage, 0.0) + time.process_time() - t
    return wrapper


def _breakdown_child(config_name: str, runs: int, queue) -> None:
    """1-thread CPU time of each stage of predict (median over runs), for each of the NETWORKS.

    Each stage's function is wrapped with a process-time counter; "other" is the rest of predict
    (crop, point sampling, NMS, top-k, glue)."""
    import torch

    import estimator.inference as inference
    import estimator.model.fusion as fusion_module
    import estimator.model.grouping as grouping
    import estimator.model.network as network

    torch.set_num_threads(1)
    out = {}
    for net in NETWORKS:
        est = _estimator(config_name, net, "cpu")
        ref, aux, T = tabletop(np.random.default_rng(0), est.config.inference.num_points)
        roots = {"model": est.model, "network": network, "fusion_module": fusion_module, "grouping": grouping,
                 "inference": inference}
        acc: dict[str, float] = {}
        restore = []
        for stage, path, attr in _STAGES:
            obj = roots[path.split(".")[0]]
            for part in path.split(".")[1:]:
                obj = getattr(obj, part, None)
            if obj is None or not hasattr(obj, attr):
                continue  # a stage this network does not have
            fn = getattr(obj, attr)
            restore.append((obj, attr, fn))
            setattr(obj, attr, _timed(acc, stage, fn))
        est.predict(ref, aux, T)  # warm-up
        samples: dict[str, list[float]] = {}
        for _ in range(runs):
            acc.clear()
            t = time.process_time()
            est.predict(ref, aux, T)
            total = time.process_time() - t
            acc["other"] = total - sum(acc.values())
            acc["total"] = total
            for k, v in acc.items():
                samples.setdefault(k, []).append(v)
        for obj, attr, fn in reversed(restore):
            setattr(obj, attr, fn)
        out[net] = {k: statistics.median(v) for k, v in samples.items()}
    queue.put(out)


def _memory_child(config_name: str, device: str, net: str, queue) -> None:
    """Peak memory of one predict call above the process with the model loaded."""
    import torch

    est = _estimator(config_name, net, device)
    ref, aux, T = tabletop(np.random.default_rng(0), est.config.inference.num_points)
    loaded_mb = _rss_mb()
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    est.predict(ref, aux, T)
    if device == "cuda":
        queue.put((torch.cuda.max_memory_allocated() - base) / 2**20)
    else:
        queue.put(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - loaded_mb)  # Linux: KiB


def _child(target, *args):
    """Run ``target(*args, queue)`` in a fresh process (own max-RSS, no state shared) and return its result."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    result = queue.get(timeout=3600)
    proc.join(timeout=60)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="timed predict calls per setting (median)")
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = parser.parse_args()
    import torch

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    load_before = os.getloadavg()
    rows = []
    for device in devices:
        for name in ("cpu_small", "paper"):
            pair = _child(_time_child, name, device, args.runs)
            for net in NETWORKS:
                pair[net]["memory_mb"] = _child(_memory_child, name, device, net)
                print(json.dumps(pair[net]))
                rows.append(pair[net])
    lines = [
        "Random weights; graspable head biased so every point is a seed candidate (full seed count), widths ~6 cm.",
        "Synthetic tabletop, ref view 0.6 m above, aux view to the side; median of "
        f"{args.runs} calls after a warm-up, the networks' calls interleaved. `post` = two-view cross-view network as "
        "configured, `post_L2` = the same with two attention rounds (the configs' L before 2026-12-23), `none` = "
        "single-view GSNet network of the same size on the ref view (same-run reference). predict = crop + "
        "sampling + network + decode + collision filter + NMS + top-k; forward = network alone; 1-thread CPU = process "
        "CPU time of predict with torch on one thread (robust to machine load); memory = peak of "
        "one predict call above the process with the model loaded (CPU: max RSS; CUDA: max memory allocated).",
        "",
        f"1-min load average {load_before[0]:.1f} at the start and {os.getloadavg()[0]:.1f} at the end on "
        f"{os.cpu_count()} cores (this machine is shared: timings vary several-fold between runs).",
        "",
        "| config | device | network | points/view | seeds | params [M] | predict wall [s] | forward wall [s] | "
        "predict 1-thread CPU [s] | post/none (1-thread CPU; CUDA: wall) | memory [MB] | grasps |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ref = next(x for x in rows if x["config"] == r["config"] and x["device"] == r["device"]
                   and x["network"] == "none")
        key = "predict_cpu1_s" if r["device"] == "cpu" else "predict_s"
        cpu1 = f"{r['predict_cpu1_s']:.3f}" if r["predict_cpu1_s"] is not None else "-"
        lines.append(
            f"| {r['config']} | {r['device']} | {r['network']} | {r['points']} | {r['seeds']} | {r['params_m']:.2f} | "
            f"{r['predict_s']:.3f} | {r['forward_s']:.3f} | {cpu1} | {r[key] / ref[key]:.2f} | "
            f"{r['memory_mb']:.0f} | {r['grasps']} |")
    breakdown = {name: _child(_breakdown_child, name, args.runs) for name in ("cpu_small", "paper")}
    stages = list(dict.fromkeys([st for st, _, _ in _STAGES] + ["other", "total"]))
    columns = [(name, net) for name in breakdown for net in NETWORKS]
    lines += [
        "",
        "Two-view predict by stage, 1-thread CPU time [s] (median of the same calls; each stage's function timed, "
        "\"other\" = the rest of predict: crop, point sampling, NMS, top-k):",
        "",
        "| stage | " + " | ".join(f"{n} {f}" for n, f in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for stage in stages:
        cells = [breakdown[n][f].get(stage) for n, f in columns]
        lines.append(f"| {stage} | " + " | ".join("-" if c is None else f"{c:.3f}" for c in cells) + " |")
    print("\n".join(lines))
    if not args.no_write:
        write_section("estimator", lines)


if __name__ == "__main__":
    main()
