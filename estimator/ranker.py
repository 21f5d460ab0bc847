"""A learned grasp ranker: the chance that a candidate holds, judged from the observed surface around it.

An estimator proposes grasps; which of them to try first is a separate question (Dex-Net's grasp
quality network asks it on a depth image).  Here it is asked on what both cameras saw:

* :func:`candidate_features`: per candidate, the observed points and normals
  (``estimator.observed.ObservedSurface``) in the candidate's fingertip frame (x = approach,
  y = closing, z = finger height, origin at the fingertip line, as the robot executes it), binned
  into a voxel grid with 4 channels (log point count and the mean normal), plus three numbers: the
  opening, the finger depth and the observed contacts' force-closure friction
  (``estimator.observed.observed_contact_mu``; ``-1`` when none).  No estimator score enters, so one
  ranker serves every estimator.
* :class:`RankerNet`: a small 3-D CNN over the grid, the numbers joined before the last layers, one
  logit out.
* :class:`GraspRanker`: features + network; checkpoints carry their config
  (``{"format", "config", "state_dict", "metadata"}``, written atomically, finite weights only).
* :func:`train_ranker`: binary cross-entropy on labelled candidates, augmented by the gripper's
  symmetry (:func:`flipped`: mirror images, and the half turn about the approach that swaps the
  fingers).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from torch import nn

from estimator.config import ConfigError, check, from_dict, to_dict
from estimator.grasp import GraspSet
from estimator.io import atomic_write
from estimator.model.checkpoint import CheckpointError, check_finite, load_weights, read_payload
from estimator.observed import ObservedSurface, observed_contact_mu
from estimator.pointcloud import ball_pairs

__all__ = ["RANKER_FORMAT", "GraspRanker", "RankerConfig", "RankerFeatures", "RankerNet", "RankerTrainResult",
           "candidate_features", "first_choices", "flipped", "load_ranker", "ranking_summary", "symmetric_views",
           "top1_rate", "train_ranker"]

RANKER_FORMAT = "crossgrasp-ranker-1"
GRID_CHANNELS = 4  # log(1 + points), mean normal x, y, z (fingertip frame)
NUM_SCALARS = 3  # opening [m], depth [m], observed contact mu (-1: none)


@dataclass(frozen=True)
class RankerConfig:
    """The ranker's grid and network.

    Attributes:
        voxel_m: grid cell edge [m].
        x_range_m: the grid's extent along the approach, fingertip line at 0 (negative: toward the
            palm) [m].
        y_half_m: half extent along the closing axis [m].
        z_half_m: half extent along the finger height [m].
        width: channels of the first convolution (doubled at each of the two poolings).
    """

    voxel_m: float = 0.005
    x_range_m: tuple[float, float] = (-0.07, 0.02)
    y_half_m: float = 0.06
    z_half_m: float = 0.03
    width: int = 16

    def __post_init__(self) -> None:
        check(self.voxel_m > 0, "voxel_m", "must be > 0")
        check(self.x_range_m[0] < 0 < self.x_range_m[1], "x_range_m", "must span the fingertip line (lo < 0 < hi)")
        check(self.y_half_m > 0 and self.z_half_m > 0, "y_half_m/z_half_m", "must be > 0")
        check(self.width >= 1, "width", "must be >= 1")
        check(min(self.shape) >= 4, "voxel_m", f"gives a grid {self.shape}; every side needs >= 4 cells")

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid cells along (x, y, z)."""
        lo, hi = self.x_range_m
        return (int(round((hi - lo) / self.voxel_m)), int(round(2 * self.y_half_m / self.voxel_m)),
                int(round(2 * self.z_half_m / self.voxel_m)))


@dataclass(frozen=True)
class RankerFeatures:
    """Network inputs of N candidates: ``grid`` (N, 4, X, Y, Z) and ``scalars`` (N, 3), float32."""

    grid: NDArray[np.float32]
    scalars: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.scalars)

    def __getitem__(self, index) -> RankerFeatures:
        return RankerFeatures(self.grid[index], self.scalars[index])

    @staticmethod
    def concatenate(parts: list[RankerFeatures], config: RankerConfig) -> RankerFeatures:
        if not parts:
            return RankerFeatures(np.zeros((0, GRID_CHANNELS, *config.shape), np.float32),
                                  np.zeros((0, NUM_SCALARS), np.float32))
        return RankerFeatures(np.concatenate([p.grid for p in parts]), np.concatenate([p.scalars for p in parts]))


def candidate_features(surface: ObservedSurface, grasps: GraspSet, config: RankerConfig) -> RankerFeatures:
    """The ranker's inputs for ``grasps`` (module docstring), both in the surface's frame."""
    n, shape = len(grasps), config.shape
    grid = np.zeros((n, GRID_CHANNELS, *shape), dtype=np.float32)
    R = np.asarray(grasps.rotation, dtype=np.float64)
    tip = np.asarray(grasps.translation) + np.asarray(grasps.depth)[:, None] * R[:, :, 0]
    if n and len(surface.points):
        lo = np.array([config.x_range_m[0], -config.y_half_m, -config.z_half_m])
        hi = np.array([config.x_range_m[1], config.y_half_m, config.z_half_m])
        # the points within the grid's circumscribed ball (centre (lo + hi) / 2 in the grasp frame)
        centre = tip + np.einsum("nij,j->ni", R, 0.5 * (lo + hi))
        owner, point = ball_pairs(centre, cKDTree(surface.points), 0.5 * float(np.linalg.norm(hi - lo)))
        # Grasp-frame coordinates and normals: the rows of R^T applied to each point.
        q = np.einsum("nji,nj->ni", R[owner], surface.points[point] - tip[owner])
        m = np.einsum("nji,nj->ni", R[owner], surface.normals[point])
        cell = np.floor((q - lo) / config.voxel_m).astype(np.int64)
        ok = np.all((cell >= 0) & (cell < np.array(shape)), axis=1)
        owner, cell, m = owner[ok], cell[ok], m[ok]
        flat = np.ravel_multi_index((owner, *cell.T), (n, *shape))
        count = np.bincount(flat, minlength=n * int(np.prod(shape))).astype(np.float32)
        sums = [np.bincount(flat, weights=m[:, k], minlength=len(count)) for k in range(3)]
        occupied = np.maximum(count, 1.0)
        grid[:, 0] = np.log1p(count).reshape(n, *shape)
        for k in range(3):
            grid[:, 1 + k] = (sums[k] / occupied).reshape(n, *shape)
    mu = observed_contact_mu(surface, grasps) if n else np.zeros(0)
    scalars = np.stack([np.asarray(grasps.width), np.asarray(grasps.depth), mu], axis=1).astype(np.float32)
    return RankerFeatures(grid, scalars.reshape(n, NUM_SCALARS))


def flipped(features: RankerFeatures, flip_y: bool, flip_z: bool) -> RankerFeatures:
    """The candidates mirrored through the x-z plane (``flip_y``: y -> -y) and/or the x-y plane
    (``flip_z``: z -> -z); both together are a half turn about the approach (the fingers swap).
    The gripper is symmetric and friction isotropic, so every copy holds as the original does."""
    g = features.grid
    sign = np.ones(GRID_CHANNELS, dtype=g.dtype)
    if flip_y:
        g = g[:, :, :, ::-1]
        sign[2] = -1
    if flip_z:
        g = g[:, :, :, :, ::-1]
        sign[3] = -1
    return RankerFeatures(np.ascontiguousarray(g * sign[None, :, None, None, None]), features.scalars)


def symmetric_views(features: RankerFeatures) -> list[RankerFeatures]:
    """The four equivalent copies of the candidates (:func:`flipped`), the original first."""
    return [flipped(features, fy, fz) for fy in (False, True) for fz in (False, True)]


class RankerNet(nn.Module):
    """(grid (B, 4, X, Y, Z), scalars (B, 3)) -> (B,) logit that the grasp holds."""

    def __init__(self, config: RankerConfig) -> None:
        super().__init__()
        w = config.width

        def block(cin: int, cout: int) -> list[nn.Module]:
            return [nn.Conv3d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm3d(cout), nn.ReLU(inplace=True)]

        self.conv = nn.Sequential(*block(GRID_CHANNELS, w), nn.MaxPool3d(2), *block(w, 2 * w), nn.MaxPool3d(2),
                                  *block(2 * w, 4 * w), nn.AdaptiveMaxPool3d(1), nn.Flatten())
        self.scale = nn.BatchNorm1d(NUM_SCALARS)  # metres and friction on one scale
        self.head = nn.Sequential(nn.Linear(4 * w + NUM_SCALARS, 4 * w), nn.ReLU(inplace=True), nn.Linear(4 * w, 1))

    def forward(self, grid: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.conv(grid), self.scale(scalars)], dim=1)).squeeze(1)


class GraspRanker:
    """Features + network: :meth:`probability` of holding per candidate."""

    def __init__(self, net: RankerNet, config: RankerConfig, metadata: dict[str, Any] | None = None) -> None:
        self.net = net.eval()
        self.config = config
        self.metadata = dict(metadata or {})

    @classmethod
    def create(cls, config: RankerConfig | None = None, seed: int = 0) -> GraspRanker:
        """A ranker with random weights (seeded; torch's global generator is left as it was)."""
        config = config or RankerConfig()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return cls(RankerNet(config), config)

    @torch.no_grad()
    def probability_of(self, features: RankerFeatures, batch: int = 512,
                       symmetric: bool = False) -> NDArray[np.float64]:
        """(N,) probability that each featurised candidate holds.  ``symmetric``: the mean over the
        four :func:`symmetric_views` (exactly symmetric, four times the cost; the app does not)."""
        if symmetric:
            return np.mean([self.probability_of(view, batch) for view in symmetric_views(features)], axis=0)
        self.net.eval()
        out = [torch.sigmoid(self.net(torch.from_numpy(features.grid[i:i + batch].astype(np.float32)),
                                      torch.from_numpy(features.scalars[i:i + batch])))
               for i in range(0, len(features), batch)]
        return torch.cat(out).double().numpy() if out else np.zeros(0)

    def probability(self, surface: ObservedSurface, grasps: GraspSet) -> NDArray[np.float64]:
        """(N,) probability that each grasp holds, grasps and surface in one frame."""
        return self.probability_of(candidate_features(surface, grasps, self.config))

    def save(self, path: str | Path) -> Path:
        """Write config, weights and plain metadata atomically (no optimizer state)."""
        path = Path(path)
        check_finite(self.net.state_dict(), f"{path} (not written)")
        payload = {"format": RANKER_FORMAT, "config": to_dict(self.config),
                   "state_dict": {k: v.detach().cpu() for k, v in self.net.state_dict().items()},
                   "metadata": self.metadata}
        atomic_write(path, lambda f: torch.save(payload, f))
        return path


def load_ranker(path: str | Path) -> GraspRanker:
    """Load a ranker written by :meth:`GraspRanker.save`.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: an unreadable or foreign file, a bad config, or weights that do not fit.
    """
    payload = read_payload(path, RANKER_FORMAT)
    try:
        config = from_dict(RankerConfig, payload.get("config"), source=f"{path} [config]")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from exc
    net = RankerNet(config)
    load_weights(net, payload, str(path))
    return GraspRanker(net, config, payload.get("metadata") or {})


@dataclass(frozen=True)
class RankerTrainResult:
    """The trained ranker and its per-epoch history (train loss, validation loss and top-1 hold rate)."""

    ranker: GraspRanker
    history: list[dict[str, float]]


def first_choices(probability: NDArray, group: NDArray) -> NDArray[np.intp]:
    """Index of each group's most probable candidate (the first of equals), groups in ascending order."""
    group = np.asarray(group)
    order = np.lexsort((-np.asarray(probability), group))
    return order[np.r_[True, group[order][1:] != group[order][:-1]]] if len(order) else order


def top1_rate(probability: NDArray, held: NDArray, group: NDArray) -> float:
    """Hold rate of each group's most probable candidate (mean over the groups)."""
    first = first_choices(probability, group)
    return float(np.mean(np.asarray(held)[first])) if len(first) else float("nan")


CALIBRATION_BINS = (0.0, 0.3, 0.5, 0.8, 0.9, 1.0)


def ranking_summary(probability: NDArray, held: NDArray, group: NDArray,
                    thresholds: tuple[float, ...] = (0.3, 0.45, 0.6, 0.8)) -> dict[str, Any]:
    """How well ``probability`` (N,) orders labelled candidates (``held`` (N,), ``group`` (N,) = cycle).

    Returns ``top1`` (hold rate of each cycle's first choice), ``first_held`` (per cycle, ascending
    group, whether its first choice holds), ``log_loss`` (mean binary cross-entropy over all
    candidates), ``thresholds``: per threshold t, the share of cycles whose first choice is rated at
    least t and the hold rate of those first choices (what ``selection.min_probability`` trades), and
    ``calibration``: per bin of :data:`CALIBRATION_BINS` (the last closed), the candidates in it, their
    mean probability and hold rate."""
    p, held, group = np.asarray(probability, dtype=np.float64), np.asarray(held, dtype=bool), np.asarray(group)
    first = first_choices(p, group)
    eps = 1e-6
    out: dict[str, Any] = {
        "cycles": len(first), "top1": float(held[first].mean()) if len(first) else float("nan"),
        "first_held": held[first],
        "log_loss": float(-np.mean(np.where(held, np.log(p + eps), np.log(1 - p + eps)))) if len(p) else float("nan"),
    }
    out["thresholds"] = []
    for t in thresholds:
        kept = first[p[first] >= t]
        out["thresholds"].append({"t": t, "share": len(kept) / max(len(first), 1),
                                  "held": float(held[kept].mean()) if len(kept) else float("nan")})
    edges = np.asarray(CALIBRATION_BINS)
    bins = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, len(edges) - 2)
    out["calibration"] = []
    for b in range(len(edges) - 1):
        inside = bins == b
        some = bool(inside.any())
        out["calibration"].append({"low": float(edges[b]), "high": float(edges[b + 1]), "candidates": int(inside.sum()),
                                   "mean_p": float(p[inside].mean()) if some else float("nan"),
                                   "held": float(held[inside].mean()) if some else float("nan")})
    return out


def train_ranker(features: RankerFeatures, held: NDArray, group: NDArray, *, config: RankerConfig,
                 val_groups: NDArray, epochs: int = 20, batch: int = 256, lr: float = 1e-3, seed: int = 0,
                 init: GraspRanker | None = None, progress=None) -> RankerTrainResult:
    """Train on labelled candidates; ``group`` (N,) names each candidate's cycle, ``val_groups`` the
    cycles held out for validation.  Each batch is one random symmetry copy (:func:`flipped`) of
    its candidates.  ``init``: start from this ranker's weights (fine-tuning; its config must be
    ``config``) instead of random ones; it is left unchanged.  Returns the epoch with the best
    validation top-1 hold rate (the last one without validation cycles); with ``init`` and
    validation cycles, ``init`` itself competes as epoch 0 (a history row without train loss).
    Deterministic for a seed on CPU."""
    held = np.asarray(held, dtype=bool)
    group = np.asarray(group)
    val = np.isin(group, val_groups)
    train, y = features[~val], torch.from_numpy(held[~val].astype(np.float32))
    ranker = GraspRanker.create(config, seed)
    if init is not None:
        check(init.config == config, "init", f"has config {init.config}, training uses {config}")
        ranker.net.load_state_dict(init.net.state_dict())
    net = ranker.net
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, epochs))
    rng = np.random.default_rng(seed)
    loss_fn = nn.BCEWithLogitsLoss()
    history: list[dict[str, float]] = []
    best, best_state = -1.0, None

    def validated(row: dict[str, float]) -> None:
        """Complete ``row`` with the validation numbers, record it, keep the weights if they are the best."""
        nonlocal best, best_state
        if val.any():
            p = ranker.probability_of(features[val])
            eps = 1e-6
            row["val_loss"] = float(-np.mean(np.where(held[val], np.log(p + eps), np.log(1 - p + eps))))
            row["val_top1"] = top1_rate(p, held[val], group[val])
        history.append(row)
        if progress is not None:
            progress(row)
        if not val.any() or row["val_top1"] > best:
            best = row.get("val_top1", best)
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}

    if init is not None and val.any():
        validated({"epoch": 0})
    for epoch in range(epochs):
        net.train()
        perm = rng.permutation(len(y))
        total, seen = 0.0, 0
        for i in range(0, len(perm), batch):
            k = np.sort(perm[i:i + batch])
            if len(k) < 2:  # batch norm needs two samples
                continue
            f = flipped(train[k], *rng.integers(0, 2, 2).astype(bool))
            loss = loss_fn(net(torch.from_numpy(f.grid.astype(np.float32)), torch.from_numpy(f.scalars)), y[k])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, seen = total + float(loss.detach()) * len(k), seen + len(k)
        sched.step()
        validated({"epoch": epoch + 1, "train_loss": total / max(seen, 1)})
    net.load_state_dict(best_state)
    return RankerTrainResult(GraspRanker(net.eval(), config), history)
