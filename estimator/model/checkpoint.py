"""Checkpoints that carry their config: ``{"format", "config", "state_dict", "metadata"}``.

The config is stored as plain data (``estimator.config.to_dict``) so the file loads with
``torch.load(weights_only=True)``; loading rebuilds the network from it, never from a file
name or a YAML file next to the checkpoint.  Files are written with ``estimator.io.atomic_write``
(temporary file, fsync, rename, folder fsync; mode from the umask or the replaced file), so a crash
never leaves a half-written checkpoint.  Weights holding NaN or inf are refused on save and on load.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from estimator.config import ConfigError, from_dict, to_dict
from estimator.io import atomic_write
from estimator.model.config import EstimatorConfig
from estimator.model.network import CrossViewGraspNet

__all__ = ["CHECKPOINT_FORMAT", "Checkpoint", "CheckpointError", "check_finite", "check_state_dict",
           "load_checkpoint", "load_weights", "read_payload", "save_checkpoint"]

CHECKPOINT_FORMAT = "crossgrasp-estimator-1"
_PLAIN = (str, int, float, bool, type(None))


class CheckpointError(ValueError):
    """A checkpoint file is unreadable, malformed, or does not fit the network it describes."""


@dataclass
class Checkpoint:
    """A loaded checkpoint: the rebuilt network (eval mode), its config and metadata."""

    model: CrossViewGraspNet
    config: EstimatorConfig
    metadata: dict[str, Any]


def _check_plain(value: Any, where: str) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise CheckpointError(f"{where}: keys must be strings, got {k!r}")
            _check_plain(v, f"{where}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
    elif not isinstance(value, _PLAIN):
        raise CheckpointError(f"{where}: only str/int/float/bool/None/list/dict are stored, got {type(value).__name__}")


def save_checkpoint(
    path: str | Path, model: torch.nn.Module, config: EstimatorConfig, metadata: Mapping[str, Any] | None = None
) -> Path:
    """Write ``model``'s weights with ``config`` and plain ``metadata`` atomically to ``path``.

    Raises:
        CheckpointError: non-plain metadata, or a weight tensor holding NaN or inf (a diverged
            run must not overwrite a good checkpoint); nothing is written then.
    """
    path = Path(path)
    meta = dict(metadata or {})
    _check_plain(meta, "metadata")
    check_finite(model.state_dict(), f"{path} (not written)")
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": to_dict(config),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "metadata": meta,
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def check_finite(state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    """Raise CheckpointError naming every floating-point tensor that holds NaN or inf."""
    bad = sorted(k for k, v in state_dict.items()
                 if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all()))
    if bad:
        shown = ", ".join(bad[:8]) + (f", ... ({len(bad)} in all)" if len(bad) > 8 else "")
        raise CheckpointError(f"{source}: {len(bad)} weight tensor(s) hold NaN or inf: {shown}")


def check_state_dict(model: torch.nn.Module, state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    """Raise CheckpointError listing every missing, unexpected and mis-shaped key."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(expected))
    misshaped = sorted(
        f"{k}: file {tuple(state_dict[k].shape)} vs model {tuple(expected[k].shape)}"
        for k in set(expected) & set(state_dict)
        if tuple(state_dict[k].shape) != tuple(expected[k].shape)
    )
    problems = []
    for label, keys in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped)):
        if keys:
            shown = ", ".join(keys[:8]) + (f", ... ({len(keys)} in all)" if len(keys) > 8 else "")
            problems.append(f"{len(keys)} {label} key(s): {shown}")
    if problems:
        raise CheckpointError(f"{source}: weights do not fit the network: " + "; ".join(problems))


def read_payload(path: str | Path, fmt: str, hint: str = "") -> dict[str, Any]:
    """The dict stored at ``path`` (``torch.load(weights_only=True)``) whose ``"format"`` is ``fmt``.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: an empty, truncated or foreign file (``hint`` is appended for the latter).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt or foreign files
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(f"{path}: cannot read as a torch checkpoint ({type(exc).__name__}: {first_line})") \
            from exc
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        keys = sorted(payload) if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{path}: not a {fmt} checkpoint (found {keys}){hint}")
    return payload


def load_weights(model: torch.nn.Module, payload: Mapping[str, Any], source: str) -> None:
    """Load ``payload["state_dict"]`` into ``model`` after :func:`check_state_dict` and :func:`check_finite`."""
    state_dict = payload.get("state_dict")
    if not isinstance(state_dict, dict):
        raise CheckpointError(f"{source}: has no state_dict")
    check_state_dict(model, state_dict, source)
    check_finite(state_dict, source)
    model.load_state_dict(state_dict)


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint written by :func:`save_checkpoint` and rebuild its network.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: an empty, truncated or foreign file, a bad config, weights that do not
            fit the network (every missing / unexpected / mis-shaped key is listed) or that hold
            NaN or inf.
    """
    path = Path(path)
    payload = read_payload(path, CHECKPOINT_FORMAT, "; GSNet .tar files go through estimator.model.gsnet_import")
    try:
        config = from_dict(EstimatorConfig, payload.get("config"), source=f"{path} [config]")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from exc
    model = CrossViewGraspNet(config.model)
    load_weights(model, payload, str(path))
    return Checkpoint(model=model.to(device).eval(), config=config, metadata=dict(payload.get("metadata") or {}))
