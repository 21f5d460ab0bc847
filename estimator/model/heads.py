"""Per-point and per-seed prediction heads (GSNet GraspableNet, ApproachNet, SWADNet layouts).

Tensors are channels-last: point features (B, N, C), seed features (B, M, C).  The layers are
``nn.Linear`` where GSNet has 1x1 ``Conv1d``; the GSNet importer squeezes the kernel axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from estimator.geometry import generate_views, viewpoint_to_rotation

__all__ = ["ApproachHead", "ApproachOutput", "GraspHead", "GraspableHead", "template_rotations", "template_views"]


class GraspableHead(nn.Module):
    """Objectness (2 logits) and graspness (1, plain regression) per point."""

    def __init__(self, feature_dim: int) -> None:
        super().__init__()
        self.conv = nn.Linear(feature_dim, 3)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """features (B, N, C) -> objectness logits (B, N, 2), graspness (B, N)."""
        out = self.conv(features)
        return out[..., :2], out[..., 2]

    @staticmethod
    def graspable_mask(objectness: torch.Tensor, graspness: torch.Tensor, threshold: float) -> torch.Tensor:
        """(B, N) bool: argmax objectness == 1 and graspness > threshold (GSNet seed rule)."""
        return (objectness.argmax(dim=-1) == 1) & (graspness > threshold)


def template_views(num_views: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(V, 3) float32 GraspNet views; the approach of view i is ``-views[i]``."""
    return torch.as_tensor(generate_views(num_views), dtype=torch.float32, device=device)


def template_rotations(num_views: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(V, 3, 3) float32 gripper rotations R(-view_i, angle 0) in the views' (camera) frame."""
    views = generate_views(num_views)
    return torch.as_tensor(viewpoint_to_rotation(-views, 0.0), dtype=torch.float32, device=device)


@dataclass
class ApproachOutput:
    """ApproachHead results for M seeds.

    Attributes:
        view_score: (B, M, V) predicted view graspness.
        view_index: (B, M) chosen view (sampled in training, argmax otherwise).
        rotation: (B, M, 3, 3) template gripper rotation R(-view, 0) of the chosen view.
        features: (B, M, C) seed features plus the head's residual feature.
    """

    view_score: torch.Tensor
    view_index: torch.Tensor
    rotation: torch.Tensor
    features: torch.Tensor


class ApproachHead(nn.Module):
    """GSNet ApproachNet: residual feature and per-view scores, then the approach choice.

    In training the view is drawn from the per-seed min-max normalised scores
    (``torch.multinomial``); in eval it is the argmax.
    """

    def __init__(self, feature_dim: int, num_views: int) -> None:
        super().__init__()
        self.num_views = num_views
        self.conv1 = nn.Linear(feature_dim, feature_dim)
        self.conv2 = nn.Linear(feature_dim, num_views)
        self.register_buffer("rotations", template_rotations(num_views), persistent=False)

    def forward(self, seed_features: torch.Tensor, generator: torch.Generator | None = None) -> ApproachOutput:
        """seed_features (B, M, C) -> ApproachOutput."""
        residual = F.relu(self.conv1(seed_features))
        view_score = self.conv2(residual)
        if self.training:
            s = view_score.detach().flatten(0, 1)
            lo, hi = s.min(dim=1, keepdim=True).values, s.max(dim=1, keepdim=True).values
            probs = (s - lo) / (hi - lo + 1e-8)
            # a seed whose scores are all equal has all-zero probabilities: sample uniformly
            probs = torch.where(probs.sum(dim=1, keepdim=True) > 0, probs, torch.ones_like(probs))
            view_index = torch.multinomial(probs, 1, generator=generator).view(view_score.shape[:2])
        else:
            view_index = view_score.argmax(dim=-1)
        return ApproachOutput(
            view_score=view_score,
            view_index=view_index,
            rotation=self.rotations[view_index],
            features=seed_features + residual,
        )


class GraspHead(nn.Module):
    """GSNet SWADNet: seed feature -> score and width x 10 for every (angle, depth) cell.

    The last layer's channel c = s * A * D + a * D + d, with s = 0 score, s = 1 width x 10.
    """

    def __init__(self, in_dim: int, hidden_dim: int, num_angles: int, num_depths: int) -> None:
        super().__init__()
        self.num_angles = num_angles
        self.num_depths = num_depths
        self.conv1 = nn.Linear(in_dim, hidden_dim)
        self.conv_swad = nn.Linear(hidden_dim, 2 * num_angles * num_depths)

    def forward(self, seed_features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """seed_features (B, M, in_dim) -> score (B, M, A, D), width x 10 (B, M, A, D)."""
        out = self.conv_swad(F.relu(self.conv1(seed_features)))
        out = out.view(*out.shape[:2], 2, self.num_angles, self.num_depths)
        return out[:, :, 0], out[:, :, 1]
