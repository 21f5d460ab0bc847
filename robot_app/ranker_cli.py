"""``grasp-ranker``: label the app's candidates in the analytic mock, and train a grasp ranker on them.

    grasp-ranker collect --config configs/app/mock_demo.yaml --seeds 1000-1199 --objects seen --out data/ranker
    grasp-ranker train --data data/ranker --out checkpoints/grasp_ranker.pt [--epochs 20] [--val-fraction 0.15]
                       [--init checkpoints/grasp_ranker.pt]   # fine-tune the shipped ranker instead
    grasp-ranker eval --ranker checkpoints/grasp_ranker.pt [runs/other.pt ...] --data data/ranker_dev [--symmetric]

``collect`` runs the app on mock scenes (the config's estimator, noise and camera-mount error, the
scene seed replaced, objects from ``--objects``) and, at every cycle, labels each candidate that
passed selection's filters with the analytic mock's verdict at the pose and opening the robot
would execute (``MockWorld.analytic_grasps``), beside its ranker features
(``estimator.ranker.candidate_features``).  One file per seed, ``seed_<N>.npz``; seeds already
collected are skipped, so an interrupted run continues where it stopped.

``train`` fits ``estimator.ranker.RankerNet`` on them, the cycles of ``--val-fraction`` of the seeds
held out to pick the epoch (top-1 hold rate), and writes the checkpoint (weights, config, the
data's seeds and the history; no optimizer state) atomically.

``eval`` scores rankers on collected cycles (collect them with seeds and objects no ranker was trained
on): how often each cycle's first choice holds (the first ranker's paired difference beside the
others, +- its standard error over the cycles), the log loss, what each ``selection.min_probability``
would keep, and the calibration.  The first choice is among the labelled candidates, before
planning; the app tries the next one when a choice does not plan.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from estimator.config import ConfigError, int_at_least
from estimator.io import atomic_write
from estimator.model.checkpoint import CheckpointError
from robot_app.app_config import AppConfig, load_app_config
from robot_app.backends.registry import parse_mock
from robot_app.clutter import CandidateView
from robot_app.clutter_bench import parse_seeds
from robot_app.session import open_session

EXIT_OK, EXIT_USAGE = 0, 2
FILE_KEYS = ("grid", "scalars", "held", "cycle")


class _Labeller:
    """``on_candidates`` of one session: each cycle's filtered candidates, featurised and labelled."""

    def __init__(self, ranker_config) -> None:
        self.ranker_config = ranker_config
        self.session = None  # set once the session is open
        self.features, self.held, self.cycle = [], [], []

    def __call__(self, view: CandidateView) -> None:
        from estimator.ranker import candidate_features

        if not view.ranked:
            return
        idx = np.array([i for i, _ in view.ranked])
        self.held.append(self.session.devices.mock_world.candidates_held(view.ranked, view.grasps_ref.width))
        self.features.append(candidate_features(view.surface, view.grasps_ref[idx], self.ranker_config))
        self.cycle.append(np.full(len(idx), view.cycle))


def collect_seed(cfg: AppConfig, seed: int, out: Path, ranker_config) -> int:
    """Run one mock scene; write ``out/seed_<seed>.npz`` (grid float16, scalars, held, cycle) atomically.
    Returns the number of candidates labelled."""
    from estimator.ranker import RankerFeatures

    label = _Labeller(ranker_config)
    with (tempfile.TemporaryDirectory(prefix="grasp-ranker-") as tmp,
          open_session(cfg, run_dir=Path(tmp) / "run", seed=seed, report=False, on_candidates=label) as session):
        label.session = session
        session.run()
    f = RankerFeatures.concatenate(label.features, ranker_config)
    arrays = {"grid": f.grid.astype(np.float16), "scalars": f.scalars,
              "held": np.concatenate(label.held) if label.held else np.zeros(0, bool),
              "cycle": np.concatenate(label.cycle) if label.cycle else np.zeros(0, np.int64)}
    atomic_write(out / f"seed_{seed}.npz", lambda fh: np.savez_compressed(fh, **arrays))
    return len(f)


def load_collected(folders: Sequence[Path]):
    """(features, held (N,), group (N,) = seed * 1000 + cycle, seeds) of every ``seed_<N>.npz`` in
    ``folders``, in seed order.

    Raises:
        FileNotFoundError: a folder without such files.
        ValueError: a file without the expected arrays, or a seed in two folders (named).
    """
    from estimator.ranker import RankerFeatures

    by_seed: dict[int, Path] = {}
    for folder in folders:
        files = list(folder.glob("seed_*.npz"))
        if not files:
            raise FileNotFoundError(f"no seed_<N>.npz files in {folder} (run grasp-ranker collect first)")
        for path in files:
            seed = int(path.stem.split("_")[1])
            if seed in by_seed:
                raise ValueError(f"seed {seed} is in both {by_seed[seed].parent} and {folder}")
            by_seed[seed] = path
    grids, scalars, held, group, seeds = [], [], [], [], []
    for seed, path in sorted(by_seed.items()):
        with np.load(path) as data:
            missing = [k for k in FILE_KEYS if k not in data]
            if missing:
                raise ValueError(f"{path}: missing array(s) {', '.join(missing)}")
            grids.append(data["grid"])
            scalars.append(data["scalars"])
            held.append(data["held"].astype(bool))
            group.append(seed * 1000 + data["cycle"].astype(np.int64))
        seeds.append(seed)
    features = RankerFeatures(np.concatenate(grids), np.concatenate(scalars))
    return features, np.concatenate(held), np.concatenate(group), seeds


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="grasp-ranker", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="label the app's candidates in the analytic mock")
    c.add_argument("--config", type=Path, default=Path("configs/app/mock_demo.yaml"), help="app config (mock backend)")
    c.add_argument("--seeds", required=True, help="scene seeds, e.g. 1000-1199 (keep them apart from benchmark seeds)")
    c.add_argument("--objects", choices=("seen", "novel", "all"), default="seen",
                   help="object split of the scenes (default seen: the benchmarks use novel objects)")
    c.add_argument("--out", type=Path, required=True, help="folder for seed_<N>.npz")
    t = sub.add_parser("train", help="train a ranker on collected candidates")
    t.add_argument("--data", type=Path, nargs="+", required=True, help="folder(s) written by collect")
    t.add_argument("--out", type=Path, required=True, help="checkpoint to write")
    t.add_argument("--epochs", type=int_at_least(1), default=20)
    # a batch of one cannot pass batch norm
    t.add_argument("--batch", type=int_at_least(2), default=256)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--val-fraction", type=float, default=0.15, help="fraction of the seeds held out (default 0.15)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int_at_least(1), default=None, help="torch CPU threads (default: torch's)")
    t.add_argument("--init", type=Path, default=None,
                   help="fine-tune: start from this ranker checkpoint's weights (e.g. after the app changed)")
    e = sub.add_parser("eval", help="score rankers on collected candidates")
    e.add_argument("--ranker", type=Path, nargs="+", required=True,
                   help="ranker checkpoint(s); the others are compared with the first")
    e.add_argument("--data", type=Path, nargs="+", required=True, help="folder(s) written by collect")
    e.add_argument("--symmetric", action="store_true",
                   help="average each ranker over the gripper's four symmetric copies (diagnostic; the app does not)")
    e.add_argument("--threads", type=int_at_least(1), default=None, help="torch CPU threads (default: torch's)")
    return parser


def _collect(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from estimator.ranker import RankerConfig

    cfg = load_app_config(args.config)
    if cfg.backend != "mock" or parse_mock(cfg.mock).physics != "none":
        print("grasp-ranker: collect needs the analytic mock (backend: mock, mock.physics: none)", file=sys.stderr)
        return EXIT_USAGE
    mock = dict(cfg.mock)
    mock["scene"] = {**mock.get("scene", {}), "object_split": args.objects}
    # every candidate is labelled, the ones the config's ranker would not try too
    cfg = dataclasses.replace(cfg, mock=mock, selection=cfg.selection.without_probability_floors())
    seeds = parse_seeds(args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    todo = [s for s in seeds if not (args.out / f"seed_{s}.npz").exists()]
    if len(todo) < len(seeds):
        print(f"grasp-ranker: {len(seeds) - len(todo)} of {len(seeds)} seeds already in {args.out}", flush=True)
    total = 0
    bar = tqdm(todo, desc="collect", unit="scene", file=sys.stderr)
    for seed in bar:
        n = collect_seed(cfg, seed, args.out, RankerConfig())
        total += n
        bar.set_postfix(candidates=total)
    return EXIT_OK


def _grids_fit(data: Sequence[Path], features, config, who: str) -> bool:
    """Whether the collected grids have ``config``'s shape; if not, says so in one line on stderr."""
    expected = (4, *config.shape)
    if features.grid.shape[1:] == expected:
        return True
    print(f"grasp-ranker: {' '.join(map(str, data))} hold grids of shape {features.grid.shape[1:]}, "
          f"{who} expects {expected}", file=sys.stderr)
    return False


def _train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import torch

    from estimator.ranker import RankerConfig, load_ranker, train_ranker

    if not 0 <= args.val_fraction < 1:
        print(f"grasp-ranker: --val-fraction must be in [0, 1), got {args.val_fraction}", file=sys.stderr)
        return EXIT_USAGE
    if not (np.isfinite(args.lr) and args.lr > 0):
        print(f"grasp-ranker: --lr must be a positive number, got {args.lr}", file=sys.stderr)
        return EXIT_USAGE
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    features, held, group, seeds = load_collected(args.data)
    init = load_ranker(args.init) if args.init is not None else None
    config = RankerConfig() if init is None else init.config
    if not _grids_fit(args.data, features, config, "the ranker"):
        return EXIT_USAGE
    rng = np.random.default_rng(args.seed)
    val_seeds = sorted(rng.choice(seeds, size=int(round(args.val_fraction * len(seeds))), replace=False).tolist())
    val_groups = np.unique(group[np.isin(group // 1000, val_seeds)])
    print(f"grasp-ranker: {len(held)} candidates ({held.mean():.1%} hold) from {len(seeds)} seeds; "
          f"{len(val_seeds)} seeds held out", flush=True)

    def progress(row: dict) -> None:
        print("epoch {epoch:3d}  ".format(**row)
              + ("train loss {train_loss:.4f}".format(**row) if "train_loss" in row else "(--init as it is)")
              + ("  val loss {val_loss:.4f}  val top-1 {val_top1:.3f}".format(**row) if "val_top1" in row else ""),
              flush=True)

    t0 = time.perf_counter()
    result = train_ranker(features, held, group, config=config, val_groups=val_groups, epochs=args.epochs,
                          batch=args.batch, lr=args.lr, seed=args.seed, init=init, progress=progress)
    result.ranker.metadata.update({
        "command": " ".join(["grasp-ranker", *argv]), "data": [str(d) for d in args.data],
        "seeds": [min(seeds), max(seeds), len(seeds)], "val_seeds": val_seeds,
        "candidates": int(len(held)), "held_fraction": float(held.mean()), "epochs": args.epochs,
        "lr": args.lr, "batch": args.batch, "seed": args.seed, "wall_s": round(time.perf_counter() - t0, 1),
        "init": None if args.init is None else str(args.init),
        "history": result.history,
    })
    result.ranker.save(args.out)
    print(f"grasp-ranker: wrote {args.out}")
    return EXIT_OK


def _pct(fraction: float) -> str:
    """A share in percent; ``-`` where nothing was counted (NaN)."""
    return "-" if np.isnan(fraction) else f"{100 * fraction:.1f} %"


def _evaluate(args: argparse.Namespace) -> int:
    import torch

    from estimator.ranker import load_ranker, ranking_summary

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    rankers = [load_ranker(path) for path in args.ranker]
    features, held, group, seeds = load_collected(args.data)
    if not all(_grids_fit(args.data, features, r.config, str(path))
               for path, r in zip(args.ranker, rankers, strict=True)):
        return EXIT_USAGE
    summaries = [ranking_summary(r.probability_of(features, symmetric=args.symmetric), held, group) for r in rankers]
    first = summaries[0]
    print(f"grasp-ranker: {len(held)} candidates ({_pct(held.mean())} hold) in {first['cycles']} cycles of "
          f"{len(seeds)} seeds" + (", each ranker averaged over the four symmetric copies" if args.symmetric else ""))
    thresholds = [row["t"] for row in first["thresholds"]]
    print("\n| ranker | first choice holds | minus the first ranker [points] | log loss | "
          + " | ".join(f"first rated >= {t:g}: cycles / holds" for t in thresholds) + " |")
    print("|---|---|---|---|" + "---|" * len(thresholds))
    for path, summary in zip(args.ranker, summaries, strict=True):
        d = summary["first_held"].astype(float) - first["first_held"]
        paired = "" if summary is first else f"{100 * d.mean():+.1f} +- {100 * d.std(ddof=1) / np.sqrt(len(d)):.1f}"
        print(f"| {path} | {_pct(summary['top1'])} | {paired} | {summary['log_loss']:.4f} | "
              + " | ".join(f"{_pct(row['share'])} / {_pct(row['held'])}" for row in summary["thresholds"]) + " |")
    for path, summary in zip(args.ranker, summaries, strict=True):
        print(f"\ncalibration of {path}, all candidates\n\n"
              "| probability | candidates | mean probability | hold |\n|---|---|---|---|")
        for row in summary["calibration"]:
            mean_p = "-" if np.isnan(row["mean_p"]) else f"{row['mean_p']:.3f}"
            print(f"| {row['low']:.1f}-{row['high']:.1f} | {row['candidates']} | {mean_p} | {_pct(row['held'])} |")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:
        commands = {"collect": _collect, "train": lambda a: _train(a, argv), "eval": _evaluate}
        return commands[args.command](args)
    except (ConfigError, ValueError, FileNotFoundError, CheckpointError) as exc:
        print(f"grasp-ranker: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
