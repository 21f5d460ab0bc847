"""benchmarks/app.py's oracle ranking on the mock: only the grasps the mock would hold are planned."""

from __future__ import annotations

import importlib

import pytest

import robot_app.clutter
from robot_app.runlog import read_events
from robot_app.session import open_session
from tests.robot_app.app_helpers import REPO, EmptySpaceFirst, app_config, ball_scene, unranked


@pytest.mark.parametrize("mu", [None, 0.5])  # with and without the observed-contact preference
def test_oracle_ranking_plans_only_the_grasp_the_mock_holds(tmp_path, monkeypatch, mu):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    app = importlib.import_module("app")
    cfg = app_config(tmp_path, scene_file=ball_scene(tmp_path / "ball.json"))
    # the observed-contact order instead of the demo's ranker
    cfg = unranked(cfg, observed_friction_mu=mu)
    worlds = []
    monkeypatch.setattr(robot_app.clutter, "select_candidates",
                        app.oracle_selection(robot_app.clutter.select_candidates, lambda: worlds[-1]))
    with open_session(cfg, run_dir=tmp_path / "run", estimator=EmptySpaceFirst(width_m=0.09)) as session:
        worlds.append(session.devices.mock_world)
        summary = session.run()
    events = read_events(tmp_path / "run" / "events.jsonl")
    assert [e["index"] for e in events if e["kind"] == "chosen"] == [1]  # the empty-space grasp never planned
    assert summary.successes == summary.attempts == 1


@pytest.mark.parametrize(("flags", "probability", "section"), [
    ([], 0.45, "app"),
    (["--min-probability", "0.3", "--seeds", "70-89"], 0.3, "app_p0_3_70_89"),
    (["--min-probability", "0.6", "--seeds", "30-49"], 0.6, "app_p0_6_30_49"),
    (["--min-probability", "0.45"], 0.45, "app"),  # the config's own threshold changes nothing
])
def test_min_probability_replaces_the_configs_threshold_and_names_the_section(monkeypatch, flags, probability,
                                                                               section):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    app = importlib.import_module("app")
    parser = app.make_parser()
    cfg, name = app.bench_config(parser, parser.parse_args(["--config", str(REPO / "configs/app/mock_demo.yaml"),
                                                            *flags]))
    assert cfg.selection.min_probability == probability and name == section
    assert cfg.selection.ranker is not None


@pytest.mark.parametrize(("flags", "after", "section"), [
    ([], 0.9, "app"),
    (["--min-probability-after-failure", "0.8", "--seeds", "30-49"], 0.8, "app_pf0_8_30_49"),
    (["--min-probability", "0.3", "--min-probability-after-failure", "0.6"], 0.6, "app_p0_3_pf0_6"),
    (["--min-probability-after-failure", "0.9"], 0.9, "app"),  # the config's own floor changes nothing
    (["--min-probability", "0.95", "--min-probability-after-failure", "0.97"], 0.97, "app_p0_95_pf0_97"),
])
def test_min_probability_after_failure_replaces_the_configs_and_names_the_section(monkeypatch, flags, after, section):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    app = importlib.import_module("app")
    parser = app.make_parser()
    cfg, name = app.bench_config(parser, parser.parse_args(["--config", str(REPO / "configs/app/mock_demo.yaml"),
                                                            *flags]))
    assert cfg.selection.probability_floor(after_failure=True) == after and name == section


@pytest.mark.parametrize(("flags", "message"), [
    (["--min-probability", "1.5"], "--min-probability: min_probability: must be in [0, 1), got 1.5"),
    (["--observed-friction-mu", "0.5", "--min-probability", "0.5"], "needs selection.ranker"),
    (["--min-probability-after-failure", "0.3"],
     "--min-probability-after-failure: min_probability_after_failure: must be in [min_probability = 0.45, 1)"),
    (["--min-probability", "0.95"], "min_probability_after_failure: must be in [min_probability = 0.95, 1)"),
])
def test_a_min_probability_the_config_rejects_is_one_usage_line(monkeypatch, capsys, flags, message):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    app = importlib.import_module("app")
    parser = app.make_parser()
    with pytest.raises(SystemExit) as exit_:
        app.bench_config(parser, parser.parse_args(["--config", str(REPO / "configs/app/mock_demo.yaml"), *flags]))
    assert exit_.value.code == 2 and message in capsys.readouterr().err
