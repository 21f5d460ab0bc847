"""The clutter-removal state machine.

One cycle::

    MOVE_REF -> CAPTURE_REF -> MOVE_AUX -> CAPTURE_AUX -> ESTIMATE -> SELECT -> PLAN
      -> PREGRASP -> APPROACH -> CLOSE -> LIFT -> VERIFY -> PLACE -> (next cycle)

preceded by INIT -> HOME and ended by DONE (table clear, no valid grasp, attempt limit, or
``max_consecutive_failures`` failures in a row) or SAFE_STOP (any robot, camera or gripper
fault, or a motion the safety layer refuses: motion stops, the gripper is left as it is, the
reason is logged and the run exits 1).  An operator stop (Ctrl-C, or SIGTERM / SIGHUP inside
``robot_app.signals.stop_on_signals``) ends in SAFE_STOP the same way, with stop reason
OPERATOR_STOP, the signal named and exit code 128 + signal number.  Every state entry is an
event in ``events.jsonl``.

The machine sees devices only through ``robot_app.backends.base`` and grasps only through the
``GraspPredictor`` protocol, so the mock world, the lab robot, the learned model and the
model-free sampler are interchangeable.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import signal
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from estimator.cell import Box
from estimator.geometry import invert, look_at, transform_points
from estimator.grasp import GraspSet
from estimator.observed import ObservedSurface, observed_contact_mu, views_in_ref
from estimator.pointcloud import measured_pixels, pixel_points, voxel_first_indices
from robot_app.app_config import AppConfig, ObservationConfig
from robot_app.aux_view import occluded_seen
from robot_app.backends.base import BackendError, Camera, Gripper, RGBDFrame
from robot_app.kinematics import RobotModel
from robot_app.planning import GraspPlan, PlanFailure, plan_grasp, plan_joint_move
from robot_app.runlog import RunLog
from robot_app.safety import GuardedRobot, SafetyViolation
from robot_app.selection import CandidateRejection, select_candidates
from robot_app.signals import OperatorStop, hold
from robot_app.table_refine import refine_on_table

__all__ = ["AttemptOutcome", "ClutterRemoval", "GraspPredictor", "ObservationUnreachable", "RunSummary", "State",
           "ObservationPoses", "StopReason", "plan_observation_poses"]

log = logging.getLogger(__name__)

# VERIFY: an object is held when the gripper, re-read after the lift, is open wider than its closed
# width by more than this [m]: the width reading's tolerance, so that a gripper closed on nothing (or
# on a sliver it then drops) does not count as a grasp.
HELD_WIDTH_TOLERANCE_M = 0.002


class GraspPredictor(Protocol):
    """What the app needs from an estimator (learned model, model-free sampler, test double)."""

    name: str

    def predict(self, ref: NDArray, aux: NDArray | None = None, T_ref_aux: NDArray | None = None) -> GraspSet:
        """Grasps in the reference camera frame from (N, 3) clouds, each in its own camera frame."""


class CandidateScorer(Protocol):
    """What the app needs from a grasp ranker (``estimator.ranker.GraspRanker``, test double)."""

    def probability(self, surface: ObservedSurface, grasps: GraspSet) -> NDArray[np.float64]:
        """(N,) chance that each grasp holds; grasps and surface in one frame."""


@dataclass(frozen=True)
class CandidateView:
    """One cycle's candidates as selection left them (for ``on_candidates``: ranker training data).

    Attributes:
        cycle: the cycle number.
        grasps_ref: the estimator's grasps, reference camera frame.
        surface: the observed surface of both views around them, reference camera frame (what the
            ranker judges them by).
        ranked: [(index into grasps_ref, T_base_grasp at the fingertips)] in the order they are tried.
    """

    cycle: int
    grasps_ref: GraspSet
    surface: ObservedSurface
    ranked: list[tuple[int, NDArray[np.float64]]]


class State(enum.Enum):
    INIT = "INIT"
    HOME = "HOME"
    MOVE_REF = "MOVE_REF"
    CAPTURE_REF = "CAPTURE_REF"
    MOVE_AUX = "MOVE_AUX"
    CAPTURE_AUX = "CAPTURE_AUX"
    ESTIMATE = "ESTIMATE"
    SELECT = "SELECT"
    PLAN = "PLAN"
    PREGRASP = "PREGRASP"
    APPROACH = "APPROACH"
    CLOSE = "CLOSE"
    LIFT = "LIFT"
    VERIFY = "VERIFY"
    PLACE = "PLACE"
    DONE = "DONE"
    SAFE_STOP = "SAFE_STOP"


# Which timing bucket of the summary each state's time goes to.
STAGE_OF_STATE = {
    State.MOVE_REF: "capture", State.CAPTURE_REF: "capture", State.MOVE_AUX: "capture",
    State.CAPTURE_AUX: "capture", State.ESTIMATE: "estimate", State.SELECT: "select_plan",
    State.PLAN: "select_plan", State.PREGRASP: "execute", State.APPROACH: "execute", State.CLOSE: "execute",
    State.LIFT: "execute", State.VERIFY: "execute", State.PLACE: "execute",
}


class AttemptOutcome(enum.Enum):
    SUCCESS = "SUCCESS"
    SLIPPED = "SLIPPED"  # closed on nothing, or lost the object before VERIFY


class StopReason(enum.Enum):
    WORKSPACE_EMPTY = "WORKSPACE_EMPTY"
    NO_VALID_GRASP = "NO_VALID_GRASP"
    ATTEMPT_LIMIT = "ATTEMPT_LIMIT"
    CONSECUTIVE_FAILURES = "CONSECUTIVE_FAILURES"
    FAULT = "FAULT"
    OPERATOR_STOP = "OPERATOR_STOP"  # Ctrl-C, SIGTERM or SIGHUP


@dataclass
class RunSummary:
    """What a run did; written to ``summary.json``.  Rates are fractions in [0, 1].

    ``exit_code``: 0 after DONE, 1 after a fault, 128 + signal number after an operator stop
    (whose signal ``stop_signal`` names, e.g. ``SIGTERM``).
    """

    estimator: str
    backend: str
    final_state: str
    stop_reason: str
    fault: str | None
    objects_at_start: int | None
    objects_left: int | None
    attempts: int
    successes: int
    cycles: int
    grasp_success_rate: float | None
    declutter_rate: float | None
    stage_time_s: dict[str, float]
    total_time_s: float
    exit_code: int
    run_dir: str
    stop_signal: str | None = None


class _Fault(Exception):
    """Internal: carries the original fault out of the cycle loop to SAFE_STOP."""


class ObservationUnreachable(ValueError):
    """An observation pose has no IK solution; the message names the config keys to check."""


@dataclass(frozen=True)
class ObservationPoses:
    """Where the camera looks from: the reference view and the auxiliary candidates to use.

    Attributes:
        q_ref: (6,) joints of the reference view [rad].
        aux: (offset [m], joints [rad]) of the reachable aux candidates, in config order: one with
            ``aux_choice: first_reachable``, all reachable ones with ``occlusion``; empty without
            ``use_aux``.
    """

    q_ref: NDArray[np.float64]
    aux: list[tuple[NDArray[np.float64], NDArray[np.float64]]]


def plan_observation_poses(
    observation: ObservationConfig, model: RobotModel,
    on_aux_unreachable: Callable[[tuple[float, float, float]], None] | None = None,
) -> ObservationPoses:
    """The reference camera ``ref_height_m`` above the cell's workspace centre looking down, and the
    reachable ``aux_offsets_m`` views looking at the centre (the first one only unless
    ``aux_choice`` is ``occlusion``); ``on_aux_unreachable`` hears every offset skipped.

    Raises:
        ObservationUnreachable: the reference pose, or every aux candidate, is unreachable.
    """
    centre = np.asarray(model.cell.table_origin_base_m)
    up = np.asarray(observation.image_up_base)
    ref = model.ik(look_at(centre + [0.0, 0.0, observation.ref_height_m], centre, up), model.home_q, frame="camera")
    if not ref.success:
        raise ObservationUnreachable("reference observation pose is unreachable: check the cell's "
                                     "table_origin_base_m and observation.ref_height_m")
    aux: list[tuple[NDArray, NDArray]] = []
    if not observation.use_aux:
        return ObservationPoses(ref.q, aux)
    for offset in observation.aux_offsets_m:
        solution = model.ik(look_at(centre + np.asarray(offset), centre, up), ref.q, frame="camera")
        if solution.success:
            aux.append((np.asarray(offset, dtype=np.float64), solution.q))
            if observation.aux_choice == "first_reachable":
                break
        elif on_aux_unreachable is not None:
            on_aux_unreachable(offset)
    if not aux:
        raise ObservationUnreachable("no auxiliary observation pose is reachable: check observation.aux_offsets_m")
    return ObservationPoses(ref.q, aux)


@dataclass
class _Views:
    """Both captures: each measured pixel's point in its camera frame (N, 3) [m], depth scale
    corrected, and the camera poses and joints they were taken at."""

    ref_cam: NDArray[np.float64]
    aux_cam: NDArray[np.float64] | None
    T_base_ref: NDArray[np.float64]
    T_base_aux: NDArray[np.float64] | None
    q_ref: NDArray[np.float64]
    q_aux: NDArray[np.float64] | None


@dataclass
class _Counters:
    attempts: int = 0
    successes: int = 0
    consecutive_failures: int = 0
    cycles_without_grasp: int = 0
    cycles: int = 0
    failed_grasps: list = field(default_factory=list)
    stage_time_s: dict[str, float] = field(default_factory=lambda: defaultdict(float))


class ClutterRemoval:
    """Runs cycles until DONE or SAFE_STOP; see the module docstring.

    Args:
        config: the app config.
        model: the robot model (kinematics, limits, mounts).
        robot, camera, gripper: connected devices; ``robot`` must already be behind the safety
            layer (``robot_app.safety.GuardedRobot``), the single choke point for motion.
        estimator: any ``GraspPredictor``.
        runlog: where events, frames, candidates and the summary go.
        count_objects: optional oracle (mock world only) used for the summary, never for decisions.
    """

    def __init__(self, config: AppConfig, model: RobotModel, robot: GuardedRobot, camera: Camera, gripper: Gripper,
                 estimator: GraspPredictor, runlog: RunLog, count_objects: Callable[[], int] | None = None,
                 on_cycle: Callable[[dict], None] | None = None, ranker: CandidateScorer | None = None,
                 on_candidates: Callable[[CandidateView], None] | None = None) -> None:
        self.cfg = config
        self.model = model
        self.robot = robot
        self.camera = camera
        self.gripper = gripper
        self.estimator = estimator
        self.log = runlog
        self.count_objects = count_objects
        self.on_cycle = on_cycle
        self.ranker = ranker
        self.on_candidates = on_candidates
        self.period_s = model.cell.controller_period_s
        self._state = State.INIT
        self._n = _Counters()

    # -- plumbing ------------------------------------------------------------------------
    @contextmanager
    def _enter(self, state: State, **fields) -> Iterator[None]:
        self._state = state
        self.log.event("state", state=state.value, cycle=self._n.cycles, **fields)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            stage = STAGE_OF_STATE.get(state)
            if stage is not None:
                self._n.stage_time_s[stage] += time.perf_counter() - t0

    def _move_to(self, q_goal: NDArray) -> None:
        traj = plan_joint_move(self.robot.joint_positions(), np.asarray(q_goal), self.model, self.period_s)
        self.robot.execute(traj)

    # -- observation poses -----------------------------------------------------------------
    def _plan_observation_poses(self) -> ObservationPoses:
        """The observation poses; an unreachable pose is a fault."""
        try:
            return plan_observation_poses(self.cfg.observation, self.model,
                                          lambda offset: self.log.event("aux_pose_unreachable", offset_m=list(offset)))
        except ObservationUnreachable as exc:
            raise _Fault(str(exc)) from None

    # -- perception ------------------------------------------------------------------------
    def _capture(self, view: str) -> tuple[RGBDFrame, NDArray, NDArray, NDArray]:
        """(frame, its measured pixels' points (N, 3) in the camera frame, measured joints,
        T_base_camera): the pose the arm really reached, from the joints and the hand-eye
        calibration, and the frame and points, all refined on the table plane
        (``observation.table_refine``: the pose levelled, the depth divided by its scale)."""
        frame = self.camera.read(timeout_s=5.0)
        q_meas = self.robot.joint_positions()
        T_kinematic = self.model.fk(q_meas, "camera")
        obs = self.cfg.observation
        # one back-projection for the refinement and the estimator's crop (``_clouds``)
        u, v, z = measured_pixels(frame.depth_m)
        points_cam = pixel_points(u, v, z, frame.intrinsics.K)
        fix = None
        if obs.table_refine:
            near = points_cam[self._crop_box().contains(points_cam, T_kinematic)]
            fix = refine_on_table(near, T_kinematic, self.model.cell.table_z_base_m,
                                  max_tilt_deg=obs.table_refine_max_tilt_deg,
                                  max_scale_error=obs.table_refine_max_scale_error, seed=self._n.cycles)
            self.log.event("table_refine", cycle=self._n.cycles, view=view, applied=fix.applied,
                           tilt_deg=fix.tilt_deg, scale_error=fix.scale_error, inliers=fix.inliers)
            if not fix.applied and fix.inliers:
                log.warning("%s view: the table plane is tilted %.2f deg and its distance is %+.1f %% off from "
                            "where the calibration puts it (limits observation.table_refine_max_tilt_deg / "
                            "_max_scale_error); not corrected: recalibrate the camera or check "
                            "cell.table_origin_base_m",
                            view, fix.tilt_deg, 100 * fix.scale_error)
        T_base_camera = T_kinematic if fix is None else fix.T_base_camera
        depth_scale = 1.0 if fix is None else fix.depth_scale
        self.log.save_frame(self._n.cycles, view, frame.color, frame.depth_m, frame.intrinsics.K, T_base_camera,
                            T_kinematic, depth_scale)
        if depth_scale != 1.0:
            frame = dataclasses.replace(frame, depth_m=frame.depth_m / depth_scale)
            # each pixel's depth scaled as the frame's is: the same numbers as back-projecting the frame
            points_cam = pixel_points(u, v, z / depth_scale, frame.intrinsics.K)
        return frame, points_cam, q_meas, T_base_camera

    def _crop_box(self) -> Box:
        """The box (base frame) both clouds are cropped to."""
        return self.model.cell.workspace_base(xy_margin_m=self.cfg.selection.workspace_margin_m,
                                              below_m=self.cfg.segmentation.crop_below_m)

    def _clouds(self, views: _Views) -> tuple[NDArray, NDArray | None, NDArray | None, NDArray, NDArray]:
        """Both views cropped to the workspace: (ref cloud, aux cloud, each in its camera frame;
        T_ref_aux; the scene points of both views in base; the reference view's object points in base)."""
        box = self._crop_box()

        def crop(points_cam: NDArray, T_base_cam: NDArray) -> tuple[NDArray, NDArray]:
            p_cam = points_cam[box.contains(points_cam, T_base_cam)]
            return p_cam, transform_points(T_base_cam, p_cam)

        ref_cam, ref_base = crop(views.ref_cam, views.T_base_ref)
        objects = ref_base[ref_base[:, 2] > self.model.cell.table_z_base_m + self.cfg.segmentation.min_object_height_m]
        if views.aux_cam is None:
            return ref_cam, None, None, ref_base, objects
        aux_cam, aux_base = crop(views.aux_cam, views.T_base_aux)
        T_ref_aux = invert(views.T_base_ref) @ views.T_base_aux
        return ref_cam, aux_cam, T_ref_aux, np.concatenate([ref_base, aux_base]), objects

    # -- one cycle -------------------------------------------------------------------------
    def _choose_aux(self, poses: ObservationPoses, ref: RGBDFrame, T_base_ref: NDArray) -> NDArray:
        """The joints of the aux candidate that sees most of the reference view's occluded volume
        (``robot_app.aux_view``; ties: the first in config order)."""
        if len(poses.aux) == 1:
            return poses.aux[0][1]
        seen = occluded_seen(ref.depth_m, ref.intrinsics.K, T_base_ref, self.model.cell.workspace_base(),
                             [self.model.fk(q, "camera") for _, q in poses.aux],
                             self.cfg.observation.aux_choice_voxel_m)
        best = int(np.argmax(seen))
        self.log.event("aux_choice", cycle=self._n.cycles, offsets_m=[offset for offset, _ in poses.aux],
                       occluded_seen=seen, chosen=best)
        return poses.aux[best][1]

    def _observe(self, poses: ObservationPoses) -> _Views:
        with self._enter(State.MOVE_REF):
            self._move_to(poses.q_ref)
        with self._enter(State.CAPTURE_REF):
            ref, ref_cam, q_ref_meas, T_base_ref = self._capture("ref")
        aux_cam = T_base_aux = q_aux_meas = None
        if poses.aux:
            with self._enter(State.MOVE_AUX):
                self._move_to(self._choose_aux(poses, ref, T_base_ref))
            with self._enter(State.CAPTURE_AUX):
                _, aux_cam, q_aux_meas, T_base_aux = self._capture("aux")
        return _Views(ref_cam, aux_cam, T_base_ref, T_base_aux, q_ref_meas, q_aux_meas)

    def _candidate_order(self, grasps_ref: GraspSet, surface: ObservedSurface | None,
                         ) -> tuple[NDArray[np.bool_] | None, NDArray | None]:
        """(preferred, key) for ``select_candidates`` from the observed surface of both views
        (reference camera frame; None when nothing needs it): the ranker's probability as the key
        when there is one; else the candidates whose observed contacts need at most
        ``selection.observed_friction_mu`` preferred; else neither (the estimator's order)."""
        mu_max = self.cfg.selection.observed_friction_mu
        if self.ranker is None and mu_max is None:
            return None, None
        if self.ranker is not None:
            return None, self.ranker.probability(surface, grasps_ref)
        mu = observed_contact_mu(surface, grasps_ref)
        return (mu > 0) & (mu <= mu_max + 1e-9), None

    def _select_and_plan(self, grasps_ref: GraspSet, views: _Views, scene_base: NDArray,
                         clouds: tuple[NDArray, NDArray | None, NDArray | None],
                         ) -> tuple[int, GraspPlan, NDArray] | None:
        """The first candidate (in ``_candidate_order``) that passes the filters and plans, or None;
        ``clouds`` = (ref cloud, aux cloud, T_ref_aux) as the estimator got them."""
        grasps_base = grasps_ref.transformed(views.T_base_ref)
        with self._enter(State.SELECT):
            failed = np.array(self._n.failed_grasps).reshape(-1, 4, 4)
            surface = None
            if self.ranker is not None or self.cfg.selection.observed_friction_mu is not None or self.on_candidates:
                surface = ObservedSurface.from_views(views_in_ref(*clouds), around=grasps_ref)
            preferred, key = self._candidate_order(grasps_ref, surface)
            sel, after_failure = self.cfg.selection, self._n.consecutive_failures > 0
            ranked, rejected = select_candidates(grasps_base, self.model.gripper, self.cfg, self.model.cell, failed,
                                                 preferred, key, after_failure)
            scene = None
            if self.cfg.selection.collision_check:
                scene = scene_base[voxel_first_indices(scene_base, self.cfg.selection.collision_voxel_m)]
        self.log.event("candidates", cycle=self._n.cycles, total=len(grasps_ref), passed=len(ranked),
                       rejected={r.name: int(n) for r, n in rejected.items()},
                       **({} if preferred is None else {"observed_preferred": int(preferred.sum())}),
                       **({} if key is None else {"ranked_by": "ranker",
                                                  "best_probability": float(np.max(key, initial=0.0)),
                                                  "min_probability": sel.probability_floor(after_failure)}))
        if self.on_candidates is not None:
            self.on_candidates(CandidateView(self._n.cycles, grasps_ref, surface, ranked))
        with self._enter(State.PLAN):
            q_start = self.robot.joint_positions()
            for rank, (index, T_base_grasp) in enumerate(ranked[: self.cfg.selection.max_candidates]):
                plan = plan_grasp(self.model, q_start, T_base_grasp, drop_q=np.asarray(self.cfg.drop_q_rad),
                                  period_s=self.period_s, scene_points_base=scene,
                                  open_width_m=float(grasps_ref.width[index]))
                if isinstance(plan, PlanFailure):
                    self.log.event("candidate_rejected", cycle=self._n.cycles, index=int(index), rank=rank,
                                   reason=plan.status.name, detail=plan.reason)
                    continue
                violations = self.robot.safety.violations_of_plan(plan)
                if violations:
                    self.log.event("candidate_rejected", cycle=self._n.cycles, index=int(index), rank=rank,
                                   reason=CandidateRejection.SAFETY.name, detail="; ".join(violations))
                    continue
                return int(index), plan, T_base_grasp
        return None

    def _execute(self, plan: GraspPlan, open_width_m: float) -> AttemptOutcome:
        with self._enter(State.PREGRASP):
            self.gripper.open(open_width_m)
            self.robot.execute(plan.pregrasp)
        with self._enter(State.APPROACH):
            self.robot.execute(plan.approach)
        with self._enter(State.CLOSE):
            closed = self.gripper.close()
        with self._enter(State.LIFT):
            self.robot.execute(plan.lift)
        with self._enter(State.VERIFY):
            # Re-read after the lift: an object that slipped out shows as a closed gripper.
            width_m = self.gripper.width()
            held = closed.object_detected and width_m > self.model.gripper.min_width_m + HELD_WIDTH_TOLERANCE_M
            self.log.event("verify", cycle=self._n.cycles, close_width_m=closed.width_m,
                           close_detected=closed.object_detected, width_after_lift_m=width_m, held=held)
        with self._enter(State.PLACE):
            self.robot.execute(plan.place)
            self.gripper.open()
        return AttemptOutcome.SUCCESS if held else AttemptOutcome.SLIPPED

    def _cycle(self, poses: ObservationPoses) -> StopReason | None:
        """One estimation-execution cycle; returns a stop reason or None to go on."""
        n = self._n
        views = self._observe(poses)
        with self._enter(State.ESTIMATE):
            ref_cloud, aux_cloud, T_ref_aux, scene_base, objects_base = self._clouds(views)
            if len(objects_base) < self.cfg.segmentation.min_object_points:
                self.log.event("workspace_empty", cycle=n.cycles, object_points=len(objects_base))
                return StopReason.WORKSPACE_EMPTY
            t0 = time.perf_counter()
            grasps = self.estimator.predict(ref_cloud, aux_cloud, T_ref_aux)
            estimate_s = time.perf_counter() - t0
            self.log.save_candidates(n.cycles, grasps)
            self.log.event("estimate", cycle=n.cycles, estimator=self.estimator.name, grasps=len(grasps),
                           ref_points=len(ref_cloud), aux_points=0 if aux_cloud is None else len(aux_cloud),
                           estimate_s=estimate_s)
        chosen = self._select_and_plan(grasps, views, scene_base, (ref_cloud, aux_cloud, T_ref_aux))
        if chosen is None:
            n.cycles_without_grasp += 1
            self.log.event("no_valid_grasp", cycle=n.cycles, in_a_row=n.cycles_without_grasp)
            if self.on_cycle is not None:
                self.on_cycle({"cycle": n.cycles, "outcome": "NO_GRASP", "attempts": n.attempts,
                               "successes": n.successes, "candidates": len(grasps), "chosen": None})
            if n.cycles_without_grasp >= self.cfg.stop.max_cycles_without_grasp:
                return StopReason.NO_VALID_GRASP
            return None
        n.cycles_without_grasp = 0
        index, plan, T_base_grasp = chosen
        self.log.event("chosen", cycle=n.cycles, index=index, score=float(grasps.score[index]),
                       width_m=float(grasps.width[index]), T_base_grasp=T_base_grasp)
        n.attempts += 1
        outcome = self._execute(plan, min(float(grasps.width[index]), self.model.gripper.max_width_m))
        if outcome is AttemptOutcome.SUCCESS:
            n.successes += 1
            n.consecutive_failures = 0
        else:
            n.consecutive_failures += 1
            n.failed_grasps.append(np.array(T_base_grasp, dtype=np.float64))
        record = {"cycle": n.cycles, "outcome": outcome.name, "attempts": n.attempts, "successes": n.successes,
                  "candidates": len(grasps), "chosen": index}
        self.log.event("attempt", **record)
        if self.on_cycle is not None:
            self.on_cycle(record)
        if n.consecutive_failures >= self.cfg.stop.max_consecutive_failures:
            return StopReason.CONSECUTIVE_FAILURES
        if n.attempts >= self.cfg.stop.max_attempts:
            return StopReason.ATTEMPT_LIMIT
        return None

    # -- the run ---------------------------------------------------------------------------
    def run(self) -> RunSummary:
        """Run to DONE or SAFE_STOP and return the summary (also written to ``summary.json``)."""
        t_start = time.perf_counter()
        objects_at_start = self.count_objects() if self.count_objects else None
        fault: str | None = None
        stop: OperatorStop | None = None
        try:
            with self._enter(State.INIT, estimator=self.estimator.name, objects_at_start=objects_at_start):
                poses = self._plan_observation_poses()
                crop = self._crop_box()
                self.log.event("observation_poses", q_ref=poses.q_ref, q_aux=[q for _, q in poses.aux],
                               aux_offset_m=[offset for offset, _ in poses.aux],
                               aux_choice=self.cfg.observation.aux_choice, crop_box_base_m=[crop.min_m, crop.max_m])
            with self._enter(State.HOME):
                self._move_to(self.model.home_q)
            reason = None
            while reason is None:
                reason = self._cycle(poses)
                self._n.cycles += 1
        except (BackendError, SafetyViolation, _Fault) as exc:
            hold()
            fault = f"{type(exc).__name__} in {self._state.value}: {exc}"
            reason = StopReason.FAULT
            self._safe_stop(fault, fault=fault)
        except (OperatorStop, KeyboardInterrupt) as exc:  # KeyboardInterrupt: Ctrl-C outside stop_on_signals
            hold()
            stop = exc if isinstance(exc, OperatorStop) else OperatorStop(signal.SIGINT)
            reason = StopReason.OPERATOR_STOP
            self._safe_stop(f"operator stop ({stop.signal_name}) in {self._state.value}", signal=stop.signal_name)
        except Exception as exc:  # a bug: stop the arm all the same
            hold()
            log.exception("unexpected error in %s", self._state.value)
            fault = f"unexpected {type(exc).__name__} in {self._state.value}: {exc}"
            reason = StopReason.FAULT
            self._safe_stop(fault, fault=fault)
        else:
            hold()
            with self._enter(State.DONE, reason=reason.name):
                pass
        return self._summary(reason, fault, objects_at_start, time.perf_counter() - t_start, stop)

    def _safe_stop(self, why: str, **fields: str) -> None:
        """Stop motion, leave the gripper as it is (it may hold an object), log why (the event carries ``fields``)."""
        log.error("SAFE_STOP: %s", why)
        failed_state = self._state
        with self._enter(State.SAFE_STOP, reason=why, failed_state=failed_state.value, **fields):
            try:
                self.robot.stop()
            except Exception as exc:  # noqa: BLE001 - stopping must not mask the original fault
                self.log.event("stop_failed", error=f"{type(exc).__name__}: {exc}")

    def _summary(self, reason: StopReason, fault: str | None, objects_at_start: int | None,
                 total_s: float, stop: OperatorStop | None) -> RunSummary:
        n = self._n
        objects_left = None
        if self.count_objects is not None:
            objects_left = self.count_objects()
        summary = RunSummary(
            estimator=self.estimator.name,
            backend=self.cfg.backend,
            final_state=self._state.value,
            stop_reason=reason.name,
            fault=fault,
            objects_at_start=objects_at_start,
            objects_left=objects_left,
            attempts=n.attempts,
            successes=n.successes,
            cycles=n.cycles,
            grasp_success_rate=n.successes / n.attempts if n.attempts else None,
            declutter_rate=n.successes / objects_at_start if objects_at_start else None,
            stage_time_s={k: round(v, 4) for k, v in sorted(n.stage_time_s.items())},
            total_time_s=round(total_s, 4),
            exit_code=stop.exit_code if stop is not None else 1 if reason is StopReason.FAULT else 0,
            run_dir=str(self.log.run_dir),
            stop_signal=None if stop is None else stop.signal_name,
        )
        self.log.event("summary", **summary.__dict__)
        self.log.write_json("summary.json", summary)
        return summary
