"""Generation of a dataset (or of one shard of it): the object phase, then the scene phase.

Resumable and shardable: every file is written to ``.NAME.PID.part``, fsync'ed and renamed
(``estimator.io.atomic_write``); existing files are kept, so a killed run restarts where it stopped
(:mod:`sim.datagen.integrity` removes the temp files of dead writers and the files that are empty or
do not decode, and refuses a folder that holds another dataset).  Object labels are computed once
(the first shard that needs one writes it; labels are deterministic, so two shards racing on one
object write identical files).  Randomness is seeded per scene and per view from the preset seed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from estimator.data.layout import GraspNetLayout
from estimator.data.models import write_model_files
from estimator.data.reader import GraspNetReader
from estimator.geometry import invert
from estimator.gripper import GripperConfig, load_gripper
from sim.datagen.files import annotation_xml, read_npz, write_meta, write_npy, write_npz, write_png, write_text
from sim.datagen.graspness import write_graspness
from sim.datagen.integrity import adopt, check_manifest, clear_dataset, remove_invalid, remove_partial, write_identity
from sim.datagen.labels import compute_object_label, compute_scene_collision
from sim.datagen.presets import DatagenConfig, scene_cameras
from sim.objects import ObjectLibrary, load_object_split
from sim.render import PinholeCamera
from sim.scenes import Scene, generate_scene
from sim.world import World

log = logging.getLogger(__name__)

_LIBRARIES: dict[int, ObjectLibrary] = {}


def _library(max_faces: int) -> ObjectLibrary:
    """One object library per process and mesh budget (meshes are processed lazily, cached in it)."""
    if max_faces not in _LIBRARIES:
        _LIBRARIES[max_faces] = ObjectLibrary(max_faces=max_faces)
    return _LIBRARIES[max_faces]


def _gripper(cfg: DatagenConfig) -> GripperConfig:
    """The label gripper (``cfg.labels.gripper``)."""
    return load_gripper(cfg.labels.gripper)


def make_scenes(cfg: DatagenConfig, scene_ids: Iterable[int]) -> dict[int, Scene]:
    """The (deterministic) scene of each id (``cfg.physics_scenes``: settled with physics)."""
    library = _library(cfg.mesh_faces)
    split = load_object_split()
    scenes = {}
    for s in scene_ids:
        scene_cfg = replace(cfg.scene, object_split=cfg.object_pool(s))
        if cfg.physics_scenes:
            from sim.physics import generate_physics_scene  # MuJoCo only when asked for

            scenes[s] = generate_physics_scene(library, scene_cfg, cfg.scene_seed(s), split=split)
        else:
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
        label = compute_object_label(mesh, obj, cfg.labels, _gripper(cfg), cfg.collision_point_spacing_m,
                                     cfg.rng(obj, 0x1AB))
        write_npz(label_path, **label)
    return obj


def _render_views(out: Path, cfg: DatagenConfig, scene_id: int, scene: Scene) -> None:
    layout = GraspNetLayout(out)
    T_table_cams = scene_cameras(cfg, scene_id)
    T_table_cam0 = T_table_cams[0]
    K = cfg.camera.K
    width, height = cfg.camera.size
    ids = [int(i) for i in scene.object_ids]
    per_scene = {  # written once: the manifest guarantees that existing ones are this preset's
        "object_id_list": lambda p: write_text(p, "".join(f"{i}\n" for i in ids)),
        "camK": lambda p: write_npy(p, K),
        "camera_poses": lambda p: write_npy(p, invert(T_table_cam0) @ T_table_cams),
        "cam0_wrt_table": lambda p: write_npy(p, T_table_cam0),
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
        write_png(layout.path("rgb", scene=scene_id, ann=ann), cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
        write_png(layout.path("depth", scene=scene_id, ann=ann), frame.depth_mm)
        # only pixels with a depth return are labelled (sim.datagen docstring)
        label = np.where(frame.depth_mm > 0, frame.graspnet_label(), 0).astype(np.uint8)
        write_png(layout.path("label", scene=scene_id, ann=ann), label)
        write_meta(layout.path("meta", scene=scene_id, ann=ann), ids, T_cam_objects, K)
        write_text(layout.path("annotation", scene=scene_id, ann=ann), annotation_xml(ids, T_cam_objects))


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
        labels = [read_npz(layout.path("grasp_label", obj=o)) for o in ids]
        library = _library(cfg.mesh_faces)
        coll = compute_scene_collision([library.get(o).simplified for o in ids], ids, scene.poses, labels,
                                       _gripper(cfg), cfg.collision_point_spacing_m, cfg.labels.chunk_grasps)
        write_npz(coll_path, **{f"arr_{i}": c for i, c in enumerate(coll)})
    write_graspness(reader, scene_id)
    return scene_id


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
        log.info("--force: deleted %d dataset files under %s", clear_dataset(out), out)
    layout = GraspNetLayout(out)
    known = check_manifest(layout, cfg)
    removed = remove_partial(out)
    if removed:
        log.info("removed %d partial files of an interrupted run", removed)
    scene_ids = [s for s in range(cfg.num_scenes) if s % count == index]
    scenes = make_scenes(cfg, scene_ids)
    if not known:
        adopt(layout, cfg, scenes)
    write_identity(layout, cfg)
    objects = sorted({int(o) for s in scenes.values() for o in s.object_ids})
    remove_invalid(layout, scene_ids, objects)
    _run([(out, cfg, o) for o in objects], _object_job, workers, "objects")
    _run([(out, cfg, s, scenes[s]) for s in scene_ids], _scene_job, workers, "scenes")
    return scene_ids
