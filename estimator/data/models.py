"""GraspNet's per-object model files: ``nontextured.ply`` (a mesh), ``textured.obj``, ``textured.sdf``.

What graspnetAPI's evaluation reads from ``models/XXX/``: the vertices of ``nontextured.ply`` as
the object's points (voxel-downsampled at 8 mm: the cloud of the collision and empty tests and of
the grasp-to-object assignment), and Dex-Net's ``textured.obj`` and ``textured.sdf`` (SDFGen's
100^3 grid, :mod:`estimator.sdf`) for the force-closure contacts.  GraspNet-1Billion ships all
three; :func:`write_model_files` writes them for one of our objects:

* ``textured.obj``: the mesh (vertices and triangles, no normals or texture);
* ``nontextured.ply``: the same surface as a dense binary mesh (float32 x, y, z vertices; uchar
  count + int32 triangles), the triangles split at edge midpoints until the mesh has at least
  about ``dense_vertices`` vertices, so its vertices sample the surface like a scan's;
* ``textured.sdf``: :func:`estimator.sdf.build_sdf` of the mesh as ``textured.obj`` stores it
  (what Dex-Net and SDFGen parse), in SDFGen's text format.

Files that exist are kept, except a ``nontextured.ply`` without triangles (the point cloud older
datasets hold), which is replaced by the mesh; so a resumed ``grasp-datagen`` run adds the files to
an older dataset.

Example:
    >>> write_model_files(GraspNetLayout("data/mini"), 3, mesh, dense_vertices=5000)  # doctest: +SKIP
"""

from __future__ import annotations

import io

import numpy as np
import trimesh
from numpy.typing import NDArray

from estimator.data.layout import GraspNetLayout
from estimator.io import atomic_write
from estimator.sdf import build_sdf, format_sdf

__all__ = ["dense_mesh", "mesh_ply", "ply_counts", "write_model_files"]


def mesh_ply(vertices: NDArray, faces: NDArray) -> bytes:
    """A binary little-endian PLY mesh: float32 x, y, z vertices and uchar-count int32 triangles."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.asarray(faces, dtype="<i4")
    rows = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    rows["n"] = 3
    rows["idx"] = f
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    return header.encode() + v.tobytes() + rows.tobytes()


def ply_counts(data: bytes) -> dict[str, int]:
    """Element counts of a PLY header (``{"vertex": V, "face": F}``; absent elements are missing).

    Raises:
        ValueError: no ``end_header`` line.
    """
    end = data.find(b"end_header\n")
    if end < 0:
        raise ValueError("no PLY header")
    lines = data[:end].decode("ascii", "replace").splitlines()
    return {ln.split()[1]: int(ln.split()[2]) for ln in lines if ln.startswith("element ") and len(ln.split()) == 3}


def dense_mesh(mesh: trimesh.Trimesh, dense_vertices: int) -> trimesh.Trimesh:
    """``mesh`` with triangles split at edge midpoints (same surface) until no edge is longer than
    sqrt(area / dense_vertices): about ``dense_vertices`` vertices or more."""
    max_edge = float(np.sqrt(mesh.area / max(dense_vertices, 1)))
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge, max_iter=20)
    return trimesh.Trimesh(vertices, faces, process=False)


def write_model_files(
    layout: GraspNetLayout, obj: int, mesh: trimesh.Trimesh | None, dense_vertices: int
) -> None:
    """Write the missing model files of object ``obj`` (module docstring), atomically.

    Args:
        layout: the dataset's layout.
        obj: 0-based object id (``models/XXX``).
        mesh: the object's mesh in its frame [m], written when ``textured.obj`` is missing; None:
            ``textured.obj`` exists (completing an older dataset).
        dense_vertices: vertex count (at least about) of ``nontextured.ply``.

    Raises:
        FileNotFoundError: ``mesh`` is None and ``textured.obj`` is missing.
    """
    obj_path = layout.path("model_mesh", obj=obj)
    if mesh is None and not obj_path.exists():
        raise FileNotFoundError(f"{obj_path}: missing, and no mesh to write it from")
    if not obj_path.exists():
        atomic_write(obj_path, trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False))
    ply_path = layout.path("model_points", obj=obj)
    sdf_path = layout.path("model_sdf", obj=obj)
    ply_is_mesh = ply_path.exists() and ply_counts(ply_path.read_bytes()).get("face", 0) > 0
    if ply_is_mesh and sdf_path.exists():
        return
    stored = trimesh.load(io.BytesIO(obj_path.read_bytes()), file_type="obj", process=False, force="mesh")
    if not ply_is_mesh:
        dense = dense_mesh(stored, dense_vertices)
        atomic_write(ply_path, mesh_ply(dense.vertices, dense.faces))
    if not sdf_path.exists():
        atomic_write(sdf_path, format_sdf(build_sdf(stored)))
