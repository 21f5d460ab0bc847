"""hand-eye-calibrate: board, run (mock), solve, and the error exits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calibration.board import BoardSpec
from calibration.cli import load_calibration_config, main
from calibration.io import load_capture
from calibration.procedure import mount_error
from estimator.config import ConfigError, load_config
from robot_app.kinematics import read_T_flange_camera

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "calibration" / "cr5_d435.yaml"


def _config(tmp_path: Path, **changes) -> Path:
    """The shipped config with absolute paths and ``changes`` applied, written to tmp_path."""
    data = yaml.safe_load(CONFIG.read_text())
    data["robot_config"] = str(REPO / "configs" / "robot" / "cr5.yaml")
    data["app_config"] = str(REPO / "configs" / "app" / "cr5_d435.yaml")
    data["output_file"] = str(tmp_path / "hand_eye.yaml")
    data["capture_root"] = str(tmp_path / "captures")
    for key, value in changes.items():
        data[key] = value
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_config_loads():
    cfg = load_calibration_config(CONFIG)
    assert cfg.output_file == REPO / "configs" / "calibration" / "hand_eye.yaml"
    assert cfg.robot_config == REPO / "configs" / "robot" / "cr5.yaml"
    assert cfg.backend == "mock" and cfg.mock is not None
    assert cfg.app_config == REPO / "configs" / "app" / "cr5_d435.yaml" and cfg.app_config.is_file()
    assert 15 <= cfg.poses.num_poses <= 20 and 15 <= cfg.poses.tilt_deg <= 30


def test_board_command(tmp_path, capsys):
    out = tmp_path / "board.png"
    assert main(["board", "--out", str(out), "--squares", "6x4", "--square-mm", "40", "--marker-mm", "30",
                 "--dict", "DICT_4X4_50", "--legacy", "--dpi", "200"]) == 0
    spec = load_config(tmp_path / "board.yaml", BoardSpec)
    assert spec == BoardSpec(6, 4, 0.040, 0.030, "DICT_4X4_50", True)
    assert out.is_file() and "print at actual size" in capsys.readouterr().out


def test_board_command_bad_values(tmp_path, capsys):
    assert main(["board", "--out", str(tmp_path / "b.png"), "--square-mm", "20", "--marker-mm", "25"]) == 2
    assert "marker_length_m" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["board", "--out", str(tmp_path / "b.png"), "--squares", "seven"])


def test_mock_run_from_another_folder_writes_into_its_capture_folder_then_solve_offline(tmp_path, capsys,
                                                                                         monkeypatch):
    # capture_root relative to the working directory, which is not the config's folder (the README's case)
    config = _config(tmp_path, poses={"num_poses": 8, "seed": 1}, capture_root="runs/calibration")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", "--config", str(config), "--backend", "mock"]) == 0
    out = capsys.readouterr().out
    (capture,) = (work / "runs" / "calibration").iterdir()
    # A mock result must not replace the lab calibration: it goes into the capture folder.
    assert "chosen:" in out and f"wrote {capture / 'hand_eye.yaml'}" in out
    assert not (tmp_path / "hand_eye.yaml").exists()
    assert (capture / "mock_board.png").is_file() and (capture / "mock_empty_table.json").is_file()
    # Provenance: the backend and the true mount; the error against it is printed (README: < 2 mm, < 0.2 deg).
    manifest = load_capture(capture)
    assert manifest.backend == "mock" and np.asarray(manifest.T_flange_camera_true).shape == (4, 4)
    mm, deg = mount_error(read_T_flange_camera(capture / "hand_eye.yaml"), manifest.T_flange_camera_true)
    assert mm < 2.0 and deg < 0.2
    assert f"error against the mock's true mount: {mm:.2f} mm, {deg:.3f} deg" in out
    first = read_T_flange_camera(capture / "hand_eye.yaml")
    # Offline, a mock capture is re-solved into its own folder, never into the config's output_file ...
    assert main(["solve", "--from", str(capture), "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "captured by the mock backend" in out and "previous calibration kept as" in out
    assert "error against the mock's true mount" in out
    assert not (tmp_path / "hand_eye.yaml").exists()
    # ... unless --out says so (twice: the second keeps the first as backup).
    for _ in range(2):
        assert main(["solve", "--from", str(capture), "--config", str(config), "--out",
                     str(tmp_path / "hand_eye.yaml")]) == 0
    assert "previous calibration kept as" in capsys.readouterr().out
    np.testing.assert_allclose(read_T_flange_camera(tmp_path / "hand_eye.yaml"), first, atol=1e-6)
    np.testing.assert_allclose(read_T_flange_camera(tmp_path / "hand_eye.yaml.bak"), first, atol=1e-6)
    assert main(["solve", "--from", str(capture), "--config", str(config), "--dry-run",
                 "--out", str(tmp_path / "other.yaml")]) == 0
    assert not (tmp_path / "other.yaml").exists()


def test_a_real_capture_is_solved_into_the_configs_output_file(tmp_path, capsys):
    """A capture recorded as real (here: a mock capture relabelled) goes where the robot config reads it."""
    config = _config(tmp_path, poses={"num_poses": 6, "seed": 1})
    capture = tmp_path / "cap"
    assert main(["run", "--config", str(config), "--capture-dir", str(capture), "--dry-run"]) == 0
    text = (capture / "capture.yaml").read_text()
    assert "backend: mock" in text
    (capture / "capture.yaml").write_text(text.replace("backend: mock", "backend: real"))
    capsys.readouterr()
    assert main(["solve", "--from", str(capture), "--config", str(config)]) == 0
    assert f"wrote {tmp_path / 'hand_eye.yaml'}" in capsys.readouterr().out


def test_an_unwritable_result_is_refused_before_the_arm_moves(tmp_path, capsys):
    config = _config(tmp_path)
    capture = tmp_path / "cap"
    assert main(["run", "--config", str(config), "--capture-dir", str(capture), "--out",
                 "/proc/crossgrasp/hand_eye.yaml"]) == 2
    err = capsys.readouterr().err
    assert "--out: the result /proc/crossgrasp/hand_eye.yaml cannot be written" in err
    assert not capture.exists()  # nothing captured, nothing moved
    (tmp_path / "dir.yaml").mkdir()
    assert main(["solve", "--from", str(capture), "--config", str(config), "--out", str(tmp_path / "dir.yaml")]) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize(("changes", "key"), [
    ({"start_q_rad": [0.0, ".nan", 0.0, 0.0, 0.0, 0.0]}, "start_q_rad[1]"),
    ({"mock": {"board_center_table_m": [".nan", 0.0]}}, "mock.board_center_table_m[0]"),
    ({"mock": {"board_yaw_rad": ".inf"}}, "mock.board_yaw_rad"),
    ({"settle_s": ".nan"}, "settle_s"),
])
def test_non_finite_numbers_are_refused_at_load(tmp_path, changes, key):
    path = _config(tmp_path, **changes)
    path.write_text(path.read_text().replace("'.nan'", ".nan").replace("'.inf'", ".inf"))
    with pytest.raises(ConfigError) as err:
        load_calibration_config(path)
    assert str(err.value).startswith(f"{path}: {key}: must be a finite number")


def test_config_errors_exit_2_naming_file_and_key(tmp_path, capsys):
    config = _config(tmp_path, poses={"tilt_deg": 80.0})
    assert main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert str(config) in err and "poses.tilt_deg" in err
    with pytest.raises(ConfigError, match="unknown key 'speed'"):
        load_calibration_config(_config(tmp_path, speed=3))


def test_calibration_failure_exits_1(tmp_path, capsys):
    config = _config(tmp_path)
    data = yaml.safe_load(config.read_text())
    data["mock"]["board_center_table_m"] = [0.0, 0.8]
    config.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(config), "--capture-dir", str(tmp_path / "c")]) == 1
    assert "board not visible" in capsys.readouterr().err
    assert not (tmp_path / "c" / "hand_eye.yaml").exists()


def test_mock_world_must_not_set_its_own_board(tmp_path, capsys):
    config = _config(tmp_path)
    data = yaml.safe_load(config.read_text())
    data["mock"]["world"]["board"] = {"image": "x.png", "size_m": [0.2, 0.1]}
    config.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(config)]) == 2
    assert "mock.world.board" in capsys.readouterr().err


def test_app_and_calibration_must_share_the_robot_config(tmp_path, capsys):
    other = tmp_path / "robot"
    other.mkdir()
    for name in ("cr5.yaml", "cr5.urdf"):
        (other / name).write_text((REPO / "configs" / "robot" / name).read_text())
    text = (other / "cr5.yaml").read_text()
    for folder in ("gripper", "cell"):
        text = text.replace(f"../{folder}/", str(REPO / "configs" / folder) + "/")
    (other / "cr5.yaml").write_text(text)
    config = _config(tmp_path, robot_config=str(other / "cr5.yaml"))
    assert main(["run", "--config", str(config), "--capture-dir", str(tmp_path / "c")]) == 2
    assert "must be the same file" in capsys.readouterr().err


def test_device_fault_exits_1(tmp_path, capsys):
    config = _config(tmp_path)
    data = yaml.safe_load(config.read_text())
    data["mock"]["world"]["faults"] = [{"kind": "camera_timeout", "at_call": 3}]
    config.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(config), "--capture-dir", str(tmp_path / "c")]) == 1
    assert "device fault, calibration stopped: CameraTimeout" in capsys.readouterr().err
