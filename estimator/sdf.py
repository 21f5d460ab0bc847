"""Signed distance fields on SDFGen's grid, in SDFGen's text format (GraspNet's ``textured.sdf``).

Grid (SDFGen as GraspNet-1Billion ran it for Dex-Net, ``SDFGen textured.obj 100 5``): a cube of
``dim``^3 nodes with spacing dx = (longest extent of the vertices' bounding box) / (dim - 2 padding)
and origin = (box centre) - dim dx / 2, computed in float32 as SDFGen does, so the box keeps
``padding`` cells to the grid faces along its longest axis.  Node (i, j, k) is at origin + dx (i, j, k)
in the mesh frame [m]; its value is the signed distance to the mesh [m], negative inside.

Values: exact point-to-triangle distances at every node within ``band_cells`` cells of a
triangle's bounding box (all that the contact search reads: its on-surface band is 0.71 cells and
its normal stencil reaches 2.5 cells), and beyond that the distance to the nearest band node plus
that node's distance (an upper bound; SDFGen also approximates there, by fast sweeping).  A node is
inside when most of three ray-parity tests say so (a watertight mesh: its interior; where parts
of a self-intersecting mesh overlap the parity is even, so those nodes count as outside, as with
SDFGen's parity along x).

File (:func:`format_sdf`, :func:`read_sdf`): ``ni nj nk``, ``ox oy oz``, ``dx``, then one value per
line with i fastest, then j, then k; every number with 6 significant digits (the C++ stream
default SDFGen writes with).  Dex-Net's ``SdfFile`` reads exactly this.

Example:
    >>> sdf = build_sdf(trimesh.creation.box((0.1, 0.05, 0.02)))           # doctest: +SKIP
    >>> Path("models/000/textured.sdf").write_text(format_sdf(sdf))       # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = ["SDFGEN_DIM", "SDFGEN_PADDING", "SignedDistanceField", "build_sdf", "format_sdf", "parse_sdf",
           "read_sdf"]

SDFGEN_DIM = 100
SDFGEN_PADDING = 5
# Three generic ray directions for the inside test (none along a grid axis or a box edge).
_PARITY_DIRECTIONS = np.array([[1.0, 0.0123, 0.0071], [-0.0089, 1.0, 0.0153], [0.0137, -0.0061, 1.0]])
# Corner order of Dex-Net's trilinear interpolation (Sdf3D.points_buf_ rows): offsets in (x, y, z).
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]])


@dataclass(frozen=True, eq=False)
class SignedDistanceField:
    """A signed distance field on a regular grid (module docstring).

    Attributes:
        data: (ni, nj, nk) signed distances [m], negative inside; ``data[i, j, k]`` at node (i, j, k).
        origin: (3,) position of node (0, 0, 0) in the mesh frame [m].
        resolution: grid spacing dx [m].
    """

    data: NDArray[np.float64]
    origin: NDArray[np.float64]
    resolution: float

    def __post_init__(self) -> None:
        if self.data.ndim != 3 or min(self.data.shape) < 2:
            raise ValueError(f"data must be (ni, nj, nk) with every size >= 2, got {self.data.shape}")
        if self.origin.shape != (3,):
            raise ValueError(f"origin must be (3,), got {self.origin.shape}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be a finite value > 0, got {self.resolution}")
        if not (np.isfinite(self.data).all() and np.isfinite(self.origin).all()):
            raise ValueError("data and origin must be finite")

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.data.shape  # type: ignore[return-value]

    @property
    def surface_threshold(self) -> float:
        """Dex-Net's on-surface band: |value| < dx sqrt(2) / 2 [m]."""
        return self.resolution * np.sqrt(2) / 2

    def to_grid(self, points: ArrayLike) -> NDArray[np.float64]:
        """Mesh-frame points (M, 3) [m] -> grid coordinates (M, 3) [cells]."""
        inv = 1.0 / self.resolution
        return np.asarray(points, dtype=np.float64) * inv + (-inv * self.origin)

    def to_world(self, coords: ArrayLike) -> NDArray[np.float64]:
        """Grid coordinates (M, 3) [cells] -> mesh-frame points (M, 3) [m]."""
        return self.resolution * np.asarray(coords, dtype=np.float64) + self.origin

    def interpolate(self, coords: ArrayLike) -> NDArray[np.float64]:
        """Signed distance [m] at grid coordinates (..., 3), with Dex-Net's rules.

        Inside the grid: trilinear interpolation of the coordinates clamped to [0, n - 1], a corner
        past the last node counting as 0 (it has weight 0 there).  Outside (any coordinate < 0 or
        >= n): the distance to the nearest near-surface node plus that node's value; Dex-Net takes
        the nearest of 1000 near-surface nodes drawn at random when the field is loaded, this takes
        all of them (deterministic; at most Dex-Net's value, and like it far above the on-surface band).
        """
        c = np.asarray(coords, dtype=np.float64)
        flat = c.reshape(-1, 3)
        dims = np.asarray(self.shape)
        out = np.empty(len(flat))
        outside = (flat < 0).any(axis=1) | (flat >= dims).any(axis=1)
        if (~outside).any():
            out[~outside] = self._trilinear(flat[~outside], dims)
        if outside.any():
            nodes, tree = self._surface_nodes()
            dist, idx = tree.query(flat[outside])
            out[outside] = dist * self.resolution + self.data[tuple(nodes[idx].T)]
        return out.reshape(c.shape[:-1])

    def _trilinear(self, coords: NDArray[np.float64], dims: NDArray[np.int64]) -> NDArray[np.float64]:
        snapped = np.clip(coords, 0, dims - 1)
        base = np.floor(snapped).astype(np.int64)
        total = np.zeros(len(coords))
        for offset in _CORNERS:
            p = base + offset
            inside = (p < dims).all(axis=1)
            value = np.zeros(len(coords))
            value[inside] = self.data[tuple(p[inside].T)]
            one = 1.0 - np.abs(p - snapped)
            total = total + (one[:, 0] * one[:, 1]) * one[:, 2] * value
        return total

    def _surface_nodes(self) -> tuple[NDArray[np.int64], cKDTree]:
        """Nodes with |value| < surface_threshold and a KD-tree of them (built once)."""
        cached = self.__dict__.get("_surface")
        if cached is None:
            nodes = np.argwhere(np.abs(self.data) < self.surface_threshold)
            if len(nodes) == 0:
                raise ValueError("the field has no node near a surface")
            cached = (nodes, cKDTree(nodes))
            object.__setattr__(self, "_surface", cached)
        return cached


def _grid_frame(vertices: NDArray, dim: int, padding: int) -> tuple[np.float32, NDArray[np.float32]]:
    """SDFGen's spacing and origin (float32 arithmetic, as its Vec3f)."""
    v = np.asarray(vertices, dtype=np.float32)
    lo, hi = v.min(axis=0), v.max(axis=0)
    dx = np.float32(np.max(hi - lo) / np.float32(dim - 2 * padding))
    centre = lo + (hi - lo) / np.float32(2)
    origin = centre - np.float32(np.float32(dim) * dx) / np.float32(2)
    return dx, origin.astype(np.float32)


def build_sdf(
    mesh: trimesh.Trimesh, dim: int = SDFGEN_DIM, padding: int = SDFGEN_PADDING, band_cells: int = 3
) -> SignedDistanceField:
    """The SDFGen-like signed distance field of ``mesh`` (module docstring); values are float32.

    Raises:
        ValueError: an empty or flat mesh, or padding that leaves no cells for the object.
    """
    import open3d as o3d  # heavy; only building needs it

    if dim < 4 or not 1 <= padding < dim // 2:
        raise ValueError(f"need dim >= 4 and 1 <= padding < dim / 2, got dim {dim}, padding {padding}")
    vertices = np.asarray(mesh.vertices, dtype=np.float32)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or np.ptp(vertices, axis=0).max() <= 0:
        raise ValueError("the mesh has no faces or no extent")
    dx, origin = _grid_frame(vertices, dim, padding)
    shape = (dim, dim, dim)
    # exact band: nodes within band_cells of each triangle's bounding box (SDFGen's exact band, wider)
    tri = vertices[faces]
    lo = np.floor((tri.min(axis=1) - origin) / dx).astype(np.int64) - band_cells
    hi = np.ceil((tri.max(axis=1) - origin) / dx).astype(np.int64) + band_cells + 1
    lo, hi = np.clip(lo, 0, dim), np.clip(hi, 0, dim)
    band = np.zeros(shape, dtype=bool)
    for (i0, j0, k0), (i1, j1, k1) in zip(lo, hi):
        band[i0:i1, j0:j1, k0:k1] = True
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces.astype(np.uint32)))
    axis = np.arange(dim, dtype=np.float32) * dx
    nodes = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1) + origin  # float32 as SDFGen
    magnitude = np.zeros(shape, dtype=np.float32)
    magnitude[band] = scene.compute_distance(o3d.core.Tensor(nodes[band])).numpy()
    # beyond the band: distance to the nearest band node, plus that node's distance
    far = ~band
    if far.any():
        gap, nearest = ndimage.distance_transform_edt(far, return_indices=True)
        magnitude[far] = (gap[far] * dx + magnitude[tuple(n[far] for n in nearest)]).astype(np.float32)
    inside = _inside(scene, nodes, band)
    return SignedDistanceField(np.where(inside, -magnitude, magnitude).astype(np.float64),
                               origin.astype(np.float64), float(dx))


def _inside(scene, nodes: NDArray[np.float32], band: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Majority of three ray-parity tests, at band nodes and at one node per connected far region
    (a far region holds no surface, so it is all inside or all outside)."""
    import open3d as o3d

    def vote(points: NDArray[np.float32]) -> NDArray[np.bool_]:
        odd = np.zeros(len(points), dtype=np.int64)
        for d in _PARITY_DIRECTIONS:
            unit = np.broadcast_to((d / np.linalg.norm(d)).astype(np.float32), points.shape)
            rays = o3d.core.Tensor(np.ascontiguousarray(np.concatenate([points, unit], axis=1)))
            odd += scene.count_intersections(rays).numpy().astype(np.int64) % 2
        return odd >= 2

    inside = np.zeros(band.shape, dtype=bool)
    inside[band] = vote(nodes[band])
    labels, count = ndimage.label(~band)
    if count:
        _, first = np.unique(labels.ravel(), return_index=True)  # first node of each label (0 = band)
        flat_nodes = nodes.reshape(-1, 3)
        region_inside = np.concatenate([[False], vote(flat_nodes[first[1:]])])
        far = labels > 0
        inside[far] = region_inside[labels[far]]
    return inside


def format_sdf(sdf: SignedDistanceField) -> str:
    """SDFGen's text for ``sdf`` (module docstring)."""
    ni, nj, nk = sdf.shape
    header = f"{ni} {nj} {nk}\n" + " ".join(f"{v:g}" for v in sdf.origin) + f"\n{sdf.resolution:g}\n"
    values = np.asarray(sdf.data, dtype=np.float32).transpose(2, 1, 0).ravel().astype(np.float64).tolist()
    return header + ("%g\n" * len(values)) % tuple(values)


def parse_sdf(text: str) -> SignedDistanceField:
    """Read SDFGen's text (module docstring).

    Raises:
        ValueError: a malformed header, a value count that does not match it, or non-finite numbers.
    """
    lines = text.split("\n", 3)
    if len(lines) < 4:
        raise ValueError("an SDF file needs 3 header lines and values")
    try:
        dims = [int(v) for v in lines[0].split()]
        origin = np.array([float(v) for v in lines[1].split()])
        resolution = float(lines[2])
    except ValueError as exc:
        raise ValueError(f"malformed SDF header: {exc}") from None
    if len(dims) != 3 or min(dims) < 2 or origin.shape != (3,):
        raise ValueError(f"SDF header must give 3 sizes >= 2 and a 3D origin, got {lines[0]!r} / {lines[1]!r}")
    values = np.fromstring(lines[3], dtype=np.float64, sep=" ")  # stops at the first bad token: count checked
    if values.size != np.prod(dims):
        raise ValueError(f"{values.size} values for a {dims[0]}x{dims[1]}x{dims[2]} grid")
    data = values.reshape(dims[2], dims[1], dims[0]).transpose(2, 1, 0)
    return SignedDistanceField(np.ascontiguousarray(data), origin, resolution)


def read_sdf(path: str | Path) -> SignedDistanceField:
    """Read an SDFGen ``.sdf`` file (:func:`parse_sdf`).

    Raises:
        OSError: the file cannot be read.
        ValueError: its content is malformed (:func:`parse_sdf`).
    """
    return parse_sdf(Path(path).read_text())
