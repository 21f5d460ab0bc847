"""Data benchmark: dataset generation throughput (scenes/hour) and evaluator throughput (frames/s).

Run::

    .venv/bin/python benchmarks/data.py                   # mini preset (seconds)
    .venv/bin/python benchmarks/data.py --cpu-shards 8     # also shard 0/8 of the cpu preset
    .venv/bin/python benchmarks/data.py --cpu-shards 1 --cpu-out data/cpu   # the whole cpu preset, kept

The generator is timed on the ``mini`` preset and, with ``--cpu-shards N``, on shard 0/N of the
``cpu`` preset (scenes with id % N == 0 and every object they need, ``--workers`` processes),
extrapolated to the whole preset as N x the shard time: an upper bound, since the shards share
most object labels, which only the first shard computes.  The evaluator is timed on the mini
frames with a dump of ground-truth grasps (the graspnetAPI protocol, 1 process); as a same-run
reference it also times the frames' ``GraspNetReader.frame`` loads, the floor any evaluator pays.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# Run as a script: its own folder gives _results, the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import write_section  # noqa: E402

from estimator.data.reader import GraspNetReader  # noqa: E402
from estimator.evaluate import dump_path, evaluate_scenes  # noqa: E402
from sim.datagen import generate, load_preset  # noqa: E402


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6


def _gt_dump(reader: GraspNetReader, out: Path) -> int:
    """Dump the 100 lowest-mu collision-free labelled grasps per object of every frame."""
    frames = 0
    for scene in reader.scene_ids():
        for ann in reader.ann_ids(scene):
            path = dump_path(out, scene, "realsense", ann)
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, reader.labelled_grasps(scene, ann).to_array())
            frames += 1
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cpu-shards", type=int, default=0, help="also time shard 0/N of the cpu preset")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cpu-out", type=Path, default=None,
                        help="keep the cpu shard here (must not exist yet; default: a temp folder)")
    args = parser.parse_args()
    if args.cpu_out is not None and args.cpu_out.exists():
        parser.error(f"--cpu-out {args.cpu_out} exists: a resumed run would not measure generation")
    lines = []
    with tempfile.TemporaryDirectory(prefix="bench-data-") as tmp:
        tmp = Path(tmp)
        mini = load_preset("mini")
        start = time.perf_counter()
        generate(tmp / "mini", mini, workers=1)
        dt = time.perf_counter() - start
        lines.append(f"- datagen mini: {mini.num_scenes} scenes x {mini.views.count} views in {dt:.1f} s "
                     f"= {3600 * mini.num_scenes / dt:.0f} scenes/hour (1 process, {_size_mb(tmp / 'mini'):.1f} MB)")
        reader = GraspNetReader(tmp / "mini")
        n = _gt_dump(reader, tmp / "dump")
        start = time.perf_counter()
        frames = evaluate_scenes(tmp / "dump", tmp / "mini", reader.scene_ids())
        dt_eval = time.perf_counter() - start
        start = time.perf_counter()
        for scene in reader.scene_ids():
            for ann in reader.ann_ids(scene):
                reader.frame(scene, ann)
        dt_load = time.perf_counter() - start
        lines.append(f"- grasp-eval: {n} frames in {dt_eval:.2f} s = {n / dt_eval:.2f} frames/s (1 process, "
                     f"{np.mean([f.n_evaluated for f in frames]):.0f} grasps evaluated per frame); reference "
                     f"frame loading {n / dt_load:.0f} frames/s, ratio eval/load time {dt_eval / dt_load:.0f}x")
        if args.cpu_shards:
            cpu = load_preset("cpu")
            cpu_root = args.cpu_out or tmp / "cpu"
            start = time.perf_counter()
            done = generate(cpu_root, cpu, workers=args.workers, shard=(0, args.cpu_shards))
            dt = time.perf_counter() - start
            size = _size_mb(cpu_root)
            lines.append(f"- datagen cpu shard 0/{args.cpu_shards}: {len(done)} scenes x {cpu.views.count} views "
                         f"({len(list((cpu_root / 'grasp_label').glob('*.npz')))} objects labelled) in "
                         f"{dt / 60:.1f} min with {args.workers} workers = {3600 * len(done) / dt:.0f} scenes/hour, "
                         f"{size:.0f} MB")
            if args.cpu_shards > 1:
                lines.append(f"- cpu preset extrapolated (x{args.cpu_shards}, an upper bound): "
                             f"{args.cpu_shards * dt / 3600:.2f} h, ~{args.cpu_shards * size / 1e3:.1f} GB "
                             f"({cpu.num_scenes} scenes x {cpu.views.count} views)")
    print("\n".join(lines))
    write_section("data", lines)


if __name__ == "__main__":
    main()
