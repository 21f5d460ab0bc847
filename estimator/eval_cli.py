"""``grasp-eval``: the GraspNet-1Billion AP protocol (graspnetAPI) on real or synthetic data.

The protocol itself is :mod:`estimator.evaluate`; this module is its command line and reports.

Outputs (``--out``): ``results.json`` (fractions in [0, 1]), ``results.md`` (percent, as papers
report), ``ap_vs_mu.png`` and ``frames.csv`` (one row per frame, to find weak views).

The scene splits come from ``--splits``, else from the dataset's own ``splits.yaml`` (which
``grasp-datagen`` writes), else GraspNet-1Billion's; a split whose scenes the dataset lacks is
refused before anything is evaluated.

Example:
    grasp-eval --dump runs/dump --data data/mini --split test_novel
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from estimator.config import ConfigError
from estimator.data.layout import SPLITS_HELP, resolve_splits, split_scenes
from estimator.data.reader import DatasetFileError, GraspNetReader
from estimator.evaluate import EvalConfig, SplitResult, check_model_files, evaluate_scenes
from estimator.io import check_writable


def _write_outputs(out: Path, results: list[SplitResult], cfg: EvalConfig) -> None:
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        r.name: {"frames": len(r.frames), "ap": r.ap, "ap_0.8": r.ap_at(0.8), "ap_0.4": r.ap_at(0.4),
                 "ap_per_mu": dict(zip((f"{m:.1f}" for m in cfg.frictions), r.ap_per_mu()))}
        for r in results
    }
    (out / "results.json").write_text(json.dumps({"frictions": list(cfg.frictions), "splits": summary}, indent=2))
    lines = ["| split | frames | AP | AP0.8 | AP0.4 |", "|---|---|---|---|---|"]
    lines += [f"| {r.name} | {len(r.frames)} | {100 * r.ap:.2f} | {100 * r.ap_at(0.8):.2f} | {100 * r.ap_at(0.4):.2f} |"
              for r in results]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    with (out / "frames.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["split", "scene", "ann", "ap", "ap_0.8", "ap_0.4", "n_dump", "n_nms", "n_evaluated",
                    "n_collision", "n_empty", "n_success_1.2"])
        for r in results:
            if r.name == "overall":
                continue
            for f in r.frames:
                one = SplitResult(r.name, [f], cfg.frictions)
                w.writerow([r.name, f.scene, f.ann, f"{one.ap:.6f}", f"{one.ap_at(0.8):.6f}", f"{one.ap_at(0.4):.6f}",
                            f.n_dump, f.n_nms, f.n_evaluated, f.n_collision, f.n_empty, int((f.mu > 0).sum())])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for r in results:
        ax.plot(cfg.frictions, [100 * v for v in r.ap_per_mu()], marker="o", label=r.name)
    ax.set_xlabel("friction coefficient mu")
    ax.set_ylabel("AP (%)")
    ax.set_title("AP vs mu")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "ap_vs_mu.png", dpi=100)
    plt.close(fig)


def _ranges(ids: Sequence[int]) -> str:
    """Sorted scene ids as compact ranges: ``0-71, 84``."""
    runs: list[list[int]] = []
    for s in sorted(ids):
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs) if runs else "none"


def _check_out(out: Path) -> None:
    """Refuse an output folder that cannot be written, before any evaluation runs."""
    if out.exists() and not out.is_dir():
        raise ConfigError("exists and is not a folder: choose a folder", source=f"--out {out}")
    try:
        check_writable(out / "results.json")
    except OSError as exc:
        raise ConfigError(f"cannot write there ({exc.strerror})", source=f"--out {out}") from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="grasp-eval", description=__doc__.split("\n\n")[0])
    parser.add_argument("--dump", required=True, type=Path, help="dump root (scene_XXXX/{camera}/NNNN.npy)")
    parser.add_argument("--data", required=True, type=Path, help="dataset root in the GraspNet layout")
    parser.add_argument("--split", nargs="+", default=None,
                        help="split name(s); default: every split except 'train' (and 'test', a union)")
    parser.add_argument("--splits", default=None, help=SPLITS_HELP)
    parser.add_argument("--camera", default="realsense", choices=["realsense", "kinect"])
    parser.add_argument("--anns", nargs="*", type=int, default=None, help="annotation ids (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: DUMP/eval)")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    out = args.out or args.dump / "eval"
    try:
        reader = GraspNetReader(args.data, camera=args.camera)
        splits, origin = resolve_splits(args.splits, args.data)
        names = args.split or [n for n in splits if n not in ("train", "test")]
        present = set(reader.scene_ids())
        for name in names:
            missing = [s for s in split_scenes(name, splits) if s not in present]
            if missing:
                hint = "" if args.splits is not None else \
                    "; pass --splits with the preset the data was made with (configs/data/<preset>.yaml)"
                raise ConfigError(f"split {name!r} ({origin}) needs scenes {_ranges(missing)}, which {args.data} does "
                                  f"not have (it has scenes {_ranges(present)}){hint}")
        _check_out(out)
        cfg = EvalConfig()
        check_model_files(args.data, sorted({s for n in names for s in split_scenes(n, splits)}), cfg, args.camera)
        results = []
        for name in names:
            frames = evaluate_scenes(args.dump, args.data, split_scenes(name, splits), camera=args.camera,
                                     anns=args.anns, cfg=cfg, workers=args.workers)
            results.append(SplitResult(name, frames, cfg.frictions))
        if len(results) > 1:
            results.append(SplitResult("overall", [f for r in results for f in r.frames], cfg.frictions))
    except (DatasetFileError, ConfigError, KeyError) as exc:
        print(f"grasp-eval: error: {exc}", file=sys.stderr)
        return 2
    try:
        _write_outputs(out, results, cfg)
    except OSError as exc:
        print(f"grasp-eval: could not write the results to {out}: {exc}", file=sys.stderr)
        return 1
    print((out / "results.md").read_text(), end="")
    print(f"wrote {out}/results.json, results.md, ap_vs_mu.png, frames.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
