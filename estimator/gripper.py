"""Parallel-jaw gripper geometry (box model) and the grasp -> TCP transform.

All boxes are in the grasp frame (x = approach, y = closing direction, z = finger height),
with the grasp centre at the origin.  For a grasp of opening ``w`` and depth ``d``:

* fingers: x in (d - L, d), |y| in (w/2, w/2 + finger_width), |z| < height/2, where the
  finger length L is ``finger_length_m`` or, when that is null, ``d + depth_base_m``
  (the GraspNet evaluation gripper, whose finger bases sit at x = -depth_base);
* palm: x in (x_base - palm_thickness, x_base), |y| < w/2 + finger_width, |z| < height/2,
  with x_base = d - L;
* approach corridor (swept by the hand while approaching): x in (x_palm - corridor, x_palm).

The robot TCP frame has z = approach; ``T_grasp_tcp`` maps TCP coordinates into the grasp frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from estimator.config import check, load_config
from estimator.geometry import make_transform

__all__ = ["GRIPPER_DIR", "GripperConfig", "gripper_path", "load_gripper"]

#: The shipped gripper models; :func:`gripper_path` resolves a bare name here.
GRIPPER_DIR = Path(__file__).resolve().parents[1] / "configs" / "gripper"


@dataclass(frozen=True)
class GripperConfig:
    """A parallel-jaw gripper: opening, box model and grasp -> TCP transform.

    Attributes:
        name: human-readable name.
        max_width_m: largest opening [m].
        min_width_m: opening when fully closed [m].
        height_m: finger height along the grasp z axis [m].
        finger_width_m: finger thickness along the closing axis [m].
        finger_length_m: finger length along the approach axis [m]; null = GraspNet model.
        depth_base_m: with ``finger_length_m`` null, finger bases sit at x = -depth_base_m.
        palm_thickness_m: palm thickness along the approach axis [m].
        approach_corridor_m: length swept behind the palm during the approach [m].
        tcp_in_grasp_m: TCP origin in the grasp frame [m].
        tcp_rpy_in_grasp_rad: TCP orientation in the grasp frame, fixed-axis XYZ roll-pitch-yaw
            [rad]; the default (0, pi/2, 0) makes TCP z = approach, TCP y = closing direction.
        flange_to_tcp_m: distance from the robot flange to the TCP along TCP z [m].
    """

    name: str
    max_width_m: float
    height_m: float
    finger_width_m: float
    min_width_m: float = 0.0
    finger_length_m: float | None = None
    depth_base_m: float = 0.02
    palm_thickness_m: float = 0.01
    approach_corridor_m: float = 0.0
    tcp_in_grasp_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tcp_rpy_in_grasp_rad: tuple[float, float, float] = (0.0, float(np.pi / 2), 0.0)
    flange_to_tcp_m: float = 0.2
    _T_grasp_tcp: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check(self.max_width_m > 0, "max_width_m", f"must be > 0, got {self.max_width_m}")
        check(0 <= self.min_width_m < self.max_width_m, "min_width_m",
              f"must be in [0, max_width_m), got {self.min_width_m}")
        check(self.height_m > 0, "height_m", f"must be > 0, got {self.height_m}")
        check(self.finger_width_m > 0, "finger_width_m", f"must be > 0, got {self.finger_width_m}")
        check(self.finger_length_m is None or self.finger_length_m > 0, "finger_length_m",
              f"must be > 0 or null, got {self.finger_length_m}")
        check(self.depth_base_m >= 0, "depth_base_m", f"must be >= 0, got {self.depth_base_m}")
        check(self.palm_thickness_m > 0, "palm_thickness_m", f"must be > 0, got {self.palm_thickness_m}")
        check(self.approach_corridor_m >= 0, "approach_corridor_m",
              f"must be >= 0, got {self.approach_corridor_m}")
        check(0 < self.flange_to_tcp_m < 1.0, "flange_to_tcp_m", f"must be in (0, 1) m, got {self.flange_to_tcp_m}")
        R = Rotation.from_euler("xyz", self.tcp_rpy_in_grasp_rad).as_matrix()
        object.__setattr__(self, "_T_grasp_tcp", make_transform(R, self.tcp_in_grasp_m))

    @property
    def T_grasp_tcp(self) -> NDArray[np.float64]:
        """(4, 4) TCP pose in the grasp frame."""
        return self._T_grasp_tcp.copy()

    def opening_for(self, width_m: float | None) -> float:
        """The opening [m] the gripper takes when asked for ``width_m``: clamped to
        [min_width_m, max_width_m]; None = fully open."""
        return self.max_width_m if width_m is None else float(np.clip(width_m, self.min_width_m, self.max_width_m))

    def finger_base_x(self, depth_m: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """x of the finger bases (palm front face) for grasp depth(s) [m]."""
        d = np.asarray(depth_m, dtype=np.float64)
        if self.finger_length_m is None:
            return np.full_like(d, -self.depth_base_m)
        return d - self.finger_length_m

    def tcp_poses(self, T_frame_grasp: NDArray[np.float64]) -> NDArray[np.float64]:
        """Grasp poses (..., 4, 4) in some frame -> TCP poses in that frame."""
        return np.asarray(T_frame_grasp) @ self._T_grasp_tcp


def gripper_path(name_or_path: str | Path) -> Path:
    """A gripper YAML: a bare name (``ag95``, ``graspnet_eval``) is ``GRIPPER_DIR/<name>.yaml``."""
    path = Path(name_or_path)
    return GRIPPER_DIR / f"{path}.yaml" if not path.suffix and path.parent == Path() else path


def load_gripper(name_or_path: str | Path) -> GripperConfig:
    """Load a gripper YAML by path or by name in ``configs/gripper/`` (:func:`gripper_path`)."""
    return load_config(gripper_path(name_or_path), GripperConfig)
