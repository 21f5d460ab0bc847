"""``clutter-removal``: clear the table, on the mock world or on the lab robot.

Examples::

    clutter-removal --config configs/app/mock_demo.yaml
    clutter-removal --config configs/app/cr5_d435.yaml --confirm-real-robot --max-attempts 10

Prints one line per cycle and a final summary; writes ``runs/<timestamp>/`` (events.jsonl,
frames, candidates, summary.json, report.html).  Exit code 0 after DONE, 1 after SAFE_STOP or when
report.html could not be written, 2 for a bad config or command line.

SIGINT (Ctrl-C), SIGTERM and SIGHUP are operator stops: the arm stops, the run ends in SAFE_STOP
(OPERATOR_STOP) with summary.json and report.html written, and the exit code is 128 + the signal
number (130, 143, 129).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from estimator.config import ConfigError, int_at_least
from robot_app.app_config import ESTIMATOR_TYPES

__all__ = ["main"]

EXIT_FAULT = 1
EXIT_CONFIG = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="clutter-removal", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Config reference: configs/app/mock_demo.yaml and configs/app/cr5_d435.yaml.")
    p.add_argument("--config", required=True, type=Path, help="app YAML (configs/app/*.yaml)")
    p.add_argument("--max-attempts", type=int_at_least(1), default=None, help="override stop.max_attempts (>= 1)")
    p.add_argument("--run-dir", type=Path, default=None, help="run folder (default: <run_root>/<UTC timestamp>)")
    p.add_argument("--confirm-real-robot", action="store_true",
                   help="required to move a real robot (backend: real)")
    p.add_argument("--seed", type=int_at_least(0), default=None, help="override the mock world's seed (>= 0)")
    p.add_argument("--estimator", choices=ESTIMATOR_TYPES, default=None,
                   help="override estimator.type (learned and hybrid run the config's checkpoint)")
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _fmt(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "n/a"
    return f"{100 * v:.1f} %" if pct else f"{v:.3f}"


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    from robot_app.signals import OperatorStop, stop_on_signals

    try:
        with stop_on_signals():
            return _main(args)
    except OperatorStop as stop:  # before the run started (a stop during the run ends it in SAFE_STOP)
        print(f"clutter-removal: {stop} before the run started: nothing moved", file=sys.stderr)
        return stop.exit_code


def _main(args: argparse.Namespace) -> int:
    from robot_app.app_config import load_app_config
    from robot_app.backends.base import BackendError
    from robot_app.safety import SafetyViolation
    from robot_app.session import open_session

    try:
        cfg = load_app_config(args.config)
        if args.max_attempts is not None:
            cfg = dataclasses.replace(cfg, stop=dataclasses.replace(cfg.stop, max_attempts=args.max_attempts))
        if args.estimator is not None:
            cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, type=args.estimator))
    except (ConfigError, ValueError) as exc:
        print(f"clutter-removal: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    if cfg.backend == "real" and not args.confirm_real_robot:
        print("clutter-removal: this config moves a real robot; clear the workspace, keep the e-stop at hand "
              "and re-run with --confirm-real-robot", file=sys.stderr)
        return EXIT_CONFIG

    bad_input: tuple[type[Exception], ...] = (ConfigError,)
    if cfg.estimator.type != "model_free" or cfg.selection.ranker is not None:  # torch only for a checkpoint
        from estimator.model.checkpoint import CheckpointError

        bad_input = (ConfigError, CheckpointError)

    def on_cycle(record: dict) -> None:
        print(f"cycle {record['cycle']:2d}: {record['outcome']:9s} candidates={record['candidates']:3d} "
              f"attempts={record['attempts']} successes={record['successes']}", flush=True)

    try:
        session = open_session(cfg, run_dir=args.run_dir, seed=args.seed, on_cycle=on_cycle)
    except bad_input as exc:
        print(f"clutter-removal: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except (BackendError, SafetyViolation, OSError) as exc:
        print(f"clutter-removal: could not set up the devices: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAULT
    with session:
        print(f"clutter-removal: backend={cfg.backend} estimator={session.app.estimator.name} "
              f"run_dir={session.runlog.run_dir}", flush=True)
        summary = session.run()
    detail = summary.fault or summary.stop_signal
    print(f"\n{summary.final_state} ({summary.stop_reason})" + (f": {detail}" if detail else ""))
    print(f"  estimator          {summary.estimator}")
    print(f"  objects at start   {summary.objects_at_start if summary.objects_at_start is not None else 'n/a'}")
    print(f"  attempts           {summary.attempts}")
    print(f"  successes          {summary.successes}")
    print(f"  grasp success rate {_fmt(summary.grasp_success_rate, pct=True)}")
    print(f"  declutter rate     {_fmt(summary.declutter_rate, pct=True)}")
    for stage, t in summary.stage_time_s.items():
        print(f"  time {stage:13s} {t:.2f} s")
    print(f"  total time         {summary.total_time_s:.2f} s")
    if session.report_path is None:
        print(f"clutter-removal: the report could not be written: {session.report_error}", file=sys.stderr)
        return max(summary.exit_code, EXIT_FAULT)
    print(f"  report             {session.report_path}")
    return summary.exit_code


if __name__ == "__main__":
    raise SystemExit(main())
