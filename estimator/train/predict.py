"""``grasp-predict``: run a checkpoint on every frame of a split and write graspnetAPI dumps.

For each reference frame the aux view is drawn as in the paper's test protocol: uniformly among
the scene's other views (``--aux-policy uniform``, seeded per frame by ``--seed``, scene and
view, so every checkpoint sees the same pairs), or the next view of the scene (``fixed``).
Both clouds are the frame's masked depth points (GSNet's workspace mask) in their own camera
frames; the estimator samples, predicts in the reference frame, removes colliding grasps and
applies NMS.  Dumps are ``OUT/scene_XXXX/{camera}/NNNN.npy`` ((N, 17) float32) plus
``OUT/pairs.csv`` (scene, ref, aux, grasps, seconds), ready for ``grasp-eval``.

Example:
    grasp-predict --checkpoint checkpoints/cpu_small_crossview.pt --data data/cpu --split test_seen \\
        --out runs/dump_seen
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from estimator.config import ConfigError, int_at_least
from estimator.data.layout import SPLITS_HELP, resolve_splits, split_scenes
from estimator.data.pairs import ViewPolicy, choose_aux_view, relative_pose
from estimator.data.reader import DatasetFileError, GraspNetReader, WorkspaceConfig
from estimator.evaluate import dump_path
from estimator.inference import GraspEstimator
from estimator.io import atomic_write, atomic_write_text

__all__ = ["AuxPolicy", "aux_view_for", "main", "predict_frames"]

AuxPolicy = Literal["uniform", "fixed"]


def aux_view_for(reader: GraspNetReader, scene: int, ann: int, policy: AuxPolicy, seed: int) -> int:
    """The aux view of reference frame (scene, ann): reproducible from ``seed`` alone."""
    poses = reader.camera_poses(scene)
    if policy == "fixed":
        return (ann + 1) % len(poses)
    return choose_aux_view(poses, ann, ViewPolicy("uniform"), np.random.default_rng([seed, scene, ann]))


def predict_frames(
    estimator: GraspEstimator,
    reader: GraspNetReader,
    frames: Sequence[tuple[int, int]],
    out: Path,
    policy: AuxPolicy = "uniform",
    seed: int = 0,
    workspace: WorkspaceConfig | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """Predict every (scene, ann) of ``frames`` and write its dump under ``out``.

    Returns one row per frame: scene, ref, aux, grasps, seconds (the ``predict`` call alone).
    """
    workspace = workspace or WorkspaceConfig()
    rows = []
    for scene, ann in tqdm(frames, desc="predict", unit="frame", disable=not progress):
        aux_ann = aux_view_for(reader, scene, ann, policy, seed)
        ref_frame, aux_frame = reader.frame(scene, ann), reader.frame(scene, aux_ann)
        ref = ref_frame.cloud()[ref_frame.mask(workspace)]
        aux = aux_frame.cloud()[aux_frame.mask(workspace)]
        T_ref_aux = relative_pose(reader.camera_poses(scene), ann, aux_ann)
        start = time.perf_counter()
        grasps = estimator.predict(ref, aux, T_ref_aux)
        seconds = time.perf_counter() - start
        buffer = io.BytesIO()
        np.save(buffer, grasps.to_array(np.float32))
        atomic_write(dump_path(out, scene, reader.camera, ann), buffer.getvalue())
        rows.append({"scene": scene, "ref": ann, "aux": aux_ann, "grasps": len(grasps), "seconds": seconds})
    return rows


def write_pairs_csv(path: Path, rows: Sequence[dict[str, float]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=["scene", "ref", "aux", "grasps", "seconds"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, text.getvalue())


def main(argv: Sequence[str] | None = None) -> int:
    from estimator.inference import load

    parser = argparse.ArgumentParser(prog="grasp-predict", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True, type=Path, help="a checkpoint written by grasp-train")
    parser.add_argument("--data", required=True, type=Path, help="dataset root in the GraspNet layout")
    parser.add_argument("--split", required=True, help="split name, e.g. test_seen")
    parser.add_argument("--splits", default=None, help=SPLITS_HELP)
    parser.add_argument("--out", required=True, type=Path, help="dump root (scene_XXXX/{camera}/NNNN.npy)")
    parser.add_argument("--aux-policy", choices=["uniform", "fixed"], default="uniform",
                        help="uniform: any other view, seeded (the paper's protocol); fixed: the next view")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of the aux-view draw (>= 0)")
    parser.add_argument("--camera", default="realsense", choices=["realsense", "kinect"])
    parser.add_argument("--anns", nargs="*", type=int, default=None, help="annotation ids (default: all)")
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda:0")
    args = parser.parse_args(argv)
    try:
        splits, _ = resolve_splits(args.splits, args.data)
        scenes = split_scenes(args.split, splits)
        reader = GraspNetReader(args.data, camera=args.camera)
        frames = [(s, a) for s in scenes for a in (args.anns if args.anns is not None else reader.ann_ids(s))]
        estimator = load(args.checkpoint, device=args.device)
        rows = predict_frames(estimator, reader, frames, args.out, args.aux_policy, args.seed, progress=True)
        write_pairs_csv(args.out / "pairs.csv", rows)
    except (DatasetFileError, ConfigError, KeyError, FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"grasp-predict: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"grasp-predict: error: cannot write the dumps: {exc}", file=sys.stderr)
        return 1
    mean_s = float(np.mean([r["seconds"] for r in rows])) if rows else 0.0
    print(f"wrote {len(rows)} dumps to {args.out} (mean predict {mean_s:.3f} s/frame); "
          f"score them with: grasp-eval --dump {args.out} --data {args.data} --split {args.split}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
