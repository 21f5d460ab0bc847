"""Run graspnetAPI 1.2.11's ``GraspNetEval.eval_scene`` on chosen frames; runs in the side venv only.

graspnetAPI's ``eval_scene`` loops ``for ann_id in range(256)`` and opens every frame's dump and
annotation, so it fails on a scene with fewer views.  To evaluate the frames that exist (or a
subset), this binds the name ``range`` in ``graspnetAPI.graspnet_eval`` to a function that yields the
chosen frame ids for ``range(256)`` and is the builtin otherwise; ``eval_scene`` itself runs
unmodified.  Called by ``benchmarks/eval_agreement.py``::

    .venv-graspnetapi/bin/python benchmarks/_graspnetapi_worker.py ROOT DUMP FRAMES_JSON OUT_NPZ CACHE_ROOT

graspnetAPI loads each object's Dex-Net model from ``ROOT/dex_models/XXX.pkl`` when that exists
(its own cache, which ``gen_pickle_dexmodel.py`` writes) and parses ``textured.obj`` and
``textured.sdf`` otherwise.  So that the timing is of the evaluation and the dataset stays as it
is, the worker evaluates CACHE_ROOT: links to ROOT's ``scenes`` and ``models`` plus a
``dex_models`` folder it fills first (missing pickles only).

FRAMES_JSON maps scene ids to annotation ids; OUT_NPZ gets, per frame ``S_A``, ``S_A_acc`` (50, 6),
``S_A_grasps`` (n, 17) and ``S_A_mu`` (n,) (sorted by predicted score, -1 = collision, empty or no
closure), ``seconds`` (wall time of each ``eval_scene`` call, cached models loaded inside it),
``scenes`` and ``cache_seconds`` (building the missing pickles).
"""

import builtins
import contextlib
import io
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np


def build_cache(root: Path, cache_root: Path, scenes: list[int]) -> float:
    """Link ROOT's scenes and models into CACHE_ROOT and pickle the missing Dex-Net models; seconds."""
    from graspnetAPI.utils.eval_utils import load_dexnet_model

    start = time.perf_counter()
    (cache_root / "dex_models").mkdir(parents=True, exist_ok=True)
    for name in ("scenes", "models"):
        link = cache_root / name
        if not link.exists():
            link.symlink_to(root / name, target_is_directory=True)
    lists = [root / "scenes" / f"scene_{s:04d}" / "object_id_list.txt" for s in scenes]
    objects = {int(t) for path in lists for t in path.read_text().split()}
    for obj in sorted(objects):
        path = cache_root / "dex_models" / f"{obj:03d}.pkl"
        if not path.exists():
            model = load_dexnet_model(str(root / "models" / f"{obj:03d}" / "textured"))
            with path.open("wb") as fh:
                pickle.dump(model, fh)
    return time.perf_counter() - start


def main() -> None:
    root, dump, frames_json, out, cache_root = sys.argv[1:6]
    import graspnetAPI.graspnet_eval as api

    frames = {int(s): [int(a) for a in anns] for s, anns in json.loads(Path(frames_json).read_text()).items()}
    cache_seconds = build_cache(Path(root), Path(cache_root), list(frames))
    evaluator = api.GraspNetEval(cache_root, "realsense", split="custom")
    arrays, seconds = {}, []
    for scene, anns in frames.items():
        api.range = lambda *a, _anns=anns: iter(_anns) if a == (256,) else builtins.range(*a)
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # eval_scene prints a progress line per frame
            acc, grasps, mus, _ = evaluator.eval_scene(scene, dump, return_list=True)
        seconds.append(time.perf_counter() - start)
        del api.range
        for ann, a, g, m in zip(anns, acc, grasps, mus):
            arrays[f"{scene}_{ann}_acc"] = np.asarray(a, dtype=np.float64)
            arrays[f"{scene}_{ann}_grasps"] = np.asarray(g, dtype=np.float32).reshape(-1, 17)
            arrays[f"{scene}_{ann}_mu"] = np.asarray(m, dtype=np.float64).reshape(-1)
    np.savez(out, seconds=np.array(seconds), scenes=np.array(list(frames)), cache_seconds=cache_seconds, **arrays)


if __name__ == "__main__":
    main()
