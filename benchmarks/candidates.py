"""One-thread CPU time per cycle of the demo's candidate pipeline: the estimator's parts and the ranker.

Usage:
    python benchmarks/candidates.py [--config configs/app/mock_demo.yaml] [--seeds 0-2] [--repeats 3]
                                    [--no-write]

Runs the config on its mock for ``--seeds`` and records every cycle's estimator inputs (both clouds
and ``T_ref_aux``) and the ranker's (the candidates and the observed surface around them).  Then
each part runs on those inputs with one thread in every native pool (torch, OpenBLAS, OpenMP) and
its process CPU time is taken, which depends far less than wall time on the load of this shared
2-core machine: the median of ``--repeats`` calls per cycle, averaged over the cycles.  Parts: each
estimator of a ``hybrid`` (the network, the model-free sampler) or the one estimator; the observed
surface (``ObservedSurface.from_views`` around the candidates, as selection builds it); the
ranker's features and its network.  The hybrid's wall time on 2 cores (both parts at once, as the
app runs them) is reported beside them.  Writes the ``candidates`` section of RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _results import median_times, repo_path, write_section  # noqa: E402

from estimator.config import int_at_least  # noqa: E402
from estimator.observed import ObservedSurface, views_in_ref  # noqa: E402
from estimator.ranker import candidate_features  # noqa: E402
from robot_app.app_config import load_app_config  # noqa: E402
from robot_app.clutter_bench import parse_seeds  # noqa: E402
from robot_app.estimators import HybridEstimator, make_estimator  # noqa: E402
from robot_app.kinematics import RobotModel  # noqa: E402
from robot_app.session import open_session  # noqa: E402


class _Recording:
    """An estimator that keeps each call's inputs and passes it on."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.calls = inner, inner.name, []

    def predict(self, ref, aux=None, T_ref_aux=None):
        self.calls.append((ref, aux, T_ref_aux))
        return self.inner.predict(ref, aux, T_ref_aux)


def _short(name: str) -> str:
    """An estimator's name with this checkout's path left out of the checkpoints it names."""
    return name.replace(f"{ROOT.as_posix()}/", "")


def _cpu_s(repeats: int, fn, *args, **kwargs) -> tuple[float, object]:
    """(median process CPU time [s] of ``fn(*args, **kwargs)`` over ``repeats`` calls, what it returned)."""
    t = median_times({"fn": lambda: fn(*args, **kwargs)}, repeats, warmup=False)["fn"]
    return t.cpu_s, t.result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "app" / "mock_demo.yaml")
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-2 or 1,4,7")
    parser.add_argument("--repeats", type=int_at_least(1), default=3)
    parser.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = parser.parse_args()
    cfg = load_app_config(args.config)
    if cfg.selection.ranker is None:
        parser.error(f"{args.config} names no selection.ranker")
    estimator = _Recording(make_estimator(cfg.estimator, RobotModel.from_config(cfg.robot_config).gripper))
    views = []
    with tempfile.TemporaryDirectory(prefix="crossgrasp-bench-") as tmp:
        for seed in parse_seeds(args.seeds):
            with open_session(cfg, run_dir=Path(tmp) / f"seed_{seed}", seed=seed, report=False,
                              estimator=estimator, on_candidates=views.append) as session:
                session.run()
                ranker = session.app.ranker
    # every cycle that reached selection: its estimator call and its candidates
    cycles = [(estimator.calls[i], view) for i, view in enumerate(views) if len(view.grasps_ref)]
    inner = estimator.inner
    parts = list(inner.parts) if isinstance(inner, HybridEstimator) else [inner]
    rows: dict[str, list[float]] = {part.name: [] for part in parts}
    rows |= {"observed surface": [], "ranker features": [], "ranker network": []}
    wall: list[float] = []
    torch.set_num_threads(1)
    with threadpool_limits(1):
        n = args.repeats
        for (ref, aux, T), view in cycles:
            for part in parts:
                rows[part.name].append(_cpu_s(n, part.predict, ref, aux, T)[0])
            rows["observed surface"].append(_cpu_s(n, ObservedSurface.from_views, views_in_ref(ref, aux, T),
                                                   around=view.grasps_ref)[0])
            seconds, features = _cpu_s(n, candidate_features, view.surface, view.grasps_ref, ranker.config)
            rows["ranker features"].append(seconds)
            rows["ranker network"].append(_cpu_s(n, ranker.probability_of, features)[0])
    if isinstance(inner, HybridEstimator):
        for (ref, aux, T), _ in cycles:
            t0 = time.perf_counter()
            inner.predict(ref, aux, T)
            wall.append(time.perf_counter() - t0)
    lines = [
        f"- config: `{repo_path(args.config)}`, seeds {args.seeds}: {len(cycles)} cycles, "
        f"{np.mean([len(v.grasps_ref) for _, v in cycles]):.0f} candidates per cycle on average; "
        f"median of {args.repeats} calls per cycle, mean over the cycles",
        "",
        "| part | 1-thread CPU per cycle [s] |",
        "|---|---|",
        *(f"| {_short(name)} | {np.mean(t):.3f} |" for name, t in rows.items()),
    ]
    if wall:
        lines += ["", f"- `{_short(inner.name)}` as the app runs it (both parts at once, 2 threads): "
                      f"{np.median(wall):.3f} s wall per cycle (median, one call per cycle)"]
    print("\n".join(lines))
    if not args.no_write:
        write_section("candidates", lines)


if __name__ == "__main__":
    main()
