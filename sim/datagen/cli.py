"""``grasp-datagen``: synthetic datasets in the exact GraspNet-1Billion layout.

Example:
    grasp-datagen --out data/mini --preset mini --workers 2
    grasp-datagen --out data/cpu --preset cpu --workers 2 --shard 0/4
    grasp-datagen --out data/cpu_ag95 --preset cpu --label-gripper ag95 --workers 2
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from estimator.config import ConfigError
from estimator.data.reader import DatasetFileError, GraspNetReader
from sim.datagen.graspness import write_graspness
from sim.datagen.pipeline import generate
from sim.datagen.presets import load_preset


def _parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n, e.g. 0/4, got {text!r}") from None
    if not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"need 0 <= i < n, got {text!r}")
    return i, n


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="grasp-datagen", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="dataset root to write (or finish)")
    parser.add_argument("--preset", default="mini", help="mini | cpu | topdown | full, or a preset YAML path")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--shard", type=_parse_shard, default=(0, 1), help="i/n: scenes with id %% n == i")
    parser.add_argument("--force", action="store_true",
                        help="delete the dataset files already under --out (another preset's, say) and start over")
    parser.add_argument("--label-gripper", metavar="NAME",
                        help="gripper of the grasp labels instead of the preset's labels.gripper: a name in "
                             "configs/gripper/ (graspnet_eval, ag95) or a YAML path; the manifest records it")
    parser.add_argument("--graspness-only", action="store_true",
                        help="only write missing GSNet graspness files of an existing dataset (e.g. GraspNet-1Billion)")
    parser.add_argument("--camera", default="realsense", choices=["realsense", "kinect"],
                        help="camera for --graspness-only")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    start = time.perf_counter()
    try:
        if args.graspness_only:
            reader = GraspNetReader(args.out, camera=args.camera)
            index, count = args.shard
            scenes = [s for s in reader.scene_ids() if s % count == index]
            written = sum(write_graspness(reader, s) for s in tqdm(scenes, desc="graspness", unit="scene"))
            print(f"wrote {written} graspness files in {time.perf_counter() - start:.1f} s")
            return 0
        cfg = load_preset(args.preset)
        if args.label_gripper is not None:
            cfg = replace(cfg, labels=replace(cfg.labels, gripper=args.label_gripper))
        done = generate(args.out, cfg, workers=args.workers, shard=args.shard, force=args.force)
    except (ConfigError, DatasetFileError, ValueError) as exc:
        print(f"grasp-datagen: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"grasp-datagen: cannot write the dataset: {exc}", file=sys.stderr)
        return 1
    print(f"{cfg.name}: {len(done)} scenes x {cfg.views.count} views in {args.out} "
          f"({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
