"""What a dataset folder is and whether its files are whole.

``manifest.yaml`` at the root records the preset (all its parameters, the seed, the format
version): a resume with another preset or seed is refused (``--force`` deletes the old dataset
files first).  A folder with dataset files but no manifest (written before manifests existed) is
adopted when its object lists, camera poses, image size and label sizes match the preset, and
refused otherwise.  ``splits.yaml`` at the root holds the preset's scene splits for ``grasp-eval``
and the reader.  Temp files of dead writers and files that are empty or do not decode are removed,
so they are generated again.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import yaml

from estimator.config import ConfigError, from_dict, load_yaml, to_dict
from estimator.data.layout import GraspNetLayout
from estimator.data.reader import GraspNetReader
from estimator.geometry import invert
from estimator.io import TEMP_SUFFIX, atomic_write, temp_writer_pid
from sim.datagen.files import file_ok
from sim.datagen.presets import DatagenConfig, scene_cameras
from sim.scenes import Scene

log = logging.getLogger(__name__)

MANIFEST_FORMAT = "crossgrasp-datagen-1"
_DATA_DIRS = ("scenes", "models", "grasp_label", "collision_label", "graspness")
_REMEDY = "use another --out, or pass --force to delete its dataset files and start over"


class DatasetMismatchError(ValueError):
    """``--out`` holds a different dataset (another preset, seed or format) or files that do not fit the preset."""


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
        if file_ok(layout.path("object_id_list", scene=s)):
            have = reader.object_ids(s).tolist()
            if have != [int(i) for i in scene.object_ids]:
                return f"scene_{s:04d} lists objects {have}, the preset places {scene.object_ids.tolist()}"
        if file_ok(layout.path("camera_poses", scene=s)):
            T_table_cams = scene_cameras(cfg, s)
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


def clear_dataset(out: Path) -> int:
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


def check_manifest(layout: GraspNetLayout, cfg: DatagenConfig) -> bool:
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


def adopt(layout: GraspNetLayout, cfg: DatagenConfig, scenes: dict[int, Scene]) -> None:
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


def write_identity(layout: GraspNetLayout, cfg: DatagenConfig) -> None:
    """Write ``manifest.yaml`` and ``splits.yaml`` unless they already hold exactly this."""
    manifest = "# grasp-datagen: the preset this dataset was generated with; resuming needs the same one\n" + \
        yaml.safe_dump(manifest_document(cfg), sort_keys=False)
    splits = "# scene splits of this dataset, inclusive [first, last] scene ids (read by grasp-eval)\n" + \
        yaml.safe_dump({"splits": {k: list(v) for k, v in cfg.splits.items()}}, sort_keys=False,
                       default_flow_style=None)
    for path, text in ((layout.manifest_path, manifest), (layout.splits_path, splits)):
        if not (path.is_file() and path.read_bytes() == text.encode()):
            atomic_write(path, text)


def remove_invalid(layout: GraspNetLayout, scene_ids: Sequence[int], objects: Sequence[int]) -> list[Path]:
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
    bad = [p for p in files if p.is_file() and temp_writer_pid(p) is None and not file_ok(p)]
    for p in bad:
        log.warning("regenerating %s: empty or unreadable", p)
        p.unlink()
    return bad


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_partial(out: Path) -> int:
    """Delete temp files that killed runs left behind (not those of live writers, e.g. other
    shards); returns how many."""
    removed = 0
    for p in out.rglob(f".*{TEMP_SUFFIX}") if out.exists() else []:
        pid = temp_writer_pid(p)
        if pid is None or not _alive(pid):
            p.unlink(missing_ok=True)
            removed += 1
    return removed
