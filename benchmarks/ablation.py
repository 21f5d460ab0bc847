"""The paper's ablation (Table 2) and its corner-view analysis (Fig. 4) on held-out synthetic scenes.

    python benchmarks/ablation.py train --row 1            # one row (= make ablation ROW=1)
    python benchmarks/ablation.py train --row 1 --seed 1   # the same row, another seed (run-to-run spread)
    python benchmarks/ablation.py eval                     # every trained row -> RESULTS.md + two PNGs
    python benchmarks/ablation.py all --quick              # smoke run of every row in minutes

Every row is ``grasp-train`` on ``configs/estimator/cpu_small.yaml`` with the row's ``--set``
switches, the same data (``--data``, the ``cpu`` preset's ``train`` split), the same number of steps
(``--steps``) and the same seed; it trains into ``runs/ablation/row<N>-seed<S>/`` and resumes there
after a stop.  ``eval`` predicts the same ``test_seen`` / ``test_novel`` frames with every trained row
(the aux view drawn uniformly among the scene's other views with ``--aux-seed``, the paper's
protocol), scores them with the project's graspnetAPI-equivalent evaluator (SDF contacts), caches the
per-frame AP next to each model, and writes the ``ablation`` section of RESULTS.md with
``ablation_fig4.png`` (the frames where the baseline scores below 40 AP) and
``ablation_elevation.png`` (AP against the reference view's elevation).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _results import RESULTS, repo_path, write_section  # noqa: E402

from estimator.config import int_at_least  # noqa: E402
from estimator.data.layout import SPLITS_HELP, resolve_splits, split_scenes  # noqa: E402
from estimator.data.reader import GraspNetReader  # noqa: E402
from estimator.evaluate import EvalConfig, evaluate_scenes  # noqa: E402
from estimator.io import atomic_write_text  # noqa: E402

BASE_CONFIG = ROOT / "configs" / "estimator" / "cpu_small.yaml"
SELF_OFF = ("loss.spacon=false", "loss.dirdis=false")
POST = ("model.fusion=post", "model.cross_view.aux_view=true")


@dataclass(frozen=True)
class Row:
    """One row of Table 2: its label in the paper and the ``grasp-train --set`` switches."""

    label: str
    sets: tuple[str, ...]


# The paper's Table 2 in its order.  Rows 3-4 train with the aux view (for the self-supervised
# terms) but infer from the reference view alone; rows 5-7 are post-fusion.  Without CylReg the
# tokens carry Cartesian gripper-frame xyz; without AltAtt each group is max-pooled over its tokens.
ROWS: dict[int, Row] = {
    1: Row("single-view baseline", ("model.fusion=none", *SELF_OFF)),
    2: Row("pre-fusion of the two clouds", ("model.fusion=pre", *SELF_OFF)),
    3: Row("+ SpaCon (single-view inference)", ("model.fusion=none", "loss.spacon=true", "loss.dirdis=false")),
    4: Row("+ SpaCon + DirDis (single-view inference)", ("model.fusion=none", "loss.spacon=true", "loss.dirdis=true")),
    5: Row("+ SimAli with the aux view", (*POST, "model.cross_view.simali=true", "model.cross_view.cylreg=false",
                                          "model.cross_view.altatt=false")),
    6: Row("+ CylReg", (*POST, "model.cross_view.simali=true", "model.cross_view.cylreg=true",
                        "model.cross_view.altatt=false")),
    7: Row("+ AltAtt (the full model)", (*POST, "model.cross_view.simali=true", "model.cross_view.cylreg=true",
                                         "model.cross_view.altatt=true")),
}
BASELINE, PRE, FULL = 1, 2, 7
LOW_AP = 40.0  # Fig. 4: the frames where the baseline scores below 40 AP
DEFAULT_STEPS = 1000
QUICK_STEPS = 3


def run_dir(out: Path, row: int, seed: int) -> Path:
    return out / f"row{row}-seed{seed}"


def train_command(row: int, seed: int, args: argparse.Namespace) -> list[str]:
    """The ``grasp-train`` command line of one row (without the console-script name)."""
    sets = [*ROWS[row].sets, f"train.seed={seed}", "train.val_frames=0"]
    cmd = ["--config", str(args.config), "--data", str(args.data), "--out", str(run_dir(args.out, row, seed)),
           "--max-steps", str(args.steps), "--threads", str(args.threads)]
    if args.splits:
        cmd += ["--splits", str(args.splits)]
    for s in sets:
        cmd += ["--set", s]
    return cmd


def train(row: int, seed: int, args: argparse.Namespace) -> int:
    """Train one row (resuming an interrupted run); a finished run of the same budget is kept."""
    out = run_dir(args.out, row, seed)
    summary = out / "summary.json"
    if summary.is_file() and json.loads(summary.read_text())["step"] >= args.steps:
        print(f"row {row} seed {seed}: already trained ({out}/model.pt)")
        return 0
    cmd = train_command(row, seed, args) + (["--resume"] if (out / "last.pt").is_file() else [])
    print(f"row {row} seed {seed} ({ROWS[row].label}): grasp-train {shlex.join(cmd)}", flush=True)
    return subprocess.run([sys.executable, "-m", "estimator.train.cli", *cmd], check=False).returncode


# ---- evaluation --------------------------------------------------------------------------------

def elevation_deg(reader: GraspNetReader, scene: int, ann: int) -> float:
    """Elevation of the reference camera's viewing direction above the table plane [deg]."""
    T_table_cam = reader.cam0_wrt_table(scene) @ reader.camera_poses(scene)[ann]
    return float(np.degrees(np.arcsin(np.clip(-T_table_cam[2, 2], -1.0, 1.0))))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def evaluate_run(run: Path, reader: GraspNetReader, splits: dict, args: argparse.Namespace) -> dict:
    """Per-frame AP of one trained row on every eval split, cached in ``run/eval.json``."""
    from estimator.inference import load
    from estimator.train.predict import predict_frames

    model = run / "model.pt"
    key = {"model_sha256": _sha256(model), "data": str(Path(args.data).resolve()), "anns": args.anns,
           "aux_seed": args.aux_seed, "splits": args.split, "contact_model": "sdf"}
    cache = run / "eval.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("key") == key:
            return cached
    estimator = load(model)
    frames_out: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="crossgrasp-ablation-") as tmp:
        for split in args.split:
            scenes = split_scenes(split, splits)
            frames = [(s, a) for s in scenes for a in args.anns]
            timing = predict_frames(estimator, reader, frames, Path(tmp) / split, "uniform", args.aux_seed,
                                    progress=True)
            seconds = {(t["scene"], t["ref"]): t["seconds"] for t in timing}
            results = evaluate_scenes(Path(tmp) / split, args.data, scenes, anns=args.anns,
                                      cfg=EvalConfig(contact_model="sdf"))
            for r in results:
                frames_out.append({"split": split, "scene": r.scene, "ann": r.ann,
                                   "ap": 100 * float(r.accuracy.mean()),
                                   "ap08": 100 * float(r.accuracy[:, _col(0.8)].mean()),
                                   "ap04": 100 * float(r.accuracy[:, _col(0.4)].mean()),
                                   "elevation_deg": elevation_deg(reader, r.scene, r.ann),
                                   "predict_s": seconds[(r.scene, r.ann)]})
    summary = json.loads((run / "summary.json").read_text())
    result = {"key": key, "frames": frames_out, "train_wall_s": summary["wall_s"], "steps": summary["step"]}
    atomic_write_text(cache, json.dumps(result, indent=1))
    return result


def _col(mu: float) -> int:
    frictions = np.asarray(EvalConfig().frictions)
    return int(np.argmin(np.abs(frictions - mu)))


def _mean(frames: list[dict], split: str, key: str) -> float:
    values = [f[key] for f in frames if f["split"] == split]
    return float(np.mean(values)) if values else float("nan")


def _trained_runs(out: Path, steps: int) -> dict[int, dict[int, Path]]:
    """row -> seed -> run folder, for the finished runs of this step budget."""
    found: dict[int, dict[int, Path]] = {}
    for row in ROWS:
        for run in sorted(out.glob(f"row{row}-seed*")):
            summary = run / "summary.json"
            if summary.is_file() and json.loads(summary.read_text())["step"] == steps and (run / "model.pt").is_file():
                found.setdefault(row, {})[int(run.name.rsplit("seed", 1)[1])] = run
    return found


def evaluate(args: argparse.Namespace) -> int:
    splits, _ = resolve_splits(args.splits, args.data)
    reader = GraspNetReader(args.data)
    runs = _trained_runs(args.out, args.steps)
    if args.rows:  # fill the per-model caches only (e.g. while other rows still train)
        for row in args.rows:
            for seed, run in sorted(runs.get(row, {}).items()):
                frames = evaluate_run(run, reader, splits, args)["frames"]
                aps = ", ".join(f"{split} AP {_mean(frames, split, 'ap'):.2f}" for split in args.split)
                print(f"row {row} seed {seed}: {aps}", flush=True)
        return 0
    if BASELINE not in runs:
        print(f"ablation: error: no finished row {BASELINE} (baseline) of {args.steps} steps under {args.out}; "
              f"train it first: python benchmarks/ablation.py train --row {BASELINE}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    evals = {row: {seed: evaluate_run(run, reader, splits, args) for seed, run in seeds.items()}
             for row, seeds in sorted(runs.items())}
    lines = report(evals, args)
    lines.insert(0, f"- evaluation: {time.perf_counter() - t0:.0f} s wall (cached per model in eval.json)")
    print("\n".join(lines))
    if args.results is None:
        write_section("ablation", lines)
    else:
        args.results.write_text("\n".join(lines) + "\n")
    return 0


def _split_ap(evals_row: dict[int, dict], split: str, key: str = "ap") -> tuple[float, float | None]:
    """(mean over seeds, half the range over seeds or None with one seed) of a split's AP."""
    values = [_mean(e["frames"], split, key) for e in evals_row.values()]
    return float(np.mean(values)), (0.5 * (max(values) - min(values)) if len(values) > 1 else None)


def _per_frame(evals_row: dict[int, dict]) -> dict[tuple[str, int, int], float]:
    """(split, scene, ann) -> AP, averaged over the row's seeds."""
    acc: dict[tuple[str, int, int], list[float]] = {}
    for e in evals_row.values():
        for f in e["frames"]:
            acc.setdefault((f["split"], f["scene"], f["ann"]), []).append(f["ap"])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def report(evals: dict[int, dict[int, dict]], args: argparse.Namespace) -> list[str]:
    splits = args.split
    header = ["row", "components", "seeds"]
    for split in splits:
        header += [f"{split} AP", "AP0.8", "AP0.4", "vs prev", "vs base"]
    header += ["predict [s/frame]", "train [min]"]
    lines = [
        f"- budget: every row {args.steps} steps of `grasp-train` (batch 1, seed 0 unless listed), "
        f"`{repo_path(args.config)}` with the "
        f"row's switches, data `{repo_path(args.data)}` (train split, {_train_frames(args)} frames: "
        f"{args.steps / _train_frames(args):.2f} epoch); 1 thread per run",
        f"- eval: views {args.anns} of every scene of {', '.join(splits)}; aux view uniform among the "
        f"scene's other views (seed {args.aux_seed}); AP in percent, SDF force-closure contacts",
        "- switches: rows 3-4 train with the aux view (for the self-supervised terms only) and infer from the "
        "reference view alone; rows 5-7 are post-fusion; without CylReg the tokens carry Cartesian gripper-frame "
        "xyz, without AltAtt each group is max-pooled over its tokens",
        "- rows with two seeds show mean +- half the range",
        "- predict and train times were taken while other rows trained and were scored on the same 2 cores "
        "(load 5-6): compare them loosely",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    prev: dict[str, float] = {}
    base = {s: _split_ap(evals[BASELINE], s)[0] for s in splits}
    for row in ROWS:
        if row not in evals:
            lines.append(f"| {row} | {ROWS[row].label} | not trained |" + " |" * (len(header) - 3))
            continue
        cells = [str(row), ROWS[row].label, ",".join(str(s) for s in sorted(evals[row]))]
        for split in splits:
            ap, spread = _split_ap(evals[row], split)
            cells.append(f"{ap:.2f}" + (f" +- {spread:.2f}" if spread is not None else ""))
            cells += [f"{_split_ap(evals[row], split, key)[0]:.2f}" for key in ("ap08", "ap04")]
            cells.append(f"{ap - prev[split]:+.2f}" if split in prev else "")
            cells.append(f"{ap - base[split]:+.2f}" if row != BASELINE else "")
            prev[split] = ap
        frames = [f for e in evals[row].values() for f in e["frames"]]
        cells.append(f"{np.mean([f['predict_s'] for f in frames]):.3f}")
        cells.append(f"{np.mean([e['train_wall_s'] for e in evals[row].values()]) / 60:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *spread_statement(evals, splits), "",
              f"Limits: every row is the `cpu_small` network (4096-point clouds) after "
              f"{args.steps} steps, far from converged (the shipped cross-view checkpoint, 6210 steps, scores "
              "39.25 / 41.38 on the same splits); rows 2-6 have one seed; the data are 96 synthetic scenes "
              "(procedural and YCB-like meshes, simulated D435 noise). Read the table as what each component "
              "does early in training here, not as the paper's converged numbers.", ""]
    if FULL in evals:
        lines += fig4(evals, args)
    lines += elevation_plot(evals, args)
    lines += ["", "Commands, one per row (each resumes after a stop; `make ablation ROW=N` is the same):", ""]
    for row in ROWS:
        lines.append(f"- row {row}: `python benchmarks/ablation.py train --row {row}`")
    lines.append(f"- spread: `python benchmarks/ablation.py train --row {BASELINE} --seed 1` and "
                 f"`... --row {FULL} --seed 1`; then `python benchmarks/ablation.py eval`")
    return lines


def _train_frames(args: argparse.Namespace) -> int:
    splits, _ = resolve_splits(args.splits, args.data)
    reader = GraspNetReader(args.data)
    return sum(len(reader.ann_ids(s)) for s in split_scenes("train", splits))


def spread_statement(evals: dict[int, dict[int, dict]], splits: list[str]) -> list[str]:
    """Each row's gain over the previous row against the run-to-run spread (seeds of rows 1 and 7)."""
    spreads = [s for row in (BASELINE, FULL) if row in evals for split in splits
               if (s := _split_ap(evals[row], split)[1]) is not None]
    if not spreads:
        return ["Run-to-run spread: not measured (train rows 1 and 7 with --seed 1)."]
    spread = 2 * max(spreads)  # the full seed-to-seed difference, the larger of the two rows
    out = [f"Run-to-run spread: the two seeds of rows {BASELINE}/{FULL} differ by up to {spread:.2f} AP on a split; "
           f"a gain counts below only when it exceeds that on both splits."]
    previous = None
    for row in ROWS:
        if row not in evals:
            continue
        if previous is not None:
            gains = [_split_ap(evals[row], s)[0] - _split_ap(evals[previous], s)[0] for s in splits]
            verdict = ("helps" if min(gains) > spread else "hurts" if max(gains) < -spread
                       else "within the spread")
            out.append(f"- row {row} ({ROWS[row].label}) vs row {previous}: "
                       + ", ".join(f"{s} {g:+.2f}" for s, g in zip(splits, gains)) + f" -> {verdict}")
        previous = row
    return out


def fig4(evals: dict[int, dict[int, dict]], args: argparse.Namespace) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base, full = _per_frame(evals[BASELINE]), _per_frame(evals[FULL])
    keys = sorted(base.keys() & full.keys())
    gain_all = np.array([full[k] - base[k] for k in keys])
    low = [k for k in keys if base[k] < LOW_AP]
    gain_low = np.array([full[k] - base[k] for k in low])
    png = args.plots / "ablation_fig4.png"
    fig, ax = plt.subplots(figsize=(8, 3.5))
    order = np.argsort(-gain_low) if len(low) else []
    ax.bar(range(len(low)), gain_low[order] if len(low) else [], color="tab:blue")
    ax.axhline(float(gain_low.mean()) if len(low) else 0.0, color="tab:red", label="mean gain, these frames")
    ax.axhline(float(gain_all.mean()), color="tab:gray", ls="--", label="mean gain, all frames")
    ax.set_xlabel(f"frames where the baseline scores below {LOW_AP:.0f} AP (sorted)")
    ax.set_ylabel("full model - baseline [AP]")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    low_text = (f"mean gain {gain_low.mean():+.2f} AP on those frames (median {np.median(gain_low):+.2f}, "
                f"{np.mean(gain_low > 0) * 100:.0f} % improved)" if len(low) else "no such frame")
    # A weaker baseline than the paper's puts nearly every frame below 40 AP; its hardest quarter is
    # the closer analogue of the paper's corner views.
    base_ap = np.array([base[k] for k in keys])
    hard = base_ap <= np.quantile(base_ap, 0.25)
    return [f"Fig. 4 analogue (`{png.name}`): {len(low)} of {len(keys)} frames have baseline AP < {LOW_AP:.0f}; "
            f"{low_text}; over all frames the mean gain is {gain_all.mean():+.2f} AP "
            f"(paper: 28.11 on such frames against 10.28 overall).  On the baseline's hardest quarter "
            f"({int(hard.sum())} frames, baseline AP <= {np.quantile(base_ap, 0.25):.1f}) the mean gain is "
            f"{gain_all[hard].mean():+.2f} AP.", ""]


def elevation_plot(evals: dict[int, dict[int, dict]], args: argparse.Namespace) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next(iter(evals[BASELINE].values()))["frames"]
    elev = {(f["split"], f["scene"], f["ann"]): f["elevation_deg"] for f in first}
    edges = np.linspace(np.floor(min(elev.values())), np.ceil(max(elev.values())) + 1e-6, 5)
    png = args.plots / "ablation_elevation.png"
    fig, ax = plt.subplots(figsize=(6, 3.5))
    rows_out = []
    for row, colour in ((BASELINE, "tab:gray"), (PRE, "tab:orange"), (FULL, "tab:blue")):
        if row not in evals:
            continue
        per = _per_frame(evals[row])
        x = np.array([elev[k] for k in per])
        y = np.array(list(per.values()))
        ax.scatter(x, y, s=6, alpha=0.3, color=colour)
        centres = 0.5 * (edges[:-1] + edges[1:])
        means = np.array([y[(x >= lo) & (x < hi)].mean() if ((x >= lo) & (x < hi)).any() else np.nan
                          for lo, hi in zip(edges[:-1], edges[1:])])
        ax.plot(centres, means, "-o", color=colour, label=f"row {row}: {ROWS[row].label}")
        rows_out.append(f"| {row} | " + " | ".join("-" if np.isnan(m) else f"{m:.1f}" for m in means) + " |")
    ax.set_xlabel("reference view elevation [deg]")
    ax.set_ylabel("per-frame AP")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    counts = np.histogram(list(elev.values()), edges)[0]
    bins = [f"{lo:.0f}-{hi:.0f} deg ({n} frames)" for lo, hi, n in zip(edges[:-1], edges[1:], counts)]
    return [f"AP by reference-view elevation (`{png.name}`; mean per-frame AP in each bin, all eval splits):", "",
            "| row | " + " | ".join(bins) + " |", "|" + "---|" * (len(bins) + 1), *rows_out]


# ---- command line ------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("command", choices=["train", "eval", "all"])
    parser.add_argument("--row", type=int, choices=sorted(ROWS), help="train: the row (default for all: every row)")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="train: the training seed (default 0)")
    parser.add_argument("--rows", nargs="+", type=int, default=None,
                        help="eval: only evaluate these rows into their per-model caches, no report (e.g. while "
                             "other rows still train)")
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "cpu")
    parser.add_argument("--splits", default=None, help=SPLITS_HELP)
    parser.add_argument("--config", type=Path, default=BASE_CONFIG)
    parser.add_argument("--out", type=Path, default=None, help="runs folder (default runs/ablation)")
    parser.add_argument("--steps", type=int_at_least(1), default=None,
                        help=f"training steps per row (default {DEFAULT_STEPS})")
    parser.add_argument("--threads", type=int_at_least(1), default=1, help="torch threads per run (default 1)")
    parser.add_argument("--split", nargs="+", default=["test_seen", "test_novel"], help="eval splits")
    parser.add_argument("--anns", nargs="+", type=int, default=[0, 8, 16, 24], help="eval views of each scene")
    parser.add_argument("--aux-seed", type=int_at_least(0), default=0, help="seed of the aux-view draw at evaluation")
    parser.add_argument("--results", type=Path, default=None,
                        help="write the report here instead of the ablation section of RESULTS.md")
    parser.add_argument("--quick", action="store_true",
                        help=f"smoke run: {QUICK_STEPS} steps, one view per scene, into runs/ablation-quick")
    args = parser.parse_args(argv)
    if args.command == "train" and args.row is None:
        parser.error("train needs --row N (1-7)")
    args.steps = args.steps or (QUICK_STEPS if args.quick else DEFAULT_STEPS)
    args.out = args.out or ROOT / "runs" / ("ablation-quick" if args.quick else "ablation")
    if args.quick:
        args.anns = args.anns[:1]
        args.results = args.results or args.out / "ablation.md"
    args.plots = RESULTS.parent if args.results is None else args.results.parent
    if not (args.data / "scenes").is_dir():
        print(f"ablation: error: {args.data} is not a dataset (no scenes/); make it with "
              f"grasp-datagen --out {args.data} --preset cpu", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    args.plots.mkdir(parents=True, exist_ok=True)
    if args.command in ("train", "all"):
        for row in [args.row] if args.row is not None else list(ROWS):
            code = train(row, args.seed, args)
            if code != 0:
                return code
    if args.command in ("eval", "all"):
        return evaluate(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
