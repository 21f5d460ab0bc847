"""GraspSet: a batch of parallel-jaw grasps and its GraspNet-1Billion (N, 17) row layout.

Row layout (graspnetAPI): ``[score, width, height, depth, R (9, row-major), t (3), object_id]``.
Grasps live in the frame their producer states (the estimator: the reference camera frame).
The gripper frame has x = approach, y = closing direction, z = finger height; ``t`` is the
grasp centre [m], ``width`` the opening [m], ``depth`` how far the fingers reach past ``t``
along x [m], ``height`` the finger height along z [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["GRASPNET_ROW", "GraspSet"]

GRASPNET_ROW = 17


@dataclass(frozen=True)
class GraspSet:
    """N grasps as parallel arrays (float64 unless noted).

    Attributes:
        score: (N,) higher is better.
        width: (N,) opening [m].
        height: (N,) finger height [m].
        depth: (N,) finger depth past the centre [m].
        rotation: (N, 3, 3) gripper axes as columns, in the set's frame.
        translation: (N, 3) grasp centre [m].
        object_id: (N,) int64, -1 when unknown.
    """

    score: NDArray[np.float64]
    width: NDArray[np.float64]
    height: NDArray[np.float64]
    depth: NDArray[np.float64]
    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    object_id: NDArray[np.int64]

    def __post_init__(self) -> None:
        n = len(self.score)
        shapes = {
            "score": (n,), "width": (n,), "height": (n,), "depth": (n,),
            "rotation": (n, 3, 3), "translation": (n, 3), "object_id": (n,),
        }
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value.shape != shape:
                raise ValueError(f"GraspSet.{name} has shape {value.shape}, expected {shape}")

    @classmethod
    def create(
        cls,
        *,
        score: ArrayLike,
        width: ArrayLike,
        rotation: ArrayLike,
        translation: ArrayLike,
        depth: ArrayLike = 0.02,
        height: ArrayLike = 0.02,
        object_id: ArrayLike = -1,
    ) -> GraspSet:
        """Build from array-likes; scalars broadcast to N."""
        score = np.atleast_1d(np.asarray(score, dtype=np.float64))
        n = len(score)

        def vec(v: ArrayLike) -> NDArray[np.float64]:
            return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()

        return cls(
            score=score,
            width=vec(width),
            height=vec(height),
            depth=vec(depth),
            rotation=np.asarray(rotation, dtype=np.float64).reshape(n, 3, 3),
            translation=np.asarray(translation, dtype=np.float64).reshape(n, 3),
            object_id=np.broadcast_to(np.asarray(object_id, dtype=np.int64), (n,)).copy(),
        )

    @classmethod
    def empty(cls) -> GraspSet:
        return cls.create(score=np.zeros(0), width=0.0, rotation=np.zeros((0, 3, 3)), translation=np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.score)

    @property
    def approach(self) -> NDArray[np.float64]:
        """(N, 3) approach directions (gripper x axes)."""
        return self.rotation[:, :, 0]

    # -- GraspNet-1Billion layout -------------------------------------------------
    @classmethod
    def from_array(cls, rows: ArrayLike) -> GraspSet:
        """Import an (N, 17) GraspNet array (exact; object_id rounded to int)."""
        a = np.asarray(rows, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != GRASPNET_ROW:
            raise ValueError(f"GraspNet grasp array must have shape (N, 17), got {a.shape}")
        return cls(
            score=a[:, 0].copy(),
            width=a[:, 1].copy(),
            height=a[:, 2].copy(),
            depth=a[:, 3].copy(),
            rotation=a[:, 4:13].reshape(-1, 3, 3).copy(),
            translation=a[:, 13:16].copy(),
            object_id=np.rint(a[:, 16]).astype(np.int64),
        )

    def to_array(self, dtype: type = np.float32) -> NDArray:
        """Export the (N, 17) GraspNet array (float32 by default, as graspnetAPI dumps)."""
        out = np.empty((len(self), GRASPNET_ROW), dtype=np.float64)
        out[:, 0] = self.score
        out[:, 1] = self.width
        out[:, 2] = self.height
        out[:, 3] = self.depth
        out[:, 4:13] = self.rotation.reshape(-1, 9)
        out[:, 13:16] = self.translation
        out[:, 16] = self.object_id
        return out.astype(dtype)

    # -- selection ----------------------------------------------------------------
    def __getitem__(self, index: ArrayLike | slice) -> GraspSet:
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        return GraspSet(
            score=self.score[index],
            width=self.width[index],
            height=self.height[index],
            depth=self.depth[index],
            rotation=self.rotation[index],
            translation=self.translation[index],
            object_id=self.object_id[index],
        )

    @staticmethod
    def concatenate(sets: list[GraspSet]) -> GraspSet:
        if not sets:
            return GraspSet.empty()
        return GraspSet(*(np.concatenate([getattr(s, f) for s in sets]) for f in
                          ("score", "width", "height", "depth", "rotation", "translation", "object_id")))

    def sorted(self) -> GraspSet:
        """Sorted by descending score (stable)."""
        return self[np.argsort(-self.score, kind="stable")]

    def top_k(self, k: int) -> GraspSet:
        """The k best grasps by score (fewer if the set is smaller)."""
        return self.sorted()[: max(int(k), 0)]

    def transformed(self, T_new_old: ArrayLike) -> GraspSet:
        """The same grasps expressed in a new frame: R' = R_no R, t' = R_no t + t_no."""
        T = np.asarray(T_new_old, dtype=np.float64)
        R = T[:3, :3]
        return GraspSet(
            score=self.score.copy(),
            width=self.width.copy(),
            height=self.height.copy(),
            depth=self.depth.copy(),
            rotation=np.einsum("ij,njk->nik", R, self.rotation),
            translation=self.translation @ R.T + T[:3, 3],
            object_id=self.object_id.copy(),
        )

    def nms(self, translation_thresh_m: float = 0.03, rotation_thresh_rad: float = np.deg2rad(30.0)) -> GraspSet:
        """Greedy grasp NMS as graspnetAPI: by descending score, a grasp is suppressed when a
        kept one is closer than ``translation_thresh_m`` AND within ``rotation_thresh_rad``
        (geodesic).  Returns the kept grasps sorted by score."""
        g = self.sorted()
        n = len(g)
        if n == 0:
            return g
        t = g.translation
        Rf = g.rotation.reshape(n, 9)
        cos_thresh = np.cos(rotation_thresh_rad)
        suppressed = np.zeros(n, dtype=bool)
        keep = []
        for i in range(n):
            if suppressed[i]:
                continue
            keep.append(i)
            rest = np.arange(i + 1, n)
            rest = rest[~suppressed[rest]]
            if len(rest) == 0:
                continue
            close = np.sum((t[rest] - t[i]) ** 2, axis=1) < translation_thresh_m**2
            # cos(angle) = (tr(R_i R_j^T) - 1) / 2, and tr(R_i R_j^T) = <R_i, R_j>_F
            cos_angle = (Rf[rest] @ Rf[i] - 1.0) / 2.0
            suppressed[rest[close & (cos_angle > cos_thresh)]] = True
        return g[np.asarray(keep)]
