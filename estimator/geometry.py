"""Rigid transforms, the GraspNet approach views and the view+angle -> rotation convention.

Conventions (see DESIGN.md): ``T_a_b`` is a (4, 4) float64 homogeneous matrix mapping
points in frame ``b`` to frame ``a`` (``p_a = T_a_b @ p_b``); SI units; the gripper frame
has x = approach, y = closing direction, z = finger height.  Quaternions are ``(x, y, z, w)``
(scalar last, as scipy) unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from estimator.config import check

__all__ = [
    "GOLDEN_PHI",
    "NUM_VIEWS",
    "PinholeCamera",
    "generate_views",
    "invert",
    "look_at",
    "make_transform",
    "matrix_from_quat_xyzw",
    "quat_xyzw_from_matrix",
    "rotation_angle",
    "transform_points",
    "viewpoint_to_rotation",
    "rot_x",
    "rot_y",
    "rot_z",
]

NUM_VIEWS = 300
GOLDEN_PHI = (np.sqrt(5.0) - 1.0) / 2.0


def make_transform(R: ArrayLike | None = None, t: ArrayLike | None = None) -> NDArray[np.float64]:
    """(4, 4) transform from rotation (3, 3) and translation (3,) [m]; batches (..., 3, 3) too."""
    R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
    t = np.zeros(R.shape[:-2] + (3,)) if t is None else np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of rigid transform(s) (..., 4, 4), exact for orthonormal rotations."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply T (4, 4) to points (N, 3) -> (N, 3)."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_angle(R1: ArrayLike, R2: ArrayLike) -> NDArray[np.float64]:
    """Geodesic angle [rad] between rotations (..., 3, 3): acos((tr(R1 R2^T) - 1) / 2)."""
    R1 = np.asarray(R1, dtype=np.float64)
    R2 = np.asarray(R2, dtype=np.float64)
    tr = np.einsum("...ij,...ij->...", R1, R2)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def quat_xyzw_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation (..., 3, 3) -> unit quaternion (..., 4) in (x, y, z, w) order."""
    return Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()


def matrix_from_quat_xyzw(q: ArrayLike) -> NDArray[np.float64]:
    """Quaternion (..., 4) in (x, y, z, w) order -> rotation (..., 3, 3)."""
    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def rot_x(angle_rad: float) -> NDArray[np.float64]:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> NDArray[np.float64]:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> NDArray[np.float64]:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> NDArray[np.float64]:
    """(4, 4) ``T_world_camera`` of an OpenCV camera at ``eye`` looking at ``target``.

    Camera z points at the target, x is ``z cross up`` (right in the image), y = z cross x (down).
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up; pass another up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def generate_views(n: int = NUM_VIEWS, phi: float = GOLDEN_PHI, radius: float = 1.0) -> NDArray[np.float64]:
    """The GraspNet Fibonacci-lattice views (n, 3) on a sphere of ``radius``.

    z_i = (2i + 1)/n - 1, x_i = sqrt(1 - z_i^2) cos(2 pi i phi), y_i = sqrt(1 - z_i^2) sin(2 pi i phi).
    The approach vector of view i is ``-views[i]``.
    """
    i = np.arange(n, dtype=np.float64)
    z = (2.0 * i + 1.0) / n - 1.0
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    x = rho * np.cos(2.0 * np.pi * i * phi)
    y = rho * np.sin(2.0 * np.pi * i * phi)
    return radius * np.stack([x, y, z], axis=1)


def viewpoint_to_rotation(approach: ArrayLike, angle_rad: ArrayLike) -> NDArray[np.float64]:
    """GraspNet's ``batch_viewpoint_params_to_matrix``: approach (N, 3), in-plane angle (N,) -> (N, 3, 3).

    x = approach / |approach|; y = normalize([-a_y, a_x, 0]) (or [0, 1, 0] when that is zero);
    z = x cross y; R = [x | y | z] @ Rx(angle).  Columns are the gripper axes in the parent frame.
    """
    a = np.atleast_2d(np.asarray(approach, dtype=np.float64))
    ang = np.broadcast_to(np.asarray(angle_rad, dtype=np.float64), a.shape[:1])
    x = a / np.linalg.norm(a, axis=1, keepdims=True)
    y = np.stack([-x[:, 1], x[:, 0], np.zeros(len(x))], axis=1)
    ny = np.linalg.norm(y, axis=1)
    degenerate = ny < 1e-12
    y[degenerate] = (0.0, 1.0, 0.0)
    ny[degenerate] = 1.0
    y = y / ny[:, None]
    z = np.cross(x, y)
    R1 = np.stack([x, y, z], axis=2)
    c, s = np.cos(ang), np.sin(ang)
    R2 = np.zeros((len(a), 3, 3))
    R2[:, 0, 0] = 1.0
    R2[:, 1, 1] = c
    R2[:, 1, 2] = -s
    R2[:, 2, 1] = s
    R2[:, 2, 2] = c
    return R1 @ R2


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera: image size [px] and intrinsics [px], OpenCV convention.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        cx, cy: principal point [px] (pixel centres at integer coordinates).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        check(self.width > 0 and self.height > 0, "width",
              f"image size must be positive, got {self.width}x{self.height}")
        check(self.fx > 0 and self.fy > 0, "fx", f"focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")
        check(np.isfinite([self.fx, self.fy, self.cx, self.cy]).all(), "fx", "intrinsics must be finite")
        check(0 <= self.cx < self.width and 0 <= self.cy < self.height, "cx",
              f"principal point ({self.cx}, {self.cy}) is outside the {self.width}x{self.height} image")

    @classmethod
    def d435_1280x720(cls) -> PinholeCamera:
        """The D435 colour stream at 1280x720 (GraspNet-1Billion's RealSense intrinsics)."""
        return cls(1280, 720, 927.17, 927.37, 651.32, 349.62)

    @classmethod
    def d435_640x480(cls) -> PinholeCamera:
        """The D435 colour stream at 640x480: the centre 960x720 crop of 1280x720, scaled by 2/3."""
        hd = cls.d435_1280x720()
        s = 2.0 / 3.0
        return cls(640, 480, hd.fx * s, hd.fy * s, (hd.cx - 160.0) * s, hd.cy * s)

    @classmethod
    def from_matrix(cls, K: ArrayLike, width: int, height: int) -> PinholeCamera:
        """From a (3, 3) intrinsic matrix and the image size."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"intrinsic matrix must be (3, 3), got {K.shape}")
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ray_directions(self) -> NDArray[np.float32]:
        """(H, W, 3) per-pixel ray directions in the camera frame with z = 1 (read-only, cached)."""
        return _ray_directions(self)


@lru_cache(maxsize=8)
def _ray_directions(camera: PinholeCamera) -> NDArray[np.float32]:
    u = (np.arange(camera.width, dtype=np.float64) - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float64) - camera.cy) / camera.fy
    d = np.empty((camera.height, camera.width, 3), dtype=np.float32)
    d[..., 0] = u[None, :]
    d[..., 1] = v[:, None]
    d[..., 2] = 1.0
    d.setflags(write=False)
    return d
