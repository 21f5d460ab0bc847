"""The clutter-removal state machine end to end on the mock backend."""

from __future__ import annotations

import dataclasses
import json
import socket

import numpy as np
import pytest
import yaml

from estimator.geometry import viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.app_config import ObservationConfig
from robot_app.cli import main as cli_main
from robot_app.clutter import State
from robot_app.kinematics import RobotModel
from robot_app.runlog import read_events
from robot_app.session import open_session
from tests.robot_app.app_helpers import (
    REPO,
    EmptySpaceFirst,
    TopObjectEstimator,
    app_config,
    ball_scene,
    cube_scene,
    demo_data,
    robot_with_cell,
    unranked,
)

MOTION_STATES = [State.HOME, State.MOVE_REF, State.MOVE_AUX, State.PREGRASP, State.APPROACH, State.LIFT,
                 State.PLACE]


def run(cfg, tmp_path, estimator=None, name="run"):
    with open_session(cfg, run_dir=tmp_path / name, estimator=estimator) as session:
        summary = session.run()
        world = session.devices.mock_world
    return summary, world, read_events(tmp_path / name / "events.jsonl")


def states(events):
    return [e["state"] for e in events if e["kind"] == "state"]


def test_one_cube_is_picked_and_the_run_ends_when_the_table_is_clear(tmp_path):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    summary, world, events = run(cfg, tmp_path, TopObjectEstimator())
    assert summary.final_state == "DONE" and summary.stop_reason == "WORKSPACE_EMPTY"
    assert (summary.objects_at_start, summary.successes, summary.attempts, summary.objects_left) == (1, 1, 1, 0)
    assert summary.exit_code == 0 and world.removed == [102]
    seq = states(events)
    cycle = ["MOVE_REF", "CAPTURE_REF", "MOVE_AUX", "CAPTURE_AUX", "ESTIMATE", "SELECT", "PLAN", "PREGRASP",
             "APPROACH", "CLOSE", "LIFT", "VERIFY", "PLACE"]
    assert seq == ["INIT", "HOME", *cycle, "MOVE_REF", "CAPTURE_REF", "MOVE_AUX", "CAPTURE_AUX", "ESTIMATE", "DONE"]
    run_dir = tmp_path / "run"
    assert json.loads((run_dir / "summary.json").read_text())["successes"] == 1
    report = (run_dir / "report.html").read_text()
    assert report.count("<img") == 3 * 2 and "Cycle 0: SUCCESS" in report  # ref, aux, depth per cycle
    assert (run_dir / "frames" / "cycle_000_aux.npz").exists()
    assert GraspSet.from_array(np.load(run_dir / "candidates" / "cycle_000.npy")).score.tolist() == [0.5]
    # Every trajectory the mock controller accepted passed the safety layer's checks too.
    assert len(world.executed) == 7 + 2


def test_empty_table_is_done_at_once(tmp_path):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator()) as session:
        session.devices.mock_world.world.remove_object(102)
        estimator = session.app.estimator
        summary = session.run()
    assert summary.final_state == "DONE" and summary.stop_reason == "WORKSPACE_EMPTY"
    assert summary.attempts == 0 and estimator.calls == 0


def test_a_benchmark_session_can_skip_the_report(tmp_path):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator(), report=False) as session:
        assert session.run().successes == 1
    assert session.report_path is None and session.report_error is None
    assert (tmp_path / "run" / "events.jsonl").exists() and not (tmp_path / "run" / "report.html").exists()


@pytest.mark.parametrize("report", [True, False])
def test_a_device_that_fails_to_close_is_not_hidden_by_the_report_choice(tmp_path, report):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    session = open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator(), report=report)

    def fail() -> None:
        raise OSError("camera did not release")

    session._stack.callback(fail)
    with pytest.raises(OSError, match="camera did not release"):
        session.close()
    tried = session.report_path is not None or session.report_error is not None
    assert tried == report  # the report is still attempted (or skipped) after the failure


def test_occlusion_aux_choice_moves_to_the_candidate_that_sees_most(tmp_path):
    observation = dataclasses.replace(ObservationConfig(), aux_choice="occlusion")
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"), observation=observation)
    summary, _, events = run(cfg, tmp_path, TopObjectEstimator())
    assert summary.successes == 1
    poses = next(e for e in events if e["kind"] == "observation_poses")
    assert poses["aux_choice"] == "occlusion" and len(poses["aux_offset_m"]) == len(observation.aux_offsets_m)
    choices = [e for e in events if e["kind"] == "aux_choice"]
    assert len(choices) == summary.cycles  # one choice per cycle, after the reference capture
    for choice in choices:
        assert choice["chosen"] == int(np.argmax(choice["occluded_seen"]))
        aux = np.load(tmp_path / "run" / "frames" / f"cycle_{choice['cycle']:03d}_aux.npz")
        model = RobotModel.from_config(cfg.robot_config)
        q_chosen = np.asarray(poses["q_aux"][choice["chosen"]])
        np.testing.assert_allclose(aux["T_base_camera"], model.fk(q_chosen, "camera"), atol=2e-3)


def test_unreachable_best_grasp_falls_through_to_the_next_candidate(tmp_path):
    # Camera y is base -x in the reference view: this grasp lies on the table 1.05 m in front of the
    # robot, beyond the CR5's 0.9 m reach; a wide workspace margin lets it through selection.
    far = GraspSet.create(score=[0.9], width=0.05, rotation=viewpoint_to_rotation([[0.0, 0.0, 1.0]], [0.0]),
                          translation=[[0.0, -0.6, 0.57]], depth=0.02)
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    # score order (no ranker), so the unreachable grasp is planned first
    cfg = unranked(cfg, workspace_margin_m=1.0)
    summary, _, events = run(cfg, tmp_path, TopObjectEstimator(extra=far))
    rejected = [e for e in events if e["kind"] == "candidate_rejected"]
    chosen = [e for e in events if e["kind"] == "chosen"]
    assert rejected and rejected[0]["index"] == 0 and rejected[0]["cycle"] == 0
    assert rejected[0]["reason"] == "IK_FAILED"
    assert chosen[0]["index"] == 1 and summary.successes == 1


def test_grasp_in_empty_space_slips_and_two_failures_end_the_run(tmp_path):
    class Beside(TopObjectEstimator):
        def predict(self, ref, aux=None, T_ref_aux=None):
            g = super().predict(ref, aux, T_ref_aux)
            return g.transformed(np.array([[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))

    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    # The demo's ranker rates grasps on nothing below its min_probability: none is tried.
    summary, _, events = run(cfg, tmp_path, Beside(), name="ranked")
    assert summary.stop_reason == "NO_VALID_GRASP" and summary.attempts == 0
    assert all(e["rejected"].get("LOW_PROBABILITY", 0) > 0 for e in events if e["kind"] == "candidates")
    # Tried anyway: it slips, and the demo's repeat test drops the same grasp in the next cycle.
    cfg = dataclasses.replace(cfg, selection=cfg.selection.without_probability_floors())
    summary, _, events = run(cfg, tmp_path, Beside(), name="repeat")
    assert summary.stop_reason == "NO_VALID_GRASP" and summary.attempts == 1 and summary.successes == 0
    assert [e["rejected"].get("REPEATS_FAILURE", 0) > 0 for e in events if e["kind"] == "candidates"][:2] == [
        False, True]
    # Without the repeat test it is tried last, and so again when it is all there is.
    cfg = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, failed_grasp_repeat_m=None))
    summary, world, events = run(cfg, tmp_path, Beside())
    assert summary.stop_reason == "CONSECUTIVE_FAILURES" and summary.attempts == 2 and summary.successes == 0
    assert [e["outcome"] for e in events if e["kind"] == "attempt"] == ["SLIPPED", "SLIPPED"]
    assert world.world.object_ids == (102,)  # a failed grasp leaves the object where it was


@pytest.mark.parametrize("mu", [None, 0.5])
def test_observed_contacts_put_a_lower_scored_grasp_on_the_ball_before_one_in_empty_space(tmp_path, mu):
    cfg = app_config(tmp_path, scene_file=ball_scene(tmp_path / "ball.json"))
    # the observed-contact order instead of the demo's ranker
    cfg = unranked(cfg, observed_friction_mu=mu)
    summary, _, events = run(cfg, tmp_path, EmptySpaceFirst(width_m=0.09))
    assert summary.successes == 1
    chosen = [e["index"] for e in events if e["kind"] == "chosen"]
    preferred = [e.get("observed_preferred") for e in events if e["kind"] == "candidates"]
    if mu is None:  # score order: the empty grasp first, it slips, then the ball
        assert chosen == [0, 1] and preferred == [None, None]
    else:
        assert chosen == [1] and preferred == [1]


class _PreferBall:
    """A scripted ranker: the grasp whose centre is nearer the observed points holds."""

    def __init__(self):
        self.given, self.surfaces = [], []

    def probability(self, surface, grasps):
        self.surfaces.append(surface)
        d = np.min(np.linalg.norm(grasps.translation[:, None] - surface.points[None], axis=2), axis=1)
        self.given.append(np.exp(-d / 0.01))
        return self.given[-1]


def test_a_ranker_orders_the_candidates_and_on_candidates_sees_them(tmp_path):
    cfg = app_config(tmp_path, scene_file=ball_scene(tmp_path / "ball.json"))
    cfg = unranked(cfg)
    ranker, views = _PreferBall(), []
    with open_session(cfg, run_dir=tmp_path / "run", estimator=EmptySpaceFirst(width_m=0.09), ranker=ranker,
                      on_candidates=views.append) as session:
        summary = session.run()
    events = read_events(tmp_path / "run" / "events.jsonl")
    assert summary.successes == summary.attempts == 1
    assert [e["index"] for e in events if e["kind"] == "chosen"] == [1]  # the ranker's, not the score's
    candidates = [e for e in events if e["kind"] == "candidates"]
    assert candidates[0]["ranked_by"] == "ranker"
    assert candidates[0]["best_probability"] == pytest.approx(ranker.given[0].max())
    assert ranker.given[0][1] > ranker.given[0][0]
    assert len(ranker.given) == len(views) == 1  # the second cycle finds the table clear
    assert [i for i, _ in views[0].ranked] == [1, 0] and len(views[0].grasps_ref) == 2
    assert views[0].surface is ranker.surfaces[0] and len(views[0].surface.points) > 0  # computed once


class _Fixed:
    """A scripted ranker: the same probabilities for every cycle's candidates."""

    def __init__(self, probabilities):
        self.probabilities = np.asarray(probabilities, dtype=np.float64)

    def probability(self, surface, grasps):
        return self.probabilities[: len(grasps)]


@pytest.mark.parametrize("after_failure", [None, 0.55])
def test_after_a_failure_the_next_grasp_needs_the_higher_probability_floor(tmp_path, after_failure):
    cfg = app_config(tmp_path, scene_file=ball_scene(tmp_path / "ball.json"))
    cfg = dataclasses.replace(cfg, selection=dataclasses.replace(
        cfg.selection, min_probability=0.3, min_probability_after_failure=after_failure))
    # rated above the ball grasp, the grasp in empty space is tried first and slips
    with open_session(cfg, run_dir=tmp_path / "run", estimator=EmptySpaceFirst(width_m=0.09),
                      ranker=_Fixed([0.6, 0.5])) as session:
        summary = session.run()
    events = read_events(tmp_path / "run" / "events.jsonl")
    candidates = [e for e in events if e["kind"] == "candidates"]
    floors = [e["min_probability"] for e in candidates]
    if after_failure is None:  # the ball grasp (0.5) passes the plain floor and holds
        assert [e["outcome"] for e in events if e["kind"] == "attempt"] == ["SLIPPED", "SUCCESS"]
        assert floors == [0.3, 0.3]  # the third cycle finds the table clear
    else:  # it is below the floor after a failure: two looks without a grasp end the run
        assert summary.stop_reason == "NO_VALID_GRASP" and summary.attempts == 1 and summary.successes == 0
        assert floors == [0.3, 0.55, 0.55]
        assert all(e["rejected"] == {"REPEATS_FAILURE": 1, "LOW_PROBABILITY": 1} for e in candidates[1:])


@pytest.mark.parametrize("kind", ["alarm", "estop", "collision", "disconnect"])
@pytest.mark.parametrize("call", range(1, len(MOTION_STATES) + 1))
def test_robot_fault_in_every_motion_state_ends_in_safe_stop(tmp_path, kind, call):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"),
                     faults=[{"kind": kind, "at_call": call}])
    summary, world, events = run(cfg, tmp_path, TopObjectEstimator())
    assert summary.final_state == "SAFE_STOP" and summary.exit_code == 1
    assert MOTION_STATES[call - 1].value in summary.fault
    assert len(world.executed) == call  # nothing moved after the fault
    assert world.stops >= 1
    seq = states(events)
    assert seq[-2:] == [MOTION_STATES[call - 1].value, "SAFE_STOP"]
    assert events[-1]["kind"] == "summary" and events[-1]["final_state"] == "SAFE_STOP"


@pytest.mark.parametrize("read", [1, 2, 3])
def test_camera_timeout_ends_in_safe_stop(tmp_path, read):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"),
                     faults=[{"kind": "camera_timeout", "at_call": read}])
    summary, world, events = run(cfg, tmp_path, TopObjectEstimator())
    assert summary.final_state == "SAFE_STOP" and "CameraTimeout" in summary.fault
    expected_state = ["CAPTURE_REF", "CAPTURE_AUX", "CAPTURE_REF"][read - 1]
    assert states(events)[-2:] == [expected_state, "SAFE_STOP"]
    executed = len(world.executed)
    assert executed == [2, 3, 8][read - 1]  # no motion after the fault
    assert events[-1]["kind"] == "summary"


@pytest.mark.parametrize(("argv", "name"), [([], "cpu_small_topdown.pt+model_free_antipodal"),
                                            (["--estimator", "model_free"], "estimator          model_free_antipodal")])
def test_cli_runs_the_demo_config_with_its_estimator_or_the_sampler_alone(tmp_path, capsys, argv, name):
    scene = cube_scene(tmp_path / "scene.json")
    data = demo_data()
    data["mock"]["scene_file"] = str(scene)
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(data))
    code = cli_main(["--config", str(path), "--run-dir", str(tmp_path / "cli"), *argv])
    out = capsys.readouterr().out
    assert code == 0, out
    assert name in out and "declutter rate" in out and "cycle  0: SUCCESS" in out
    assert (tmp_path / "cli" / "report.html").exists()


def test_cli_estimator_override_needs_the_configs_checkpoint(tmp_path, capsys):
    data = demo_data()
    del data["estimator"]["checkpoint"]
    data["estimator"]["type"] = "model_free"
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(data))
    assert cli_main(["--config", str(path), "--estimator", "hybrid"]) == 2
    assert "checkpoint: required when type is hybrid" in capsys.readouterr().err


def test_cli_refuses_bad_configs_and_unconfirmed_real_robots(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"robot_config: {REPO / 'configs/robot/cr5.yaml'}\nstop: {{max_attempts: 0}}\n")
    assert cli_main(["--config", str(bad)]) == 2
    assert f"{bad}: stop.max_attempts: must be >= 1" in capsys.readouterr().err
    assert cli_main(["--config", str(REPO / "configs/app/cr5_d435.yaml")]) == 2
    assert "--confirm-real-robot" in capsys.readouterr().err


def lab_config(tmp_path, port: int, speed_factor: int = 30):
    """configs/app/cr5_d435.yaml pointed at 127.0.0.1:port, with the cell's speed factor set."""
    text = (REPO / "configs" / "app" / "cr5_d435.yaml").read_text()
    text = text.replace("../robot/cr5.yaml", str(REPO / "configs/robot/cr5.yaml"))
    text = text.replace("../camera/d435.yaml", str(REPO / "configs/camera/d435.yaml"))
    text = text.replace("host: 192.168.5.1", f"host: 127.0.0.1\n    dashboard_port: {port}\n    connect_timeout_s: 0.5")
    robot = robot_with_cell(tmp_path, speed_factor_percent=speed_factor)
    text = text.replace(str(REPO / "configs/robot/cr5.yaml"), str(robot))
    path = tmp_path / "lab.yaml"
    path.write_text(text)
    return path


def free_port() -> int:
    with socket.socket() as probe:  # a free loopback port nothing listens on
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_cli_refuses_a_robot_speed_factor_above_the_safety_cap(tmp_path, capsys):
    path = lab_config(tmp_path, free_port(), speed_factor=80)
    assert cli_main(["--config", str(path), "--confirm-real-robot", "--run-dir", str(tmp_path / "lab")]) == 1
    assert "speed factor 80 % refused (cap 50 %)" in capsys.readouterr().err


def test_cli_reports_a_robot_that_does_not_answer_and_logs_it(tmp_path, capsys):
    path = lab_config(tmp_path, free_port())
    code = cli_main(["--config", str(path), "--confirm-real-robot", "--run-dir", str(tmp_path / "lab"),
                     "--max-attempts", "3"])
    assert code == 1
    assert "could not set up the devices: RobotConnectionError" in capsys.readouterr().err
    assert read_events(tmp_path / "lab" / "events.jsonl")[-1]["kind"] == "connect_failed"


def test_an_estimator_crash_or_ctrl_c_also_ends_in_safe_stop(tmp_path):
    class Broken(TopObjectEstimator):
        def __init__(self, error):
            super().__init__()
            self.error = error

        def predict(self, ref, aux=None, T_ref_aux=None):
            raise self.error

    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"))
    summary, world, events = run(cfg, tmp_path, Broken(ValueError("bad cloud")), name="crash")
    assert summary.final_state == "SAFE_STOP" and summary.exit_code == 1 and summary.stop_reason == "FAULT"
    assert "unexpected ValueError in ESTIMATE" in summary.fault
    assert world.stops == 1 and events[-1]["kind"] == "summary"
    # Ctrl-C (outside the CLI's signal handling: KeyboardInterrupt) is an operator stop, not a fault
    summary, world, events = run(cfg, tmp_path, Broken(KeyboardInterrupt()), name="ctrl_c")
    assert summary.final_state == "SAFE_STOP" and summary.stop_reason == "OPERATOR_STOP"
    assert summary.exit_code == 130 and summary.stop_signal == "SIGINT" and summary.fault is None
    stop = next(e for e in events if e.get("state") == "SAFE_STOP")
    assert stop["signal"] == "SIGINT" and stop["failed_state"] == "ESTIMATE"
    assert world.stops == 1 and events[-1]["kind"] == "summary"


@pytest.mark.parametrize(("kind", "suffix"), [("learned", ""), ("hybrid", "+model_free_antipodal")])
def test_a_learned_checkpoint_plugs_into_the_app(tmp_path, capsys, kind, suffix):
    from estimator.inference import GraspEstimator
    from estimator.model.config import load_estimator_config

    checkpoint = tmp_path / "tiny.pt"
    GraspEstimator.from_config(load_estimator_config(REPO / "configs/estimator/tiny.yaml"), seed=0).save(checkpoint)
    data = demo_data()
    data["estimator"].update(type=kind, checkpoint="tiny.pt")
    path = tmp_path / "learned.yaml"
    path.write_text(yaml.safe_dump(data))
    code = cli_main(["--config", str(path), "--run-dir", str(tmp_path / "run"), "--max-attempts", "1"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"estimator=cross_view_post:{checkpoint}{suffix}" in out  # the summary names what ran
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["estimator"] == f"cross_view_post:{checkpoint}{suffix}" and summary["final_state"] == "DONE"
    checkpoint.unlink()
    assert cli_main(["--config", str(path)]) == 2
    assert "estimator.checkpoint: file not found" in capsys.readouterr().err
