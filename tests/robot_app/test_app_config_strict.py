"""App configs that must fail at load, naming the file and the dotted key, before anything connects or moves."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import yaml

from estimator.config import ConfigError
from robot_app.app_config import load_app_config
from tests.robot_app.app_helpers import DEMO, demo_data


def _demo(tmp_path: Path, text_changes: dict[str, str] | None = None, **changes) -> Path:
    """configs/app/mock_demo.yaml with an absolute robot_config, top-level ``changes`` and raw YAML edits."""
    data = demo_data()
    data.update(changes)
    text = yaml.safe_dump(data)
    for old, new in (text_changes or {}).items():
        text = text.replace(old, new)
    path = tmp_path / "app.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"segmentation": {"min_object_height_m": ".nan"}}, "segmentation.min_object_height_m"),
        ({"observation": {"aux_offsets_m": [[0.15, -0.25, 0.28], [0.1, 0.2, ".inf"]]}},
         "observation.aux_offsets_m[1][2]"),
        ({"drop_q_rad": [-1.2, ".nan", -1.8, -1.0, 1.5708, 0.0]}, "drop_q_rad[1]"),
        ({"selection": {"min_score": ".nan"}}, "selection.min_score"),
        ({"selection": {"min_score": "-.inf"}}, "selection.min_score"),
        ({"safety": {"tcp_box_height_m": ".inf"}}, "safety.tcp_box_height_m"),
    ],
)
def test_non_finite_numbers_fail_at_load(tmp_path, changes, key):
    # YAML's .nan/.inf are written unquoted, as a user would type them
    path = _demo(tmp_path, {f"'{v}'": v for v in (".nan", ".inf", "-.inf")}, **changes)
    with pytest.raises(ConfigError) as err:
        load_app_config(path)
    assert str(err.value).startswith(f"{path}: {key}: must be a finite number"), str(err.value)


@pytest.mark.parametrize("up", [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
def test_a_degenerate_image_up_fails_at_load(tmp_path, up):
    path = _demo(tmp_path, observation={"image_up_base": up})
    with pytest.raises(ConfigError, match=r"observation\.image_up_base: needs a horizontal component"):
        load_app_config(path)


def test_an_unknown_aux_choice_fails_at_load(tmp_path):
    path = _demo(tmp_path, observation={"aux_choice": "nearest"})
    with pytest.raises(ConfigError,
                       match=r"observation\.aux_choice: must be one of \['first_reachable', 'occlusion'\]"):
        load_app_config(path)


@pytest.mark.parametrize(("device", "reason"), [("bogus", "must be cpu, cuda, cuda:N or mps"),
                                                ("cuda:7", "cuda:7 is not available")])
def test_an_unusable_estimator_device_fails_at_load(tmp_path, device, reason):
    checkpoint = tmp_path / "m.pt"
    checkpoint.write_bytes(b"x")  # the device is checked first; the file is read when the run starts
    path = _demo(tmp_path, estimator={"type": "learned", "checkpoint": str(checkpoint), "device": device})
    with pytest.raises(ConfigError) as err:
        load_app_config(path)
    assert str(err.value).startswith(f"{path}: estimator.device: {reason}")


def test_negative_seeds_fail_at_load(tmp_path):
    data = yaml.safe_load(DEMO.read_text())
    with pytest.raises(ConfigError, match=r"mock\.seed: must be >= 0, got -1"):
        load_app_config(_demo(tmp_path, mock={**data["mock"], "seed": -1}))
    with pytest.raises(ConfigError, match=r"estimator\.seed: must be >= 0, got -3"):
        load_app_config(_demo(tmp_path, estimator={"type": "model_free", "seed": -3}))


def test_duplicate_keys_fail_at_load(tmp_path):
    path = _demo(tmp_path, {"run_root: runs": "run_root: runs\nrun_root: elsewhere"})
    assert path.read_text().count("run_root:") == 2
    with pytest.raises(ConfigError, match="duplicate key 'run_root'"):
        load_app_config(path)


def test_a_scene_that_cannot_hold_num_objects_says_so(caplog):
    from sim.objects import ObjectLibrary
    from sim.scenes import SceneConfig, generate_scene

    with caplog.at_level(logging.WARNING, logger="sim.scenes"):
        scene = generate_scene(ObjectLibrary(), SceneConfig(num_objects=999), seed=3, object_ids=[100, 102, 105])
    assert 0 < len(scene) <= 3
    assert f"num_objects is 999, but only {len(scene)} could be placed (3 objects to draw from)" in caplog.text


def test_a_ranker_that_is_missing_or_set_beside_the_observed_friction_fails_at_load(tmp_path):
    both = _demo(tmp_path, selection={"ranker": "ranker.pt", "observed_friction_mu": 0.5})
    with pytest.raises(ConfigError, match=r"selection\.ranker.*observed_friction_mu both order the candidates"):
        load_app_config(both)
    missing = _demo(tmp_path, selection={"ranker": "ranker.pt"})
    with pytest.raises(ConfigError, match=r"selection\.ranker.*file not found: .*ranker\.pt"):
        load_app_config(missing)
    (tmp_path / "ranker.pt").write_bytes(b"")
    assert load_app_config(missing).selection.ranker == tmp_path / "ranker.pt"  # resolved against the config
    with pytest.raises(ConfigError, match=r"selection\.min_probability.*needs selection\.ranker"):
        load_app_config(_demo(tmp_path, selection={"min_probability": 0.3}))
    with pytest.raises(ConfigError, match=r"selection\.min_probability.*must be in \[0, 1\), got 1\.0"):
        load_app_config(_demo(tmp_path, selection={"ranker": "ranker.pt", "min_probability": 1.0}))
    with pytest.raises(ConfigError, match=r"selection\.min_probability_after_failure.*must be in "
                                          r"\[min_probability = 0\.5, 1\) or null, got 0\.4"):
        load_app_config(_demo(tmp_path, selection={"ranker": "ranker.pt", "min_probability": 0.5,
                                                   "min_probability_after_failure": 0.4}))
    with pytest.raises(ConfigError, match=r"selection\.min_probability_after_failure.*needs selection\.ranker"):
        load_app_config(_demo(tmp_path, selection={"min_probability_after_failure": 0.8}))


def test_a_failed_grasp_repeat_test_outside_its_range_fails_at_load(tmp_path):
    with pytest.raises(ConfigError, match=r"selection\.failed_grasp_repeat_m.*must be in \(0, failed_grasp_radius_m "
                                          r"= 0\.03\] m, got 0\.05"):
        load_app_config(_demo(tmp_path, selection={"failed_grasp_repeat_m": 0.05}))
    with pytest.raises(ConfigError, match=r"selection\.failed_grasp_repeat_deg.*must be in \(0, 90\], got 120"):
        load_app_config(_demo(tmp_path, selection={"failed_grasp_repeat_m": 0.01, "failed_grasp_repeat_deg": 120}))
    loaded = load_app_config(_demo(tmp_path, selection={"failed_grasp_repeat_m": 0.01}))
    assert loaded.selection.failed_grasp_repeat_m == 0.01
