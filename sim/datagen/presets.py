"""Dataset presets (``configs/data/{mini,cpu,full}.yaml``): image, camera views, label resolution, scenes, splits.

Example:
    >>> from sim.datagen.presets import load_preset
    >>> load_preset("mini").camera.size
    (320, 180)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from estimator.config import check, from_dict, load_yaml, resolve_path
from estimator.data.layout import split_scenes
from estimator.gripper import GRIPPER_DIR, gripper_path
from sim.noise import DepthNoiseConfig
from sim.render import look_at
from sim.scenes import SceneConfig

PRESET_DIR = Path(__file__).resolve().parents[2] / "configs" / "data"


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
        gripper: the gripper whose box model the labels' self- and scene-collision tests use and
            whose opening bounds their widths: a name in ``configs/gripper/`` or a YAML path
            (in a preset file, relative to the preset's folder).
            ``graspnet_eval`` is GraspNet-1Billion's (its labels and evaluator); ``ag95`` is the
            robot's, with its longer fingers, thicker palm and approach corridor, so the labels
            (and the graspness learned from them) keep only grasps that gripper can make.
    """

    grasp_points: int = 256
    view_stride: int = 1
    width_margin_m: float = 0.005
    model_points: int = 20000
    chunk_grasps: int = 200_000
    gripper: str = "graspnet_eval"

    def __post_init__(self) -> None:
        check(self.grasp_points > 0, "grasp_points", f"must be > 0, got {self.grasp_points}")
        check(1 <= self.view_stride <= 300, "view_stride", f"must be in 1..300, got {self.view_stride}")
        check(0 <= self.width_margin_m < 0.02, "width_margin_m", f"must be in [0, 0.02), got {self.width_margin_m}")
        check(self.model_points >= 100, "model_points", f"must be >= 100, got {self.model_points}")
        check(self.chunk_grasps > 0, "chunk_grasps", "must be > 0")
        check(gripper_path(self.gripper).is_file(), "gripper",
              f"no gripper model {self.gripper!r} ({gripper_path(self.gripper)} does not exist)")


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
        physics_scenes: settle every scene with physics, VGN's way (``sim.physics``: "pile" drops the
            objects into a box, "packed" places them upright; ``scene.layout`` picks), instead of
            the analytic generator (``sim.scenes``).  Slower (seconds per scene, plus a one-off
            convex decomposition of each non-convex object), and the scenes differ.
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
    physics_scenes: bool = False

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
    data = load_yaml(path) or {}
    labels = data.get("labels") if isinstance(data, dict) else None
    if isinstance(labels, dict) and isinstance(labels.get("gripper"), str):
        named = gripper_path(labels["gripper"])
        if named.parent != GRIPPER_DIR:  # a path, not a name: relative to the preset like every config path
            labels["gripper"] = str(resolve_path(named, path.parent))
    return from_dict(DatagenConfig, data, source=str(path))


def scene_cameras(cfg: DatagenConfig, scene_id: int) -> NDArray[np.float64]:
    """(views, 4, 4) T_table_camera of a scene's views (seeded per scene)."""
    return camera_views(cfg.views, cfg.rng(scene_id, 0xCA))
