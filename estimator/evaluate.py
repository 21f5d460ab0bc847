"""The GraspNet-1Billion AP protocol (graspnetAPI) on real or synthetic data.

Per frame (graspnet.md section 7): load the dump ``dump/scene_XXXX/{camera}/NNNN.npy`` ((N, 17),
camera frame), clip widths to [0, 0.1], NMS (0.03 m, 30 deg), assign every grasp to the object of
its nearest model point (``models/XXX/nontextured.ply`` voxel-downsampled at 0.008 m and posed in
the camera frame; no distance limit), keep the 10 best per object and then those scoring at least
the 50th best, check collisions against the posed model points plus a table grid (1 m x 1 m x
0.05 m below the table surface, 0.008 m grid) cropped to each object's box +- 0.05 m, reject
empty grasps (< 10 points between the fingers), and give each remaining grasp the smallest mu in
[0.2, 0.4, ..., 1.2] with force closure.  Precision@k for k = 1..50 and each mu counts grasps with
0 < mu_i <= mu among the k best, divided by k.  AP = mean over frames, k and mu; AP0.8 and AP0.4
take the mu = 0.8 and mu = 0.4 columns.

Force closure (``EvalConfig.contact_model``): ``"sdf"`` (default) is graspnetAPI's Dex-Net verdict,
vectorised: the jaws close from t + R [depth, 0, 0] -+ width/2 R[:, 1] on the object's SDF
``models/XXX/textured.sdf`` (SDFGen's grid), contacts at the quadratic zero crossings, normals from
the SDF's tangent planes, the antipodal friction-cone test (``estimator.analysis.sdf_min_friction``).
``EvalConfig.accept_flat_crossings`` (off by default) departs from it where the SDF is linear along a
jaw (flat faces, above all grid-aligned ones), which Dex-Net refuses as "no crossing".  ``"mesh"``
departs further: contacts and exact triangle normals by ray casting on ``models/XXX/textured.obj``
(the shared analysis the grasp labels come from), for datasets without ``textured.sdf``.

``grasp-eval`` (:mod:`estimator.eval_cli`) runs it on dumps and writes the reports.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.analysis import (
    AnalysisConfig,
    AnalysisScene,
    graspnet_collision,
    min_friction,
    sdf_min_friction,
    table_grid_points,
)
from estimator.config import check
from estimator.data.reader import DatasetFileError, GraspNetReader
from estimator.geometry import invert, transform_points
from estimator.grasp import GRASPNET_ROW, GraspSet
from estimator.gripper import GripperConfig, gripper_path, load_gripper
from estimator.sdf import SignedDistanceField, read_sdf

__all__ = [
    "GRASPNET_ANALYSIS",
    "GRASPNET_GRIPPER_PATH",
    "EvalConfig",
    "FrameResult",
    "ModelBank",
    "SplitResult",
    "check_model_files",
    "dump_path",
    "evaluate_frame",
    "evaluate_scenes",
    "frame_precision",
]

FRICTIONS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
GRASPNET_GRIPPER_PATH = gripper_path("graspnet_eval")
# One contact ray per finger on the fingertip line (x = depth): Dex-Net's line of action, which
# graspnetAPI's close_fingers marches along; the grasp labels use the same contact model.
GRASPNET_ANALYSIS = AnalysisConfig(finger_rays_x=1, finger_rays_z=1)


@dataclass(frozen=True)
class EvalConfig:
    """graspnetAPI's evaluation constants (defaults are the benchmark's)."""

    max_width_m: float = 0.1
    nms_translation_m: float = 0.03
    nms_rotation_deg: float = 30.0
    model_voxel_m: float = 0.008
    top_k_per_object: int = 10
    top_k: int = 50
    frictions: tuple[float, ...] = FRICTIONS
    crop_margin_m: float = 0.05
    empty_min_points: int = 10
    table_size_m: tuple[float, float, float] = (1.0, 1.0, 0.05)
    table_grid_m: float = 0.008
    contact_model: str = "sdf"
    accept_flat_crossings: bool = False

    def __post_init__(self) -> None:
        check(self.contact_model in ("sdf", "mesh"), "contact_model",
              f"must be 'sdf' (graspnetAPI) or 'mesh', got {self.contact_model!r}")
        check(self.max_width_m > 0, "max_width_m", f"must be > 0, got {self.max_width_m}")
        check(self.top_k > 0 and self.top_k_per_object > 0, "top_k", "top_k and top_k_per_object must be > 0")
        check(len(self.frictions) > 0 and all(f > 0 for f in self.frictions), "frictions", "must be positive")


@dataclass(frozen=True)
class FrameResult:
    """Evaluation of one frame.

    Attributes:
        accuracy: (top_k, F) precision@k for each friction coefficient.
        mu: (n_evaluated,) smallest mu with force closure of each evaluated grasp, sorted by
            predicted score (-1 = collision, empty or no closure).
        grasps: (n_evaluated, 17) the evaluated grasps (width clipped), in the order of ``mu``.
    """

    scene: int
    ann: int
    accuracy: NDArray[np.float64]
    mu: NDArray[np.float64]
    n_dump: int
    n_nms: int
    n_collision: int
    n_empty: int
    grasps: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, GRASPNET_ROW)), repr=False)

    @property
    def n_evaluated(self) -> int:
        return len(self.mu)


@dataclass(frozen=True)
class SplitResult:
    """AP of a set of frames; values are fractions in [0, 1]."""

    name: str
    frames: list[FrameResult] = field(repr=False)
    frictions: tuple[float, ...] = FRICTIONS

    @property
    def accuracy(self) -> NDArray[np.float64]:
        """(frames, top_k, F)."""
        return np.stack([f.accuracy for f in self.frames]) if self.frames else np.zeros((0, 1, len(self.frictions)))

    @property
    def ap(self) -> float:
        return float(self.accuracy.mean()) if self.frames else 0.0

    def ap_at(self, mu: float) -> float:
        """AP of the single friction column ``mu`` (AP0.8 = ap_at(0.8))."""
        col = int(np.argmin(np.abs(np.asarray(self.frictions) - mu)))
        return float(self.accuracy[..., col].mean()) if self.frames else 0.0

    def ap_per_mu(self) -> list[float]:
        return [self.ap_at(mu) for mu in self.frictions]

    def scene_ap(self) -> dict[int, float]:
        """AP of each scene's frames (scene id -> fraction): the units for a standard error, since the
        views of one scene are not independent."""
        by_scene: dict[int, list[float]] = {}
        for f in self.frames:
            by_scene.setdefault(f.scene, []).append(float(f.accuracy.mean()))
        return {scene: float(np.mean(v)) for scene, v in sorted(by_scene.items())}


def frame_precision(mu_sorted: NDArray, top_k: int, frictions: Sequence[float]) -> NDArray[np.float64]:
    """(top_k, F) precision: acc[k-1, f] = #{i <= k : 0 < mu_i <= frictions[f]} / k.

    ``mu_sorted`` is in descending order of predicted score; the denominator stays k when fewer
    than k grasps exist (graspnetAPI), so a short list is penalized and an empty one scores 0.
    """
    mu = np.asarray(mu_sorted, dtype=np.float64)[:top_k]
    ok = (mu[:, None] > 0) & (mu[:, None] <= np.asarray(frictions)[None, :] + 1e-9)
    counts = np.zeros((top_k, len(frictions)))
    if len(mu):
        csum = np.cumsum(ok, axis=0)
        counts[: len(mu)] = csum
        counts[len(mu):] = csum[-1]
    return counts / np.arange(1, top_k + 1)[:, None]


def dump_path(dump_dir: Path, scene: int, camera: str, ann: int) -> Path:
    """graspnetAPI's dump file of one frame."""
    return Path(dump_dir) / f"scene_{scene:04d}" / camera / f"{ann:04d}.npy"


class ModelBank:
    """Per-object evaluation models, loaded once: voxel-downsampled points, the SDF, the mesh scene."""

    def __init__(self, reader: GraspNetReader, voxel_m: float) -> None:
        self.reader = reader
        self.voxel_m = voxel_m
        self.gripper: GripperConfig = load_gripper(str(GRASPNET_GRIPPER_PATH))
        self._points: dict[int, NDArray[np.float64]] = {}
        self._meshes: dict[int, AnalysisScene] = {}
        self._sdfs: dict[int, SignedDistanceField] = {}

    def points(self, obj: int) -> NDArray[np.float64]:
        if obj not in self._points:
            import open3d as o3d

            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.reader.model_points(obj)))
            self._points[obj] = np.asarray(cloud.voxel_down_sample(self.voxel_m).points)
        return self._points[obj]

    def mesh(self, obj: int) -> AnalysisScene:
        """The object's mesh (object frame) prepared for contact search."""
        if obj not in self._meshes:
            self._meshes[obj] = AnalysisScene.single(self.reader.model_mesh(obj), obj)
        return self._meshes[obj]

    def sdf(self, obj: int) -> SignedDistanceField:
        """The object's SDF ``models/XXX/textured.sdf`` (object frame), parsed once per process."""
        if obj not in self._sdfs:
            self._sdfs[obj] = _load_sdf(self.reader.layout.path("model_sdf", obj=obj))
        return self._sdfs[obj]


_SDF_CACHE: OrderedDict[tuple[str, int, int], SignedDistanceField] = OrderedDict()
_SDF_CACHE_SIZE = 32  # 100^3 float64 fields: 8 MB each


_MISSING_SDF = ("missing SDF (SDFGen text; grasp-datagen writes it, also when resumed on a dataset made without "
                "it, or evaluate with contact_model='mesh')")


def check_model_files(data_dir: str | Path, scenes: Sequence[int], cfg: EvalConfig, camera: str = "realsense") -> None:
    """Refuse, before any work, a dataset that lacks an object model file evaluating ``scenes`` needs.

    Raises:
        DatasetFileError: naming the first missing file (``nontextured.ply``; ``textured.sdf`` for the
            SDF contact model, ``textured.obj`` for the mesh one).
    """
    reader = GraspNetReader(data_dir, camera=camera)
    contact = "model_sdf" if cfg.contact_model == "sdf" else "model_mesh"
    for obj in sorted({int(o) for s in scenes for o in reader.object_ids(s)}):
        for key in ("model_points", contact):
            path = reader.layout.path(key, obj=obj)
            if not path.is_file():
                raise DatasetFileError(path, _MISSING_SDF if key == "model_sdf" else "missing object model file")


def _load_sdf(path: Path) -> SignedDistanceField:
    """Parse an SDF file, or reuse the parse of the same file (path, mtime, size) in this process."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise DatasetFileError(path, _MISSING_SDF) from None
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _SDF_CACHE:
        try:
            _SDF_CACHE[key] = read_sdf(path)
        except (OSError, ValueError) as exc:
            raise DatasetFileError(path, f"unreadable SDF: {exc}") from exc
        while len(_SDF_CACHE) > _SDF_CACHE_SIZE:
            _SDF_CACHE.popitem(last=False)
    _SDF_CACHE.move_to_end(key)
    return _SDF_CACHE[key]


def _top_grasps(g: GraspSet, owner: NDArray[np.int64], n_obj: int, cfg: EvalConfig) -> list[GraspSet]:
    """graspnetAPI: the 10 best per object, then per object those scoring >= the 50th best overall."""
    per_obj = [g[np.nonzero(owner == i)[0]].top_k(cfg.top_k_per_object) for i in range(n_obj)]
    scores = np.concatenate([p.score for p in per_obj])
    if len(scores) == 0:
        return per_obj
    threshold = np.sort(scores)[::-1][min(cfg.top_k, len(scores)) - 1]
    return [p[np.nonzero(p.score >= threshold)[0]] for p in per_obj]


def evaluate_frame(
    grasps: GraspSet,
    object_ids: Sequence[int],
    poses: NDArray,
    T_table_camera: NDArray,
    models: ModelBank,
    cfg: EvalConfig,
    *,
    scene: int = -1,
    ann: int = -1,
) -> FrameResult:
    """Score one frame's grasps (camera frame) against its posed objects (T_camera_object)."""
    n_dump = len(grasps)
    n_obj = len(object_ids)
    empty_acc = np.zeros((cfg.top_k, len(cfg.frictions)))
    if n_dump == 0 or n_obj == 0:
        return FrameResult(scene, ann, empty_acc, np.zeros(0), n_dump, 0, 0, 0)
    g = GraspSet(grasps.score, np.clip(grasps.width, 0.0, cfg.max_width_m), grasps.height, grasps.depth,
                 grasps.rotation, grasps.translation, grasps.object_id)
    g = g.nms(cfg.nms_translation_m, np.deg2rad(cfg.nms_rotation_deg))
    posed = [transform_points(pose, models.points(int(obj))) for obj, pose in zip(object_ids, poses)]
    owner_of_point = np.concatenate([np.full(len(p), i) for i, p in enumerate(posed)])
    scene_points = np.concatenate(posed)
    _, nearest = cKDTree(scene_points).query(g.translation, k=1)
    selected = _top_grasps(g, owner_of_point[nearest], n_obj, cfg)
    table = transform_points(invert(T_table_camera), table_grid_points(cfg.table_size_m[:2], cfg.table_size_m[2],
                                                                        cfg.table_grid_m))
    collision_points = np.concatenate([scene_points, table])
    scores, mus, rows = [], [], []
    n_collision = n_empty = 0
    for i, sel in enumerate(selected):
        if len(sel) == 0:
            continue
        lo = posed[i].min(axis=0) - cfg.crop_margin_m
        hi = posed[i].max(axis=0) + cfg.crop_margin_m
        crop = collision_points[np.all((collision_points > lo) & (collision_points < hi), axis=1)]
        # a zero opening (after clipping) has no closing region: empty, as in graspnetAPI
        collides = np.zeros(len(sel), dtype=bool)
        empty = sel.width <= 0
        open_ = np.nonzero(~empty)[0]
        if len(open_):
            collides[open_], empty[open_] = graspnet_collision(
                crop, sel.rotation[open_], sel.translation[open_], sel.width[open_], sel.depth[open_],
                models.gripper, empty_thresh=cfg.empty_min_points)
        n_collision += int(collides.sum())
        n_empty += int(empty.sum())
        mu = np.full(len(sel), -1.0)
        ok = ~(collides | empty)
        if ok.any():
            mu[ok] = _friction_on_grid(models, int(object_ids[i]), poses[i], sel[np.nonzero(ok)[0]], cfg)
        scores.append(sel.score)
        mus.append(mu)
        rows.append(sel.to_array())
    score = np.concatenate(scores) if scores else np.zeros(0)
    order = np.argsort(-score, kind="stable")
    mu = (np.concatenate(mus) if mus else np.zeros(0))[order]
    evaluated = (np.concatenate(rows) if rows else np.zeros((0, GRASPNET_ROW)))[order]
    return FrameResult(scene, ann, frame_precision(mu, cfg.top_k, cfg.frictions), mu, n_dump, len(g),
                       n_collision, n_empty, evaluated)


def _friction_on_grid(
    models: ModelBank, obj: int, T_camera_object: NDArray, g: GraspSet, cfg: EvalConfig
) -> NDArray[np.float64]:
    """Smallest mu of ``cfg.frictions`` with force closure, -1 if none (module docstring).

    The grasps go to the object frame first.  With the mesh model the shared analysis gives the
    smallest mu on its 0.1 grid; closure is monotone in mu, so the answer on the evaluation grid is
    the smallest grid value >= that mu.
    """
    T_obj_cam = invert(T_camera_object)
    R_obj = np.einsum("ij,njk->nik", T_obj_cam[:3, :3], g.rotation)
    t_obj = transform_points(T_obj_cam, g.translation)
    if cfg.contact_model == "sdf":
        return sdf_min_friction(models.sdf(obj), R_obj, t_obj, g.width, g.depth, cfg.frictions,
                                accept_flat_crossings=cfg.accept_flat_crossings)
    mu = min_friction(models.mesh(obj), R_obj, t_obj, g.width, g.depth, models.gripper, GRASPNET_ANALYSIS)
    grid = np.asarray(cfg.frictions)
    idx = np.searchsorted(grid, mu - 1e-9, side="left")
    return np.where((mu > 0) & (idx < len(grid)), grid[np.minimum(idx, len(grid) - 1)], -1.0)


def _load_dump(path: Path) -> GraspSet:
    if not path.is_file():
        raise DatasetFileError(path, "missing dump file (graspnetAPI format: (N, 17) float array)")
    try:
        rows = np.load(path)
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetFileError(path, f"unreadable dump file: {exc}") from exc
    if rows.ndim != 2 or rows.shape[1] != GRASPNET_ROW:
        raise DatasetFileError(path, f"dump must have shape (N, 17), got {rows.shape}")
    bad = np.nonzero(~np.isfinite(rows).all(axis=1))[0]
    if len(bad):
        raise DatasetFileError(path, f"{len(bad)} of {len(rows)} rows hold NaN or inf (first: row {bad[0]})")
    return GraspSet.from_array(rows)


def _evaluate_scene(args: tuple[Path, Path, str, int, Sequence[int] | None, EvalConfig]) -> list[FrameResult]:
    dump_dir, data_dir, camera, scene, anns, cfg = args
    reader = GraspNetReader(data_dir, camera=camera)
    models = ModelBank(reader, cfg.model_voxel_m)
    poses_cam = reader.camera_poses(scene)
    T_table_cam0 = reader.cam0_wrt_table(scene)
    out = []
    for ann in anns if anns is not None else reader.ann_ids(scene):
        meta = reader.meta(scene, ann)
        grasps = _load_dump(dump_path(dump_dir, scene, camera, ann))
        out.append(evaluate_frame(grasps, meta.object_ids, meta.poses, T_table_cam0 @ poses_cam[ann], models, cfg,
                                  scene=scene, ann=ann))
    return out


def evaluate_scenes(
    dump_dir: str | Path,
    data_dir: str | Path,
    scenes: Sequence[int],
    *,
    camera: str = "realsense",
    anns: Sequence[int] | None = None,
    cfg: EvalConfig | None = None,
    workers: int = 1,
) -> list[FrameResult]:
    """Evaluate every frame (``anns``, default all) of ``scenes``; one process per scene."""
    cfg = cfg or EvalConfig()
    jobs = [(Path(dump_dir), Path(data_dir), camera, s, anns, cfg) for s in scenes]
    if workers <= 1:
        results = [_evaluate_scene(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_evaluate_scene, jobs))
    return [f for r in results for f in r]
