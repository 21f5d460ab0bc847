"""One reader for GraspNet-1Billion and for the synthetic datasets written in its layout.

Frames: depth (uint16 PNG, divided by ``factor_depth`` from meta) -> organized cloud in the
camera frame (OpenCV axes) -> mask = depth > 0 and a workspace mask -> points sampled to N.
Object poses come from ``meta/NNNN.mat`` (``poses`` (3, 4, M) T_camera_object, ``cls_indexes``
object_id + 1).  ``camera_poses[i]`` is T_cam0_cami and ``cam0_wrt_table`` is T_table_cam0, so
T_table_cami = cam0_wrt_table @ camera_poses[i].

Every missing or corrupt file raises :class:`DatasetFileError`, whose message names the file.

Example:
    >>> reader = GraspNetReader("/data/graspnet", camera="realsense")  # doctest: +SKIP
    >>> sample = reader.frame_sample(0, 0, SampleConfig(num_points=20000), rng=np.random.default_rng(0))
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeVar

import cv2
import numpy as np
import scipy.io
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.config import check
from estimator.data.graspness import GRASPNESS_MU_MAX, best_views, per_object_graspness
from estimator.data.layout import GraspNetLayout, load_splits
from estimator.geometry import generate_views, transform_points, viewpoint_to_rotation
from estimator.grasp import GraspSet
from estimator.cell import Box
from estimator.pointcloud import depth_image_points, sample_indices

__all__ = [
    "DatasetFileError",
    "Frame",
    "FrameMeta",
    "FrameSample",
    "GraspNetReader",
    "ObjectGraspLabel",
    "ObjectGrasps",
    "SampleConfig",
    "WorkspaceConfig",
    "box_workspace_mask",
    "depth_to_cloud",
    "graspnet_workspace_mask",
]

T = TypeVar("T")


class DatasetFileError(RuntimeError):
    """A dataset file is missing, unreadable or has the wrong content; ``path`` names it."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


# --- configs ---------------------------------------------------------------------------
@dataclass(frozen=True)
class WorkspaceConfig:
    """Which camera points count as the workspace.

    ``graspnet``: GraspNet's ``get_workspace_mask`` (bounding box of the foreground, i.e. label
    > 0, in the table frame, +- ``outlier_m``; needs ground-truth labels).  ``box``: the fixed
    box ``box_min_m`` .. ``box_max_m`` in the table frame (what inference uses).
    """

    mode: Literal["graspnet", "box"] = "graspnet"
    outlier_m: float = 0.02
    box_min_m: tuple[float, float, float] = (-0.25, -0.25, -0.02)
    box_max_m: tuple[float, float, float] = (0.25, 0.25, 0.3)

    def __post_init__(self) -> None:
        check(self.outlier_m >= 0, "outlier_m", f"must be >= 0, got {self.outlier_m}")
        check(all(a < b for a, b in zip(self.box_min_m, self.box_max_m)), "box_max_m",
              f"must be > box_min_m componentwise, got {self.box_min_m} .. {self.box_max_m}")


@dataclass(frozen=True)
class SampleConfig:
    """How a frame becomes a training sample.

    Attributes:
        num_points: points sampled from the masked cloud (GSNet: 15000; with replacement only
            when the mask has fewer).
        workspace: the workspace mask.
        grasp_points_per_object: grasp points kept per object; null = GSNet's rule
            min(max(Np / 4, 300), Np).
        min_object_points: objects with fewer sampled points get no grasp labels (GSNet: 50).
        approach_mu_max: mu threshold of the "best approach" used for non-matches.
        graspness_norm: ``frame``: the graspness file as it is (GSNet: min-max over the frame);
            ``object``: each object's best point in the frame scaled to 1
            (:func:`~estimator.data.graspness.per_object_graspness`).
    """

    num_points: int = 15000
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    grasp_points_per_object: int | None = None
    min_object_points: int = 50
    approach_mu_max: float = GRASPNESS_MU_MAX
    graspness_norm: Literal["frame", "object"] = "frame"

    def __post_init__(self) -> None:
        check(self.graspness_norm in ("frame", "object"), "graspness_norm",
              f"must be frame or object, got {self.graspness_norm!r}")
        check(self.num_points > 0, "num_points", f"must be > 0, got {self.num_points}")
        check(self.grasp_points_per_object is None or self.grasp_points_per_object > 0,
              "grasp_points_per_object", f"must be > 0 or null, got {self.grasp_points_per_object}")
        check(self.min_object_points >= 0, "min_object_points", f"must be >= 0, got {self.min_object_points}")
        check(0 < self.approach_mu_max <= 1.2, "approach_mu_max", f"must be in (0, 1.2], got {self.approach_mu_max}")


# --- data types --------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameMeta:
    """Contents of ``meta/NNNN.mat``.

    Attributes:
        object_ids: (M,) int64 0-based object ids (``cls_indexes - 1``).
        poses: (M, 4, 4) T_camera_object.
        K: (3, 3) intrinsics [px].
        factor_depth: depth PNG units per metre (1000 = mm).
    """

    object_ids: NDArray[np.int64]
    poses: NDArray[np.float64]
    K: NDArray[np.float64]
    factor_depth: float


@dataclass(frozen=True)
class Frame:
    """One annotated frame (camera image index ``ann``) of a scene.

    Attributes:
        rgb: (H, W, 3) uint8 RGB.
        depth: (H, W) uint16 raw depth (divide by ``meta.factor_depth`` for metres).
        label: (H, W) int32 segmentation, 0 = background, else object_id + 1.
        camera_pose: (4, 4) T_cam0_camera (row ``ann`` of camera_poses.npy).
        T_table_cam0: (4, 4) cam0_wrt_table.npy.
    """

    scene: int
    ann: int
    camera: str
    rgb: NDArray[np.uint8]
    depth: NDArray[np.uint16]
    label: NDArray[np.int32]
    meta: FrameMeta
    camera_pose: NDArray[np.float64]
    T_table_cam0: NDArray[np.float64]

    @property
    def T_table_camera(self) -> NDArray[np.float64]:
        """(4, 4) this camera in the table frame."""
        return self.T_table_cam0 @ self.camera_pose

    def cloud(self) -> NDArray[np.float64]:
        """(H, W, 3) organized cloud in the camera frame [m] (zeros where depth is 0)."""
        return depth_to_cloud(self.depth, self.meta.K, self.meta.factor_depth)

    def mask(self, workspace: WorkspaceConfig) -> NDArray[np.bool_]:
        """(H, W) depth > 0 and the workspace mask (GSNet's mask)."""
        cloud = self.cloud()
        if workspace.mode == "graspnet":
            ws = graspnet_workspace_mask(cloud, self.label, self.T_table_camera, workspace.outlier_m)
        else:
            ws = box_workspace_mask(cloud, self.T_table_camera, workspace.box_min_m, workspace.box_max_m)
        return (self.depth > 0) & ws


@dataclass(frozen=True)
class ObjectGraspLabel:
    """``grasp_label/XXX_labels.npz`` of one object (object frame).

    Attributes:
        points: (Np, 3) grasp points [m].
        offsets: (Np, 300, 12, 4, 3) [in-plane angle rad, depth m, width m].
        collision: (Np, 300, 12, 4) bool, collision with the object itself.
        scores: (Np, 300, 12, 4) minimal force-closure mu, -1 = invalid.
    """

    object_id: int
    points: NDArray[np.float32]
    offsets: NDArray[np.float32]
    collision: NDArray[np.bool_]
    scores: NDArray[np.float32]

    @property
    def widths(self) -> NDArray[np.float32]:
        """(Np, 300, 12, 4) gripper opening [m]."""
        return self.offsets[..., 2]


@dataclass(frozen=True)
class ObjectGrasps:
    """Grasp labels of one object in a sample: the fields of ``estimator.model.losses.GraspTargets``
    (GSNet's per-object label lists), so the training code passes them straight on.

    Attributes:
        object_id: 0-based id.
        points: (Np, 3) float32 grasp points in the *object* frame [m].
        scores: (Np, 300, 12, 4) float32 mu as labelled (-1 invalid; views in the object frame).
        widths: (Np, 300, 12, 4) float32 [m].
        pose: (4, 4) T_camera_object (this sample's camera).
        collision: (Np, 300, 12, 4) bool, self or scene collision.
    """

    object_id: int
    points: NDArray[np.float32]
    scores: NDArray[np.float32]
    widths: NDArray[np.float32]
    pose: NDArray[np.float64]
    collision: NDArray[np.bool_]

    @property
    def points_camera(self) -> NDArray[np.float64]:
        """(Np, 3) grasp points in the camera frame [m]."""
        return transform_points(self.pose, self.points)


@dataclass(frozen=True)
class FrameSample:
    """A frame as training/eval input, without torch.  Frame: this camera (OpenCV axes).

    Attributes:
        points: (N, 3) float32 sampled points [m].
        indices: (N,) int64 index of each point in the masked cloud (row-major masked pixels).
        segment: (N,) int32 label at each point (0 = background, else object_id + 1).
        graspness: (N,) float32 GSNet point graspness (0 where no label file exists).
        best_approach: (N, 3) float32 unit approach of the best view of the nearest grasp point
            of the point's own object (camera frame); zero where ``has_approach`` is False.
        has_approach: (N,) bool.
        object_ids: (M,) int64 objects in the frame (meta order).
        object_poses: (M, 4, 4) T_camera_object.
        grasps: per object with enough sampled points, its grasp labels.
        T_table_camera: (4, 4).
        K: (3, 3).
    """

    scene: int
    ann: int
    points: NDArray[np.float32]
    indices: NDArray[np.int64]
    segment: NDArray[np.int32]
    graspness: NDArray[np.float32]
    best_approach: NDArray[np.float32]
    has_approach: NDArray[np.bool_]
    object_ids: NDArray[np.int64]
    object_poses: NDArray[np.float64]
    grasps: tuple[ObjectGrasps, ...]
    T_table_camera: NDArray[np.float64]
    K: NDArray[np.float64]

    @property
    def objectness(self) -> NDArray[np.bool_]:
        """(N,) point lies on an object (segment > 0)."""
        return self.segment > 0


# --- geometry helpers --------------------------------------------------------------------
def depth_to_cloud(depth: NDArray, K: NDArray, factor_depth: float) -> NDArray[np.float64]:
    """Organized cloud (H, W, 3) [m] of a GraspNet depth PNG (units of 1 / ``factor_depth`` m)."""
    if factor_depth <= 0:
        raise ValueError(f"factor_depth must be > 0, got {factor_depth}")
    return depth_image_points(np.asarray(depth) / float(factor_depth), K)


def graspnet_workspace_mask(
    cloud: NDArray, label: NDArray, T_table_camera: NDArray, outlier_m: float = 0.02
) -> NDArray[np.bool_]:
    """GraspNet's ``get_workspace_mask``: points inside the table-frame bounding box of the
    foreground (label > 0, *including* pixels with no depth, as the original) +- ``outlier_m``.

    Args:
        cloud: (H, W, 3) organized cloud, camera frame.  label: (H, W).
    Returns:
        (H, W) bool (strict inequalities, as the original).  No foreground -> all False.
    """
    h, w, _ = cloud.shape
    pts = transform_points(T_table_camera, cloud.reshape(-1, 3))
    fg = pts[np.asarray(label).reshape(-1) > 0]
    if len(fg) == 0:
        return np.zeros((h, w), dtype=bool)
    lo = fg.min(axis=0) - outlier_m
    hi = fg.max(axis=0) + outlier_m
    return np.all((pts > lo) & (pts < hi), axis=1).reshape(h, w)


def box_workspace_mask(
    cloud: NDArray, T_box_camera: NDArray, box_min_m: tuple[float, ...], box_max_m: tuple[float, ...]
) -> NDArray[np.bool_]:
    """Points of an organized cloud (H, W, 3) inside an axis-aligned box given in frame ``box``."""
    return Box.of(box_min_m, box_max_m).contains(cloud.reshape(-1, 3), T_box_camera).reshape(cloud.shape[:2])


# --- file reading ------------------------------------------------------------------------
def _read(path: Path, loader: Callable[[Path], T], what: str) -> T:
    if not path.is_file():
        raise DatasetFileError(path, f"missing ({what})")
    try:
        return loader(path)
    except DatasetFileError:
        raise
    except Exception as exc:  # decoders of corrupt files raise all kinds (zlib, struct, MatReadError...)
        raise DatasetFileError(path, f"corrupt or unreadable {what}: {type(exc).__name__}: {exc}") from exc


def _imread(path: Path) -> NDArray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("not a readable image")
    return img


def _npz(path: Path) -> dict[str, NDArray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _require(path: Path, cond: bool, problem: str) -> None:
    if not cond:
        raise DatasetFileError(path, problem)


class GraspNetReader:
    """Reads one dataset root (real GraspNet-1Billion or ours) for one camera.

    Grasp labels are large (real ones: ~600 MB per object); the last ``label_cache_size``
    are kept in memory.
    """

    def __init__(self, root: str | Path, camera: str = "realsense", label_cache_size: int = 16) -> None:
        self.layout = GraspNetLayout(root, camera)
        if not self.layout.root.is_dir():
            raise DatasetFileError(self.layout.root, "dataset root does not exist")
        self._labels: OrderedDict[int, ObjectGraspLabel] = OrderedDict()
        self._label_cache_size = label_cache_size
        self._views = generate_views()

    @property
    def camera(self) -> str:
        return self.layout.camera

    def scene_ids(self) -> list[int]:
        return self.layout.scene_ids()

    def ann_ids(self, scene: int) -> list[int]:
        return self.layout.ann_ids(scene)

    def splits(self) -> dict[str, tuple[int, int]] | None:
        """The dataset's own scene splits (``splits.yaml``, written by grasp-datagen), or None if it has none.

        Raises:
            ConfigError: the file exists but is malformed (file and key named).
        """
        path = self.layout.splits_path
        return load_splits(path) if path.is_file() else None

    # -- per scene ------------------------------------------------------------------------
    def object_ids(self, scene: int) -> NDArray[np.int64]:
        """(M,) 0-based object ids of ``object_id_list.txt`` (the collision-label order)."""
        path = self.layout.path("object_id_list", scene=scene)

        def load(p: Path) -> NDArray[np.int64]:
            return np.array([int(tok) for tok in p.read_text().split()], dtype=np.int64)

        return _read(path, load, "object id list")

    def camera_poses(self, scene: int) -> NDArray[np.float64]:
        """(V, 4, 4) T_cam0_cami."""
        path = self.layout.path("camera_poses", scene=scene)
        poses = _read(path, np.load, "camera poses")
        _require(path, poses.ndim == 3 and poses.shape[1:] == (4, 4), f"expected (V, 4, 4), got {poses.shape}")
        return poses.astype(np.float64)

    def cam0_wrt_table(self, scene: int) -> NDArray[np.float64]:
        """(4, 4) T_table_cam0."""
        path = self.layout.path("cam0_wrt_table", scene=scene)
        T = _read(path, np.load, "cam0_wrt_table")
        _require(path, T.shape == (4, 4), f"expected (4, 4), got {T.shape}")
        return T.astype(np.float64)

    def camK(self, scene: int) -> NDArray[np.float64]:
        path = self.layout.path("camK", scene=scene)
        K = _read(path, np.load, "camera matrix")
        _require(path, K.shape == (3, 3), f"expected (3, 3), got {K.shape}")
        return K.astype(np.float64)

    def collision_labels(self, scene: int) -> list[NDArray[np.bool_]]:
        """Per object of ``object_ids(scene)``, (Np_i, 300, 12, 4) bool scene collision."""
        path = self.layout.path("collision_label", scene=scene)
        data = _read(path, _npz, "collision labels")
        n = len(self.object_ids(scene))
        missing = [f"arr_{i}" for i in range(n) if f"arr_{i}" not in data]
        _require(path, not missing, f"missing arrays {missing} for {n} objects")
        return [data[f"arr_{i}"].astype(bool) for i in range(n)]

    # -- per frame ------------------------------------------------------------------------
    def meta(self, scene: int, ann: int) -> FrameMeta:
        path = self.layout.path("meta", scene=scene, ann=ann)
        mat = _read(path, scipy.io.loadmat, "meta")
        for key in ("poses", "cls_indexes", "intrinsic_matrix", "factor_depth"):
            _require(path, key in mat, f"missing field {key!r}")
        ids = np.asarray(mat["cls_indexes"]).reshape(-1).astype(np.int64) - 1
        raw = np.asarray(mat["poses"], dtype=np.float64)
        if raw.ndim == 2:  # scipy squeezes nothing, but a (3, 4) single pose may be written flat
            raw = raw[:, :, None]
        _require(path, raw.shape[:2] == (3, 4) and raw.shape[2] == len(ids),
                 f"poses must be (3, 4, {len(ids)}), got {raw.shape}")
        poses = np.tile(np.eye(4), (len(ids), 1, 1))
        poses[:, :3, :] = np.moveaxis(raw, 2, 0)
        K = np.asarray(mat["intrinsic_matrix"], dtype=np.float64)
        _require(path, K.shape == (3, 3), f"intrinsic_matrix must be (3, 3), got {K.shape}")
        factor = float(np.asarray(mat["factor_depth"]).reshape(-1)[0])
        _require(path, factor > 0, f"factor_depth must be > 0, got {factor}")
        return FrameMeta(object_ids=ids, poses=poses, K=K, factor_depth=factor)

    def frame(self, scene: int, ann: int) -> Frame:
        """Images, meta and camera poses of one frame."""
        lay = self.layout
        depth_path = lay.path("depth", scene=scene, ann=ann)
        depth = _read(depth_path, _imread, "depth image")
        _require(depth_path, depth.ndim == 2 and depth.dtype == np.uint16,
                 f"depth must be a single-channel uint16 PNG, got {depth.dtype} {depth.shape}")
        rgb_path = lay.path("rgb", scene=scene, ann=ann)
        bgr = _read(rgb_path, _imread, "colour image")
        _require(rgb_path, bgr.ndim == 3 and bgr.shape[:2] == depth.shape,
                 f"colour image must be (H, W, 3) matching depth {depth.shape}, got {bgr.shape}")
        label_path = lay.path("label", scene=scene, ann=ann)
        label = _read(label_path, _imread, "label image")
        _require(label_path, label.shape == depth.shape, f"label shape {label.shape} != depth {depth.shape}")
        poses = self.camera_poses(scene)
        _require(lay.path("camera_poses", scene=scene), ann < len(poses),
                 f"has {len(poses)} poses, annotation {ann} requested")
        return Frame(
            scene=scene, ann=ann, camera=self.camera,
            rgb=cv2.cvtColor(bgr[..., :3], cv2.COLOR_BGR2RGB), depth=depth, label=label.astype(np.int32),
            meta=self.meta(scene, ann), camera_pose=poses[ann], T_table_cam0=self.cam0_wrt_table(scene),
        )

    def graspness(self, scene: int, ann: int) -> NDArray[np.float64]:
        """(N_masked, 1) float64 GSNet graspness of a frame."""
        path = self.layout.path("graspness", scene=scene, ann=ann)
        g = _read(path, np.load, "graspness")
        _require(path, g.ndim == 2 and g.shape[1] == 1, f"expected (N, 1), got {g.shape}")
        return g

    # -- per object -----------------------------------------------------------------------
    def grasp_label(self, obj: int) -> ObjectGraspLabel:
        """The raw grasp label of an object (cached)."""
        if obj in self._labels:
            self._labels.move_to_end(obj)
            return self._labels[obj]
        path = self.layout.path("grasp_label", obj=obj)
        data = _read(path, _npz, "grasp label")
        for key in ("points", "offsets", "collision", "scores"):
            _require(path, key in data, f"missing array {key!r}")
        n = len(data["points"])
        expect = {"points": (n, 3), "offsets": (n, 300, 12, 4, 3), "collision": (n, 300, 12, 4),
                  "scores": (n, 300, 12, 4)}
        for key, shape in expect.items():
            _require(path, data[key].shape == shape, f"{key} has shape {data[key].shape}, expected {shape}")
        label = ObjectGraspLabel(obj, data["points"].astype(np.float32), data["offsets"].astype(np.float32),
                                 data["collision"].astype(bool), data["scores"].astype(np.float32))
        self._labels[obj] = label
        while len(self._labels) > self._label_cache_size:
            self._labels.popitem(last=False)
        return label

    def labelled_grasps(self, scene: int, ann: int, per_object: int = 100) -> GraspSet:
        """The ``per_object`` lowest-mu labelled grasps of each object of a frame that are collision-free
        in the scene, in the camera frame, scored 1.1 - mu (best first per object, ``object_id`` set):
        a ground-truth dump for evaluator tests and benchmarks."""
        meta = self.meta(scene, ann)
        ids = list(self.object_ids(scene))
        collisions = self.collision_labels(scene)
        views = generate_views()
        sets = []
        for obj, T in zip(meta.object_ids, meta.poses):
            label = self.grasp_label(int(obj))
            ok = (label.scores > 0) & ~collisions[ids.index(obj)]
            cells = np.argwhere(ok)[np.argsort(label.scores[ok], kind="stable")[:per_object]]
            off = label.offsets[tuple(cells.T)]
            g = GraspSet.create(score=1.1 - label.scores[tuple(cells.T)], width=off[:, 2], depth=off[:, 1],
                                rotation=viewpoint_to_rotation(-views[cells[:, 1]], off[:, 0]),
                                translation=label.points[cells[:, 0]], object_id=obj)
            sets.append(g.transformed(T))
        return GraspSet.concatenate(sets)

    def model_points(self, obj: int) -> NDArray[np.float64]:
        """(P, 3) points of ``models/XXX/nontextured.ply`` (object frame) [m]."""
        path = self.layout.path("model_points", obj=obj)
        return _read(path, _read_ply_points, "model point cloud")

    def model_mesh(self, obj: int) -> trimesh.Trimesh:
        """The triangle mesh ``models/XXX/textured.obj`` (object frame) [m]."""
        path = self.layout.path("model_mesh", obj=obj)
        return _read(path, _read_mesh, "model mesh")

    # -- samples --------------------------------------------------------------------------
    def frame_sample(self, scene: int, ann: int, cfg: SampleConfig, rng: np.random.Generator) -> FrameSample:
        """A sampled frame with its labels (see :class:`FrameSample`)."""
        frame = self.frame(scene, ann)
        mask = frame.mask(cfg.workspace)
        cloud = frame.cloud()[mask]
        graspness = self.graspness(scene, ann)
        _require(self.layout.path("graspness", scene=scene, ann=ann), len(graspness) == len(cloud),
                 f"has {len(graspness)} rows but the frame mask selects {len(cloud)} points "
                 "(the workspace mask differs from the one it was generated with)")
        labels = frame.label[mask]
        if cfg.graspness_norm == "object":
            graspness = per_object_graspness(graspness, labels)
        idx = sample_indices(len(cloud), cfg.num_points, rng)
        points = cloud[idx]
        segment = labels[idx].astype(np.int32)
        grasps, approach, has_approach = self._object_grasps(scene, frame.meta, points, segment, cfg, rng)
        return FrameSample(
            scene=scene, ann=ann, points=points.astype(np.float32), indices=idx, segment=segment,
            graspness=graspness[idx, 0].astype(np.float32), best_approach=approach, has_approach=has_approach,
            object_ids=frame.meta.object_ids, object_poses=frame.meta.poses, grasps=tuple(grasps),
            T_table_camera=frame.T_table_camera, K=frame.meta.K,
        )

    def _object_grasps(
        self, scene: int, meta: FrameMeta, points: NDArray, segment: NDArray, cfg: SampleConfig,
        rng: np.random.Generator,
    ) -> tuple[list[ObjectGrasps], NDArray[np.float32], NDArray[np.bool_]]:
        scene_objects = list(self.object_ids(scene))
        collisions = self.collision_labels(scene)
        approach = np.zeros((len(points), 3), dtype=np.float32)
        has_approach = np.zeros(len(points), dtype=bool)
        grasps = []
        for obj, pose in zip(meta.object_ids, meta.poses):
            on_obj = segment == obj + 1
            if on_obj.sum() < cfg.min_object_points:
                continue
            if obj not in scene_objects:
                raise DatasetFileError(self.layout.path("object_id_list", scene=scene),
                                       f"object {obj} of the meta file is not listed")
            label = self.grasp_label(int(obj))
            scene_collision = collisions[scene_objects.index(obj)]
            _require(self.layout.path("collision_label", scene=scene), scene_collision.shape == label.scores.shape,
                     f"object {obj}: collision shape {scene_collision.shape} != label shape {label.scores.shape}")
            collision = label.collision | scene_collision
            grasp_points = transform_points(pose, label.points)
            # the best approach of the nearest grasp point, from all of the object's points
            view, valid = best_views(label.scores, collision, cfg.approach_mu_max)
            _, nearest = cKDTree(grasp_points).query(points[on_obj], k=1)
            approach[on_obj] = (-self._views[view[nearest]]) @ pose[:3, :3].T
            has_approach[on_obj] = valid[nearest]
            n = len(label.points)
            keep = cfg.grasp_points_per_object or min(max(n // 4, 300), n)
            sel = np.sort(rng.choice(n, min(keep, n), replace=False))
            grasps.append(ObjectGrasps(
                object_id=int(obj), points=label.points[sel], scores=label.scores[sel], widths=label.widths[sel],
                pose=pose, collision=collision[sel],
            ))
        approach[~has_approach] = 0.0
        return grasps, approach, has_approach


def _read_mesh(path: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("no triangles")
    return mesh


def _read_ply_points(path: Path) -> NDArray[np.float64]:
    import open3d as o3d  # heavy; only the model loaders need it

    cloud = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(cloud.points, dtype=np.float64)
    if len(pts) == 0:
        raise ValueError("no points")
    return pts
