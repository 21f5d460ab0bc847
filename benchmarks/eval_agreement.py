"""Agreement of ``grasp-eval`` with graspnetAPI 1.2.11 on the same dumps, and both evaluators' speed.

Run::

    .venv/bin/python benchmarks/eval_agreement.py --data data/cpu --preset cpu
    .venv/bin/python benchmarks/eval_agreement.py --data data/cpu --preset cpu --dump learned=runs/dump

Steps:

1. builds (once; a stamp records the requirements' hash) ``.venv-graspnetapi``: Python 3.11, numpy
   1.23.5 and Cython, ``grasp_nms`` from its source package without build isolation, then the
   pinned set of ``benchmarks/graspnetapi-requirements.txt`` (graspnetAPI 1.2.11 included) with
   ``--no-deps``;
2. adds the GraspNet model files the evaluators read (``estimator.data.models``: mesh
   ``nontextured.ply``, ``textured.sdf``) to every object of the dataset that lacks them (then
   ``grasp-eval`` and graspnetAPI can evaluate any of its scenes);
3. picks ``--frames-per-scene`` evenly spaced frames of ``--scenes`` test scenes (evenly spaced
   among those with at least ``--min-objects`` objects) and writes three dumps of them under
   ``--work``: ``ground_truth`` (the 100 lowest-mu labelled grasps per object that are
   collision-free in the scene, score 1.1 - mu less a distinct tie-break below 1e-3),
   ``perturbed`` (those rotated 5-30 deg about a random axis through the grasp point and moved
   3 mm, same scores) and ``random`` (200 random
   grasps near the objects); ``--dump NAME=DIR`` adds dumps made elsewhere (e.g. a trained
   model's), which must hold those frames;
4. evaluates each dump with ``grasp-eval``'s protocol (1 process) and with graspnetAPI's
   ``GraspNetEval.eval_scene`` in the side venv (1 process; ``benchmarks/_graspnetapi_worker.py``
   runs it unmodified on the chosen frames, see there for its 256-frame loop), one after the other;
5. writes the "eval_agreement" section of ``benchmarks/RESULTS.md``: AP, AP0.8 and AP0.4 of both,
   the per-frame AP differences, the share of evaluated grasps (matched by their 17 numbers) with
   the same friction level or the same failure, and both evaluators' wall time per frame (model
   loading included, the same frames, measured in the same run).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

# Run as a script: its own folder gives _results, the repository root gives the packages.
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _results import write_section  # noqa: E402

from estimator.data.layout import GraspNetLayout  # noqa: E402
from estimator.data.models import ply_counts, write_model_files  # noqa: E402
from estimator.data.reader import GraspNetReader  # noqa: E402
from estimator.evaluate import EvalConfig, FrameResult, SplitResult, dump_path, evaluate_scenes  # noqa: E402
from estimator.geometry import transform_points  # noqa: E402
from estimator.grasp import GraspSet  # noqa: E402
from sim.datagen import load_preset  # noqa: E402

REQUIREMENTS = Path(__file__).with_name("graspnetapi-requirements.txt")
WORKER = Path(__file__).with_name("_graspnetapi_worker.py")
BUILD_PINS = ["numpy==1.23.5", "Cython==3.0.12", "setuptools==65.5.0", "wheel==0.45.1"]
PIP_TIMEOUT_S = 1800


# --- the side environment ------------------------------------------------------------------
def _run(cmd: list[str], timeout: float) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, timeout=timeout)


def ensure_side_venv(venv: Path, python: str) -> Path:
    """Create (or keep) the graspnetAPI venv; returns its interpreter."""
    stamp = venv / ".crossgrasp-stamp"
    want = hashlib.sha256((REQUIREMENTS.read_text() + " ".join(BUILD_PINS)).encode()).hexdigest()
    py = venv / "bin" / "python"
    if stamp.is_file() and stamp.read_text().strip() == want and py.is_file():
        return py
    if not py.is_file():
        _run([python, "-m", "venv", str(venv)], 300)
    pip = [str(py), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    _run([*pip, "--no-deps", *BUILD_PINS], PIP_TIMEOUT_S)
    _run([*pip, "--no-deps", "--no-build-isolation", "grasp_nms==1.0.2"], PIP_TIMEOUT_S)
    _run([*pip, "--no-deps", "-r", str(REQUIREMENTS)], PIP_TIMEOUT_S)
    _run([str(py), "-c", "from graspnetAPI import GraspNetEval"], 600)
    stamp.write_text(want + "\n")
    return py


# --- dumps -----------------------------------------------------------------------------------
def ground_truth(reader: GraspNetReader, scene: int, ann: int, per_object: int = 100) -> GraspSet:
    """The reader's labelled grasps (the ``per_object`` lowest-mu collision-free ones per object, camera frame)."""
    g = reader.labelled_grasps(scene, ann, per_object)
    # mu has ten levels, so scores tie; both evaluators sort by score (graspnetAPI with an unstable argsort)
    # before the 10-per-object cap and NMS, so ties would let them evaluate different grasps.  Distinct
    # scores, 1e-3 apart at most, keep the mu order and make the choice the same.
    return GraspSet(g.score - 1e-3 * np.arange(len(g)) / max(len(g), 1), g.width, g.height, g.depth, g.rotation,
                    g.translation, g.object_id)


def perturbed(g: GraspSet, rng: np.random.Generator) -> GraspSet:
    """Each grasp rotated 5-30 deg about a random axis through its point and moved 3 mm."""
    n = len(g)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    turn = Rotation.from_rotvec(axis * np.deg2rad(rng.uniform(5.0, 30.0, n))[:, None]).as_matrix()
    shift = rng.normal(size=(n, 3))
    shift *= 0.003 / np.linalg.norm(shift, axis=1, keepdims=True)
    return GraspSet(g.score, g.width, g.height, g.depth, turn @ g.rotation, g.translation + shift, g.object_id)


def random_grasps(reader: GraspNetReader, scene: int, ann: int, rng: np.random.Generator, n: int = 200) -> GraspSet:
    """Random grasps at points within ~1 cm of the posed objects."""
    meta = reader.meta(scene, ann)
    pts = np.concatenate([transform_points(T, reader.model_points(int(o)))
                          for o, T in zip(meta.object_ids, meta.poses)])
    return GraspSet.create(
        score=rng.random(n), width=rng.uniform(0.02, 0.1, n), depth=rng.choice([0.01, 0.02, 0.03, 0.04], n),
        rotation=Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix(),
        translation=pts[rng.integers(len(pts), size=n)] + rng.normal(0.0, 0.01, (n, 3)),
    )


def write_dumps(reader: GraspNetReader, frames: dict[int, list[int]], work: Path) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    dumps = {name: work / "dumps" / name for name in ("ground_truth", "perturbed", "random")}
    for scene, anns in frames.items():
        for ann in anns:
            gt = ground_truth(reader, scene, ann)
            for name, g in (("ground_truth", gt), ("perturbed", perturbed(gt, rng)),
                            ("random", random_grasps(reader, scene, ann, rng))):
                path = dump_path(dumps[name], scene, "realsense", ann)
                path.parent.mkdir(parents=True, exist_ok=True)
                np.save(path, g.to_array())
    return dumps


# --- data and frames ------------------------------------------------------------------------
def _model_job(args: tuple[Path, int, int]) -> int:
    root, obj, dense_vertices = args
    write_model_files(GraspNetLayout(root), obj, None, dense_vertices)
    return obj


def ensure_model_files(root: Path, objects: list[int], dense_vertices: int, workers: int) -> int:
    """Add the missing model files of ``objects``; returns how many objects needed them."""
    layout = GraspNetLayout(root)

    def complete(obj: int) -> bool:
        ply = layout.path("model_points", obj=obj)
        return (layout.path("model_sdf", obj=obj).is_file() and ply.is_file()
                and ply_counts(ply.read_bytes()).get("face", 0) > 0)

    todo = [o for o in objects if not complete(o)]
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        list(pool.map(_model_job, [(root, o, dense_vertices) for o in todo]))
    return len(todo)


def choose_frames(
    reader: GraspNetReader, scenes: list[int], count: int, per_scene: int, min_objects: int
) -> dict[int, list[int]]:
    """``per_scene`` evenly spaced frames of ``count`` scenes evenly spaced among those with enough objects."""
    eligible = [s for s in scenes if len(reader.object_ids(s)) >= min_objects]
    chosen = [eligible[i] for i in np.unique(np.round(np.linspace(0, len(eligible) - 1, count)).astype(int))]
    frames = {}
    for s in chosen:
        anns = reader.ann_ids(s)
        pick = np.unique(np.round(np.linspace(0, len(anns) - 1, per_scene)).astype(int))
        frames[s] = [anns[i] for i in pick]
    return frames


# --- evaluation and comparison --------------------------------------------------------------------
def run_ours(dump: Path, data: Path, frames: dict[int, list[int]]) -> tuple[dict[tuple[int, int], FrameResult], float]:
    cfg = EvalConfig()
    start = time.perf_counter()
    out = {}
    for scene, anns in frames.items():
        for f in evaluate_scenes(dump, data, [scene], anns=anns, cfg=cfg):
            out[(f.scene, f.ann)] = f
    return out, time.perf_counter() - start


def run_graspnetapi(py: Path, dump: Path, data: Path, frames: dict[int, list[int]], work: Path, timeout: float) -> dict:
    spec = work / f"{dump.name}.frames.json"
    spec.write_text(json.dumps({str(s): a for s, a in frames.items()}))
    out = work / f"{dump.name}.graspnetapi.npz"
    log = work / f"{dump.name}.graspnetapi.log"
    with log.open("w") as fh:
        subprocess.run([str(py), str(WORKER), str(data.resolve()), str(dump.resolve()), str(spec), str(out),
                        str((work / "graspnetapi_root").resolve())],
                       check=True, timeout=timeout, stdout=fh, stderr=subprocess.STDOUT)
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def _keys(rows: np.ndarray) -> list[bytes]:
    return [r.tobytes() for r in np.asarray(rows, dtype=np.float32)]


def compare(ours: dict[tuple[int, int], FrameResult], api: dict, frames: dict[int, list[int]]) -> dict:
    ap_diff, same, total = [], 0, 0
    api_acc = []
    for scene, anns in frames.items():
        for ann in anns:
            f = ours[(scene, ann)]
            acc = api[f"{scene}_{ann}_acc"]
            api_acc.append(acc)
            ap_diff.append(float(f.accuracy.mean() - acc.mean()))
            mine = dict(zip(_keys(f.grasps), f.mu))
            theirs = dict(zip(_keys(api[f"{scene}_{ann}_grasps"]), api[f"{scene}_{ann}_mu"]))
            keys = set(mine) | set(theirs)
            total += len(keys)
            same += sum(1 for k in keys if k in mine and k in theirs and abs(mine[k] - theirs[k]) < 1e-9)
    acc_api = np.stack(api_acc)
    ours_split = SplitResult("ours", [ours[(s, a)] for s, anns in frames.items() for a in anns])
    diff = np.abs(ap_diff)
    return {
        "ours": (ours_split.ap, ours_split.ap_at(0.8), ours_split.ap_at(0.4)),
        "api": (float(acc_api.mean()), float(acc_api[..., 3].mean()), float(acc_api[..., 1].mean())),
        "frame_diff_max": float(diff.max()), "frame_diff_mean": float(diff.mean()),
        "same": same, "grasps": total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("data/cpu"), help="dataset root (grasp-datagen output)")
    parser.add_argument("--preset", default="cpu", help="the preset the data was made with (its test splits)")
    parser.add_argument("--scenes", type=int, default=8, help="test scenes, evenly spaced over the test splits")
    parser.add_argument("--frames-per-scene", type=int, default=4)
    parser.add_argument("--min-objects", type=int, default=3)
    parser.add_argument("--dump", action="append", default=[], metavar="NAME=DIR", help="extra dump to compare")
    parser.add_argument("--work", type=Path, default=Path("runs/eval_agreement"), help="dumps and raw results")
    parser.add_argument("--venv", type=Path, default=ROOT / ".venv-graspnetapi")
    parser.add_argument("--python", default="python3.11", help="interpreter that creates the side venv")
    parser.add_argument("--workers", type=int, default=2, help="processes that write missing model files")
    parser.add_argument("--timeout", type=float, default=7200.0, help="limit of one graspnetAPI run [s]")
    args = parser.parse_args()
    extra = {}
    for item in args.dump:
        name, sep, folder = item.partition("=")
        if not sep or not name or not Path(folder).is_dir():
            parser.error(f"--dump expects NAME=DIR with an existing DIR, got {item!r}")
        extra[name] = Path(folder)
    preset = load_preset(args.preset)
    py = ensure_side_venv(args.venv, args.python)
    reader = GraspNetReader(args.data)
    tests = sorted({s for name, (a, b) in preset.splits.items() if name.startswith("test_") for s in range(a, b + 1)})
    frames = choose_frames(reader, tests, args.scenes, args.frames_per_scene, args.min_objects)
    n_frames = sum(len(a) for a in frames.values())
    objects = sorted({int(o) for s in frames for o in reader.object_ids(s)})
    every = sorted(int(p.name) for p in (args.data / "models").iterdir() if p.name.isdigit())
    added = ensure_model_files(args.data, every, preset.labels.model_points, args.workers)
    args.work.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(args.work / "graspnetapi_root", ignore_errors=True)  # its Dex-Net pickles: built anew
    dumps = {**write_dumps(reader, frames, args.work), **extra}
    load = os.getloadavg()[0]
    rows, done, t_cache = [], True, 0.0
    for name, dump in dumps.items():
        ours, t_ours = run_ours(dump, args.data, frames)
        start = time.perf_counter()
        api = run_graspnetapi(py, dump, args.data, frames, args.work, args.timeout)
        t_api_wall = time.perf_counter() - start
        t_api = float(api["seconds"].sum())
        t_cache += float(api["cache_seconds"])
        c = compare(ours, api, frames)
        share = c["same"] / max(c["grasps"], 1)
        ok = abs(c["ours"][0] - c["api"][0]) <= 0.01 and share >= 0.97
        done &= ok
        rows.append(f"| {name} | {' / '.join(f'{v:.3f}' for v in c['ours'])} | "
                    f"{' / '.join(f'{v:.3f}' for v in c['api'])} | {c['ours'][0] - c['api'][0]:+.4f} | "
                    f"{c['frame_diff_max']:.3f} / {c['frame_diff_mean']:.4f} | {100 * share:.1f} % of {c['grasps']} | "
                    f"{t_ours / n_frames:.3f} | {t_api / n_frames:.2f} | {t_api / t_ours:.0f}x |")
        print(rows[-1], f"(graspnetAPI process {t_api_wall:.0f} s)", flush=True)
    lines = [
        f"- data: `{args.data}` ({args.preset} preset), test scenes with >= {args.min_objects} objects: "
        f"{len(frames)} scenes x {args.frames_per_scene} frames = {n_frames} frames, {len(objects)} objects (scenes "
        f"{', '.join(map(str, frames))}); model files added to {added} of the dataset's {len(every)} objects",
        "- graspnetAPI 1.2.11 `GraspNetEval.eval_scene` unmodified, in `.venv-graspnetapi` (numpy 1.23.5); its loop "
        "over 256 frames is pointed at the chosen frames (`benchmarks/_graspnetapi_worker.py`)",
        f"- time per frame: wall time of one process each, run one after the other, object models parsed once per "
        f"process (ours: `textured.sdf` text, cached in the process; graspnetAPI: its own `dex_models/XXX.pkl` "
        f"cache, built before the timed `eval_scene` calls in {t_cache:.0f} s, then loaded per scene); shared "
        f"machine, load average {load:.1f} at the start: the ratio is the comparable number",
        "",
        "| dump | ours AP / AP0.8 / AP0.4 | graspnetAPI AP / AP0.8 / AP0.4 | AP diff | per-frame AP diff max / mean "
        "| same friction level (or failure) | ours s/frame | graspnetAPI s/frame | speed ratio |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"- goal (|AP diff| <= 0.01 and >= 97 % same level on every dump): {'met' if done else 'NOT met'}",
    ]
    print("\n".join(lines))
    write_section("eval_agreement", lines)


if __name__ == "__main__":
    main()
