"""Typed settings of the physics world (``configs/world/physics.yaml``).

Units are in the field names; every range is checked in ``__post_init__`` through
:func:`estimator.config.check`, so a bad YAML value fails with its file and key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from estimator.config import check, load_config

__all__ = ["DEFAULT_PHYSICS_CONFIG", "DecompositionConfig", "GraspSequenceConfig", "PhysicsConfig",
           "load_physics_config"]

#: The repository's physics settings (the mock and the benchmarks use them unless told otherwise).
DEFAULT_PHYSICS_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "world" / "physics.yaml"

DEFAULT_CACHE_DIR = "~/.cache/crossgrasp/coacd"


@dataclass(frozen=True)
class DecompositionConfig:
    """How an object's collision model is made (:mod:`sim.physics.collision`).

    Attributes:
        cache_dir: where the CoACD parts are cached (``~`` is expanded).
        convex_volume_ratio: a mesh whose volume is at least this fraction of its convex hull's
            is taken as convex: one hull, no decomposition.
        threshold: CoACD concavity threshold (smaller = more, tighter parts; slower).
        max_parts: most convex parts per object.
        max_input_faces: the mesh is decimated to at most this many triangles before CoACD
            (CoACD on an 8000-face mug takes ~4 min, on 2000 faces ~20 s).
        resolution: CoACD sampling resolution.
        mcts_iterations: CoACD tree-search iterations.
        preprocess_resolution: CoACD manifold pre-processing resolution.
        max_hull_vertices: MuJoCo keeps at most this many vertices per convex part (collision cost).
    """

    cache_dir: str = DEFAULT_CACHE_DIR
    convex_volume_ratio: float = 0.95
    threshold: float = 0.08
    max_parts: int = 12
    max_input_faces: int = 2000
    resolution: int = 1000
    mcts_iterations: int = 60
    preprocess_resolution: int = 30
    max_hull_vertices: int = 64

    def __post_init__(self) -> None:
        check(bool(self.cache_dir), "cache_dir", "must be a directory path, got an empty string")
        check(0 < self.convex_volume_ratio <= 1, "convex_volume_ratio",
              f"must be in (0, 1], got {self.convex_volume_ratio}")
        check(0 < self.threshold < 1, "threshold", f"must be in (0, 1), got {self.threshold}")
        check(self.max_parts >= 1, "max_parts", f"must be >= 1, got {self.max_parts}")
        check(self.max_input_faces >= 100, "max_input_faces", f"must be >= 100, got {self.max_input_faces}")
        check(self.resolution >= 100, "resolution", f"must be >= 100, got {self.resolution}")
        check(self.mcts_iterations >= 1, "mcts_iterations", f"must be >= 1, got {self.mcts_iterations}")
        check(self.preprocess_resolution >= 10, "preprocess_resolution",
              f"must be >= 10, got {self.preprocess_resolution}")
        check(self.max_hull_vertices >= 4, "max_hull_vertices", f"must be >= 4, got {self.max_hull_vertices}")

    @property
    def cache_path(self) -> Path:
        """:attr:`cache_dir` with ``~`` expanded."""
        return Path(self.cache_dir).expanduser()


@dataclass(frozen=True)
class GraspSequenceConfig:
    """VGN's grasp sequence (``simulation.py::execute_grasp``; ``shared/reference/simulation.md`` 2.6).

    Attributes:
        pregrasp_offset_m: the hand starts this far back along the approach [m].
        approach_speed_m_s: speed from pre-grasp to grasp [m/s] (VGN: 0.1).
        close_duration_s: simulated time of the closing (VGN: 0.5 s).
        lift_m: retreat distance [m] (VGN: 0.1): up along the table's +z for a side grasp, back
            along the approach otherwise.
        lift_speed_m_s: retreat speed [m/s].
        side_grasp_angle_rad: an approach more than this from straight down (-z) is a side grasp
            (VGN: pi/3).
        min_opening_fraction: success needs the opening after the lift above this fraction of the
            gripper's maximum (VGN: 0.1).
    """

    pregrasp_offset_m: float = 0.05
    approach_speed_m_s: float = 0.1
    close_duration_s: float = 0.5
    lift_m: float = 0.1
    lift_speed_m_s: float = 0.1
    side_grasp_angle_rad: float = 1.0471975511965976
    min_opening_fraction: float = 0.1

    def __post_init__(self) -> None:
        check(self.pregrasp_offset_m >= 0, "pregrasp_offset_m", f"must be >= 0, got {self.pregrasp_offset_m}")
        check(self.approach_speed_m_s > 0, "approach_speed_m_s", f"must be > 0, got {self.approach_speed_m_s}")
        check(self.close_duration_s > 0, "close_duration_s", f"must be > 0, got {self.close_duration_s}")
        check(self.lift_m >= 0, "lift_m", f"must be >= 0, got {self.lift_m}")
        check(self.lift_speed_m_s > 0, "lift_speed_m_s", f"must be > 0, got {self.lift_speed_m_s}")
        check(0 <= self.side_grasp_angle_rad <= 3.141592653589793, "side_grasp_angle_rad",
              f"must be in [0, pi], got {self.side_grasp_angle_rad}")
        check(0 <= self.min_opening_fraction < 1, "min_opening_fraction",
              f"must be in [0, 1), got {self.min_opening_fraction}")


@dataclass(frozen=True)
class PhysicsConfig:
    """The MuJoCo world: solver, object material, gripper drive.

    Attributes:
        timestep_s: physics step [s].
        solver_iterations: MuJoCo solver iterations per step.
        cone: friction cone, ``"elliptic"`` or ``"pyramidal"``.  With MuJoCo's defaults (pyramidal,
            impratio 1) a held box slips 24-28 mm in 3 s; elliptic with impratio 10 about 1.2 mm
            (``shared/reference/simulation.md`` 4.3).
        impratio: ratio of frictional to normal constraint impedance (> 1 stiffens friction).
        density_kg_m3: object density; mass = density x mesh volume, inertia from the full mesh.
        friction_range: each object's sliding friction is drawn uniformly in this range from the
            world seed and the object id.  The table and the finger pads carry the range's lower
            end, so (MuJoCo takes the larger coefficient of a pair) an object's drawn value is
            the one of its table and finger contacts.
        finger_force_n: force limit of each finger's position actuator [N].
        finger_kp_n_m: position gain of the finger actuators [N/m].
        finger_damping_n_s_m: damping of the finger slide joints [N s/m].
        hand_mass_kg: mass of the palm body (gravity-compensated; it only matters in contacts).
        finger_mass_kg: mass of each finger.
        weld_timeconst_s: stiffness of the weld that makes the hand follow its mocap target
            (MuJoCo solref time constant; >= 2 timesteps).
        contact_timeconst_s: stiffness of every contact (MuJoCo solref time constant; >= 2
            timesteps).  MuJoCo's default 0.02 s lets a 75 g cube squeezed at 20 N sink 2.2 mm
            into each finger; 0.005 s keeps it near 0.1 mm.
        decomposition: collision-model settings.
        grasp: the grasp sequence of :meth:`PhysicsWorld.execute_grasp`.
    """

    timestep_s: float = 0.002
    solver_iterations: int = 50
    cone: Literal["elliptic", "pyramidal"] = "elliptic"
    impratio: float = 10.0
    density_kg_m3: float = 600.0
    friction_range: tuple[float, float] = (0.6, 1.0)
    finger_force_n: float = 20.0
    finger_kp_n_m: float = 2000.0
    finger_damping_n_s_m: float = 20.0
    hand_mass_kg: float = 0.8
    finger_mass_kg: float = 0.05
    weld_timeconst_s: float = 0.02
    contact_timeconst_s: float = 0.005
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)
    grasp: GraspSequenceConfig = field(default_factory=GraspSequenceConfig)

    def __post_init__(self) -> None:
        check(0 < self.timestep_s <= 0.01, "timestep_s", f"must be in (0, 0.01] s, got {self.timestep_s}")
        check(self.solver_iterations >= 1, "solver_iterations", f"must be >= 1, got {self.solver_iterations}")
        check(self.impratio >= 1, "impratio", f"must be >= 1, got {self.impratio}")
        check(self.density_kg_m3 > 0, "density_kg_m3", f"must be > 0, got {self.density_kg_m3}")
        lo, hi = self.friction_range
        check(0 < lo <= hi, "friction_range", f"must be (low, high) with 0 < low <= high, got {self.friction_range}")
        check(self.finger_force_n > 0, "finger_force_n", f"must be > 0, got {self.finger_force_n}")
        check(self.finger_kp_n_m > 0, "finger_kp_n_m", f"must be > 0, got {self.finger_kp_n_m}")
        check(self.finger_damping_n_s_m >= 0, "finger_damping_n_s_m", f"must be >= 0, got {self.finger_damping_n_s_m}")
        check(self.hand_mass_kg > 0, "hand_mass_kg", f"must be > 0, got {self.hand_mass_kg}")
        check(self.finger_mass_kg > 0, "finger_mass_kg", f"must be > 0, got {self.finger_mass_kg}")
        check(self.weld_timeconst_s >= 2 * self.timestep_s, "weld_timeconst_s",
              f"must be >= 2 timesteps ({2 * self.timestep_s} s), got {self.weld_timeconst_s}")
        check(self.contact_timeconst_s >= 2 * self.timestep_s, "contact_timeconst_s",
              f"must be >= 2 timesteps ({2 * self.timestep_s} s), got {self.contact_timeconst_s}")


def load_physics_config(path: str | Path) -> PhysicsConfig:
    """Load a physics YAML (``configs/world/physics.yaml``)."""
    return load_config(path, PhysicsConfig)
