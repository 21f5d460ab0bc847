"""``mock-view``: render a seeded mock-world scene from two views and write PNGs to look at.

Example::

    mock-view --out runs/mock_view --seed 3 --layout pile --noise configs/world/noise_d435.yaml

Writes ``scene.json`` and, per view k, ``view{k}_color.png``, ``view{k}_depth.png`` (colour-mapped,
black = no return) and ``view{k}_objects.png`` (object colours, grey table, black background).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from estimator.config import ConfigError, int_at_least
from sim.noise import load_noise_config
from sim.objects import ObjectLibrary
from sim.render import PinholeCamera, Render, look_at, object_colors
from sim.scenes import SceneConfig, generate_scene
from sim.world import World

__all__ = ["main", "view_poses"]

_TABLE_GREY = np.array([110, 110, 110], dtype=np.uint8)


def view_poses(distance_m: float = 0.55) -> list[NDArray[np.float64]]:
    """Two camera poses ``T_table_camera`` looking at the workspace centre: front-high and side-low."""
    front = look_at((0.0, -0.55 * distance_m, 0.85 * distance_m), (0.0, 0.0, 0.02))
    side = look_at((0.8 * distance_m, 0.25 * distance_m, 0.5 * distance_m), (0.0, 0.0, 0.02))
    return [front, side]


def depth_png(depth_m: NDArray[np.float32]) -> NDArray[np.uint8]:
    """Colour-map valid depth (turbo, near = red... far = blue range of the frame); 0 -> black."""
    valid = depth_m > 0
    out = np.zeros(depth_m.shape + (3,), dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth_m[valid], [1, 99])
        x = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
        rgb = matplotlib.colormaps["turbo"](1.0 - x)[..., :3]
        out[valid] = (255 * rgb[valid]).astype(np.uint8)
    return out


def objects_png(render: Render) -> NDArray[np.uint8]:
    """Object-id image: each object in its render colour, table grey, background black."""
    ids = render.object_id
    out = np.zeros(ids.shape + (3,), dtype=np.uint8)
    out[ids >= 0] = object_colors(ids[ids >= 0]).astype(np.uint8)
    out[ids == -1] = _TABLE_GREY
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; exit code 0, 1 when the PNGs cannot be written, 2 for a bad noise file or flag."""
    parser = argparse.ArgumentParser(prog="mock-view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory for the PNGs")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="scene seed (default 0)")
    parser.add_argument("--layout", choices=("packed", "pile"), default="packed")
    parser.add_argument("--num-objects", type=int_at_least(1), default=5)
    parser.add_argument("--split", choices=("seen", "novel", "all"), default="seen")
    parser.add_argument("--noise", type=Path, default=None, help="noise YAML (default: exact depth)")
    parser.add_argument("--hd", action="store_true", help="render 1280x720 instead of 640x480")
    parser.add_argument("--cache-dir", type=Path, default=None, help="on-disk cache of processed meshes")
    args = parser.parse_args(argv)
    try:
        return _render(args)
    except ConfigError as exc:
        print(f"mock-view: config error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mock-view: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1


def _render(args: argparse.Namespace) -> int:
    noise = load_noise_config(args.noise) if args.noise else None  # bad input before any work
    library = ObjectLibrary(cache_dir=args.cache_dir)
    config = SceneConfig(layout=args.layout, num_objects=args.num_objects, object_split=args.split)
    scene = generate_scene(library, config, seed=args.seed)
    world = World.from_scene(scene, library)
    camera = PinholeCamera.d435_1280x720() if args.hd else PinholeCamera.d435_640x480()
    args.out.mkdir(parents=True, exist_ok=True)
    scene.save(args.out / "scene.json")
    for k, T in enumerate(view_poses()):
        frame = world.render(T, camera, noise=noise, rng=np.random.default_rng([args.seed, k]))
        Image.fromarray(frame.color).save(args.out / f"view{k}_color.png")
        Image.fromarray(depth_png(frame.depth_m)).save(args.out / f"view{k}_depth.png")
        Image.fromarray(objects_png(frame)).save(args.out / f"view{k}_objects.png")
    names = ", ".join(f"{i} {library.name(i)}" for i in scene.object_ids)
    print(f"scene seed {args.seed} ({args.layout}, {len(scene)} objects: {names}) -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
