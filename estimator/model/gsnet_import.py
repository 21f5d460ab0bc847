"""Import GSNet (graspness_implementation / graspness_unofficial) weights into ``fusion: none``.

A GSNet ``.tar`` is a dict with ``model_state_dict`` in MinkowskiEngine key names
(graspnet.md 10.2).  The single-view network is built so that every GSNet tensor has a home:

=======================================  =============================================
GSNet key                                 ours
=======================================  =============================================
``backbone.*``                            ``backbone.*`` (same names and shapes)
``graspable.conv_graspable.*`` [3,C,1]    ``graspable.conv.*`` [3,C]
``rotation.conv1/conv2.*`` [.,C,1]        ``approach.conv1/conv2.*``
``crop.mlps.layer{i}.conv.weight``        ``crop.mlp.layers.{i}.linear.weight`` ([o,i,1,1] -> [o,i])
``crop.mlps.layer{i}.bn.bn.*``            ``crop.mlp.layers.{i}.bn.*``
``swad.conv1/conv_swad.*`` [.,256,1]      ``grasp_head.conv1/conv_swad.*``
=======================================  =============================================
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from estimator.model.checkpoint import CheckpointError, check_state_dict, save_checkpoint
from estimator.model.config import (
    BackboneConfig,
    CropConfig,
    CylinderConfig,
    EstimatorConfig,
    GraspGridConfig,
    ModelConfig,
    SeedConfig,
)
from estimator.model.network import CrossViewGraspNet

__all__ = ["GSNetImportError", "convert_gsnet_checkpoint", "gsnet_config", "gsnet_to_state_dict", "import_gsnet"]

# (GSNet key pattern, our key template, squeeze the 1x1 kernel axes)
_RULES = (
    (re.compile(r"backbone\.(.+)"), r"backbone.\1", False),
    (re.compile(r"graspable\.conv_graspable\.(weight|bias)"), r"graspable.conv.\1", True),
    (re.compile(r"rotation\.(conv1|conv2)\.(weight|bias)"), r"approach.\1.\2", True),
    (re.compile(r"crop\.mlps\.layer(\d+)\.conv\.weight"), r"crop.mlp.layers.\1.linear.weight", True),
    (re.compile(r"crop\.mlps\.layer(\d+)\.bn\.bn\.(.+)"), r"crop.mlp.layers.\1.bn.\2", False),
    (re.compile(r"swad\.(conv1|conv_swad)\.(weight|bias)"), r"grasp_head.\1.\2", True),
)


class GSNetImportError(CheckpointError):
    """The file or state dict is not a GSNet checkpoint that fits the single-view network."""


def gsnet_config(base: EstimatorConfig | None = None) -> EstimatorConfig:
    """The configuration of GSNet's released network (``fusion: none``), keeping ``base``'s
    loss and inference sections."""
    base = base or EstimatorConfig()
    model = ModelConfig(
        fusion="none",
        backbone=BackboneConfig(feature_dim=512, width_multiplier=1.0, voxel_size_m=0.005),
        seeds=SeedConfig(num_seeds=1024, graspness_threshold=0.1),
        grid=GraspGridConfig(num_views=300, num_angles=12, num_depths=4, depth_step_m=0.01, max_width_m=0.1,
                             head_dim=256),
        cylinder=CylinderConfig(radius_m=0.05, hmin_m=-0.02, hmax_m=0.04),
        crop=CropConfig(num_samples=16, mlp_dims=(256, 256)),
        cross_view=base.model.cross_view,
    )
    return dataclasses.replace(base, model=model)


def _squeeze_kernel(weight: torch.Tensor) -> torch.Tensor:
    """A 1x1 Conv1d/Conv2d kernel [out, in, 1(, 1)] -> the Linear weight [out, in]."""
    while weight.dim() > 2 and weight.shape[-1] == 1:
        weight = weight.squeeze(-1)
    return weight


def gsnet_to_state_dict(gsnet_state: Mapping[str, torch.Tensor], model: CrossViewGraspNet, source: str) -> dict:
    """Rename (and squeeze) GSNet tensors into ``model``'s keys; every problem is listed."""
    if model.config.fusion == "post":
        raise GSNetImportError(f"{source}: GSNet weights fit the single-view network (fusion none/pre), not post")
    out: dict[str, torch.Tensor] = {}
    unknown = []
    for key, value in gsnet_state.items():
        if not isinstance(value, torch.Tensor):
            raise GSNetImportError(f"{source}: model_state_dict[{key!r}] is a {type(value).__name__}, not a tensor")
        for pattern, template, squeeze in _RULES:
            match = pattern.fullmatch(key)
            if match:
                out[match.expand(template)] = _squeeze_kernel(value) if squeeze else value
                break
        else:
            unknown.append(key)
    if unknown:
        shown = ", ".join(unknown[:8]) + (f", ... ({len(unknown)} in all)" if len(unknown) > 8 else "")
        raise GSNetImportError(f"{source}: {len(unknown)} key(s) are not GSNet's: {shown}; "
                               "is this a GSNet (MinkUNet14D) checkpoint?")
    try:
        check_state_dict(model, out, source)
    except CheckpointError as exc:
        raise GSNetImportError(f"{exc} (keys as renamed from GSNet's)") from None
    return out


def _read_gsnet(source: str | Path | Mapping[str, Any]) -> tuple[Mapping[str, torch.Tensor], str]:
    if isinstance(source, Mapping):
        payload, name = source, "<GSNet checkpoint dict>"
    else:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"no GSNet checkpoint at {path}")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for corrupt or foreign files
            raise GSNetImportError(f"{path}: cannot read as a torch checkpoint ({exc})") from exc
        name = str(path)
    if not isinstance(payload, Mapping) or not isinstance(payload.get("model_state_dict"), Mapping):
        found = sorted(payload) if isinstance(payload, Mapping) else type(payload).__name__
        raise GSNetImportError(f"{name}: a GSNet checkpoint is a dict with 'model_state_dict', found {found}")
    return payload["model_state_dict"], name


def import_gsnet(
    source: str | Path | Mapping[str, Any], base: EstimatorConfig | None = None
) -> tuple[CrossViewGraspNet, EstimatorConfig]:
    """Build the single-view network with GSNet's weights.

    Args:
        source: a GSNet ``.tar`` path, or its loaded dict (with ``model_state_dict``).
        base: config whose loss and inference sections are kept (default: the defaults).

    Returns:
        (network in eval mode, its EstimatorConfig with ``fusion: none``).

    Raises:
        FileNotFoundError: no file.
        GSNetImportError: not a GSNet checkpoint, or keys / shapes that do not fit.
    """
    state, name = _read_gsnet(source)
    config = gsnet_config(base)
    model = CrossViewGraspNet(config.model)
    model.load_state_dict(gsnet_to_state_dict(state, model, name))
    return model.eval(), config


def convert_gsnet_checkpoint(source: str | Path, destination: str | Path, base: EstimatorConfig | None = None) -> Path:
    """Import a GSNet ``.tar`` and save it as an estimator checkpoint (loadable by ``estimator.load``)."""
    model, config = import_gsnet(source, base)
    return save_checkpoint(destination, model, config, {"imported_from": str(source), "source_format": "gsnet"})
