"""``clutter-bench``: the VGN/GIGA clutter-removal benchmark on the MuJoCo mock (issue 17, item 4).

    clutter-bench                                   # every row below, 5 rounds x seeds 0-2, pile and packed
    clutter-bench --checkpoint runs/train/x/best.pt # model-free and one learned row per checkpoint
    clutter-bench --checkpoint ... --aux-copy-control --aux-choice-row   # + the two controls per two-view row
    clutter-bench --checkpoint ... --config-row    # + the app config's own estimator (the demo's hybrid)
    clutter-bench --quick --out /tmp/cb             # 1 round, 1 seed, pile only, model-free; no RESULTS.md
    make bench-clutter

Rows without ``--checkpoint`` (the shipped checkpoints, ``checkpoints/cpu_small_*.pt``): model-free;
single-view learned; pre-fusion learned; cross-view learned; cross-view with the aux cloud replaced
by a second copy of the reference view (the control: ``T_ref_aux`` = identity, so any gain of the
cross-view row over it comes from the second view, not from the fusion network); cross-view with
the aux view chosen every cycle among the reachable candidates by how much of the reference view's
occluded volume it would see (``observation.aux_choice: occlusion``, beyond the paper, which fixes
its aux pose); the cross-view model fine-tuned on top-down views (``cpu_small_topdown``); the app
config's own estimator (``--config``, by default the mock demo's: that fine-tune beside the sampler,
``hybrid_cpu_small_topdown``).  Every row selects with the config's ``selection`` (the demo's ranker
and its floors).

Each round is a scene of 5 novel objects generated with physics (``sim.physics.generate_physics_scene``,
"pile" or "packed", seeded by ``1000 * seed + round``), cleared by the real app loop
(``open_session(...).run()``: the same state machine, selection, planner and safety layer) on the
mock backend with ``mock.physics: mujoco``, RealSense-like depth noise and the camera-mount error on.
The stop rules are VGN's: two consecutive failed grasps, or one observation without a valid grasp
(and at most 3 attempts per object).  Every row clears the same scenes with the same mock seeds.
``--workers`` processes (default 2) clear different scenes at once, each with one torch thread.

Metrics as VGN/GIGA, per row and layout, mean +- std over seeds (each seed pools its rounds):
grasp success rate GSR = successful grasps / attempts, declutter rate DR = successful grasps /
objects.  Time per grasp by stage (capture, estimate, select+plan, execute; the run summary's
``stage_time_s``) = the stage's total over all runs / all attempts, beside the paper's Table 4.
The execute stage is the simulated grasp's wall time (the physics steps of the hand's motions,
close and release); the mock robot's motions take no time of their own.

The report also lists every scene (layout and seed) with each row's grasps / attempts, as the
paper's Table 3 does per scene.

Outputs, in ``--out`` (default ``runs/clutter_bench``): ``attempts.csv`` (one row per grasp: layout,
seed, round, estimator, cycle, score, outcome, stage times of its cycle) and ``clutter_bench.png``
(GSR and DR bars with the spread); without ``--quick`` also the ``clutter_bench`` section of
``benchmarks/RESULTS.md`` (with a statement of where the cross-view row beats or trails each other
row against the seed-to-seed spread) and the chart beside it, ``benchmarks/clutter_bench.png``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib.util
import multiprocessing
import os
import shlex
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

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
#: The default learned rows: the shipped checkpoints (single-view, pre-fusion, cross-view, its top-down fine-tune).
SHIPPED = tuple(REPO / "checkpoints" / f"cpu_small_{name}.pt"
                for name in ("single", "prefusion", "crossview", "topdown"))
#: The controls run on the cross-view row trained on the cpu preset alone.
CONTROLLED = REPO / "checkpoints" / "cpu_small_crossview.pt"
OBJECTS_PER_ROUND = 5
RESULTS_SECTION = "clutter_bench"
RESULTS_CHART = REPO / "benchmarks" / "clutter_bench.png"  # beside RESULTS.md, written with its section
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


@dataclass(frozen=True)
class BenchRow:
    """One estimator set-up of the table.

    Attributes:
        name: the row's label.
        estimator: what estimates.
        aux_copy: feed the reference view as the aux view too (:class:`AuxCopy`).
        aux_choice: ``observation.aux_choice`` of the row's runs.
    """

    name: str
    estimator: EstimatorSpec
    aux_copy: bool = False
    aux_choice: str = "first_reachable"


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
    aux_view_s: float = 0.0


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"A-B"`` (inclusive) or ``"A,B,C"``; ValueError naming the text otherwise."""
    try:
        if "-" in text:
            a, b = text.split("-")
            seeds = list(range(int(a), int(b) + 1))
        else:
            seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise ValueError(f"seeds must be A-B or A,B,C with integers A <= B, got {text!r}") from None
    if not seeds:
        raise ValueError(f"seeds {text!r} name no seed (A-B needs A <= B)")
    return seeds


def _state_spans(events: list[dict]) -> list[tuple[dict, float]]:
    """(state event, its wall time [s]) for every state entered (a state lasts until the next one)."""
    states = [e for e in events if e["kind"] in ("state", "summary")]
    return [(e, nxt["t_s"] - e["t_s"]) for e, nxt in zip(states, states[1:]) if e["kind"] == "state"]


def _cycle_stage_times(events: list[dict]) -> dict[int, dict[str, float]]:
    """Per cycle, the wall time of each stage."""
    times: dict[int, dict[str, float]] = defaultdict(lambda: dict.fromkeys(STAGES, 0.0))
    for e, span in _state_spans(events):
        stage = STAGE_OF_STATE.get(State(e["state"]))
        if stage is not None:
            times[e["cycle"]][stage] += span
    return times


def _aux_view_s(events: list[dict]) -> float:
    """Wall time of getting the aux view in a run: its choice, the move there and its capture [s]."""
    aux_states = (State.MOVE_AUX.value, State.CAPTURE_AUX.value)
    return sum(span for e, span in _state_spans(events) if e["state"] in aux_states)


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
                 mount_error_deg: float, aux_choice: str = "first_reachable") -> AppConfig:
    """``cfg`` on the physics mock with ``scene_file``, depth noise and mount error on, VGN's stop
    rules, and the row's ``observation.aux_choice``."""
    mock = {**cfg.mock, "physics": "mujoco", "scene_file": str(scene_file), "seed": mock_seed,
            "mount_error_m": mount_error_m, "mount_error_deg": mount_error_deg, "faults": []}
    if mock.get("depth_noise", {}) is None:
        del mock["depth_noise"]  # the default RealSense-like noise
    observation = dataclasses.replace(cfg.observation, aux_choice=aux_choice)
    return dataclasses.replace(cfg, backend="mock", mock=mock, stop=VGN_STOP, observation=observation)


def _uses_aux(spec: EstimatorSpec) -> bool:
    """Whether a learned checkpoint's network reads the aux view (model-free rows: no controls)."""
    if spec.type != "learned":
        return False
    from estimator.model.checkpoint import load_checkpoint

    return load_checkpoint(spec.checkpoint).config.model.uses_aux_in_network


def bench_rows(checkpoints: list[Path], *, aux_copy_control: bool, aux_choice_row: bool, seed: int,
               device: str = "cpu", controlled: list[Path] | None = None,
               config_estimator: EstimatorSpec | None = None) -> list[BenchRow]:
    """Model-free, one learned row per checkpoint, the requested controls of every two-view
    checkpoint (of those in ``controlled`` only, when given), and ``config_estimator`` (the app
    config's) unless a row already runs it."""
    rows = [BenchRow("model_free", EstimatorSpec(type="model_free", seed=seed))]
    for ckpt in checkpoints:
        spec = EstimatorSpec(type="learned", checkpoint=ckpt.resolve(), device=device, seed=seed)
        rows.append(BenchRow(ckpt.stem, spec))
        if (controlled is None or ckpt in controlled) and _uses_aux(spec):
            if aux_copy_control:
                rows.append(BenchRow(f"{ckpt.stem}+aux_copy", spec, aux_copy=True))
            if aux_choice_row:
                rows.append(BenchRow(f"{ckpt.stem}+aux_occlusion", spec, aux_choice="occlusion"))
    if config_estimator is not None and all(row.estimator != config_estimator for row in rows):
        stem = "" if config_estimator.checkpoint is None else config_estimator.checkpoint.stem
        name = {"model_free": "model_free", "learned": stem, "hybrid": f"hybrid_{stem}"}[config_estimator.type]
        rows.append(BenchRow(name, config_estimator))
    return rows


@dataclass(frozen=True)
class _Job:
    """What a worker needs to clear scenes (picklable for the ``spawn`` start method)."""

    cfg: AppConfig
    rows: tuple[BenchRow, ...]
    object_ids: tuple[int, ...] | None
    mount_error_m: float
    mount_error_deg: float


_WORKER: dict = {}


def _init_worker(job: _Job) -> None:
    """Build once per process what every scene reuses: models, meshes, physics settings, estimators."""
    import torch

    torch.set_num_threads(1)
    model = RobotModel.from_config(job.cfg.robot_config)
    shared = {}  # one network per checkpoint, whatever rows use it
    for spec in dict.fromkeys(row.estimator for row in job.rows):
        shared[spec] = make_estimator(spec, model.gripper)
    estimators = {row.name: AuxCopy(shared[row.estimator]) if row.aux_copy else shared[row.estimator]
                  for row in job.rows}
    _WORKER.update(job=job, model=model, library=ObjectLibrary(),
                   physics=load_physics_config(DEFAULT_PHYSICS_CONFIG), estimators=estimators)


def _clear_scene(task: tuple[str, int, int]) -> list[BenchRun]:
    """Generate one physics scene and clear it with every row (in this worker process)."""
    layout, seed, r = task
    job, model = _WORKER["job"], _WORKER["model"]
    scene_config = SceneConfig(layout=layout, num_objects=OBJECTS_PER_ROUND, object_split="novel",
                               workspace_size_m=model.cell.workspace_size_m)
    scene_seed = 1000 * seed + r
    scene = generate_physics_scene(_WORKER["library"], scene_config, scene_seed, physics=_WORKER["physics"],
                                   gripper=model.gripper, object_ids=job.object_ids)
    runs = []
    with tempfile.TemporaryDirectory(prefix="crossgrasp-clutter-bench-") as tmp:
        scene_file = Path(tmp) / f"{layout}_{scene_seed}.json"
        scene.save(scene_file)
        for row in job.rows:
            run_cfg = bench_config(job.cfg, scene_file, scene_seed, job.mount_error_m, job.mount_error_deg,
                                   aux_choice=row.aux_choice)
            run_dir = Path(tmp) / row.name
            with open_session(run_cfg, run_dir=run_dir, estimator=_WORKER["estimators"][row.name],
                              report=False) as session:
                summary = session.run()
                stats = session.devices.mock_world.physics.physics.stats()
            run = BenchRun(row.name, layout, seed, r, summary, physics_steps=stats.steps,
                           physics_step_wall_s=stats.step_wall_s)
            events = read_events(run_dir / "events.jsonl")
            run.attempts, run.aux_view_s = _attempt_rows(events, run), _aux_view_s(events)
            runs.append(run)
    return runs


def run_benchmark(cfg: AppConfig, rows: list[BenchRow], layouts: list[str], seeds: list[int], rounds: int, *,
                  object_ids: list[int] | None = None, mount_error_m: float = 0.002,
                  mount_error_deg: float = 0.5, workers: int = 1, log=print) -> list[BenchRun]:
    """Clear ``rounds`` physics scenes per layout and seed with every row (module docstring), on
    ``workers`` processes (1: in this one); the runs come back in scene order whatever finishes first."""
    job = _Job(cfg, tuple(rows), None if object_ids is None else tuple(object_ids), mount_error_m, mount_error_deg)
    tasks = [(layout, seed, r) for layout in layouts for seed in seeds for r in range(rounds)]
    runs: list[BenchRun] = []

    def report(scene_runs: list[BenchRun]) -> None:
        for run in scene_runs:
            s = run.summary
            log(f"{run.row:>28} {run.layout:>6} seed {run.seed} round {run.round}: {s.successes}/"
                f"{s.objects_at_start} objects in {s.attempts} attempts ({s.stop_reason})")
        runs.extend(scene_runs)

    if workers <= 1:
        _init_worker(job)
        for task in tqdm(tasks, desc="clutter-bench", unit="scene", file=sys.stderr):
            report(_clear_scene(task))
        return runs
    with multiprocessing.get_context("spawn").Pool(workers, _init_worker, (job,)) as pool:
        for scene_runs in tqdm(pool.imap(_clear_scene, tasks), total=len(tasks), desc="clutter-bench",
                               unit="scene", file=sys.stderr):
            report(scene_runs)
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
    """GSR and DR bars (mean, std over seeds as error bar) per row, one panel per layout."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(dict.fromkeys(row for row, _ in table))
    layouts = list(dict.fromkeys(layout for _, layout in table))
    labels = [row.removeprefix("cpu_small_").replace("+", "\n+") for row in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, len(layouts), figsize=(max(6.0, 1.25 * len(rows)) * len(layouts), 3.8),
                             squeeze=False, sharey=True)
    for ax, layout in zip(axes[0], layouts):
        for k, (metric, label) in enumerate((("gsr", "GSR"), ("dr", "DR"))):
            values = [table.get((row, layout), {}).get(metric, (np.nan, 0.0)) for row in rows]
            ax.bar(x + (k - 0.5) * 0.38, [v[0] for v in values], 0.38, yerr=[v[1] for v in values], capsize=3,
                   label=label)
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(layout)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("% (mean +- std over seeds)")
    axes[0][-1].legend(loc="lower right")
    fig.suptitle("clutter removal on the MuJoCo mock")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report_lines(runs: list[BenchRun], args: argparse.Namespace) -> list[str]:
    table = metrics(runs)
    times = stage_times(runs)
    aux = {row: sum(r.aux_view_s for r in runs if r.row == row)
           / max(1, sum(r.summary.attempts for r in runs if r.row == row)) for row in times}
    steps = sum(r.physics_steps for r in runs)
    step_wall = sum(r.physics_step_wall_s for r in runs)
    attempts = max(1, sum(r.summary.attempts for r in runs))
    lines = [
        f"- {args.rounds} rounds x seeds {args.seeds} per layout, {OBJECTS_PER_ROUND} objects per round from "
        f"{'the novel split' if args.objects is None else 'ids ' + args.objects}; "
        f"mock.physics mujoco, depth noise on, camera-mount error {args.mount_error_mm:.1f} mm / "
        f"{args.mount_error_deg} deg; VGN stop rules (2 consecutive failures, no grasp); "
        f"{args.workers} worker process(es), one torch thread each",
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
        "| estimator | capture | of it: aux view | estimate | select+plan | execute | total |",
        "|---|---|---|---|---|---|---|",
        *(f"| {row} | {t['capture']:.3f} | {aux[row]:.3f} | " + " | ".join(f"{t[s]:.3f}" for s in STAGES[1:])
          + f" | {sum(t.values()):.3f} |" for row, t in times.items()),
        "",
        *table4_lines(times, aux),
        "",
        *statement_lines(table),
        "",
        *scene_table(runs),
    ]
    return lines


def _verdict(delta: float, spread: float) -> str:
    if abs(delta) <= spread:
        return "within the spread"
    return "better" if delta > 0 else "worse"


def statement_lines(table: dict[tuple[str, str], dict]) -> list[str]:
    """Where the cross-view row beats or trails each other row, per layout and metric, against the
    run-to-run spread (the larger of the two rows' std over seeds)."""
    rows = list(dict.fromkeys(row for row, _ in table))
    cross = next((r for r in rows if r.endswith("_crossview")), None)
    if cross is None:
        return []
    lines = [f"Where the cross-view row (`{cross}`) stands, per layout (difference in points; spread = the "
             "larger std over seeds of the two rows; a difference inside it is not a finding):", ""]
    for layout in dict.fromkeys(layout for _, layout in table):
        if (cross, layout) not in table:
            continue
        mine = table[(cross, layout)]
        parts = []
        for other in rows:
            if other == cross or (other, layout) not in table:
                continue
            theirs = table[(other, layout)]
            cells = []
            for metric in ("gsr", "dr"):
                delta = mine[metric][0] - theirs[metric][0]
                spread = max(mine[metric][1], theirs[metric][1])
                cells.append(f"{metric.upper()} {delta:+.1f} (spread {spread:.1f}: {_verdict(delta, spread)})")
            parts.append(f"vs `{other}` " + ", ".join(cells))
        lines.append(f"- {layout}: " + "; ".join(parts))
    return lines


#: The paper's Table 4: mean time per grasp on its real CR5 [s] (aux capture or reconstruction,
#: inference on a TITAN RTX at the paper's network size, grasp execution, total).
PAPER_TABLE4 = {"single-view": (0.0, 0.0024, 3.2, 3.2), "multi-view (6 views)": (5.4, 0.0038, 3.1, 8.5),
                "cross-view (ours)": (1.2, 0.0041, 3.4, 4.6)}


def table4_lines(times: dict[str, dict[str, float]], aux: dict[str, float]) -> list[str]:
    """The paper's Table 4 beside ours, and the ratios that compare across the two set-ups."""
    lines = ["The paper's Table 4 (real robot, mean per grasp [s]; its inference on a TITAN RTX):", "",
             "| paper | reconstruction / aux capture | inference | grasp execution | total |", "|---|---|---|---|---|",
             *(f"| {name} | {v[0]:.1f} | {v[1]:.4f} | {v[2]:.1f} | {v[3]:.1f} |" for name, v in PAPER_TABLE4.items()),
             ""]
    single = next((r for r in times if r.endswith("_single")), None)
    cross = next((r for r in times if r.endswith("_crossview")), None)
    if single and cross:
        ratio = times[cross]["estimate"] / max(times[single]["estimate"], 1e-9)
        paper = PAPER_TABLE4["cross-view (ours)"][1] / PAPER_TABLE4["single-view"][1]
        lines.append(f"- estimate, cross-view / single-view: {ratio:.2f}x here (CPU, cpu_small, with the "
                     f"crop, sampling, decoding and collision filter) against {paper:.2f}x in the paper "
                     "(network inference alone)")
    lines.append("- the aux view (choice, move and capture) costs "
                 + ", ".join(f"{row} {aux[row]:.2f} s" for row in times)
                 + " per grasp here, against 1.2 s in the paper: the mock's motions are instantaneous, so "
                 "this is rendering and noise only; every row here captures both views (the single-view "
                 "network ignores the aux cloud)")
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


def _results_module():
    """The checkout's ``benchmarks/_results.py``, which writes benchmarks/RESULTS.md.  Load it when the
    run starts: a section names the commit checked out when its module was imported."""
    path = REPO / "benchmarks" / "_results.py"
    loaded = sys.modules.get("_results")
    if loaded is not None and Path(loaded.__file__).resolve() == path:
        return loaded
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: RESULTS.md is written from a source checkout only")
    spec = importlib.util.spec_from_file_location("_results", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="clutter-bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="app config (robot, observation, drop)")
    parser.add_argument("--rounds", type=int_at_least(1), default=5, help="scenes per layout and seed")
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-4 or 1,4,7")
    parser.add_argument("--layouts", default="pile,packed")
    parser.add_argument("--full", action="store_true", help="100 rounds x 5 seeds")
    parser.add_argument("--quick", action="store_true", help="1 round, 1 seed, pile only; no RESULTS.md")
    parser.add_argument("--checkpoint", type=Path, action="append", default=[],
                        help="a learned row for this checkpoint (repeatable; default: the shipped checkpoints, "
                             "the cross-view one's two controls and the config's estimator)")
    parser.add_argument("--aux-copy-control", action="store_true",
                        help="also run each two-view learned row with aux = a copy of the reference view")
    parser.add_argument("--aux-choice-row", action="store_true",
                        help="also run each two-view learned row with the aux view chosen per cycle by occlusion")
    parser.add_argument("--config-row", action="store_true",
                        help="also run the config's own estimator (the mock demo's: the hybrid); on by default")
    parser.add_argument("--workers", type=int_at_least(1), default=min(2, os.cpu_count() or 1),
                        help="processes clearing scenes at once (default: 2, or 1 on a 1-core machine)")
    parser.add_argument("--objects", default=None, help="object ids to draw from (default: the novel split)")
    parser.add_argument("--mount-error-mm", type=float, default=2.0)
    parser.add_argument("--mount-error-deg", type=float, default=0.5)
    parser.add_argument("--out", type=Path, default=Path("runs/clutter_bench"), help="CSV and PNG folder")
    args = parser.parse_args(argv)
    if args.full:
        args.rounds, args.seeds = 100, "0-4"
    if args.quick:
        args.rounds, args.seeds, args.layouts = 1, str(parse_seeds(args.seeds)[0]), "pile"
    args.controlled = None
    if not args.quick and not args.checkpoint:
        args.checkpoint, args.controlled = list(SHIPPED), [CONTROLLED]
        args.aux_copy_control = args.aux_choice_row = args.config_row = True
    missing = [str(c) for c in args.checkpoint if not c.is_file()]
    if missing:
        parser.error(f"no checkpoint at {', '.join(missing)}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    results = None if args.quick else _results_module()
    cfg = load_app_config(args.config)
    rows = bench_rows(args.checkpoint, aux_copy_control=args.aux_copy_control, aux_choice_row=args.aux_choice_row,
                      seed=cfg.estimator.seed, device=cfg.estimator.device, controlled=args.controlled,
                      config_estimator=cfg.estimator if args.config_row else None)
    objects = None if args.objects is None else [int(i) for i in args.objects.split(",")]
    t0 = time.perf_counter()
    runs = run_benchmark(cfg, rows, args.layouts.split(","), parse_seeds(args.seeds), args.rounds, object_ids=objects,
                         mount_error_m=1e-3 * args.mount_error_mm, mount_error_deg=args.mount_error_deg,
                         workers=args.workers)
    lines = report_lines(runs, args)
    lines.insert(2, f"- {time.perf_counter() - t0:.0f} s wall in all")
    write_csv(runs, args.out / "attempts.csv")
    write_chart(metrics(runs), args.out / "clutter_bench.png")
    print("\n".join(lines))
    print(f"wrote {args.out / 'attempts.csv'} and {args.out / 'clutter_bench.png'}")
    if not args.quick:
        write_chart(metrics(runs), RESULTS_CHART)
        lines.insert(3, f"- chart: `benchmarks/{RESULTS_CHART.name}`; per-attempt CSV: `{args.out / 'attempts.csv'}`")
        results.write_section(RESULTS_SECTION, lines,
                              command=shlex.join(["clutter-bench", *(sys.argv[1:] if argv is None else argv)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
