"""The clutter-removal application's config tree (``configs/app/*.yaml``).

Paths inside an app config are relative to that file.  Backends are tagged unions: ``type``
names the backend and the section of the same name holds its settings, e.g.::

    robot: {type: dobot, dobot: {host: 192.168.5.1, protocol: v4}}
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from estimator.config import ConfigError, check, load_config, resolve_path
from robot_app.backends.registry import BackendSpec, parse_backend, parse_mock

__all__ = [
    "ESTIMATOR_TYPES",
    "AppConfig",
    "EstimatorSpec",
    "ObservationConfig",
    "SafetyConfig",
    "SelectionConfig",
    "SegmentationConfig",
    "StopConfig",
    "load_app_config",
]


@dataclass(frozen=True)
class SegmentationConfig:
    """How the observed clouds are cropped and objects told from the table.  The table plane and
    the workspace box come from the cell (``estimator.cell.CellConfig``, via the robot model).

    Attributes:
        min_object_height_m: points lower than this above the table count as table [m].
        min_object_points: fewer object points than this in the reference view means "empty".
        crop_below_m: the clouds keep points this far below the table plane, so the estimator sees
            the table despite depth and calibration errors [m].
    """

    min_object_height_m: float = 0.008
    min_object_points: int = 80
    crop_below_m: float = 0.03

    def __post_init__(self) -> None:
        check(self.min_object_height_m >= 0, "min_object_height_m", "must be >= 0")
        check(self.min_object_points >= 1, "min_object_points", "must be >= 1")
        check(self.crop_below_m >= 0, "crop_below_m", "must be >= 0")


AUX_CHOICES = ("first_reachable", "occlusion")
EstimatorType = Literal["model_free", "learned", "hybrid"]
ESTIMATOR_TYPES: tuple[str, ...] = get_args(EstimatorType)


@dataclass(frozen=True)
class ObservationConfig:
    """Camera poses for the two views.

    Attributes:
        ref_height_m: reference camera height above the workspace centre, looking down [m].
        aux_offsets_m: auxiliary camera positions relative to the workspace centre (base axes) [m],
            tried in order until one is reachable; each looks at the centre.
        image_up_base: base direction that appears "up" in the reference image.
        use_aux: false runs single-view (the estimator then gets no auxiliary cloud).
        aux_choice: ``first_reachable`` uses the first reachable offset every cycle (the paper's
            fixed aux pose); ``occlusion`` plans every reachable offset once and, each cycle after
            the reference capture, moves to the one that would see most of the reference view's
            occluded workspace volume (``robot_app.aux_view``).
        aux_choice_voxel_m: cube side of that occlusion test [m].
        table_refine: correct each capture on the observed table plane (``robot_app.table_refine``):
            level the camera pose's tilt (the hand-eye calibration's residual) and divide the depth
            by its scale error, so that the table lies flat at the cell's table height.
        table_refine_max_tilt_deg, table_refine_max_scale_error: a larger correction is not
            applied but logged (``table_refine`` event, a warning): recalibrate the camera or check
            the cell's ``table_origin_base_m``.  A D435's depth scale is off by about 1 % (the
            mock's noise: 1 % standard deviation per frame), so 5 % is beyond any plausible frame;
            a table height 3 cm off at 0.6 m reads as 5 %.
    """

    ref_height_m: float = 0.6
    aux_offsets_m: list[tuple[float, float, float]] = field(
        default_factory=lambda: [(0.15, -0.25, 0.28), (-0.1, -0.3, 0.26), (0.15, 0.25, 0.28)]
    )
    image_up_base: tuple[float, float, float] = (1.0, 0.0, 0.0)
    use_aux: bool = True
    aux_choice: str = "first_reachable"
    aux_choice_voxel_m: float = 0.01
    table_refine: bool = True
    table_refine_max_tilt_deg: float = 2.0
    table_refine_max_scale_error: float = 0.05

    def __post_init__(self) -> None:
        check(self.aux_choice in AUX_CHOICES, "aux_choice",
              f"must be one of {list(AUX_CHOICES)}, got {self.aux_choice!r}")
        check(0.002 <= self.aux_choice_voxel_m <= 0.05, "aux_choice_voxel_m",
              f"must be in [0.002, 0.05] m, got {self.aux_choice_voxel_m}")
        check(0 < self.table_refine_max_tilt_deg <= 10, "table_refine_max_tilt_deg",
              f"must be in (0, 10] deg, got {self.table_refine_max_tilt_deg}")
        check(0 < self.table_refine_max_scale_error <= 0.1, "table_refine_max_scale_error",
              f"must be in (0, 0.1], got {self.table_refine_max_scale_error}")
        check(0.2 <= self.ref_height_m <= 1.0, "ref_height_m", f"must be in [0.2, 1.0] m, got {self.ref_height_m}")
        check(not self.use_aux or len(self.aux_offsets_m) > 0, "aux_offsets_m", "needs at least one candidate")
        for i, off in enumerate(self.aux_offsets_m):
            check(off[2] > 0.1, f"aux_offsets_m[{i}]", f"camera must be > 0.1 m above the table, got z={off[2]}")
        up = np.asarray(self.image_up_base)
        check(np.linalg.norm(up[:2]) > 1e-6 * max(1.0, float(np.linalg.norm(up))), "image_up_base",
              f"needs a horizontal component (the reference view looks straight down), got {list(self.image_up_base)}")


@dataclass(frozen=True)
class SelectionConfig:
    """How candidates become one executed grasp.

    Attributes:
        max_candidates: candidates tried (best score first) before giving up on a cycle.
        max_width_excess_m: a grasp's width is the opening it asks for, clearance included (GSNet
            decodes 1.2 x the learned width, the model-free sampler adds 2 cm to the contacts);
            one asking for more than the gripper's maximum opening plus this is dropped
            (TOO_WIDE), a smaller excess is executed with the gripper fully open.
        min_score: candidates scoring below this are dropped.
        max_tilt_deg: largest angle between the approach and straight down.
        workspace_margin_m: grasp centres may lie this far outside the workspace area.
        collision_check: test the approach against the observed cloud of both views.
        collision_voxel_m: the scene cloud is voxel-downsampled to this size for that test.
        failed_grasp_radius_m: candidates this close to an earlier failed grasp are tried last.
        failed_grasp_repeat_m: a candidate this close to an earlier failed grasp and within
            ``failed_grasp_repeat_deg`` of its orientation (either finger first) is not tried at all
            (REPEATS_FAILURE): the same grasp on an object that has not moved fails the same way, and
            a second failure in a row ends the run; null = such candidates are only tried last.
        failed_grasp_repeat_deg: the orientation half of that test.
        observed_friction_mu: candidates whose fingertips meet observed surfaces of both views that
            need at most this force-closure friction (``estimator.observed.observed_contact_mu``)
            are tried first, each group best score first; null = the estimator's order alone.
            Set it to about the pads' friction.  The cameras see one side of an object, so a
            candidate without such contacts is not rejected, only tried later.
        ranker: a grasp ranker checkpoint (``estimator.ranker``; relative to the app config):
            candidates are tried most probable to hold first, as it judges them from the observed
            surface of both views; null = the order above.  Replaces ``observed_friction_mu``
            (the ranker sees the observed contacts' friction itself), so set one of the two.
        min_probability: with a ranker, candidates it rates less likely than this to hold are not
            tried (LOW_PROBABILITY): a run then ends with no valid grasp rather than with failed
            attempts that may also push the objects around; 0 = try them all.
        min_probability_after_failure: the same floor while the last attempt failed (at least
            ``min_probability``; null = ``min_probability``): after a failure the next one may end
            the run (``stop.max_consecutive_failures``), and the failure is evidence that the ranker
            overrates what it sees in this scene.
    """

    max_candidates: int = 30
    max_width_excess_m: float = 0.01
    min_score: float = 0.0
    max_tilt_deg: float = 60.0
    workspace_margin_m: float = 0.02
    collision_check: bool = True
    collision_voxel_m: float = 0.004
    failed_grasp_radius_m: float = 0.03
    failed_grasp_repeat_m: float | None = None
    failed_grasp_repeat_deg: float = 30.0
    observed_friction_mu: float | None = None
    ranker: Path | None = None
    min_probability: float = 0.0
    min_probability_after_failure: float | None = None

    def __post_init__(self) -> None:
        check(self.ranker is None or self.observed_friction_mu is None, "ranker",
              "and observed_friction_mu both order the candidates; set one of them")
        check(0 <= self.min_probability < 1, "min_probability", f"must be in [0, 1), got {self.min_probability}")
        check(self.min_probability == 0 or self.ranker is not None, "min_probability",
              "needs selection.ranker (it is the ranker's probability)")
        if self.min_probability_after_failure is not None:
            check(self.min_probability <= self.min_probability_after_failure < 1, "min_probability_after_failure",
                  f"must be in [min_probability = {self.min_probability}, 1) or null, "
                  f"got {self.min_probability_after_failure}")
            check(self.ranker is not None, "min_probability_after_failure",
                  "needs selection.ranker (it is the ranker's probability)")
        check(self.max_candidates >= 1, "max_candidates", "must be >= 1")
        check(0 <= self.max_width_excess_m <= 0.03, "max_width_excess_m",
              f"must be in [0, 0.03] m, got {self.max_width_excess_m}")
        check(0 < self.max_tilt_deg <= 90, "max_tilt_deg", f"must be in (0, 90], got {self.max_tilt_deg}")
        check(self.collision_voxel_m > 0, "collision_voxel_m", "must be > 0")
        check(self.failed_grasp_repeat_m is None or 0 < self.failed_grasp_repeat_m <= self.failed_grasp_radius_m,
              "failed_grasp_repeat_m", f"must be in (0, failed_grasp_radius_m = {self.failed_grasp_radius_m}] m, "
              f"got {self.failed_grasp_repeat_m}")
        check(0 < self.failed_grasp_repeat_deg <= 90, "failed_grasp_repeat_deg",
              f"must be in (0, 90], got {self.failed_grasp_repeat_deg}")
        check(self.observed_friction_mu is None or 0 < self.observed_friction_mu <= 2.0, "observed_friction_mu",
              f"must be in (0, 2] or null, got {self.observed_friction_mu}")

    def without_probability_floors(self) -> SelectionConfig:
        """This selection trying every candidate the ranker rates (both probability floors off)."""
        return dataclasses.replace(self, min_probability=0.0, min_probability_after_failure=None)

    def probability_floor(self, after_failure: bool) -> float:
        """The least ranker probability a candidate needs: ``min_probability``, or
        ``min_probability_after_failure`` (when set) while the last attempt failed."""
        if after_failure and self.min_probability_after_failure is not None:
            return self.min_probability_after_failure
        return self.min_probability


@dataclass(frozen=True)
class StopConfig:
    """When a run ends (VGN protocol: two consecutive failures, or no grasp).

    Attributes:
        max_attempts: grasp attempts before the run ends.
        max_consecutive_failures: failed attempts in a row that end the run.
        max_cycles_without_grasp: cycles in a row whose observation gave no valid grasp that end the
            run (1 = VGN's rule; more re-observes, since every frame's noise differs).
    """

    max_attempts: int = 20
    max_consecutive_failures: int = 2
    max_cycles_without_grasp: int = 1

    def __post_init__(self) -> None:
        check(self.max_attempts >= 1, "max_attempts", "must be >= 1")
        check(self.max_consecutive_failures >= 1, "max_consecutive_failures", "must be >= 1")
        check(self.max_cycles_without_grasp >= 1, "max_cycles_without_grasp", "must be >= 1")


@dataclass(frozen=True)
class SafetyConfig:
    """Limits enforced by the safety layer on every trajectory sample.

    Attributes:
        limit_margin: fraction of the robot's velocity/acceleration limits allowed (<= 1).
        speed_factor_cap_percent: highest controller speed factor the app may set.
        tcp_box_margin_m: the TCP may leave the workspace volume by this much in x/y ...
        tcp_box_height_m: ... and rise to this height above the table (its lowest height is the
            cell's ``tcp_clearance_m``).
        start_tolerance_rad: a trajectory must start this close to the measured joints.
    """

    limit_margin: float = 1.0
    speed_factor_cap_percent: int = 50
    tcp_box_margin_m: float = 0.45
    tcp_box_height_m: float = 1.0
    start_tolerance_rad: float = 0.01

    def __post_init__(self) -> None:
        check(0 < self.limit_margin <= 1.0, "limit_margin", f"must be in (0, 1], got {self.limit_margin}")
        check(1 <= self.speed_factor_cap_percent <= 100, "speed_factor_cap_percent", "must be in [1, 100]")
        check(self.tcp_box_margin_m >= 0, "tcp_box_margin_m", "must be >= 0")
        check(self.tcp_box_height_m > 0, "tcp_box_height_m", "must be > 0")
        check(self.start_tolerance_rad > 0, "start_tolerance_rad", "must be > 0")


@dataclass(frozen=True)
class EstimatorSpec:
    """Which grasp estimator runs.

    Attributes:
        type: ``model_free`` (antipodal sampling on the observed clouds), ``learned`` (a checkpoint)
            or ``hybrid`` (both at once, their grasps in one list, each with its own score:
            ``robot_app.estimators.HybridEstimator``).
        checkpoint: path of a crossgrasp checkpoint (``learned``, ``hybrid``), relative to the app config.
        device: torch device of the checkpoint: ``cpu``, ``cuda``, ``cuda:N`` or ``mps`` (checked to
            exist when the config loads).
        seed: seed of the model-free sampling.
        max_grasps: candidates the model-free sampler returns per cycle.
    """

    type: EstimatorType = "model_free"
    checkpoint: Path | None = None
    device: str = "cpu"
    seed: int = 0
    max_grasps: int = 50

    def __post_init__(self) -> None:
        check(self.type == "model_free" or self.checkpoint is not None, "checkpoint",
              f"required when type is {self.type}")
        check(re.fullmatch(r"cpu|cuda(:\d+)?|mps", self.device) is not None, "device",
              f"must be cpu, cuda, cuda:N or mps, got {self.device!r}")
        check(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        check(self.max_grasps >= 1, "max_grasps", "must be >= 1")


@dataclass(frozen=True)
class AppConfig:
    """One clutter-removal set-up.

    Attributes:
        robot_config: the robot model YAML (``configs/robot/cr5.yaml``); it names the cell YAML,
            which states the table, workspace, clearances, controller period and speed factor.
        backend: ``mock`` (simulated world) or ``real`` (the lab robot; needs confirmation to move).
        robot, camera, gripper: real backends (ignored by ``mock``).
        mock: mock-world settings (ignored by ``real``).
        drop_q_rad: joint configuration above the drop zone.
        run_root: where ``runs/<timestamp>`` folders go (relative to the working directory).
        base_dir: the folder of the app YAML (set by the loader; mock files resolve against it).
    """

    robot_config: Path
    backend: Literal["mock", "real"] = "mock"
    robot: BackendSpec | None = None
    camera: BackendSpec | None = None
    gripper: BackendSpec | None = None
    mock: dict = field(default_factory=dict)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    stop: StopConfig = field(default_factory=StopConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    drop_q_rad: tuple[float, float, float, float, float, float] = (-1.2, -0.3, -1.6, -1.2, 1.5708, 0.0)
    run_root: Path = Path("runs")
    base_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.backend == "real":
            for name in ("robot", "camera", "gripper"):
                check(getattr(self, name) is not None, name, "required when backend is real")


def _check_device_exists(device: str, source: str) -> None:
    """ConfigError unless the torch device (already checked for syntax) is present on this machine."""
    import torch

    if device.startswith("cuda"):
        index = int(device.split(":")[1]) if ":" in device else 0
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if index >= count:
            raise ConfigError(f"{device} is not available ({count} CUDA device(s) on this machine)", source=source,
                              key="estimator.device")
    elif device == "mps" and not torch.backends.mps.is_available():
        raise ConfigError("mps is not available on this machine", source=source, key="estimator.device")


def load_app_config(path: str | Path) -> AppConfig:
    """Load an app YAML; relative paths inside it are resolved against its folder."""
    path = Path(path)
    cfg = load_config(path, AppConfig)
    base = path.resolve().parent

    def resolve(p: Path | None) -> Path | None:
        return resolve_path(p, base)

    robot_config = resolve(cfg.robot_config)
    if not robot_config.exists():
        raise ConfigError(f"file not found: {robot_config}", source=str(path), key="robot_config")
    estimator = cfg.estimator
    if estimator.checkpoint is not None:
        estimator = EstimatorSpec(**{**estimator.__dict__, "checkpoint": resolve(estimator.checkpoint)})
        if not estimator.checkpoint.is_file():
            raise ConfigError(f"file not found: {estimator.checkpoint}", source=str(path), key="estimator.checkpoint")
    if estimator.type != "model_free":
        _check_device_exists(estimator.device, str(path))
    selection = cfg.selection
    if selection.ranker is not None:
        selection = dataclasses.replace(selection, ranker=resolve(selection.ranker))
        if not selection.ranker.is_file():
            raise ConfigError(f"file not found: {selection.ranker}", source=str(path), key="selection.ranker")
    backends = {}
    for kind in ("robot", "camera", "gripper"):
        spec = getattr(cfg, kind)
        if spec is not None:
            spec = BackendSpec(spec.type, resolve(spec.config_file), spec.settings)
            parse_backend(kind, spec, source=str(path))  # validate now; the factory parses again to build
        backends[kind] = spec
    parse_mock(cfg.mock, source=str(path))
    return AppConfig(**{**cfg.__dict__, "robot_config": robot_config, "estimator": estimator, "selection": selection,
                        **backends, "base_dir": base})
