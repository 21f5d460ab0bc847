"""benchmarks/app.py's oracle ranking on the mock: only the grasps the mock would hold are planned."""

from __future__ import annotations

import dataclasses
import importlib

import pytest

import robot_app.clutter
from robot_app.runlog import read_events
from robot_app.session import open_session
from tests.robot_app.app_helpers import REPO, EmptySpaceFirst, app_config, ball_scene


@pytest.mark.parametrize("mu", [None, 0.5])  # with and without the observed-contact preference
def test_oracle_ranking_plans_only_the_grasp_the_mock_holds(tmp_path, monkeypatch, mu):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    app = importlib.import_module("app")
    cfg = app_config(tmp_path, scene_file=ball_scene(tmp_path / "ball.json"))
    # the observed-contact order instead of the demo's ranker
    cfg = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, ranker=None, min_probability=0.0,
                                                                 observed_friction_mu=mu))
    worlds = []
    monkeypatch.setattr(robot_app.clutter, "select_candidates",
                        app.oracle_selection(robot_app.clutter.select_candidates, lambda: worlds[-1]))
    with open_session(cfg, run_dir=tmp_path / "run", estimator=EmptySpaceFirst(width_m=0.09)) as session:
        worlds.append(session.devices.mock_world)
        summary = session.run()
    events = read_events(tmp_path / "run" / "events.jsonl")
    assert [e["index"] for e in events if e["kind"] == "chosen"] == [1]  # the empty-space grasp never planned
    assert summary.successes == summary.attempts == 1
