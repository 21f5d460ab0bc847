"""The work cell, stated once: table plane, workspace, clearances, controller period, speed factor.

Every physical fact of the cell lives in one YAML (``configs/cell/*.yaml``, referenced by the
robot YAML's ``cell`` key) and is read into :class:`CellConfig`; planning, the safety layer,
grasp selection, object segmentation, the mock world and the calibration tool derive their
planes and boxes from it, so moving the table on the real robot is one edit.

Frames: the *table frame* has the robot base frame's axes and its origin on the table surface at
the workspace centre (``T_base_table`` is a pure translation by ``table_origin_base_m``).

:class:`Box` is the project's one axis-aligned box and its one point-in-box test (inclusive
bounds); the frame it is in is named by whoever holds it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimator.config import check, load_config
from estimator.geometry import transform_points

__all__ = ["DEFAULT_CELL", "Box", "CellConfig", "default_cell", "load_cell"]

# The lab cell; synthetic scenes take their workspace from it unless a scene config says otherwise.
DEFAULT_CELL = Path(__file__).resolve().parents[1] / "configs" / "cell" / "cr5_table.yaml"


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [m] in the frame named by its holder; bounds are inclusive."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        check(all(lo < hi for lo, hi in zip(self.min_m, self.max_m)), "max_m",
              f"must exceed min_m on every axis, got min {list(self.min_m)} max {list(self.max_m)}")

    @classmethod
    def of(cls, lo: ArrayLike, hi: ArrayLike) -> Box:
        return cls(tuple(float(v) for v in lo), tuple(float(v) for v in hi))

    @property
    def lo(self) -> NDArray[np.float64]:
        return np.asarray(self.min_m, dtype=np.float64)

    @property
    def hi(self) -> NDArray[np.float64]:
        return np.asarray(self.max_m, dtype=np.float64)

    def contains(self, points: ArrayLike, T_box_points: ArrayLike | None = None) -> NDArray[np.bool_]:
        """(N,) bool: points (N, 3) [or (3,)], moved into the box frame by ``T_box_points``
        (identity when None), lie inside the box (bounds inclusive)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if T_box_points is not None:
            p = transform_points(T_box_points, p)
        inside = np.ones(len(p), dtype=bool)
        for i in range(3):  # column by column: ~5x faster than np.all(..., axis=1) on (N, 3)
            inside &= (p[:, i] >= self.lo[i]) & (p[:, i] <= self.hi[i])
        return inside

    def grown(self, xy_m: float = 0.0, below_m: float = 0.0, above_m: float = 0.0) -> Box:
        """This box grown by ``xy_m`` on each side in x and y, ``below_m`` down and ``above_m`` up."""
        grow = np.array([xy_m, xy_m, below_m]), np.array([xy_m, xy_m, above_m])
        return Box.of(self.lo - grow[0], self.hi + grow[1])


@dataclass(frozen=True)
class CellConfig:
    """One robot cell (``configs/cell/*.yaml``); every field is required: the file states the cell.

    Attributes:
        table_origin_base_m: table-frame origin in the base frame: the point on the table surface
            at the workspace centre [m]; its z is the table plane.
        workspace_size_m: x and y extent of the area to clear, centred on the origin [m]
            (VGN/GIGA: 0.3 x 0.3).
        workspace_height_m: height above the table that still belongs to the workspace [m].
        tcp_clearance_m: the safety layer refuses a TCP sample lower than this above the table [m].
        body_clearance_m: planning keeps every checked point (link origins, camera, TCP, gripper box
            samples) this far above the table [m].
        controller_period_s: the robot controller's trajectory period: plans are sampled at it and
            the state machine streams them at it [s].
        speed_factor_percent: the controller's global speed ratio, sent on connect (1..100).
    """

    table_origin_base_m: tuple[float, float, float]
    workspace_size_m: tuple[float, float]
    workspace_height_m: float
    tcp_clearance_m: float
    body_clearance_m: float
    controller_period_s: float
    speed_factor_percent: int

    def __post_init__(self) -> None:
        origin = self.table_origin_base_m
        check(all(math.isfinite(v) for v in origin) and abs(origin[2]) < 1.0, "table_origin_base_m",
              f"must be finite with z within 1 m of the base, got {list(origin)}")
        check(all(0 < s <= 2.0 for s in self.workspace_size_m), "workspace_size_m",
              f"must be in (0, 2] m, got {list(self.workspace_size_m)}")
        check(0 < self.workspace_height_m <= 1.0, "workspace_height_m",
              f"must be in (0, 1] m, got {self.workspace_height_m}")
        check(0 <= self.tcp_clearance_m < 0.1, "tcp_clearance_m", f"must be in [0, 0.1) m, got {self.tcp_clearance_m}")
        check(0 <= self.body_clearance_m < 0.1, "body_clearance_m",
              f"must be in [0, 0.1) m, got {self.body_clearance_m}")
        check(0.001 <= self.controller_period_s <= 0.1, "controller_period_s",
              f"must be in [0.001, 0.1] s, got {self.controller_period_s}")
        check(1 <= self.speed_factor_percent <= 100, "speed_factor_percent",
              f"must be in 1..100, got {self.speed_factor_percent}")

    @property
    def table_z_base_m(self) -> float:
        """Height of the table plane in the base frame [m]."""
        return float(self.table_origin_base_m[2])

    @property
    def T_base_table(self) -> NDArray[np.float64]:
        """(4, 4) the table frame in the base frame (a translation)."""
        T = np.eye(4)
        T[:3, 3] = self.table_origin_base_m
        return T

    def workspace_table(self) -> Box:
        """The workspace volume in the table frame: the area, from the plane up to its height."""
        hx, hy = 0.5 * self.workspace_size_m[0], 0.5 * self.workspace_size_m[1]
        return Box((-hx, -hy, 0.0), (hx, hy, self.workspace_height_m))

    def workspace_base(self, xy_margin_m: float = 0.0, below_m: float = 0.0) -> Box:
        """The workspace volume in the base frame, grown by ``xy_margin_m`` in x/y and reaching
        ``below_m`` under the table plane."""
        box = self.workspace_table().grown(xy_margin_m, below_m)
        origin = np.asarray(self.table_origin_base_m)
        return Box.of(box.lo + origin, box.hi + origin)


def load_cell(path: str | Path) -> CellConfig:
    """Load a cell YAML (strict: unknown keys and non-finite numbers are errors naming file and key)."""
    return load_config(path, CellConfig)


@functools.cache
def default_cell() -> CellConfig:
    """The lab cell, :data:`DEFAULT_CELL` (read once)."""
    return load_cell(DEFAULT_CELL)
