"""The strict loader refuses NaN and infinity (unless a field allows infinity), duplicate keys and binary files,
naming the file and the dotted key."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from estimator.config import ALLOW_INF, ConfigError, load_config, load_yaml


@dataclass(frozen=True)
class Limits:
    gain: float = 1.0
    offsets_m: list[tuple[float, float, float]] = field(default_factory=list)
    reach_m: float = field(default=1.0, metadata=ALLOW_INF)
    bounds_m: tuple[float, float] = field(default=(0.0, 1.0), metadata=ALLOW_INF)
    scale: float | None = None


@dataclass(frozen=True)
class Top:
    limits: Limits = field(default_factory=Limits)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("limits: {gain: .nan}", "limits.gain"),
        ("limits: {gain: .inf}", "limits.gain"),
        ("limits: {gain: -.inf}", "limits.gain"),
        ("limits: {gain: 1.0e+400}", "limits.gain"),  # overflows to inf
        ("limits: {offsets_m: [[0, 0, 1], [0, .inf, 1]]}", "limits.offsets_m[1][1]"),
        ("limits: {scale: .nan}", "limits.scale"),
        ("limits: {reach_m: .nan}", "limits.reach_m"),  # infinity allowed there, NaN never
        ("limits: {bounds_m: [.nan, 1]}", "limits.bounds_m[0]"),
    ],
)
def test_non_finite_numbers_are_refused_with_file_and_key(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path, Top)
    assert str(err.value).startswith(f"{path}: {key}: must be a finite number")


def test_infinity_where_the_field_allows_it(tmp_path):
    cfg = load_config(_write(tmp_path, "limits: {reach_m: .inf, bounds_m: [-.inf, 2]}"), Top)
    assert cfg.limits.reach_m == float("inf") and cfg.limits.bounds_m == (float("-inf"), 2.0)


def test_duplicate_keys_are_refused_with_both_lines(tmp_path):
    path = _write(tmp_path, "limits:\n  gain: 1.0\n  scale: 2.0\n  gain: 3.0\n")
    with pytest.raises(ConfigError, match=r"duplicate key 'gain' \(first given on line 2\)") as err:
        load_config(path, Top)
    assert str(path) in str(err.value) and "line 4" in str(err.value)
    path = _write(tmp_path, "limits: {}\nlimits: {gain: 2}\n")
    with pytest.raises(ConfigError, match="duplicate key 'limits'"):
        load_yaml(path)


def test_merge_keys_may_override(tmp_path):
    text = "base: &b {gain: 1.0, scale: 2.0}\nlimits:\n  <<: *b\n  gain: 3.0\n"
    assert load_yaml(_write(tmp_path, text))["limits"] == {"gain": 3.0, "scale": 2.0}


def test_a_binary_file_is_named(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError) as err:
        load_config(path, Top)
    assert str(err.value).startswith(f"{path}: not a YAML text file")
