"""Mock clutter-removal benchmark: declutter/grasp success over seeds, and cycle time by stage.

    python benchmarks/app.py [--config configs/app/mock_demo.yaml] [--seeds 0-9] [--checkpoint C.pt]
        [--estimator model_free|learned|hybrid] [--ranker R.pt | --observed-friction-mu MU] [--min-probability P]
        [--min-probability-after-failure P]

Every run uses the config's mock world (noise and camera-mount error as configured) with the
scene seed replaced; the estimator is the config's, or the one ``--estimator`` / ``--checkpoint``
name (``--checkpoint`` alone runs that checkpoint ``learned``).  The section of RESULTS.md is
``app`` for the config's estimator, else ``app_model_free``, ``app_<checkpoint name>`` or
``app_hybrid_<checkpoint name>``, followed by ``_<ranker name>`` or ``_observed_mu`` when
``--ranker`` (order the candidates with that grasp ranker) or ``--observed-friction-mu`` (order
them by observed contacts, without a ranker) changes the config's order, by ``_p<P>`` when
``--min-probability`` changes the ranker's threshold (``selection.min_probability``: the trade of
objects cleared for grasp success), by ``_pf<P>`` when ``--min-probability-after-failure`` changes
the threshold that holds while the last attempt failed, and by the seeds (``_30_49``) unless they
are the default 0-9.  Stage times are per cycle, averaged over all cycles of all runs: capture
(moves to both views + frames), estimate, select+plan, execute.

``--oracle-ranking`` is a diagnostic of the analytic mock: before planning, only the candidates the
mock would hold (``MockWorld.analytic_grasps`` at the grasp's execution pose and opening) stay, in
the estimator's order.  Its declutter rate is what a perfect scorer of this estimator's candidates
would reach, the ceiling the proposals set; the gap to the plain run is what ranking loses.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import tempfile
import time
from pathlib import Path

# Run as a script: its own folder gives _results, the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _results import repo_path, write_section  # noqa: E402

import robot_app.clutter  # noqa: E402
from estimator.config import ConfigError  # noqa: E402
from robot_app.app_config import ESTIMATOR_TYPES, load_app_config  # noqa: E402
from robot_app.backends.registry import parse_mock  # noqa: E402
from robot_app.clutter_bench import parse_seeds  # noqa: E402
from robot_app.session import open_session  # noqa: E402


def oracle_selection(select, world_of):
    """``select_candidates`` that keeps only the candidates the current mock world would hold.

    ``world_of()`` gives the running session's ``MockWorld``; the order and the rejection counts
    are the selector's own.
    """
    def oracle_select(grasps_base, gripper, cfg, cell, *args, **kwargs):
        ranked, rejected = select(grasps_base, gripper, cfg, cell, *args, **kwargs)
        held = world_of().candidates_held(ranked, grasps_base.width)
        return [c for c, ok in zip(ranked, held) if ok], rejected
    return oracle_select


def bench_config(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """(the app config the runs use, the RESULTS.md section) from the command line; a bad
    combination of flags exits through ``parser.error``."""
    cfg = load_app_config(args.config)
    kind = args.estimator or ("learned" if args.checkpoint is not None else cfg.estimator.type)
    checkpoint = args.checkpoint.resolve() if args.checkpoint is not None else cfg.estimator.checkpoint
    if kind != "model_free" and checkpoint is None:
        parser.error(f"--estimator {kind} needs --checkpoint (the config names none)")
    if (kind, checkpoint) != (cfg.estimator.type, cfg.estimator.checkpoint):
        cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(
            cfg.estimator, type=kind, checkpoint=None if kind == "model_free" else checkpoint))
        default_section = {"model_free": "app_model_free", "learned": f"app_{checkpoint.stem}",
                           "hybrid": f"app_hybrid_{checkpoint.stem}"}[kind]
    else:
        default_section = "app"
    if args.ranker is not None and args.observed_friction_mu is not None:
        parser.error("--ranker and --observed-friction-mu both order the candidates; give one")
    if args.ranker is not None or args.observed_friction_mu is not None:
        ranker = None if args.ranker is None else args.ranker.resolve()
        # without a ranker there is no probability to floor
        kept = cfg.selection if ranker is not None else cfg.selection.without_probability_floors()
        selection = dataclasses.replace(kept, ranker=ranker, observed_friction_mu=args.observed_friction_mu)
        if selection != cfg.selection:
            default_section += "_observed_mu" if ranker is None else f"_{ranker.stem}"
        cfg = dataclasses.replace(cfg, selection=selection)
    # both floors change in one step: each is checked against the other's new value
    floors, flags = {}, []
    if args.min_probability is not None and args.min_probability != cfg.selection.min_probability:
        floors["min_probability"] = args.min_probability
        flags.append("--min-probability")
        default_section += f"_p{args.min_probability:g}".replace(".", "_")
    after = args.min_probability_after_failure
    if after is not None and after != cfg.selection.probability_floor(after_failure=True):
        floors["min_probability_after_failure"] = after
        flags.append("--min-probability-after-failure")
        default_section += f"_pf{after:g}".replace(".", "_")
    if floors:
        try:
            cfg = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, **floors))
        except ConfigError as exc:  # out of range, or no ranker to rate the candidates
            parser.error(f"{' / '.join(flags)}: {exc}")
    if args.seeds != parser.get_default("seeds"):
        default_section += "_" + args.seeds.replace("-", "_").replace(",", "_")
    section = args.section or default_section
    return cfg, section


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/app/mock_demo.yaml")
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 1,4,7")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="run this checkpoint instead of the config's (learned, unless --estimator says hybrid)")
    parser.add_argument("--estimator", choices=ESTIMATOR_TYPES, default=None,
                        help="estimator type instead of the config's")
    parser.add_argument("--ranker", type=Path, default=None,
                        help="order the candidates with this grasp ranker checkpoint instead of the config's order")
    parser.add_argument("--observed-friction-mu", type=float, default=None,
                        help="order the candidates by observed contacts at this friction instead of a ranker")
    parser.add_argument("--min-probability", type=float, default=None,
                        help="try no candidate the ranker rates below this instead of the config's "
                             "selection.min_probability")
    parser.add_argument("--min-probability-after-failure", type=float, default=None,
                        help="override selection.min_probability_after_failure "
                             "(the ranker's threshold while the last attempt failed)")
    parser.add_argument("--oracle-ranking", action="store_true",
                        help="diagnostic: plan only candidates the analytic mock would hold (module docstring)")
    parser.add_argument("--section", default=None,
                        help="section of RESULTS.md (default: app, or app_<checkpoint name> with --checkpoint)")
    return parser


def main() -> int:
    parser = make_parser()
    args = parser.parse_args()
    cfg, section = bench_config(parser, args)
    if args.oracle_ranking:
        if parse_mock(cfg.mock).physics != "none":
            parser.error("--oracle-ranking needs the analytic mock (mock.physics: none)")
        section = args.section or f"{section}_oracle_ranking"
        # the ceiling of the candidates: the oracle keeps every held one, however the ranker rates it
        cfg = dataclasses.replace(cfg, selection=cfg.selection.without_probability_floors())
        current: list = []
        robot_app.clutter.select_candidates = oracle_selection(robot_app.clutter.select_candidates,
                                                               lambda: current[-1])
    rows, stages, cycles = [], {}, 0
    successes = objects = attempts = 0
    tmp = Path(tempfile.mkdtemp(prefix="crossgrasp-bench-"))
    t0 = time.perf_counter()
    for seed in parse_seeds(args.seeds):
        with open_session(cfg, run_dir=tmp / f"seed_{seed}", seed=seed, report=False) as session:
            if args.oracle_ranking:
                current.append(session.devices.mock_world)
            s = session.run()
        rows.append(f"| {seed} | {s.objects_at_start} | {s.successes} | {s.attempts} | {s.stop_reason} |")
        print(rows[-1], flush=True)
        successes += s.successes
        objects += s.objects_at_start
        attempts += s.attempts
        cycles += s.cycles
        for k, v in s.stage_time_s.items():
            stages[k] = stages.get(k, 0.0) + v
    shutil.rmtree(tmp)
    dr = successes / objects
    gsr = successes / attempts if attempts else float("nan")
    per_cycle = {k: v / cycles for k, v in stages.items()}
    mock = parse_mock(cfg.mock)
    lines = [
        f"- estimator: `{cfg.estimator.type}`"
        f"{'' if cfg.estimator.checkpoint is None else f' ({repo_path(cfg.estimator.checkpoint)})'}; "
        f"mock: depth noise {'on' if mock.depth_noise else 'off'}, "
        f"camera-mount error {mock.mount_error_m * 1e3:.1f} mm / {mock.mount_error_deg} deg, "
        f"friction mu {mock.friction_mu}, scene {mock.scene.layout} x {mock.scene.num_objects} "
        f"({mock.scene.object_split} objects); candidate order: "
        + (f"ranker {repo_path(cfg.selection.ranker)} (min probability {cfg.selection.min_probability:g}"
           + ("" if cfg.selection.min_probability_after_failure is None
              else f", {cfg.selection.min_probability_after_failure:g} after a failure") + ")"
           if cfg.selection.ranker is not None
           else f"selection.observed_friction_mu {cfg.selection.observed_friction_mu}")
        + ("; **oracle ranking** (only candidates the mock would hold are planned)" if args.oracle_ranking else ""),
        f"- declutter rate **{100 * dr:.1f} %** ({successes}/{objects} objects), grasp success rate "
        f"**{100 * gsr:.1f} %** ({successes}/{attempts} attempts), {len(rows)} seeded runs, "
        f"{time.perf_counter() - t0:.0f} s wall",
        "- mean time per cycle by stage [s]: " + ", ".join(f"{k} {v:.3f}" for k, v in sorted(per_cycle.items())),
        "",
        "| seed | objects | cleared | attempts | stop |",
        "|---|---|---|---|---|",
        *rows,
    ]
    print("\n".join(lines))
    write_section(section, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
