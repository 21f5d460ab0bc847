"""``clutter-bench``: the VGN/GIGA clutter-removal benchmark on the MuJoCo mock (issue 17, item 4).

    clutter-bench                                   # 5 rounds x seeds 0-2, pile and packed, model-free
    clutter-bench --checkpoint runs/train/x/best.pt # adds a learned row per checkpoint
    clutter-bench --checkpoint ... --aux-copy-control   # + each two-view row with aux = a copy of ref
    clutter-bench --quick --out /tmp/cb             # 1 round, 1 seed, pile only; no RESULTS.md
    make bench-clutter

Each round is a scene of 5 novel objects generated with physics (``sim.physics.generate_physics_scene``,
"pile" or "packed", seeded by ``1000 * seed + round``), cleared by the real app loop
(``open_session(...).run()``: the same state machine, selection, planner and safety layer) on the
mock backend with ``mock.physics: mujoco``, RealSense-like depth noise and the camera-mount error on.
The stop rules are VGN's: two consecutive failed grasps, or one observation without a valid grasp
(and at most 3 attempts per object).  Every row clears the same scenes with the same mock seeds.

Metrics as VGN/GIGA, per row and layout, mean +- std over seeds (each seed pools its rounds):
grasp success rate GSR = successful grasps / attempts, declutter rate DR = successful grasps /
objects.  Time per grasp by stage (capture, estimate, select+plan, execute; the run summary's
``stage_time_s``) = the stage's total over all runs / all attempts.  The execute stage is the
simulated grasp's wall time (the physics steps of the hand's motions, close and release).

The control row (``--aux-copy-control``): every learned row whose network uses the aux view runs
again with the aux cloud replaced by a second copy of the reference view (``T_ref_aux`` = identity),
so any gain of the cross-view row over it comes from the second view, not from the fusion network.

The report also lists every scene (layout and seed) with each row's grasps / attempts, as the
paper's Table 3 does per scene.

Outputs, in ``--out`` (default ``runs/clutter_bench``): ``attempts.csv`` (one row per grasp: layout,
seed, round, estimator, cycle, score, outcome, stage times of its cycle) and ``clutter_bench.png``
(GSR and DR bars with the spread); without ``--quick`` also the ``clutter_bench`` section of
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib.util
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.config import int_at_least
from robot_app.app_config import AppConfig, EstimatorSpec, StopConfig, load_app_config
from robot_app.clutter import STAGE_OF_STATE, RunSummary, State
from robot_app.estimators import make_estimator
from robot_app.kinematics import RobotModel
from robot_app.runlog import read_events
from robot_app.session import open_session
from sim.objects import ObjectLibrary
from sim.physics import DEFAULT_PHYSICS_CONFIG, generate_physics_scene, load_physics_config
from sim.scenes import SceneConfig

__all__ = ["BenchRun", "main", "run_benchmark"]

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO / "configs" / "app" / "mock_demo.yaml"
OBJECTS_PER_ROUND = 5
RESULTS_SECTION = "clutter_bench"
#: VGN's stop rules (``MAX_CONSECUTIVE_FAILURES = 2``; a round also ends when no grasp is found).
VGN_STOP = StopConfig(max_attempts=3 * OBJECTS_PER_ROUND, max_consecutive_failures=2, max_cycles_without_grasp=1)
STAGES = ("capture", "estimate", "select_plan", "execute")
CSV_FIELDS = ["layout", "seed", "round", "estimator", "cycle", "score", "width_m", "outcome",
              *(f"{s}_s" for s in STAGES)]


class AuxCopy:
    """The control: ``inner`` with the aux cloud replaced by a copy of the reference view."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = f"{inner.name}+aux_copy"

    def predict(self, ref: np.ndarray, aux: np.ndarray | None = None, T_ref_aux: np.ndarray | None = None):
        return self.inner.predict(ref, ref, np.eye(4))


@dataclass
class BenchRun:
    """One round cleared by one row."""

    row: str
    layout: str
    seed: int
    round: int
    summary: RunSummary
    attempts: list[dict] = field(default_factory=list)
    physics_steps: int = 0
    physics_step_wall_s: float = 0.0


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def _cycle_stage_times(events: list[dict]) -> dict[int, dict[str, float]]:
    """Per cycle, the wall time of each stage (a state lasts until the next state event)."""
    times: dict[int, dict[str, float]] = defaultdict(lambda: dict.fromkeys(STAGES, 0.0))
    states = [e for e in events if e["kind"] in ("state", "summary")]
    for e, nxt in zip(states, states[1:]):
        stage = STAGE_OF_STATE.get(State(e["state"])) if e["kind"] == "state" else None
        if stage is not None:
            times[e["cycle"]][stage] += nxt["t_s"] - e["t_s"]
    return times


def _attempt_rows(events: list[dict], run: BenchRun) -> list[dict]:
    stage_times = _cycle_stage_times(events)
    chosen = {e["cycle"]: e for e in events if e["kind"] == "chosen"}
    rows = []
    for e in (e for e in events if e["kind"] == "attempt"):
        c = chosen[e["cycle"]]
        rows.append({"layout": run.layout, "seed": run.seed, "round": run.round, "estimator": run.row,
                     "cycle": e["cycle"], "score": round(c["score"], 4), "width_m": round(c["width_m"], 4),
                     "outcome": e["outcome"],
                     **{f"{s}_s": round(stage_times[e["cycle"]][s], 4) for s in STAGES}})
    return rows


def bench_config(cfg: AppConfig, scene_file: Path, mock_seed: int, mount_error_m: float,
                 mount_error_deg: float) -> AppConfig:
    """``cfg`` on the physics mock with ``scene_file``, depth noise and mount error on, VGN's stop rules."""
    mock = {**cfg.mock, "physics": "mujoco", "scene_file": str(scene_file), "seed": mock_seed,
            "mount_error_m": mount_error_m, "mount_error_deg": mount_error_deg, "faults": []}
    if mock.get("depth_noise", {}) is None:
        del mock["depth_noise"]  # the default RealSense-like noise
    return dataclasses.replace(cfg, backend="mock", mock=mock, stop=VGN_STOP)


def run_benchmark(cfg: AppConfig, rows: dict[str, EstimatorSpec], layouts: list[str], seeds: list[int],
                  rounds: int, *, object_ids: list[int] | None = None, mount_error_m: float = 0.002,
                  mount_error_deg: float = 0.5, aux_copy_control: bool = False, log=print) -> list[BenchRun]:
    """Clear ``rounds`` physics scenes per layout and seed with every row (module docstring)."""
    model = RobotModel.from_config(cfg.robot_config)
    library = ObjectLibrary()
    physics = load_physics_config(DEFAULT_PHYSICS_CONFIG)
    estimators = {name: make_estimator(spec, model.gripper) for name, spec in rows.items()}
    if aux_copy_control:
        estimators |= {f"{name}_aux_copy": AuxCopy(est) for name, est in list(estimators.items())
                       if getattr(getattr(est, "config", None), "model", None) is not None
                       and est.config.model.uses_aux_in_network}
    runs: list[BenchRun] = []
    tmp = Path(tempfile.mkdtemp(prefix="crossgrasp-clutter-bench-"))
    try:
        for layout in layouts:
            scene_config = SceneConfig(layout=layout, num_objects=OBJECTS_PER_ROUND, object_split="novel",
                                       workspace_size_m=model.cell.workspace_size_m)
            for seed in seeds:
                for r in range(rounds):
                    scene_seed = 1000 * seed + r
                    scene = generate_physics_scene(library, scene_config, scene_seed, physics=physics,
                                                   gripper=model.gripper, object_ids=object_ids)
                    scene_file = tmp / f"{layout}_{scene_seed}.json"
                    scene.save(scene_file)
                    for name, estimator in estimators.items():
                        run_cfg = bench_config(cfg, scene_file, scene_seed, mount_error_m, mount_error_deg)
                        run_dir = tmp / f"{name}_{layout}_{scene_seed}"
                        with open_session(run_cfg, run_dir=run_dir, estimator=estimator, report=False) as session:
                            summary = session.run()
                            stats = session.devices.mock_world.physics.physics.stats()
                        run = BenchRun(name, layout, seed, r, summary, physics_steps=stats.steps,
                                       physics_step_wall_s=stats.step_wall_s)
                        run.attempts = _attempt_rows(read_events(run_dir / "events.jsonl"), run)
                        runs.append(run)
                        log(f"{name:>12} {layout:>6} seed {seed} round {r}: {summary.successes}/"
                            f"{summary.objects_at_start} objects in {summary.attempts} attempts "
                            f"({summary.stop_reason})")
                        shutil.rmtree(run_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return runs


def _rate(num: int, den: int) -> float:
    return 100.0 * num / den if den else float("nan")


def metrics(runs: list[BenchRun]) -> dict[tuple[str, str], dict]:
    """Per (row, layout): GSR and DR [%] mean and std over seeds, and the totals."""
    out = {}
    for key in dict.fromkeys((r.row, r.layout) for r in runs):
        mine = [r for r in runs if (r.row, r.layout) == key]
        gsr, dr = [], []
        for seed in dict.fromkeys(r.seed for r in mine):
            s = [r.summary for r in mine if r.seed == seed]
            gsr.append(_rate(sum(x.successes for x in s), sum(x.attempts for x in s)))
            dr.append(_rate(sum(x.successes for x in s), sum(x.objects_at_start or 0 for x in s)))
        out[key] = {"gsr": (float(np.nanmean(gsr)), float(np.nanstd(gsr))),
                    "dr": (float(np.mean(dr)), float(np.std(dr))), "seeds": len(gsr),
                    "rounds": len(mine), "attempts": sum(r.summary.attempts for r in mine),
                    "successes": sum(r.summary.successes for r in mine),
                    "objects": sum(r.summary.objects_at_start or 0 for r in mine)}
    return out


def stage_times(runs: list[BenchRun]) -> dict[str, dict[str, float]]:
    """Per row: mean wall time per grasp attempt of each stage [s] (the summaries' ``stage_time_s``)."""
    out = {}
    for row in dict.fromkeys(r.row for r in runs):
        mine = [r for r in runs if r.row == row]
        attempts = max(1, sum(r.summary.attempts for r in mine))
        out[row] = {s: sum(r.summary.stage_time_s.get(s, 0.0) for r in mine) / attempts for s in STAGES}
    return out


def write_csv(runs: list[BenchRun], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for run in runs:
            writer.writerows(run.attempts)


def write_chart(table: dict[tuple[str, str], dict], path: Path) -> None:
    """GSR and DR bars (mean, std as error bar) per row and layout."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(table)
    x = np.arange(len(keys))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(keys)), 3.4))
    for k, (metric, label) in enumerate((("gsr", "GSR"), ("dr", "DR"))):
        ax.bar(x + (k - 0.5) * 0.38, [table[key][metric][0] for key in keys], 0.38,
               yerr=[table[key][metric][1] for key in keys], capsize=3, label=label)
    ax.set_xticks(x, [f"{row}\n{layout}" for row, layout in keys])
    ax.set_ylim(0, 105)
    ax.set_ylabel("%")
    ax.legend(loc="lower right")
    ax.set_title("clutter removal (MuJoCo mock)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report_lines(runs: list[BenchRun], args: argparse.Namespace) -> list[str]:
    table = metrics(runs)
    times = stage_times(runs)
    steps = sum(r.physics_steps for r in runs)
    step_wall = sum(r.physics_step_wall_s for r in runs)
    attempts = max(1, sum(r.summary.attempts for r in runs))
    lines = [
        f"- {args.rounds} rounds x seeds {args.seeds} per layout, {OBJECTS_PER_ROUND} objects per round from "
        f"{'the novel split' if args.objects is None else 'ids ' + args.objects}; "
        f"mock.physics mujoco, depth noise on, camera-mount error {args.mount_error_mm:.1f} mm / "
        f"{args.mount_error_deg} deg; VGN stop rules (2 consecutive failures, no grasp)",
        f"- physics: {steps} steps at {steps / step_wall if step_wall else 0:.0f} steps/s; "
        f"{step_wall / attempts:.2f} s of physics per grasp attempt",
        "",
        "| estimator | layout | GSR % | DR % | seeds | rounds | successes / attempts | objects |",
        "|---|---|---|---|---|---|---|---|",
        *(f"| {row} | {layout} | {m['gsr'][0]:.1f} +- {m['gsr'][1]:.1f} | {m['dr'][0]:.1f} +- {m['dr'][1]:.1f} "
          f"| {m['seeds']} | {m['rounds']} | {m['successes']} / {m['attempts']} | {m['objects']} |"
          for (row, layout), m in table.items()),
        "",
        "Wall time per grasp attempt by stage [s] (execute = the simulated grasp):",
        "",
        "| estimator | capture | estimate | select+plan | execute | total |",
        "|---|---|---|---|---|---|",
        *(f"| {row} | " + " | ".join(f"{t[s]:.3f}" for s in STAGES) + f" | {sum(t.values()):.3f} |"
          for row, t in times.items()),
        "",
        *scene_table(runs),
    ]
    return lines


def scene_table(runs: list[BenchRun]) -> list[str]:
    """Per scene (the paper's Table 3 layout): objects at start and, per row, grasped / attempts."""
    rows = list(dict.fromkeys(r.row for r in runs))
    scenes: dict[tuple[str, int, int], dict[str, RunSummary]] = defaultdict(dict)
    for r in runs:
        scenes[(r.layout, r.seed, r.round)][r.row] = r.summary
    lines = ["Per scene: objects grasped / attempts:", "",
             "| scene | objects | " + " | ".join(rows) + " |", "|---|---|" + "---|" * len(rows)]
    for (layout, seed, rnd), by_row in scenes.items():
        objects = next(iter(by_row.values())).objects_at_start
        cells = [f"{by_row[row].successes} / {by_row[row].attempts}" if row in by_row else "-" for row in rows]
        lines.append(f"| {layout} {1000 * seed + rnd} | {objects} | " + " | ".join(cells) + " |")
    return lines


def _write_results_section(lines: list[str], command: str) -> None:
    """The ``clutter_bench`` section of the checkout's benchmarks/RESULTS.md (benchmarks/_results.py)."""
    path = REPO / "benchmarks" / "_results.py"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: RESULTS.md is written from a source checkout only")
    spec = importlib.util.spec_from_file_location("_results", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.write_section(RESULTS_SECTION, lines, command=command)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="clutter-bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="app config (robot, observation, drop)")
    parser.add_argument("--rounds", type=int_at_least(1), default=5, help="scenes per layout and seed")
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-4 or 1,4,7")
    parser.add_argument("--layouts", default="pile,packed")
    parser.add_argument("--full", action="store_true", help="100 rounds x 5 seeds")
    parser.add_argument("--quick", action="store_true", help="1 round, 1 seed, pile only; no RESULTS.md")
    parser.add_argument("--checkpoint", type=Path, action="append", default=[],
                        help="add a learned row for this checkpoint (repeatable)")
    parser.add_argument("--aux-copy-control", action="store_true",
                        help="also run each two-view learned row with aux = a copy of the reference view")
    parser.add_argument("--objects", default=None, help="object ids to draw from (default: the novel split)")
    parser.add_argument("--mount-error-mm", type=float, default=2.0)
    parser.add_argument("--mount-error-deg", type=float, default=0.5)
    parser.add_argument("--out", type=Path, default=Path("runs/clutter_bench"), help="CSV and PNG folder")
    args = parser.parse_args(argv)
    if args.full:
        args.rounds, args.seeds = 100, "0-4"
    if args.quick:
        args.rounds, args.seeds, args.layouts = 1, str(_seeds(args.seeds)[0]), "pile"
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = load_app_config(args.config)
    rows = {"model_free": EstimatorSpec(type="model_free", seed=cfg.estimator.seed)}
    for ckpt in args.checkpoint:
        rows[f"learned_{ckpt.stem}" if len(args.checkpoint) > 1 else "learned"] = EstimatorSpec(
            type="learned", checkpoint=ckpt.resolve(), device=cfg.estimator.device, seed=cfg.estimator.seed)
    objects = None if args.objects is None else [int(i) for i in args.objects.split(",")]
    t0 = time.perf_counter()
    runs = run_benchmark(cfg, rows, args.layouts.split(","), _seeds(args.seeds), args.rounds, object_ids=objects,
                         mount_error_m=1e-3 * args.mount_error_mm, mount_error_deg=args.mount_error_deg,
                         aux_copy_control=args.aux_copy_control)
    lines = report_lines(runs, args)
    lines.insert(2, f"- {time.perf_counter() - t0:.0f} s wall in all")
    write_csv(runs, args.out / "attempts.csv")
    write_chart(metrics(runs), args.out / "clutter_bench.png")
    print("\n".join(lines))
    print(f"wrote {args.out / 'attempts.csv'} and {args.out / 'clutter_bench.png'}")
    if not args.quick:
        _write_results_section(lines, "clutter-bench " + " ".join(sys.argv[1:] if argv is None else argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
