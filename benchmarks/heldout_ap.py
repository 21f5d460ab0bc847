"""Held-out AP of trained checkpoints on the test splits of a generated dataset.

    python benchmarks/heldout_ap.py --data data/cpu --splits configs/data/cpu.yaml \\
        --checkpoint checkpoints/cpu_small_crossview.pt --checkpoint checkpoints/cpu_small_single.pt

For every checkpoint and split (default test_seen and test_novel) it predicts the chosen views of
every scene (``--anns``; the aux view drawn uniformly among the scene's other views with
``--seed``, the paper's protocol, so every checkpoint sees the same pairs), scores the dumps with
the project's AP evaluator and writes the table to the ``heldout_ap`` section of RESULTS.md
(``--section`` names another): AP, AP0.8, AP0.4 in percent, and the mean ``predict`` time per
frame.  With the AP goes its standard error over the split's scenes (the views of one scene are
correlated) and, from the second checkpoint on, the paired difference to the first one on the
same frames with its standard error: a gap within about two standard errors is inside what the
choice of test scenes can explain.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import write_section  # noqa: E402

from estimator.data.layout import SPLITS_HELP, resolve_splits, split_scenes  # noqa: E402
from estimator.data.reader import GraspNetReader  # noqa: E402
from estimator.evaluate import EvalConfig, SplitResult, evaluate_scenes  # noqa: E402
from estimator.inference import load  # noqa: E402
from estimator.train.predict import predict_frames  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--splits", default=None, help=SPLITS_HELP)
    parser.add_argument("--checkpoint", type=Path, action="append", required=True)
    parser.add_argument("--split", nargs="+", default=["test_seen", "test_novel"])
    parser.add_argument("--anns", nargs="+", type=int, default=[0, 8, 16, 24], help="views of each scene")
    parser.add_argument("--seed", type=int, default=0, help="seed of the aux-view draw")
    parser.add_argument("--section", default="heldout_ap", help="section of RESULTS.md to write")
    parser.add_argument("--contact-model", choices=["sdf", "mesh"], default="sdf",
                        help="force-closure contacts: sdf (graspnetAPI's, needs the models' textured.sdf) or mesh")
    args = parser.parse_args()
    splits, _ = resolve_splits(args.splits, args.data)
    reader = GraspNetReader(args.data)
    rows = []
    first: dict[str, dict[int, float]] = {}  # split -> the first checkpoint's per-scene AP
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="crossgrasp-heldout-") as tmp:
        for ckpt in args.checkpoint:
            estimator = load(ckpt)
            for split in args.split:
                scenes = split_scenes(split, splits)
                frames = [(s, a) for s in scenes for a in args.anns]
                dump = Path(tmp) / ckpt.stem / split
                timing = predict_frames(estimator, reader, frames, dump, "uniform", args.seed, progress=True)
                results = evaluate_scenes(dump, args.data, scenes, anns=args.anns,
                                          cfg=EvalConfig(contact_model=args.contact_model))
                r = SplitResult(split, results)
                per_frame = sum(t["seconds"] for t in timing) / len(timing)
                scene_ap = r.scene_ap()
                first.setdefault(split, scene_ap)
                gap = "-"
                if ckpt != args.checkpoint[0]:
                    diff = [scene_ap[s] - first[split][s] for s in scene_ap]
                    gap = f"{100 * np.mean(diff):+.2f} +- {100 * _standard_error(diff):.2f}"
                rows.append(f"| `{ckpt.name}` | {split} | {len(results)} | {100 * r.ap:.2f} +- "
                            f"{100 * _standard_error(list(scene_ap.values())):.2f} | {gap} | "
                            f"{100 * r.ap_at(0.8):.2f} | {100 * r.ap_at(0.4):.2f} | {per_frame:.3f} |")
                print(rows[-1], flush=True)
    lines = [
        f"- data: `{args.data}`, views {args.anns} of every scene of each split, aux view uniform among the "
        f"scene's other views (seed {args.seed}); force-closure contacts: {args.contact_model}; "
        f"{time.perf_counter() - t0:.0f} s wall",
        "",
        f"- AP +- its standard error over the split's scenes; AP - first = the paired difference to "
        f"`{args.checkpoint[0].name}` on the same frames, +- its standard error over scenes",
        "",
        "| checkpoint | split | frames | AP | AP - first | AP0.8 | AP0.4 | predict [s/frame] |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    print("\n".join(lines))
    write_section(args.section, lines)
    return 0


def _standard_error(values: list[float]) -> float:
    """Standard error of the mean of ``values`` (0 for fewer than two)."""
    return float(np.std(values, ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


if __name__ == "__main__":
    raise SystemExit(main())
