"""Collision models of the library objects: convex parts by CoACD, or one hull for a convex mesh.

MuJoCo collides a mesh geom as its convex hull, so a concave object (a mug, an L) needs several
convex geoms.  :func:`convex_parts` returns them, in the object frame [m]:

* a mesh whose volume is at least ``convex_volume_ratio`` of its hull's is convex enough: its
  hull is the one part (boxes, cylinders, spheres: no CoACD run);
* otherwise CoACD (``coacd.run_coacd``) splits the simplified mesh, first decimated to
  ``max_input_faces``.  The parts are cached on disk as ``<cache_dir>/<name>_<hash>.npz``, where
  the hash covers the input mesh and every CoACD setting, so a changed mesh or setting never
  reuses a stale file; the file is written to a temporary name and renamed (atomic), so parallel
  workers never read a half-written cache.

NOTE: ``coacd`` must be imported after ``open3d``: in the other order ``import open3d`` fails with
``ImportError: std::bad_cast`` (coacd 1.0.14, open3d 0.20, measured).  ``sim.objects`` imports
open3d at module level, and coacd is imported only inside :func:`_run_coacd`.
"""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import asdict
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from estimator.io import atomic_write
from sim.objects import ObjectModel
from sim.physics.config import DecompositionConfig

__all__ = ["CACHE_VERSION", "convex_parts", "is_nearly_convex"]

log = logging.getLogger(__name__)

#: Bump when the decomposition changes in a way the settings hash does not see.
CACHE_VERSION = 1


def is_nearly_convex(mesh: trimesh.Trimesh, volume_ratio: float) -> bool:
    """True if ``mesh`` fills at least ``volume_ratio`` of its convex hull."""
    return float(mesh.volume) >= volume_ratio * float(mesh.convex_hull.volume)


def _decimated(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    if len(mesh.faces) <= max_faces:
        return mesh
    legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    legacy = legacy.simplify_quadric_decimation(max_faces)
    return trimesh.Trimesh(np.asarray(legacy.vertices), np.asarray(legacy.triangles), process=True)


def _cache_key(mesh: trimesh.Trimesh, config: DecompositionConfig) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    settings = {k: v for k, v in asdict(config).items() if k not in ("cache_dir", "max_hull_vertices")}
    h.update(repr((CACHE_VERSION, sorted(settings.items()))).encode())
    return h.hexdigest()[:16]


def _run_coacd(mesh: trimesh.Trimesh, config: DecompositionConfig) -> list[NDArray[np.float64]]:
    import coacd  # after open3d (module docstring)

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=config.threshold,
                            max_convex_hull=config.max_parts, resolution=config.resolution,
                            mcts_iterations=config.mcts_iterations,
                            preprocess_resolution=config.preprocess_resolution, seed=0)
    return [np.asarray(v, dtype=np.float64) for v, _ in parts]


def _write_atomic(path: Path, parts: list[NDArray[np.float64]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez(buffer, **{f"part_{k:03d}": v for k, v in enumerate(parts)})
    atomic_write(path, buffer.getvalue())


def _read(path: Path) -> list[NDArray[np.float64]]:
    with np.load(path) as z:
        return [z[k] for k in sorted(z.files)]


def convex_parts(model: ObjectModel, config: DecompositionConfig) -> list[NDArray[np.float64]]:
    """Vertex arrays (each (V, 3), object frame [m]) of ``model``'s convex collision parts (module docstring).

    Parts with fewer than 4 vertices or (nearly) no volume are dropped; if nothing is left, the
    hull of the whole mesh is used.
    """
    mesh = model.simplified
    if is_nearly_convex(mesh, config.convex_volume_ratio):
        return [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]
    source = _decimated(mesh, config.max_input_faces)
    path = config.cache_path / f"{model.name}_{_cache_key(source, config)}.npz"
    if path.is_file():
        parts = _read(path)
    else:
        log.info("object %s: CoACD convex decomposition of %d faces (cached in %s)", model.name,
                 len(source.faces), path.parent)
        parts = _run_coacd(source, config)
        _write_atomic(path, parts)
    kept = [p for p in parts if len(p) >= 4 and _hull_volume(p) > 1e-9]
    return kept or [np.asarray(mesh.convex_hull.vertices, dtype=np.float64)]


def _hull_volume(points: NDArray[np.float64]) -> float:
    try:
        return float(trimesh.convex.convex_hull(points).volume)
    except Exception:  # qhull refuses flat or degenerate point sets
        return 0.0
