"""``grasp-train``: train the cross-view (or single-view / pre-fusion) grasp network.

Examples:
    # CPU smoke run on the mini preset (minutes)
    grasp-datagen --out data/mini --preset mini
    grasp-train --config configs/estimator/tiny.yaml --data data/mini --out runs/train_smoke --max-steps 20

    # the shipped cpu_small model (one core, about 85 minutes, resumable)
    grasp-train --config configs/estimator/cpu_small.yaml --data data/cpu --out runs/cpu_small_crossview \\
        --threads 1 --max-steps 6210
    grasp-train ... --resume          # continue after a stop, a crash or the time budget

    # the single-view model of the same size and steps: any config key can be overridden
    grasp-train --config configs/estimator/cpu_small.yaml --set model.fusion=none --set loss.spacon=false \\
        --set loss.dirdis=false --data data/cpu --out runs/cpu_small_single --threads 1 --max-steps 6210

    # fine-tune the shipped model on views like the app's (straight down + ~45 deg)
    grasp-datagen --out data/topdown --preset topdown --workers 2
    grasp-train --config configs/estimator/cpu_small.yaml --data data/topdown \\
        --init checkpoints/cpu_small_crossview.pt --out runs/cpu_small_topdown --time-budget-min 45

    # GraspNet-1Billion on 8 GPUs (one node)
    torchrun --nproc_per_node 8 -m estimator.train.cli --config configs/estimator/paper.yaml \\
        --data /data/graspnet --out runs/paper --device cuda

Exit codes: 0 trained (or stopped cleanly by a signal or the budget, with ``last.pt`` written),
1 training failed (a non-finite loss), 2 bad input (config, data, checkpoint, command line).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.distributed as dist
import yaml

from estimator.config import ConfigError, from_dict, int_at_least, load_yaml
from estimator.data.layout import SPLITS_HELP, resolve_splits, split_scenes
from estimator.data.reader import DatasetFileError
from estimator.model.checkpoint import CheckpointError
from estimator.model.config import EstimatorConfig

__all__ = ["main"]


def _device(name: str) -> str:
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError("--device cuda, but torch sees no CUDA device (is the CUDA build of torch installed?)")
        return f"cuda:{local}"
    if name != "cpu" and not name.startswith("cuda:"):
        raise ConfigError(f"--device must be auto, cpu, cuda or cuda:N, got {name!r}")
    return name


def load_config_with_overrides(path: Path, overrides: Sequence[str]) -> EstimatorConfig:
    """The estimator config at ``path`` with dotted ``KEY=VALUE`` overrides (YAML values) applied
    before the strict load, so a wrong key or value is reported like one in the file."""
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError("expected a mapping at the top level", source=str(path))
    for item in overrides:
        key, sep, value = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(parts):
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. model.fusion=none")
        node = data
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part!r} is not a section", source=str(path))
        try:
            node[parts[-1]] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item!r}: the value is not YAML ({exc})") from None
    return from_dict(EstimatorConfig, data, source=f"{path}" + (" with --set" if overrides else ""))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grasp-train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    p.add_argument("--config", required=True, type=Path, help="estimator YAML (configs/estimator/*.yaml)")
    p.add_argument("--data", required=True, type=Path, help="dataset root in the GraspNet layout")
    p.add_argument("--out", required=True, type=Path, help="output folder (checkpoints, metrics, plots)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. model.fusion=none (YAML value; repeatable)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--init", type=Path, default=None, metavar="CKPT",
                   help="fine-tune: start from this checkpoint's weights (its network must match --config's); "
                        "optimizer and schedules start fresh")
    p.add_argument("--epochs", type=int_at_least(1), default=None, help="override train.epochs")
    p.add_argument("--max-steps", type=int_at_least(1), default=None, help="stop after this many steps in all")
    p.add_argument("--time-budget-min", type=float, default=None,
                   help="stop (with a checkpoint) after this many minutes of this invocation")
    p.add_argument("--splits", default=None, help=SPLITS_HELP)
    p.add_argument("--train-split", default="train", help="split to train on (default: train)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda (cuda:LOCAL_RANK under torchrun) or cuda:N")
    p.add_argument("--threads", type=int_at_least(1), default=None, help="torch CPU threads (default: torch's)")
    return p


def _distributed() -> bool:
    """Whether this process is one rank of several (torchrun sets WORLD_SIZE)."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def main(argv: Sequence[str] | None = None) -> int:
    code = _train(argv)
    if _distributed():
        # A DistributedDataParallel, once built, keeps the gloo process group and its threads alive
        # past destroy_process_group (torch 2.13, measured: the group's threads outlive the freed DDP).
        # The interpreter's teardown with those threads running is the likely cause of a finished rank
        # aborting now and then (once in CI: "terminate called without an active exception" after the
        # last step). Every file is written and closed by now, so a rank leaves without that teardown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _train(argv: Sequence[str] | None) -> int:
    args = _parser().parse_args(argv)
    if args.time_budget_min is not None and not args.time_budget_min > 0:
        _parser().error(f"--time-budget-min must be > 0, got {args.time_budget_min}")
    if args.init is not None and args.resume:
        _parser().error("--init starts a new run and --resume continues one (its weights are in last.pt): pass one")
    from estimator.train.trainer import Trainer

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    distributed = _distributed()
    try:
        config = load_config_with_overrides(args.config, args.set)
        if args.epochs is not None:
            config = dataclasses.replace(config, train=dataclasses.replace(config.train, epochs=args.epochs))
        device = _device(args.device)
        if distributed:
            backend = "nccl" if device.startswith("cuda") else "gloo"
            if device.startswith("cuda"):
                torch.cuda.set_device(torch.device(device))
            dist.init_process_group(backend=backend)
        splits, _ = resolve_splits(args.splits, args.data)
        train_scenes = split_scenes(args.train_split, splits)
        val_split = config.train.val_split
        val_scenes = split_scenes(val_split, splits) if val_split in splits and config.train.val_frames else []
        if args.resume and not (args.out / "last.pt").is_file():
            raise FileNotFoundError(f"--resume: no {args.out / 'last.pt'} to continue from")
        if not args.resume and (args.out / "last.pt").exists():
            raise FileExistsError(f"{args.out} already holds a run (last.pt): pass --resume to continue it "
                                  "or choose another --out")
        command = shlex.join(["grasp-train", *(sys.argv[1:] if argv is None else argv)])
        trainer = Trainer(config, args.data, args.out, train_scenes, val_scenes, device=device, command=command)
        if args.resume:
            trainer.load_state(args.out / "last.pt")
        elif args.init is not None:
            trainer.init_weights(args.init)
        budget = None if args.time_budget_min is None else 60.0 * args.time_budget_min
        result = trainer.train(max_steps=args.max_steps, time_budget_s=budget)
    except (ConfigError, DatasetFileError, CheckpointError, FileNotFoundError, FileExistsError, KeyError,
            ValueError) as exc:
        print(f"grasp-train: error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"grasp-train: training diverged: {exc}", file=sys.stderr)
        return 1
    finally:
        if distributed and dist.is_initialized():
            dist.destroy_process_group()
    if trainer.rank == 0:
        loss = ", ".join(f"{k} {v:.4g}" for k, v in result.last_loss.items())
        print(f"grasp-train: {result.step} steps ({result.epoch} epochs, {result.wall_s / 60:.1f} min), "
              f"stopped by {result.stopped_by}; last loss: {loss}")
        print(f"wrote {args.out}/model.pt (weights + config), last.pt (resume state), metrics.jsonl, loss.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
