"""The training loop behind ``grasp-train``: one process, or one per GPU/CPU rank under torchrun.

Per step: a batch of cross-view pairs (:mod:`estimator.train.data`) -> the network's seed stage
-> seed labels (:func:`~estimator.model.losses.assign_seed_labels`, outside the network) -> the
grasp stage with the label rotations -> the loss (supervised + self-supervised) -> Adam with
gradient clipping.  The learning rate follows GSNet (lr x 0.95^epoch) or a cosine; batch-norm
momentum decays per epoch.

Outputs in ``out``: ``last.pt`` (the full training state: weights, optimizer, scheduler, step,
epoch, position in the epoch, RNG states; every ``checkpoint_every_steps``, at the end, on
SIGTERM/SIGINT and when the time budget runs out), ``model.pt`` (weights + config + metadata,
what ``estimator.load`` and the app read), ``metrics.jsonl`` (train and val records),
``loss.png``, ``report.html`` (the curves, interactive), ``config.yaml`` and, with the optional
``tensorboard`` package, event files in ``tb/``.  :meth:`Trainer.init_weights` (``grasp-train
--init``) starts a run from another checkpoint's weights (fine-tuning).  ``resume=True`` continues from ``last.pt``
exactly: the same batches in the same order with the same random draws, so on CPU the losses
after a resume equal those of an uninterrupted run.

Distributed (``torchrun --nproc_per_node N``): DistributedDataParallel over gloo (CPU) or nccl
(CUDA), each rank takes every N-th batch of the epoch's shuffled order (the sampler is seeded,
so all ranks agree), rank 0 logs, validates and writes files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch import nn
from tqdm import tqdm

from estimator.config import to_dict
from estimator.data.reader import GraspNetReader
from estimator.evaluate import EvalConfig, SplitResult, check_model_files, evaluate_scenes
from estimator.inference import GraspEstimator
from estimator.io import atomic_write, atomic_write_text
from estimator.model.checkpoint import CheckpointError, check_finite, load_checkpoint, save_checkpoint
from estimator.model.config import EstimatorConfig
from estimator.model.losses import GraspLabels, LossTerms, assign_seed_labels, compute_loss
from estimator.model.network import CrossViewGraspNet
from estimator.train.data import PairBatch, PairDataset, collate_pairs
from estimator.train.predict import predict_frames
from estimator.training_report import write_training_report

__all__ = ["TRAIN_STATE_FORMAT", "TrainingModel", "TrainResult", "Trainer", "needs_aux", "val_frames"]

TRAIN_STATE_FORMAT = "crossgrasp-train-state-1"
LOSS_TERMS = tuple(f.name for f in fields(LossTerms))


def needs_aux(config: EstimatorConfig) -> bool:
    """Whether training feeds the aux view: the network uses it, or a self-supervised term does."""
    loss = config.loss
    return config.model.uses_aux_in_network or ((loss.spacon or loss.dirdis) and loss.self_weight > 0)


class TrainingModel(nn.Module):
    """Network + labels + loss as one module (what DistributedDataParallel wraps).

    ``forward(batch, generator)`` returns the loss terms as a dict of scalar tensors
    (``total`` is the weighted sum that is back-propagated).
    """

    def __init__(self, net: CrossViewGraspNet, config: EstimatorConfig) -> None:
        super().__init__()
        self.net = net
        self.config = config

    def forward(self, batch: PairBatch, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        stage = self.net.seed_stage(batch.ref, batch.aux, batch.T_ref_aux if batch.aux is not None else None,
                                    generator=generator)
        seeds = assign_seed_labels(stage.seed_xyz, stage.view_index, batch.grasps, self.config.model.grid,
                                   self.config.loss.view_mu_threshold, self.config.loss.score_zero_mu)
        output = self.net.grasp_stage(stage, seeds.rotation, generator=generator)
        labels = GraspLabels(objectness=batch.objectness, graspness=batch.graspness, seeds=seeds)
        terms = compute_loss(output, labels, self.config.loss, batch.pairs if batch.aux is not None else None)
        return {name: getattr(terms, name) for name in LOSS_TERMS}


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or stopped) run reached."""

    step: int
    epoch: int
    wall_s: float
    stopped_by: str
    last_loss: dict[str, float]
    weights_sha256: str


def val_frames(reader: GraspNetReader, scenes: list[int], count: int) -> list[tuple[int, int]]:
    """``count`` (scene, ann) frames spread evenly over the scenes and their views."""
    all_frames = [(s, a) for s in scenes for a in reader.ann_ids(s)]
    if count == 0 or not all_frames:
        return []
    picks = np.linspace(0, len(all_frames) - 1, min(count, len(all_frames))).round().astype(int)
    return [all_frames[i] for i in picks]


def _resumable(config: dict[str, Any]) -> dict[str, Any]:
    """The part of a config dict a resume must match: everything but ``train.epochs``."""
    return config | {"train": {k: v for k, v in config["train"].items() if k != "epochs"}}


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config dict as {"a.b.c": leaf}."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def _weights_sha256(model: nn.Module) -> str:
    """SHA-256 of the learned parameters (not the batch-norm statistics: under DDP every forward
    overwrites them with rank 0's, so only rank 0's, which model.pt holds, are meaningful)."""
    h = hashlib.sha256()
    for name, tensor in sorted(model.named_parameters()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _rank() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


class _StopFlag:
    """SIGTERM / SIGINT / SIGHUP ask the loop to checkpoint and stop after the current step."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            with contextlib.suppress(ValueError):  # not the main thread: no handlers
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        self.reason = f"signal {signal.Signals(signum).name}"

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class Trainer:
    """Train ``config`` on the GraspNet-layout dataset at ``data`` into ``out``.

    Args:
        config: estimator config (model, loss, inference, train).
        data: dataset root.
        out: output folder (created).
        train_scenes: scene ids to train on.
        val_scenes: held-out scene ids for the per-epoch validation (may be empty).
        device: torch device; under torchrun with CUDA each rank takes ``cuda:LOCAL_RANK``.
        command: the command line, recorded in the checkpoint metadata.
    """

    def __init__(self, config: EstimatorConfig, data: Path, out: Path, train_scenes: list[int],
                 val_scenes: list[int], device: str = "cpu", command: str = "") -> None:
        self.config = config
        self.data = Path(data)
        self.out = Path(out)
        self.rank, self.world = _rank()
        self.device = torch.device(device)
        self.command = command
        train = config.train
        self.dataset = PairDataset(str(self.data), train_scenes, config, with_aux=needs_aux(config))
        self.steps_per_epoch = len(self.dataset) // (train.batch_size * self.world)
        if self.steps_per_epoch == 0:
            raise ValueError(f"{len(self.dataset)} training frames cannot fill one batch of {train.batch_size} "
                             f"on {self.world} rank(s)")
        self.val_scenes = list(val_scenes)
        self._val_frames: list[tuple[int, int]] | None = None  # listed at the first validation
        torch.manual_seed(train.seed)
        self.net = CrossViewGraspNet(config.model).to(self.device)
        self.model = TrainingModel(self.net, config)
        self.ddp: nn.Module = self.model
        if self.world > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.ddp = nn.parallel.DistributedDataParallel(self.model, device_ids=ids, find_unused_parameters=True)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=train.lr, weight_decay=train.weight_decay)
        self.total_steps = train.epochs * self.steps_per_epoch
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, self._lr_factor)
        self.generator = torch.Generator(device="cpu").manual_seed(train.seed)
        self.scaler = torch.amp.GradScaler("cuda", enabled=train.amp == "fp16" and self.device.type == "cuda")
        self.step = 0
        self.wall_s = 0.0
        self.init_from: str | None = None
        self._tb = None

    def init_weights(self, path: Path) -> None:
        """Start from the weights of the checkpoint at ``path`` (fine-tuning); the optimizer, the
        schedules and the step count start fresh.  Its model config must equal this run's."""
        checkpoint = load_checkpoint(path)
        ours, theirs = _flat(to_dict(self.config.model)), _flat(to_dict(checkpoint.config.model))
        differ = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
        if differ:
            shown = ", ".join(f"model.{k} ({theirs.get(k)!r} there, {ours.get(k)!r} here)" for k in differ[:4])
            more = f" and {len(differ) - 4} more" if len(differ) > 4 else ""
            raise CheckpointError(f"{path}: its network differs from --config's: {shown}{more}")
        self.net.load_state_dict(checkpoint.model.state_dict())
        self.init_from = str(path)

    # -- schedules ----------------------------------------------------------------------
    def _lr_factor(self, step: int) -> float:
        train = self.config.train
        if train.lr_schedule == "cosine":
            return 0.5 * (1.0 + math.cos(math.pi * min(step, self.total_steps) / max(1, self.total_steps)))
        return train.lr_decay ** (step // self.steps_per_epoch)

    def _set_bn_momentum(self, epoch: int) -> None:
        momentum = self.config.train.bn_momentum(epoch)
        for module in self.net.modules():
            if isinstance(module, nn.modules.batchnorm._BatchNorm):
                module.momentum = momentum

    # -- data ---------------------------------------------------------------------------
    def _batches(self, epoch: int, skip: int) -> list[list[int]]:
        """This rank's batches of ``epoch`` (seeded shuffle shared by all ranks), from ``skip`` on."""
        train = self.config.train
        order = np.random.default_rng([train.seed, epoch, 0x5EED]).permutation(len(self.dataset))
        per_step = train.batch_size * self.world
        steps = [order[i * per_step:(i + 1) * per_step] for i in range(self.steps_per_epoch)]
        mine = [s[self.rank * train.batch_size:(self.rank + 1) * train.batch_size].tolist() for s in steps]
        return mine[skip:]

    def _loader(self, epoch: int, skip: int) -> Iterator[PairBatch]:
        self.dataset.set_epoch(epoch)
        pre = self.config.model.fusion == "pre"
        loader = torch.utils.data.DataLoader(
            self.dataset, batch_sampler=self._batches(epoch, skip), num_workers=self.config.train.num_workers,
            collate_fn=functools.partial(collate_pairs, pre_fusion=pre),
            persistent_workers=False, multiprocessing_context="spawn" if self.config.train.num_workers else None,
        )
        return iter(loader)

    # -- state ----------------------------------------------------------------------------
    def _state(self) -> dict[str, Any]:
        return {
            "format": TRAIN_STATE_FORMAT,
            "config": to_dict(self.config),
            "model": {k: v.detach().cpu() for k, v in self.net.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "step": self.step,
            "wall_s": self.wall_s,
            "init_from": self.init_from,
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
        }

    def save_state(self) -> Path:
        """Write ``last.pt`` atomically (rank 0); a diverged (non-finite) model is refused."""
        path = self.out / "last.pt"
        if self.rank != 0:
            return path
        state = self._state()
        check_finite(state["model"], f"{path} (not written: the previous state is kept)")

        def write(f: Any) -> None:
            torch.save(state, f)

        return atomic_write(path, write)

    def load_state(self, path: Path) -> None:
        """Continue from a ``last.pt`` of the same config."""
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for corrupt files
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"{path}: cannot read the training state ({first})") from exc
        if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
            raise CheckpointError(f"{path}: not a {TRAIN_STATE_FORMAT} file")
        if _resumable(state["config"]) != _resumable(to_dict(self.config)):
            raise CheckpointError(f"{path}: was written with another config; resume with the same --config "
                                  "(only train.epochs may change) or start a new --out")
        self.net.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.scaler.load_state_dict(state["scaler"])
        self.step = int(state["step"])
        self.wall_s = float(state["wall_s"])
        self.init_from = state.get("init_from")
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self._truncate_metrics()

    def _truncate_metrics(self) -> None:
        """Drop metric records written after the resumed state (they are recomputed)."""
        path = self.out / "metrics.jsonl"
        if self.rank != 0 or not path.is_file():
            return
        kept = [line for line in path.read_text().splitlines()
                if line.strip() and json.loads(line).get("step", 0) <= self.step]
        atomic_write_text(path, "".join(line + "\n" for line in kept))

    # -- logging --------------------------------------------------------------------------
    def _log(self, record: dict[str, Any]) -> None:
        if self.rank != 0:
            return
        with open(self.out / "metrics.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if self._tb is not None:
            if record["kind"] == "train":
                for name, value in record["loss"].items():
                    self._tb.add_scalar(f"loss/{name}", value, record["step"])
                self._tb.add_scalar("lr", record["lr"], record["step"])
            else:
                for key in ("AP", "AP0.8", "AP0.4"):
                    self._tb.add_scalar(f"val_{record['split']}/{key}", record[key], record["step"])

    def _open_tensorboard(self) -> None:
        if self.rank != 0:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # optional: only when the tensorboard package is installed
            return
        self._tb = SummaryWriter(str(self.out / "tb"))

    # -- validation -----------------------------------------------------------------------
    def validate(self, epoch: int) -> dict[str, Any] | None:
        """Predict and score the held-out frames (rank 0); the AP record (percent), or None without frames."""
        if self._val_frames is None:
            self._val_frames = val_frames(self.dataset.reader, self.val_scenes, self.config.train.val_frames)
        if self.rank != 0 or not self._val_frames:
            return None
        was_training = self.net.training
        estimator = GraspEstimator(self.net.eval(), self.config, self.device)
        dump = self.out / "val" / f"step_{self.step:07d}"
        predict_frames(estimator, self.dataset.reader, self._val_frames, dump, "uniform", self.config.train.seed)
        results = []
        for scene in sorted({s for s, _ in self._val_frames}):
            anns = [a for s, a in self._val_frames if s == scene]
            results += evaluate_scenes(dump, self.data, [scene], camera=self.dataset.camera, anns=anns)
        split = SplitResult(self.config.train.val_split, results)
        self.net.train(was_training)
        record = {"kind": "val", "step": self.step, "epoch": epoch, "wall_s": round(self.wall_s, 3),
                  "split": split.name, "frames": len(results), "AP": 100 * split.ap,
                  "AP0.8": 100 * split.ap_at(0.8), "AP0.4": 100 * split.ap_at(0.4)}
        self._log(record)
        return record

    # -- the loop -------------------------------------------------------------------------
    def train(self, max_steps: int | None = None, time_budget_s: float | None = None,
              on_step: Callable[[int, dict[str, float]], None] | None = None) -> TrainResult:
        """Run until the last epoch, ``max_steps`` (total, counting resumed steps), the time budget
        (this invocation's wall time) or a stop signal; checkpoint and write the model either way."""
        train = self.config.train
        if self.rank == 0 and self.val_scenes and train.val_frames:
            # the first validation runs after an epoch: a dataset it cannot evaluate fails now instead
            check_model_files(self.data, self.val_scenes, EvalConfig(), camera=self.dataset.camera)
        self.out.mkdir(parents=True, exist_ok=True)
        if self.rank == 0:
            atomic_write_text(self.out / "config.yaml", yaml.safe_dump(to_dict(self.config), sort_keys=False))
        self._open_tensorboard()
        end_step = self.total_steps if max_steps is None else min(self.total_steps, max_steps)
        started = time.monotonic()
        wall_at_start = self.wall_s
        last: dict[str, float] = {}
        autocast = (torch.autocast("cuda", dtype=torch.bfloat16 if train.amp == "bf16" else torch.float16)
                    if train.amp != "none" and self.device.type == "cuda" else contextlib.nullcontext())
        bar = tqdm(total=end_step, initial=self.step, desc="train", unit="step", disable=self.rank != 0,
                   mininterval=1.0 if sys.stderr.isatty() else 30.0, dynamic_ncols=True)
        self.ddp.train()
        stopped_by: str | None = None
        with _StopFlag() as stop:
            while self.step < end_step and stopped_by is None:
                epoch, skip = divmod(self.step, self.steps_per_epoch)
                self._set_bn_momentum(epoch)
                for batch in self._loader(epoch, skip):
                    last = self._step(batch.to(self.device), autocast)
                    if on_step is not None:
                        on_step(self.step, last)
                    bar.update(1)
                    if self.step % train.log_every_steps == 0 or self.step == end_step:
                        self._log({"kind": "train", "step": self.step, "epoch": epoch,
                                   "wall_s": round(self.wall_s, 3), "lr": self.scheduler.get_last_lr()[0],
                                   "loss": last})
                        bar.set_postfix({k: f"{v:.3g}" for k, v in last.items()}, refresh=False)
                    if self.step % train.checkpoint_every_steps == 0:
                        self.save_state()
                    self.wall_s = wall_at_start + time.monotonic() - started
                    stopped_by = self._stop_reason(stop, time_budget_s is not None and
                                                   time.monotonic() - started >= time_budget_s)
                    if stopped_by is None and self.step >= end_step:
                        stopped_by = "max steps" if end_step < self.total_steps else "epochs"
                    if stopped_by is not None:
                        break
                if self.step % self.steps_per_epoch == 0:
                    self.validate(epoch)
        bar.close()
        self.save_state()
        result = TrainResult(step=self.step, epoch=self.step // self.steps_per_epoch, wall_s=self.wall_s,
                             stopped_by=stopped_by or "epochs", last_loss=last,
                             weights_sha256=_weights_sha256(self.net))
        self._finish(result)
        return result

    def _step(self, batch: PairBatch, autocast: Any) -> dict[str, float]:
        """One optimisation step; the loss terms as floats."""
        with autocast:
            terms = self.ddp(batch, self.generator)
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(terms["total"]).backward()
        if self.config.train.grad_clip_norm is not None:
            self.scaler.unscale_(self.optimizer)
            nn.utils.clip_grad_norm_(self.net.parameters(), self.config.train.grad_clip_norm)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        self.step += 1
        values = {k: float(v.detach()) for k, v in terms.items()}
        if not math.isfinite(values["total"]):
            raise FloatingPointError(f"step {self.step}: the loss is {values['total']} (terms {values}); "
                                     "last.pt keeps the last finite state")
        return values

    def _stop_reason(self, stop: _StopFlag, out_of_time: bool) -> str | None:
        """Why to stop now (a signal, the time budget), or None; rank 0 decides for every rank."""
        code = 1 if stop.reason else 2 if out_of_time else 0
        if self.world > 1:
            flag = torch.tensor([code])
            dist.broadcast(flag, src=0)
            code = int(flag)
        return [None, stop.reason or "signal", "time budget"][code]

    def _finish(self, result: TrainResult) -> None:
        """Gather every rank's weight hash; rank 0 writes model.pt, the summary and the loss plot."""
        hashes = [result.weights_sha256]
        if self.world > 1:
            gathered: list[str | None] = [None] * self.world
            dist.all_gather_object(gathered, result.weights_sha256)
            hashes = [str(h) for h in gathered]
        if self.rank != 0:
            return
        metadata = {
            "data": str(self.data), "command": self.command, "steps": result.step, "epochs": result.epoch,
            "wall_s": round(result.wall_s, 1), "stopped_by": result.stopped_by,
            "final_loss": {k: round(v, 5) for k, v in result.last_loss.items()},
            "world_size": self.world, "date": time.strftime("%Y-%m-%d", time.gmtime()),
        }
        if self.init_from is not None:
            metadata["init_from"] = self.init_from
        save_checkpoint(self.out / "model.pt", self.net, self.config, metadata)
        summary = dataclasses.asdict(result) | {"weights_sha256_per_rank": hashes, "world_size": self.world}
        atomic_write_text(self.out / "summary.json", json.dumps(summary, indent=2))
        plot_losses(self.out / "metrics.jsonl", self.out / "loss.png")
        write_training_report(self.out)
        if self._tb is not None:
            self._tb.close()


def plot_losses(metrics: Path, png: Path) -> Path | None:
    """Loss terms (log scale) and validation AP against the step, from ``metrics.jsonl``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not metrics.is_file():
        return None
    records = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    train = [r for r in records if r["kind"] == "train"]
    val = [r for r in records if r["kind"] == "val"]
    if not train:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    steps = [r["step"] for r in train]
    for name in LOSS_TERMS:
        values = [max(r["loss"].get(name, 0.0), 1e-8) for r in train]
        axes[0].plot(steps, values, label=name, linewidth=2.0 if name == "total" else 1.0)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("loss term (unweighted; total weighted)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].grid(alpha=0.3)
    for key in ("AP", "AP0.8", "AP0.4"):
        axes[1].plot([r["step"] for r in val], [r[key] for r in val], marker="o", label=key)
    axes[1].set_xlabel("step")
    axes[1].set_ylabel(f"validation AP [%] ({val[0]['split'] if val else 'none'})")
    axes[1].legend()
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write(png, buffer.getvalue())
    return png
