"""``grasp-datagen``: synthetic datasets in the exact GraspNet-1Billion layout.

What is written (paths: :mod:`estimator.data.layout`):

* per scene: ``object_id_list.txt``; per view (``realsense``): ``rgb``/``depth``/``label`` PNGs
  (depth uint16 mm, label = object_id + 1), ``meta/NNNN.mat`` (``poses`` (3, 4, N)
  T_camera_object, ``cls_indexes`` (1, N), ``intrinsic_matrix``, ``factor_depth``),
  ``annotations/NNNN.xml`` (graspnetAPI's format); ``camK.npy``, ``camera_poses.npy``
  (T_cam0_cami) and ``cam0_wrt_table.npy`` (T_table_cam0);
* per object: GraspNet's model files (:mod:`estimator.data.models`: ``nontextured.ply``, a dense
  mesh whose vertices the evaluator poses, ``textured.obj`` and its SDF ``textured.sdf``, for force
  closure) and ``grasp_label/XXX_labels.npz``;
* per scene: ``collision_label/scene_XXXX/collision_labels.npz``; per frame: GSNet graspness.

Grasp labels (per object, object frame): ``points`` (Np, 3) are farthest-point samples of the
surface; for each point, view (the 300 GraspNet views, approach = -view), in-plane angle
(k * 15 deg) and depth (0.01 .. 0.04 m) the gripper (``configs/gripper/graspnet_eval.yaml``) is
closed from its full opening along its y axis on the finger-tip line x = depth (Dex-Net's line of
action, which the evaluator uses too), with the shared analysis:

* ``offsets[..., 2]`` (width): twice the distance from the grasp axis to the farther contact,
  plus ``width_margin_m`` on each side (the opening is symmetric about the grasp point); 0 where
  a finger touches nothing;
* ``scores``: the smallest force-closure mu on the grid 0.1 .. 1.2 at that width, -1 when the
  fingers find no two contacts, the width exceeds the opening or no mu works;
* ``collision``: the gripper at that width collides with the object itself.  It is evaluated
  where the grasp has force closure and is True elsewhere (no grasp either way).

Coarse presets compute only every ``view_stride``-th view; the others are stored in the full
(Np, 300, 12, 4) shape as invalid (score -1, width 0, collision True).

Scene collision labels (per scene object, same shape, ``arr_i`` in ``object_id_list.txt``
order) mark grasps colliding with anything in the scene: the object itself, the other objects or
the table (z < 0).  They are evaluated where the label is a valid, self-collision-free grasp and
are True elsewhere, so self collision is contained in them (every consumer, GSNet's graspness
and label code, graspnetAPI's loadGrasp, ANDs them with ``scores > 0``).

Label images mark only pixels with a depth return: GraspNet's workspace mask takes the box of
all foreground pixels, and one without depth projects to the camera origin.

Resumable and shardable: every file is written to ``.NAME.PID.part``, fsync'ed and renamed
(``estimator.io.atomic_write``); existing files are kept, so a killed run restarts where it stopped
(removing the temp files of dead writers, and generating again any file that is empty or does not
decode).  ``manifest.yaml`` at the root records the preset (all its parameters, the seed, the
format version): a resume with another preset or seed is refused (``--force`` deletes the old
dataset files first).  A folder with dataset files but no manifest (written before manifests
existed) is adopted when its object lists, camera poses, image size and label sizes match the
preset, and refused otherwise.  ``splits.yaml`` at the root holds the preset's scene splits for
``grasp-eval`` and the reader.
Object labels are computed once (the first shard that needs one writes it; labels are
deterministic, so two shards racing on one object write identical files).  Randomness is seeded
per scene and per view from the preset seed.

Example:
    grasp-datagen --out data/mini --preset mini --workers 2
    grasp-datagen --out data/cpu --preset cpu --workers 2 --shard 0/4
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import trimesh
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from estimator.analysis import AnalysisScene, analyze, close_fingers, force_closure_mu
from estimator.config import ConfigError, check, from_dict, load_config, load_yaml, to_dict
from estimator.data.graspness import point_graspness, scene_graspness
from estimator.data.layout import GraspNetLayout, split_scenes
from estimator.data.models import write_model_files
from estimator.data.reader import DatasetFileError, GraspNetReader, WorkspaceConfig
from estimator.evaluate import GRASPNET_ANALYSIS, GRASPNET_GRIPPER_PATH
from estimator.geometry import generate_views, invert, transform_points, viewpoint_to_rotation
from estimator.gripper import GripperConfig, load_gripper
from estimator.io import TEMP_SUFFIX, atomic_write, temp_writer_pid
from sim.noise import DepthNoiseConfig
from sim.objects import ObjectLibrary, load_object_split
from sim.render import PinholeCamera, look_at
from sim.scenes import Scene, SceneConfig, generate_scene
from sim.world import World

__all__ = [
    "CameraConfig",
    "DatagenConfig",
    "LabelConfig",
    "ViewsConfig",
    "annotation_xml",
    "camera_views",
    "compute_object_label",
    "compute_scene_collision",
    "farthest_points",
    "generate",
    "label_points",
    "load_preset",
    "main",
    "make_scenes",
    "write_graspness",
]

log = logging.getLogger(__name__)

PRESET_DIR = Path(__file__).resolve().parents[1] / "configs" / "data"
NUM_ANGLES = 12
NUM_DEPTHS = 4
ANGLES_RAD = np.arange(NUM_ANGLES) * np.pi / NUM_ANGLES
DEPTHS_M = 0.01 * np.arange(1, NUM_DEPTHS + 1)
FACTOR_DEPTH = 1000.0


# --- configuration -----------------------------------------------------------------------
@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera of the rendered views; defaults: GraspNet's RealSense at 1280x720.

    ``scale`` resizes the image and the intrinsics together (0.25 -> 320x180) for fast presets.
    """

    width: int = 1280
    height: int = 720
    fx: float = 927.17
    fy: float = 927.37
    cx: float = 651.32
    cy: float = 349.62
    scale: float = 1.0

    def __post_init__(self) -> None:
        check(self.width > 0 and self.height > 0, "width", "image size must be positive")
        check(self.fx > 0 and self.fy > 0, "fx", "focal lengths must be > 0")
        check(0 < self.scale <= 1.0, "scale", f"must be in (0, 1], got {self.scale}")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px] after scaling."""
        return round(self.width * self.scale), round(self.height * self.scale)

    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) intrinsics after scaling (pixel centres at integers, as OpenCV)."""
        s = self.scale
        return np.array([[self.fx * s, 0.0, (self.cx + 0.5) * s - 0.5],
                         [0.0, self.fy * s, (self.cy + 0.5) * s - 0.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ViewsConfig:
    """Camera views on a sphere cap around the table origin (GraspNet: 256 views).

    Views follow a Fibonacci spiral over elevations ``elevation_deg`` (above the table plane)
    and all azimuths, at a distance drawn in ``distance_m``, looking at a point jittered by
    ``target_jitter_m`` around the origin; the camera x axis is kept horizontal.
    """

    count: int = 256
    elevation_deg: tuple[float, float] = (30.0, 75.0)
    distance_m: tuple[float, float] = (0.45, 0.6)
    target_jitter_m: float = 0.02

    def __post_init__(self) -> None:
        check(self.count >= 2, "count", f"need at least 2 views for cross-view pairs, got {self.count}")
        lo, hi = self.elevation_deg
        check(0 < lo <= hi < 90, "elevation_deg", f"need 0 < min <= max < 90, got {self.elevation_deg}")
        check(0 < self.distance_m[0] <= self.distance_m[1], "distance_m", f"bad range {self.distance_m}")
        check(self.target_jitter_m >= 0, "target_jitter_m", "must be >= 0")


@dataclass(frozen=True)
class LabelConfig:
    """Per-object grasp label resolution.

    Attributes:
        grasp_points: Np, farthest-point samples of the surface per object.
        view_stride: compute views 0, s, 2s, ... of the 300 (1 = all); the rest are invalid.
        width_margin_m: clearance added on each side of the contacts [m].
        model_points: vertices (at least about) of the dense mesh ``nontextured.ply`` per object.
        chunk_grasps: grasps per analysis call (memory bound).
    """

    grasp_points: int = 256
    view_stride: int = 1
    width_margin_m: float = 0.005
    model_points: int = 20000
    chunk_grasps: int = 200_000

    def __post_init__(self) -> None:
        check(self.grasp_points > 0, "grasp_points", f"must be > 0, got {self.grasp_points}")
        check(1 <= self.view_stride <= 300, "view_stride", f"must be in 1..300, got {self.view_stride}")
        check(0 <= self.width_margin_m < 0.02, "width_margin_m", f"must be in [0, 0.02), got {self.width_margin_m}")
        check(self.model_points >= 100, "model_points", f"must be >= 100, got {self.model_points}")
        check(self.chunk_grasps > 0, "chunk_grasps", "must be > 0")


# --- geometry helpers --------------------------------------------------------------------
def camera_views(cfg: ViewsConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """(count, 4, 4) T_table_camera of the views (OpenCV axes, x horizontal, looking near the origin)."""
    n = cfg.count
    lo, hi = np.deg2rad(cfg.elevation_deg)
    # Fibonacci spiral on the cap: uniform in sin(elevation) (equal area), golden-angle azimuths
    elevation = np.arcsin(np.sin(hi) - (np.sin(hi) - np.sin(lo)) * (np.arange(n) + 0.5) / n)
    azimuth = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n)
    distance = rng.uniform(*cfg.distance_m, size=n)
    target = rng.uniform(-cfg.target_jitter_m, cfg.target_jitter_m, size=(n, 3)) * np.array([1.0, 1.0, 0.5])
    direction = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                          np.sin(elevation)], axis=1)
    return np.stack([look_at(tg + d * u, tg) for tg, d, u in zip(target, distance, direction)])


def farthest_points(points: NDArray, k: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Indices of ``k`` farthest-point samples of ``points`` (N, 3), random start."""
    n = len(points)
    if k >= n:
        return np.arange(n)
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = rng.integers(n)
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for j in range(1, k):
        chosen[j] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[j]], axis=1))
    return chosen


# --- atomic file writing (estimator.io.atomic_write: temp file, fsync, rename, folder fsync) ----
def _write_png(path: Path, image: NDArray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    atomic_write(path, buf.tobytes())


def _write_npy(path: Path, array: NDArray) -> None:
    atomic_write(path, lambda fh: np.save(fh, array))


def _write_npz(path: Path, **arrays: NDArray) -> None:
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, text)


def _write_meta(path: Path, object_ids: Sequence[int], T_camera_objects: NDArray, K: NDArray) -> None:
    poses = np.moveaxis(np.asarray(T_camera_objects, dtype=np.float64)[:, :3, :], 0, 2)  # (3, 4, N)
    mat = {
        "poses": poses,
        "cls_indexes": np.asarray(object_ids, dtype=np.float64).reshape(1, -1) + 1,
        "intrinsic_matrix": np.asarray(K, dtype=np.float64),
        "factor_depth": np.array([[FACTOR_DEPTH]]),
    }
    atomic_write(path, lambda fh: scipy.io.savemat(fh, mat))


def annotation_xml(object_ids: Sequence[int], T_camera_objects: NDArray) -> str:
    """graspnetAPI's annotation XML: per object id, name, path, position and quaternion (w x y z)."""
    top = ET.Element("scene")
    for obj, T in zip(object_ids, T_camera_objects):
        entry = ET.SubElement(top, "obj")
        ET.SubElement(entry, "obj_id").text = str(int(obj))
        ET.SubElement(entry, "obj_name").text = f"{int(obj):03d}.ply"
        ET.SubElement(entry, "obj_path").text = f"models/{int(obj):03d}/nontextured.ply"
        ET.SubElement(entry, "pos_in_world").text = "{:.4f} {:.4f} {:.4f}".format(*T[:3, 3])
        x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
        ET.SubElement(entry, "ori_in_world").text = f"{w:.4f} {x:.4f} {y:.4f} {z:.4f}"
    ET.indent(top, space="    ")
    return ET.tostring(top, encoding="unicode") + "\n"


# --- dataset configuration -----------------------------------------------------------------
@dataclass(frozen=True)
class DatagenConfig:
    """A dataset preset (``configs/data/{mini,cpu,full}.yaml``).

    Attributes:
        name: preset name.
        seed: root seed; scenes, views and noise derive their seeds from it.
        num_scenes: scenes 0 .. num_scenes - 1.
        scene: object count, layout and workspace of each scene (``SceneConfig.object_split`` is
            the pool of scenes outside ``novel_splits``).
        views: camera views per scene.
        camera: image size and intrinsics.
        labels: grasp label resolution.
        noise: depth noise model; null = exact depth.
        splits: scene splits, inclusive ``[first, last]`` ranges (also read by ``grasp-eval --splits``).
        novel_splits: splits whose scenes draw from the held-out ``novel`` objects.
        collision_point_spacing_m: surface sampling of the meshes for the gripper collision test [m].
        mesh_faces: triangle budget of the object meshes used for rendering, labels, collisions
            and ``textured.obj`` (the library's simplified meshes).
    """

    name: str
    splits: dict[str, tuple[int, int]]
    seed: int = 0
    num_scenes: int = 100
    scene: SceneConfig = field(default_factory=SceneConfig)
    views: ViewsConfig = field(default_factory=ViewsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    noise: DepthNoiseConfig | None = field(default_factory=DepthNoiseConfig)
    novel_splits: tuple[str, ...] = ("test_novel",)
    collision_point_spacing_m: float = 0.004
    mesh_faces: int = 8000

    def __post_init__(self) -> None:
        check(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        check(self.num_scenes > 0, "num_scenes", f"must be > 0, got {self.num_scenes}")
        for name, (first, last) in self.splits.items():
            check(0 <= first <= last < self.num_scenes, f"splits.{name}",
                  f"must be [first, last] with 0 <= first <= last < num_scenes={self.num_scenes}, got {[first, last]}")
        unknown = sorted(set(self.novel_splits) - set(self.splits))
        check(not unknown, "novel_splits", f"names {unknown} are not in splits")
        check(0 < self.collision_point_spacing_m <= 0.01, "collision_point_spacing_m",
              f"must be in (0, 0.01] m, got {self.collision_point_spacing_m}")
        check(self.mesh_faces >= 500, "mesh_faces", f"must be >= 500, got {self.mesh_faces}")

    def object_pool(self, scene: int) -> str:
        """The object split a scene draws from."""
        novel = any(scene in split_scenes(name, self.splits) for name in self.novel_splits)
        return "novel" if novel else self.scene.object_split

    def scene_seed(self, scene: int) -> int:
        return int(np.random.SeedSequence([self.seed, scene]).generate_state(1)[0])

    def rng(self, *key: int) -> np.random.Generator:
        """A generator for (scene, purpose[, view]) keys, independent of everything else."""
        return np.random.default_rng([self.seed, *key])


def load_preset(name_or_path: str | Path) -> DatagenConfig:
    """A preset by name (``mini``, ``cpu``, ``full`` in ``configs/data/``) or YAML path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESET_DIR / f"{name_or_path}.yaml"
    return load_config(path, DatagenConfig)


# --- grasp labels --------------------------------------------------------------------------
def _label_grasps(points: NDArray, view_ids: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Grasp poses of points x views x angles x depths, flattened in that order: R, t, depth."""
    views = generate_views()[view_ids]
    n_v = len(view_ids)
    R_va = viewpoint_to_rotation(np.repeat(-views, NUM_ANGLES, axis=0), np.tile(ANGLES_RAD, n_v))
    per_point = n_v * NUM_ANGLES * NUM_DEPTHS
    R = np.tile(np.repeat(R_va, NUM_DEPTHS, axis=0), (len(points), 1, 1))
    t = np.repeat(points, per_point, axis=0)
    depth = np.tile(DEPTHS_M, len(points) * n_v * NUM_ANGLES)
    return R, t, depth


def compute_object_label(
    mesh: trimesh.Trimesh, object_id: int, cfg: LabelConfig, gripper: GripperConfig, spacing_m: float,
    rng: np.random.Generator,
) -> dict[str, NDArray]:
    """The GraspNet label arrays of one object (module docstring) at ``cfg.grasp_points``
    farthest-point samples of its surface: points, offsets, collision, scores."""
    samples, _ = trimesh.sample.sample_surface(mesh, max(20 * cfg.grasp_points, 2000), seed=rng)
    points = samples[farthest_points(samples, cfg.grasp_points, rng)]
    return label_points(mesh, object_id, points, cfg, gripper, spacing_m)


def label_points(
    mesh: trimesh.Trimesh, object_id: int, points: NDArray, cfg: LabelConfig, gripper: GripperConfig,
    spacing_m: float,
) -> dict[str, NDArray]:
    """GraspNet label arrays for given grasp points (Np, 3) on ``mesh`` (object frame)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    view_ids = np.arange(0, 300, cfg.view_stride)
    shape = (n, 300, NUM_ANGLES, NUM_DEPTHS)
    scores = np.full(shape, -1.0, dtype=np.float32)
    widths = np.zeros(shape, dtype=np.float32)
    collision = np.ones(shape, dtype=bool)
    scene = AnalysisScene.single(mesh, object_id, point_spacing_m=spacing_m)
    acfg = GRASPNET_ANALYSIS
    per_point = len(view_ids) * NUM_ANGLES * NUM_DEPTHS
    step = max(1, cfg.chunk_grasps // per_point)
    for start in range(0, n, step):
        chunk = points[start:start + step]
        R, t, depth = _label_grasps(chunk, view_ids)
        # 1) close from the full opening: contacts and force closure
        contacts = close_fingers(scene, R, t, gripper.max_width_m, depth, gripper, acfg)
        mu, _ = force_closure_mu(contacts, acfg)
        # the opening is symmetric about t: it must clear the farther contact, plus the margin
        y_off = np.einsum("nfc,nc->nf", contacts.points - t[:, None, :], R[:, :, 1])
        width = 2.0 * (np.maximum(-y_off[:, 0], y_off[:, 1]) + cfg.width_margin_m)
        ok = (mu > 0) & np.isfinite(width) & (width <= gripper.max_width_m)
        # 2) the gripper at that opening: collision with the object itself, mu again
        res = analyze(scene, R[ok], t[ok], width[ok], depth[ok], gripper, acfg)
        flat_scores = np.full(len(R), -1.0)
        flat_scores[ok] = res.mu
        flat_width = np.where(np.isfinite(width), width, 0.0)
        flat_coll = np.ones(len(R), dtype=bool)
        flat_coll[ok] = res.collision
        block = (len(chunk), len(view_ids), NUM_ANGLES, NUM_DEPTHS)
        scores[start:start + len(chunk), view_ids] = flat_scores.reshape(block)
        widths[start:start + len(chunk), view_ids] = flat_width.reshape(block)
        collision[start:start + len(chunk), view_ids] = flat_coll.reshape(block)
    offsets = np.empty((*shape, 3), dtype=np.float32)
    offsets[..., 0] = ANGLES_RAD[None, None, :, None]
    offsets[..., 1] = DEPTHS_M[None, None, None, :]
    offsets[..., 2] = widths
    return {"points": points.astype(np.float32), "offsets": offsets, "collision": collision, "scores": scores}


def compute_scene_collision(
    world_meshes: Sequence[trimesh.Trimesh], object_ids: Sequence[int], T_table_objects: NDArray,
    labels: Sequence[dict[str, NDArray]], gripper: GripperConfig, spacing_m: float, chunk: int,
) -> list[NDArray[np.bool_]]:
    """Per scene object, (Np, 300, 12, 4) collision of its label grasps with the whole scene
    (all objects and the table z < 0); True wherever the label is not a valid self-collision-free grasp."""
    scene = AnalysisScene(world_meshes, object_ids, T_table_objects, table_z_m=0.0, point_spacing_m=spacing_m)
    acfg = GRASPNET_ANALYSIS
    out = []
    for label, T in zip(labels, T_table_objects):
        scores, offsets = label["scores"], label["offsets"]
        coll = np.ones(scores.shape, dtype=bool)
        cand = np.argwhere((scores > 0) & ~label["collision"])
        views = generate_views()
        for s in range(0, len(cand), chunk):
            c = cand[s:s + chunk]
            R_obj = viewpoint_to_rotation(-views[c[:, 1]], ANGLES_RAD[c[:, 2]])
            R = np.einsum("ij,njk->nik", T[:3, :3], R_obj)
            t = transform_points(T, label["points"][c[:, 0]])
            width = offsets[c[:, 0], c[:, 1], c[:, 2], c[:, 3], 2]
            res = analyze(scene, R, t, width, DEPTHS_M[c[:, 3]], gripper, acfg)
            coll[c[:, 0], c[:, 1], c[:, 2], c[:, 3]] = res.collision
        out.append(coll)
    return out


# --- graspness (ours and the real dataset's) ------------------------------------------------
def write_graspness(reader: GraspNetReader, scene: int, anns: Iterable[int] | None = None) -> int:
    """Write GSNet graspness files of ``anns`` (default all) of a scene that do not exist yet.

    Works on any dataset in the layout (GraspNet-1Billion too); returns the number written.
    """
    layout = reader.layout
    todo = [a for a in (reader.ann_ids(scene) if anns is None else anns)
            if not layout.path("graspness", scene=scene, ann=a).exists()]
    if not todo:
        return 0
    scene_objects = list(reader.object_ids(scene))
    collisions = reader.collision_labels(scene)
    per_object: dict[int, tuple[NDArray, NDArray]] = {}
    for obj, coll in zip(scene_objects, collisions):
        label = reader.grasp_label(int(obj))
        per_object[int(obj)] = (label.points, point_graspness(label.scores, coll))
    for ann in todo:
        frame = reader.frame(scene, ann)
        cloud = frame.cloud()[frame.mask(WorkspaceConfig())]
        ids = [int(o) for o in frame.meta.object_ids]
        missing = [o for o in ids if o not in per_object]
        if missing:
            raise DatasetFileError(layout.path("object_id_list", scene=scene),
                                   f"objects {missing} of frame {ann} are not listed")
        g = scene_graspness(cloud, [per_object[o][0] for o in ids], list(frame.meta.poses),
                            [per_object[o][1] for o in ids])
        _write_npy(layout.path("graspness", scene=scene, ann=ann), g)
    return len(todo)


# --- generation ----------------------------------------------------------------------------
_LIBRARIES: dict[int, ObjectLibrary] = {}


def _library(max_faces: int) -> ObjectLibrary:
    """One object library per process and mesh budget (meshes are processed lazily, cached in it)."""
    if max_faces not in _LIBRARIES:
        _LIBRARIES[max_faces] = ObjectLibrary(max_faces=max_faces)
    return _LIBRARIES[max_faces]


def _gripper() -> GripperConfig:
    return load_gripper(str(GRASPNET_GRIPPER_PATH))


def make_scenes(cfg: DatagenConfig, scene_ids: Iterable[int]) -> dict[int, Scene]:
    """The (deterministic) scene of each id."""
    library = _library(cfg.mesh_faces)
    split = load_object_split()
    scenes = {}
    for s in scene_ids:
        scene_cfg = replace(cfg.scene, object_split=cfg.object_pool(s))
        scenes[s] = generate_scene(library, scene_cfg, cfg.scene_seed(s), split=split)
    return scenes


def _object_job(args: tuple[Path, DatagenConfig, int]) -> int:
    """Write models/XXX/* and grasp_label/XXX_labels.npz of one object unless present."""
    out, cfg, obj = args
    layout = GraspNetLayout(out)
    mesh = _library(cfg.mesh_faces).get(obj).simplified
    write_model_files(layout, obj, mesh, cfg.labels.model_points)
    label_path = layout.path("grasp_label", obj=obj)
    if not label_path.exists():
        label = compute_object_label(mesh, obj, cfg.labels, _gripper(), cfg.collision_point_spacing_m,
                                     cfg.rng(obj, 0x1AB))
        _write_npz(label_path, **label)
    return obj


def _render_views(out: Path, cfg: DatagenConfig, scene_id: int, scene: Scene) -> None:
    layout = GraspNetLayout(out)
    T_table_cams = _scene_cameras(cfg, scene_id)
    T_table_cam0 = T_table_cams[0]
    K = cfg.camera.K
    width, height = cfg.camera.size
    ids = [int(i) for i in scene.object_ids]
    per_scene = {  # written once: the manifest guarantees that existing ones are this preset's
        "object_id_list": lambda p: _write_text(p, "".join(f"{i}\n" for i in ids)),
        "camK": lambda p: _write_npy(p, K),
        "camera_poses": lambda p: _write_npy(p, invert(T_table_cam0) @ T_table_cams),
        "cam0_wrt_table": lambda p: _write_npy(p, T_table_cam0),
    }
    for key, write in per_scene.items():
        if not layout.path(key, scene=scene_id).exists():
            write(layout.path(key, scene=scene_id))
    world = World.from_scene(scene, _library(cfg.mesh_faces))
    camera = PinholeCamera.from_matrix(K, width, height)
    keys = ("rgb", "depth", "label", "meta", "annotation")
    for ann, T_table_cam in enumerate(T_table_cams):
        if all(layout.path(k, scene=scene_id, ann=ann).exists() for k in keys):
            continue
        frame = world.render(T_table_cam, camera, noise=cfg.noise, rng=cfg.rng(scene_id, 0xF0, ann))
        T_cam_objects = invert(T_table_cam) @ scene.poses
        _write_png(layout.path("rgb", scene=scene_id, ann=ann), cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
        _write_png(layout.path("depth", scene=scene_id, ann=ann), frame.depth_mm)
        # only pixels with a depth return are labelled (module docstring)
        label = np.where(frame.depth_mm > 0, frame.graspnet_label(), 0).astype(np.uint8)
        _write_png(layout.path("label", scene=scene_id, ann=ann), label)
        _write_meta(layout.path("meta", scene=scene_id, ann=ann), ids, T_cam_objects, K)
        _write_text(layout.path("annotation", scene=scene_id, ann=ann), annotation_xml(ids, T_cam_objects))


def _scene_job(args: tuple[Path, DatagenConfig, int, Scene]) -> int:
    """Everything of one scene that is not written yet: frames, collision labels, graspness."""
    out, cfg, scene_id, scene = args
    layout = GraspNetLayout(out)
    _render_views(out, cfg, scene_id, scene)
    for obj in scene.object_ids:  # normally done in the object phase; a shard may need more
        _object_job((out, cfg, int(obj)))
    reader = GraspNetReader(out)
    coll_path = layout.path("collision_label", scene=scene_id)
    if not coll_path.exists():
        ids = [int(i) for i in scene.object_ids]
        labels = [_npz_dict(layout.path("grasp_label", obj=o)) for o in ids]
        library = _library(cfg.mesh_faces)
        coll = compute_scene_collision([library.get(o).simplified for o in ids], ids, scene.poses, labels,
                                       _gripper(), cfg.collision_point_spacing_m, cfg.labels.chunk_grasps)
        _write_npz(coll_path, **{f"arr_{i}": c for i, c in enumerate(coll)})
    write_graspness(reader, scene_id)
    return scene_id


def _npz_dict(path: Path) -> dict[str, NDArray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_partial(out: Path) -> int:
    """Delete temp files that killed runs left behind (not those of live writers, e.g. other
    shards); returns how many."""
    removed = 0
    for p in out.rglob(f".*{TEMP_SUFFIX}") if out.exists() else []:
        pid = temp_writer_pid(p)
        if pid is None or not _alive(pid):
            p.unlink(missing_ok=True)
            removed += 1
    return removed


def _run(jobs: list, fn: Callable, workers: int, desc: str) -> None:
    if not jobs:
        return
    if workers <= 1:
        for job in tqdm(jobs, desc=desc, unit=desc.rstrip("s")):
            fn(job)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for _ in tqdm(pool.map(fn, jobs), total=len(jobs), desc=desc, unit=desc.rstrip("s")):
            pass


# --- dataset identity (manifest.yaml, splits.yaml) and integrity -------------------------------
MANIFEST_FORMAT = "crossgrasp-datagen-1"
_DATA_DIRS = ("scenes", "models", "grasp_label", "collision_label", "graspness")
_REMEDY = "use another --out, or pass --force to delete its dataset files and start over"


class DatasetMismatchError(ValueError):
    """``--out`` holds a different dataset (another preset, seed or format) or files that do not fit the preset."""


def _scene_cameras(cfg: DatagenConfig, scene_id: int) -> NDArray[np.float64]:
    """(views, 4, 4) T_table_camera of a scene's views (seeded per scene)."""
    return camera_views(cfg.views, cfg.rng(scene_id, 0xCA))


def manifest_document(cfg: DatagenConfig) -> dict:
    """What ``manifest.yaml`` holds: the format version, the preset's name and seed, and all its parameters."""
    doc = {"format": MANIFEST_FORMAT, "preset": cfg.name, "seed": cfg.seed, "config": to_dict(cfg)}
    return yaml.safe_load(yaml.safe_dump(doc, sort_keys=False))  # as it reads back (tuples -> lists)


def _differences(a: object, b: object, key: str = "") -> list[str]:
    """Dotted keys at which two plain documents differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in _differences(a.get(k), b.get(k), f"{key}.{k}" if key else str(k))]
    return [] if a == b else [key or "(document)"]


def _existing_manifest(layout: GraspNetLayout) -> dict | None:
    """The parsed ``manifest.yaml``; None when it is absent, or empty / unreadable (logged)."""
    if not layout.manifest_path.exists():
        return None
    try:
        doc = load_yaml(layout.manifest_path)
    except ConfigError as exc:
        log.warning("ignoring an unreadable manifest: %s", exc)
        return None
    if not isinstance(doc, dict):
        log.warning("ignoring an empty or malformed manifest %s", layout.manifest_path)
        return None
    return doc


def _legacy_mismatch(layout: GraspNetLayout, cfg: DatagenConfig, scenes: dict[int, Scene]) -> str | None:
    """For a dataset without a manifest: why its files are not this preset's (None: they are).

    Checks the scene ids, and for this shard's scenes the object id lists, the camera poses and
    the image size, and the grasp-point count of the object labels present.
    """
    extra = [s for s in layout.scene_ids() if s >= cfg.num_scenes]
    if extra:
        return f"it has scene_{extra[0]:04d}, the preset only scenes 0-{cfg.num_scenes - 1}"
    reader = GraspNetReader(layout.root, layout.camera)
    for s, scene in scenes.items():  # files that do not decode are regenerated later, not compared
        if _file_ok(layout.path("object_id_list", scene=s)):
            have = reader.object_ids(s).tolist()
            if have != [int(i) for i in scene.object_ids]:
                return f"scene_{s:04d} lists objects {have}, the preset places {scene.object_ids.tolist()}"
        if _file_ok(layout.path("camera_poses", scene=s)):
            T_table_cams = _scene_cameras(cfg, s)
            want = invert(T_table_cams[0]) @ T_table_cams
            have = reader.camera_poses(s)
            if have.shape != want.shape or not np.allclose(have, want, atol=1e-9):
                return f"scene_{s:04d} has other camera poses ({len(have)} views; the preset: {len(want)})"
        anns = layout.ann_ids(s)
        if anns:
            depth = cv2.imread(str(layout.path("depth", scene=s, ann=anns[0])), cv2.IMREAD_UNCHANGED)
            if depth is not None and depth.shape[::-1] != cfg.camera.size:
                return f"scene_{s:04d} has {depth.shape[1]}x{depth.shape[0]} images, the preset {cfg.camera.size}"
    for obj in sorted({int(o) for sc in scenes.values() for o in sc.object_ids}):
        path = layout.path("grasp_label", obj=obj)
        if path.is_file():
            try:
                with np.load(path) as data:
                    n = len(data["points"])
            except Exception:  # noqa: BLE001 - an unreadable label is regenerated, not a mismatch
                continue
            if n != cfg.labels.grasp_points:
                return f"{path.name} has {n} grasp points, the preset {cfg.labels.grasp_points}"
    return None


def _clear_dataset(out: Path) -> int:
    """Delete the dataset files under ``out`` (layout files, manifest, splits, temporaries); keep anything else."""
    layout = GraspNetLayout(out)
    removed = 0
    for p in [layout.manifest_path, layout.splits_path]:
        if p.is_file():
            p.unlink()
            removed += 1
    for d in _DATA_DIRS:
        for p in sorted((out / d).rglob("*"), reverse=True) if (out / d).is_dir() else []:
            rel = p.relative_to(out).as_posix()
            if p.is_file() and (GraspNetLayout.match(rel) is not None or temp_writer_pid(p) is not None):
                p.unlink()
                removed += 1
            elif p.is_dir() and not any(p.iterdir()):
                p.rmdir()
        if (out / d).is_dir() and not any((out / d).iterdir()):
            (out / d).rmdir()
    return removed


def _check_manifest(layout: GraspNetLayout, cfg: DatagenConfig) -> bool:
    """True when ``manifest.yaml`` names this preset, False when there is none (or it is unreadable).

    Raises:
        DatasetMismatchError: the manifest names another preset, seed or format.
    """
    have = _existing_manifest(layout)
    if have is None:
        return False
    want = manifest_document(cfg)
    try:  # read through today's schema: a field added since (with its default) is no difference
        stored = {**have, "config": manifest_document(from_dict(DatagenConfig, have.get("config")))["config"]}
    except ConfigError:
        stored = have
    diff = _differences(stored, want)
    if diff:
        raise DatasetMismatchError(
            f"{layout.root} holds the dataset of preset {have.get('preset')!r} (seed {have.get('seed')}, format "
            f"{have.get('format')}), this run is {cfg.name!r} (seed {cfg.seed}); they differ in "
            f"{', '.join(diff[:6])}{' ...' if len(diff) > 6 else ''}: {_REMEDY}")
    return True


def _adopt(layout: GraspNetLayout, cfg: DatagenConfig, scenes: dict[int, Scene]) -> None:
    """Accept dataset files found without a manifest only if they are this preset's.

    Raises:
        DatasetMismatchError: they are not (:func:`_legacy_mismatch` says why).
    """
    if not any((layout.root / d).is_dir() and any((layout.root / d).iterdir()) for d in _DATA_DIRS):
        return
    why = _legacy_mismatch(layout, cfg, scenes)
    if why:
        raise DatasetMismatchError(f"{layout.root} holds a dataset without {layout.manifest_path.name} that is not "
                                   f"preset {cfg.name!r} (seed {cfg.seed}): {why}; {_REMEDY}")
    log.info("%s: files without a manifest match preset %s (seed %d): adopting them", layout.root, cfg.name, cfg.seed)


def _write_identity(layout: GraspNetLayout, cfg: DatagenConfig) -> None:
    """Write ``manifest.yaml`` and ``splits.yaml`` unless they already hold exactly this."""
    manifest = "# grasp-datagen: the preset this dataset was generated with; resuming needs the same one\n" + \
        yaml.safe_dump(manifest_document(cfg), sort_keys=False)
    splits = "# scene splits of this dataset, inclusive [first, last] scene ids (read by grasp-eval)\n" + \
        yaml.safe_dump({"splits": {k: list(v) for k, v in cfg.splits.items()}}, sort_keys=False,
                       default_flow_style=None)
    for path, text in ((layout.manifest_path, manifest), (layout.splits_path, splits)):
        if not (path.is_file() and path.read_bytes() == text.encode()):
            atomic_write(path, text)


def _file_ok(path: Path) -> bool:
    """A cheap check that a dataset file is complete: non-empty and decodable for its type."""
    try:
        suffix = path.suffix
        if path.stat().st_size == 0:
            return suffix == ".txt"  # an object id list of a scene without objects is empty
        if suffix == ".png":
            return cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is not None
        if suffix == ".npy":
            np.load(path, mmap_mode="r")
        elif suffix == ".npz":
            with zipfile.ZipFile(path) as z:
                return z.testzip() is None
        elif suffix == ".mat":
            scipy.io.loadmat(path)
        elif suffix == ".xml":
            ET.parse(path)
        elif suffix == ".txt":
            return all(t.isdigit() for t in path.read_text().split())
        elif suffix in (".ply", ".obj"):
            return len(getattr(trimesh.load(path, process=False), "vertices", ())) > 0
    except Exception:  # noqa: BLE001 - any decoder failure means the same: regenerate the file
        return False
    return True


def _remove_invalid(layout: GraspNetLayout, scene_ids: Sequence[int], objects: Sequence[int]) -> list[Path]:
    """Delete this shard's empty or undecodable files (a crash or a full disk) so they are generated again."""
    files: list[Path] = []
    for s in scene_ids:
        for folder in (layout.root / "scenes" / f"scene_{s:04d}",
                       layout.path("graspness", scene=s).parent):
            files += [p for p in folder.rglob("*") if p.is_file()] if folder.is_dir() else []
        files.append(layout.path("collision_label", scene=s))
    for obj in objects:
        folder = layout.path("model_points", obj=obj).parent
        files += [p for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
        files.append(layout.path("grasp_label", obj=obj))
    bad = [p for p in files if p.is_file() and temp_writer_pid(p) is None and not _file_ok(p)]
    for p in bad:
        log.warning("regenerating %s: empty or unreadable", p)
        p.unlink()
    return bad


def generate(out: str | Path, cfg: DatagenConfig, *, workers: int = 1, shard: tuple[int, int] = (0, 1),
             force: bool = False) -> list[int]:
    """Generate (or finish) the dataset; returns the scene ids of this shard.

    ``out`` must be empty, hold this preset's dataset (``manifest.yaml``: same preset parameters,
    seed and format) or, without a manifest, files that match this preset (they are adopted).
    Existing files that are empty or cannot be decoded are generated again.  ``force`` first deletes
    the dataset files under ``out`` (only those of the layout; with shards, use it on one shard
    before the others start).

    Raises:
        DatasetMismatchError: ``out`` holds another dataset (and ``force`` is False).
    """
    out = Path(out)
    index, count = shard
    if not 0 <= index < count:
        raise ValueError(f"shard must be i/n with 0 <= i < n, got {index}/{count}")
    if force and out.is_dir():
        log.info("--force: deleted %d dataset files under %s", _clear_dataset(out), out)
    layout = GraspNetLayout(out)
    known = _check_manifest(layout, cfg)
    removed = _remove_partial(out)
    if removed:
        log.info("removed %d partial files of an interrupted run", removed)
    scene_ids = [s for s in range(cfg.num_scenes) if s % count == index]
    scenes = make_scenes(cfg, scene_ids)
    if not known:
        _adopt(layout, cfg, scenes)
    _write_identity(layout, cfg)
    objects = sorted({int(o) for s in scenes.values() for o in s.object_ids})
    _remove_invalid(layout, scene_ids, objects)
    _run([(out, cfg, o) for o in objects], _object_job, workers, "objects")
    _run([(out, cfg, s, scenes[s]) for s in scene_ids], _scene_job, workers, "scenes")
    return scene_ids


def _parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n, e.g. 0/4, got {text!r}") from None
    if not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"need 0 <= i < n, got {text!r}")
    return i, n


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="grasp-datagen", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="dataset root to write (or finish)")
    parser.add_argument("--preset", default="mini", help="mini | cpu | full, or a preset YAML path")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--shard", type=_parse_shard, default=(0, 1), help="i/n: scenes with id %% n == i")
    parser.add_argument("--force", action="store_true",
                        help="delete the dataset files already under --out (another preset's, say) and start over")
    parser.add_argument("--graspness-only", action="store_true",
                        help="only write missing GSNet graspness files of an existing dataset (e.g. GraspNet-1Billion)")
    parser.add_argument("--camera", default="realsense", choices=["realsense", "kinect"],
                        help="camera for --graspness-only")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    start = time.perf_counter()
    try:
        if args.graspness_only:
            reader = GraspNetReader(args.out, camera=args.camera)
            index, count = args.shard
            scenes = [s for s in reader.scene_ids() if s % count == index]
            written = sum(write_graspness(reader, s) for s in tqdm(scenes, desc="graspness", unit="scene"))
            print(f"wrote {written} graspness files in {time.perf_counter() - start:.1f} s")
            return 0
        cfg = load_preset(args.preset)
        done = generate(args.out, cfg, workers=args.workers, shard=args.shard, force=args.force)
    except (ConfigError, DatasetFileError, ValueError) as exc:
        print(f"grasp-datagen: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"grasp-datagen: cannot write the dataset: {exc}", file=sys.stderr)
        return 1
    print(f"{cfg.name}: {len(done)} scenes x {cfg.views.count} views in {args.out} "
          f"({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
