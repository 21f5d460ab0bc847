"""The backends that exist, their config dataclasses, and the validation of a backend section.

This module holds no device code and imports no backend: config classes are loaded by name
(``"module:Class"``), so validating an app config never imports a vendor SDK, and the app config
(``robot_app.app_config``) can validate its sections when it loads without importing the factory.

=========  ==========================================  ===========================================
kind       type                                        config dataclass
=========  ==========================================  ===========================================
robot      ``dobot``                                   ``robot_app.backends.dobot.DobotConfig``
camera     ``realsense``                               ``robot_app.backends.realsense.RealSenseConfig``
gripper    ``ag95`` (tool RS-485 Modbus), ``digital``  ``AG95GripperConfig``, ``DigitalGripperConfig``
=========  ==========================================  ===========================================

Facts of the cell are never backend settings: the robot's speed factor and the mock world's
workspace come from the cell (``RobotModel.cell``); a section that states one is refused, so the
file and the cell cannot disagree.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from estimator.config import ConfigError, check, from_dict, load_yaml

__all__ = ["BACKENDS", "CELL_KEYS", "BackendSpec", "parse_backend", "parse_mock"]

# kind -> type -> "module:ConfigClass".  Config modules never import vendor SDKs.
BACKENDS: dict[str, dict[str, str]] = {
    "robot": {"dobot": "robot_app.backends.dobot.config:DobotConfig"},
    "camera": {"realsense": "robot_app.backends.realsense.config:RealSenseConfig"},
    "gripper": {"ag95": "robot_app.backends.dobot.config:AG95GripperConfig",
                "digital": "robot_app.backends.dobot.config:DigitalGripperConfig"},
}
MOCK_CONFIG = "robot_app.backends.mock.config:MockConfig"

# Keys of backend sections that the cell states instead (section -> keys).
CELL_KEYS = {"robot": ("speed_factor_percent",), "mock.scene": ("workspace_size_m", "workspace_center_m")}


@dataclass(frozen=True)
class BackendSpec:
    """A backend choice: ``type`` plus its settings, inline or from a YAML file (not both).

    The settings are validated against the backend's own config dataclass when the app config
    loads (:func:`parse_backend`), so a typo fails before anything moves.

    Attributes:
        type: ``dobot`` (robot), ``realsense`` (camera), ``ag95`` or ``digital`` (gripper).
        config_file: YAML holding the settings, relative to the app config.
        settings: the settings inline.
    """

    type: str
    config_file: Path | None = None
    settings: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check(self.config_file is None or not self.settings, "settings", "give config_file or settings, not both")


def _config_class(module_attr: str) -> type:
    module, name = module_attr.split(":")
    return getattr(importlib.import_module(module), name)


def _refuse_cell_keys(section: str, data: object, source: str | None, prefix: str) -> None:
    for key in CELL_KEYS[section]:
        if isinstance(data, dict) and key in data:
            raise ConfigError("a fact of the work cell: state it once, in the cell YAML the robot config names "
                              "(configs/cell/*.yaml)", source=source, key=f"{prefix}{key}")


def parse_backend(kind: str, spec: BackendSpec, *, source: str | None = None) -> Any:
    """Validate ``spec`` against its backend's config dataclass; errors name file and key."""
    types = BACKENDS[kind]
    if spec.type not in types:
        raise ConfigError(f"unknown {kind} type {spec.type!r} (known: {', '.join(types)})", source=source,
                          key=f"{kind}.type")
    cls = _config_class(types[spec.type])
    if spec.config_file is not None:
        data, source, prefix = load_yaml(spec.config_file) or {}, str(spec.config_file), ""
    else:
        data, prefix = spec.settings, f"{kind}.settings"
    if kind in CELL_KEYS:
        _refuse_cell_keys(kind, data, source, f"{prefix}." if prefix else "")
    return from_dict(cls, data, source=source, prefix=prefix)


def parse_mock(settings: dict, *, source: str | None = None) -> Any:
    """The ``mock`` section as a ``robot_app.backends.mock.MockConfig``; errors name file and key."""
    _refuse_cell_keys("mock.scene", settings.get("scene") if isinstance(settings, dict) else None, source,
                      "mock.scene.")
    return from_dict(_config_class(MOCK_CONFIG), settings, source=source, prefix="mock")
