"""The strict config loader: every YAML loads, and each kind of bad input names file and key."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

from estimator.config import ConfigError, check, from_dict, load_config

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Inner:
    max_velocity_rad_s: list[float]
    mode: str = "servoj"

    def __post_init__(self) -> None:
        for i, v in enumerate(self.max_velocity_rad_s):
            check(v > 0, f"max_velocity_rad_s[{i}]", f"must be > 0, got {v}")


@dataclass(frozen=True)
class Outer:
    name: str
    joints: Inner
    period_s: float = 0.008
    tags: tuple[str, ...] = field(default_factory=tuple)
    optional_m: float | None = None


def write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_valid_config_loads_with_defaults(tmp_path):
    cfg = load_config(write(tmp_path, {"name": "cr5", "joints": {"max_velocity_rad_s": [1, 2.5]}}), Outer)
    assert cfg.joints.max_velocity_rad_s == [1.0, 2.5]
    assert isinstance(cfg.joints.max_velocity_rad_s[0], float)
    assert cfg.period_s == 0.008 and cfg.optional_m is None and cfg.joints.mode == "servoj"


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        ({"name": "a", "joints": {"max_velocity_rad_s": [1]}, "speed": 3}, "speed", "unknown key"),
        ({"name": "a", "joints": {"max_velocity_rad_s": [1], "modee": "x"}}, "joints.modee", "unknown key"),
        ({"joints": {"max_velocity_rad_s": [1]}}, "name", "missing required key"),
        ({"name": "a", "joints": {}}, "joints.max_velocity_rad_s", "missing required key"),
        ({"name": 3, "joints": {"max_velocity_rad_s": [1]}}, "name", "expected a string"),
        ({"name": "a", "joints": {"max_velocity_rad_s": [1, "x"]}}, "joints.max_velocity_rad_s[1]", "a number"),
        ({"name": "a", "joints": {"max_velocity_rad_s": [1, -2]}}, "joints.max_velocity_rad_s[1]", "must be > 0"),
        ({"name": "a", "joints": {"max_velocity_rad_s": [1]}, "period_s": True}, "period_s", "expected a number"),
        ({"name": "a", "joints": [1, 2]}, "joints", "expected a mapping"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path, data, key, reason):
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_config(path, Outer)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: ")
    assert reason in message
    assert info.value.key == key


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read file"):
        load_config(tmp_path / "nope.yaml", Outer)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=f"{bad}: invalid YAML") as info:
        load_config(bad, Outer)
    assert "\n" not in str(info.value) and "line 2, column 1" in str(info.value)
    bad.write_bytes(b"name: a\x00\x01")  # valid UTF-8, but binary
    with pytest.raises(ConfigError, match=f"{bad}: not a YAML text file \\(NUL byte at offset 7\\)"):
        load_config(bad, Outer)


def test_from_dict_without_source_still_names_key():
    with pytest.raises(ConfigError, match=r"^joints\.max_velocity_rad_s\[0\]: must be > 0"):
        from_dict(Outer, {"name": "a", "joints": {"max_velocity_rad_s": [0]}})


def _loaders():
    """(folder under configs/, file-name glob) -> the loader that owns those YAML files.

    A new folder or file kind must be registered here, so no config file escapes this test.
    """
    from calibration.cli import load_calibration_config
    from estimator.cell import load_cell
    from estimator.gripper import load_gripper
    from estimator.model.config import load_estimator_config
    from robot_app.app_config import load_app_config
    from robot_app.backends.realsense import RealSenseConfig
    from robot_app.kinematics import RobotModel, read_T_flange_camera
    from sim.datagen import load_preset
    from sim.noise import load_noise_config
    from sim.objects import load_object_split
    from sim.physics.config import load_physics_config
    from sim.scenes import load_scene_config

    return {
        ("app", "*.yaml"): load_app_config,
        ("calibration", "hand_eye*.yaml"): read_T_flange_camera,
        ("calibration", "*.yaml"): load_calibration_config,
        ("camera", "*.yaml"): lambda p: load_config(p, RealSenseConfig),
        ("cell", "*.yaml"): load_cell,
        ("data", "*.yaml"): load_preset,
        ("estimator", "*.yaml"): load_estimator_config,
        ("gripper", "*.yaml"): load_gripper,
        ("robot", "*.yaml"): RobotModel.from_config,
        ("world", "objects.yaml"): load_object_split,
        ("world", "noise_*.yaml"): load_noise_config,
        ("world", "physics.yaml"): load_physics_config,
        ("world", "scene_*.yaml"): load_scene_config,
    }


def test_every_yaml_under_configs_loads():
    paths = sorted((REPO / "configs").rglob("*.yaml"))
    assert len(paths) >= 15, paths
    loaders = _loaders()
    for path in paths:
        folder = path.relative_to(REPO / "configs").parts[0]
        owner = next((f for (d, pattern), f in loaders.items() if d == folder and path.match(pattern)), None)
        assert owner is not None, f"{path} has no registered loader in this test"
        owner(path)


def test_a_gripper_loads_by_name_or_path():
    from estimator.gripper import gripper_path, load_gripper

    path = REPO / "configs" / "gripper" / "ag95.yaml"
    assert gripper_path("ag95") == path and gripper_path(path) == path
    assert gripper_path("elsewhere/ag95") == Path("elsewhere/ag95")  # a path is never taken as a name
    assert load_gripper("ag95") == load_gripper(str(path))
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_gripper("nope")


def test_the_gripper_takes_a_requested_opening_within_its_stroke():
    from estimator.gripper import load_gripper

    g = load_gripper("ag95")
    assert g.opening_for(None) == g.max_width_m == 0.095
    assert g.opening_for(0.05) == 0.05
    assert g.opening_for(0.12) == 0.095 and g.opening_for(-0.01) == g.min_width_m == 0.0
