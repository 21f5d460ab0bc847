"""The GraspNet-1Billion file layout: the one list of paths the generator writes and the reader opens.

Every path is relative to the dataset root and is built from a template with the fields
``scene`` (int, scene_XXXX), ``camera`` ("realsense" | "kinect"), ``ann`` (int, annotation /
frame index NNNN) and ``obj`` (int, 0-based object id, XXX).  All templates below exist in the
real dataset as documented by graspnetAPI, except ``graspness``, which GSNet's
``generate_graspness.py`` writes into the dataset root (``origin = "gsnet"``).

A dataset written by ``grasp-datagen`` also holds two files of its own at the root:
``manifest.yaml`` (the preset it was generated with, see ``sim.datagen``) and
``splits.yaml`` (its scene splits, a ``splits`` mapping of inclusive ``[first, last]`` scene
ids), which the reader and ``grasp-eval`` use; the real dataset has neither.

Example:
    >>> layout = GraspNetLayout("/data/graspnet")
    >>> layout.path("depth", scene=3, ann=17).as_posix()
    '/data/graspnet/scenes/scene_0003/realsense/depth/0017.png'
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from estimator.config import ConfigError, load_yaml

__all__ = ["CAMERAS", "GRASPNET_SPLITS", "LAYOUT", "MANIFEST_FILE", "SPLITS_FILE", "GraspNetLayout", "LayoutEntry",
           "SPLITS_HELP", "load_splits", "resolve_splits", "split_scenes"]

CAMERAS = ("realsense", "kinect")

# GraspNet-1Billion's scene splits, inclusive ranges (graspnetAPI).
GRASPNET_SPLITS: dict[str, tuple[int, int]] = {
    "train": (0, 99),
    "test": (100, 189),
    "test_seen": (100, 129),
    "test_similar": (130, 159),
    "test_novel": (160, 189),
}


# grasp-datagen's own files at the dataset root (module docstring).
MANIFEST_FILE = "manifest.yaml"
SPLITS_FILE = "splits.yaml"


def load_splits(path: str | Path) -> dict[str, tuple[int, int]]:
    """Scene splits from a YAML with a top-level ``splits`` mapping (a preset or a dataset's ``splits.yaml``).

    Raises:
        ConfigError: unreadable file, no ``splits`` mapping, or a range that is not ``[first, last]``
            integers with first <= last; the message names the file and key.
    """
    data = load_yaml(path)
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        raise ConfigError("expected a top-level 'splits' mapping", source=str(path))
    out = {}
    for name, rng in data["splits"].items():
        if not (isinstance(rng, list) and len(rng) == 2 and all(type(v) is int and v >= 0 for v in rng)
                and rng[0] <= rng[1]):
            raise ConfigError(f"must be [first, last] scene ids, got {rng!r}", source=str(path), key=f"splits.{name}")
        out[str(name)] = (rng[0], rng[1])
    return out


SPLITS_HELP = ("'graspnet' (GraspNet-1Billion's) or a YAML with a 'splits' mapping (configs/data/*.yaml); "
               "default: DATA/splits.yaml (grasp-datagen writes it), else 'graspnet'")


def resolve_splits(arg: str | None, root: str | Path) -> tuple[dict[str, tuple[int, int]], str]:
    """The scene splits of the dataset at ``root`` and where they came from, for every ``--splits`` flag.

    ``arg`` (``graspnet`` or a YAML with a ``splits`` mapping) wins; without it the dataset's own
    ``splits.yaml`` (written by grasp-datagen), else GraspNet-1Billion's splits.

    Raises:
        ConfigError: a malformed splits file (file and key named).
    """
    if arg == "graspnet":
        return dict(GRASPNET_SPLITS), "--splits graspnet"
    if arg is not None:
        return load_splits(arg), f"--splits {arg}"
    own = GraspNetLayout(root).splits_path
    if own.is_file():
        return load_splits(own), str(own)
    return dict(GRASPNET_SPLITS), "GraspNet-1Billion's splits (the dataset has no splits.yaml)"


def split_scenes(name: str, splits: dict[str, tuple[int, int]]) -> list[int]:
    """Scene ids of split ``name`` from inclusive ``(first, last)`` ranges."""
    if name not in splits:
        raise KeyError(f"unknown split {name!r} (known: {', '.join(splits)})")
    first, last = splits[name]
    return list(range(first, last + 1))


@dataclass(frozen=True)
class LayoutEntry:
    """One kind of file: its template and who produces it in the real dataset."""

    key: str
    template: str
    origin: Literal["dataset", "gsnet"] = "dataset"

    @property
    def pattern(self) -> re.Pattern[str]:
        """Regex matching a relative POSIX path of this kind."""
        regex = re.escape(self.template)
        for field, sub in (
            (r"\{scene:04d\}", r"(?P<scene>\d{4})"),
            (r"\{ann:04d\}", r"(?P<ann>\d{4})"),
            (r"\{obj:03d\}", r"(?P<obj>\d{3})"),
            (r"\{camera\}", r"(?P<camera>realsense|kinect)"),
        ):
            regex = regex.replace(field, sub)
        return re.compile(f"^{regex}$")


_SCENE = "scenes/scene_{scene:04d}"
_CAM = _SCENE + "/{camera}"
LAYOUT: dict[str, LayoutEntry] = {
    e.key: e
    for e in (
        LayoutEntry("object_id_list", _SCENE + "/object_id_list.txt"),
        LayoutEntry("rgb", _CAM + "/rgb/{ann:04d}.png"),
        LayoutEntry("depth", _CAM + "/depth/{ann:04d}.png"),
        LayoutEntry("label", _CAM + "/label/{ann:04d}.png"),
        LayoutEntry("meta", _CAM + "/meta/{ann:04d}.mat"),
        LayoutEntry("annotation", _CAM + "/annotations/{ann:04d}.xml"),
        LayoutEntry("camK", _CAM + "/camK.npy"),
        LayoutEntry("camera_poses", _CAM + "/camera_poses.npy"),
        LayoutEntry("cam0_wrt_table", _CAM + "/cam0_wrt_table.npy"),
        LayoutEntry("model_points", "models/{obj:03d}/nontextured.ply"),
        LayoutEntry("model_mesh", "models/{obj:03d}/textured.obj"),
        LayoutEntry("model_sdf", "models/{obj:03d}/textured.sdf"),
        LayoutEntry("grasp_label", "grasp_label/{obj:03d}_labels.npz"),
        LayoutEntry("collision_label", "collision_label/scene_{scene:04d}/collision_labels.npz"),
        LayoutEntry("graspness", "graspness/scene_{scene:04d}/{camera}/{ann:04d}.npy", origin="gsnet"),
    )
}


class GraspNetLayout:
    """Paths of one dataset root for one camera."""

    def __init__(self, root: str | Path, camera: str = "realsense") -> None:
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        self.root = Path(root)
        self.camera = camera

    def relpath(self, key: str, *, scene: int = 0, ann: int = 0, obj: int = 0) -> str:
        """The POSIX path of ``key`` relative to the root."""
        try:
            entry = LAYOUT[key]
        except KeyError:
            raise KeyError(f"unknown layout key {key!r} (known: {', '.join(LAYOUT)})") from None
        return entry.template.format(scene=scene, ann=ann, obj=obj, camera=self.camera)

    def path(self, key: str, *, scene: int = 0, ann: int = 0, obj: int = 0) -> Path:
        """Absolute path of ``key`` for the given scene / annotation / object."""
        return self.root / self.relpath(key, scene=scene, ann=ann, obj=obj)

    @property
    def manifest_path(self) -> Path:
        """``manifest.yaml`` at the root (grasp-datagen's datasets only)."""
        return self.root / MANIFEST_FILE

    @property
    def splits_path(self) -> Path:
        """``splits.yaml`` at the root (grasp-datagen's datasets only)."""
        return self.root / SPLITS_FILE

    def scene_ids(self) -> list[int]:
        """Scene ids present under ``scenes/`` (sorted)."""
        found = (re.fullmatch(r"scene_(\d{4})", p.name) for p in (self.root / "scenes").glob("scene_*"))
        return sorted(int(m.group(1)) for m in found if m)

    def ann_ids(self, scene: int) -> list[int]:
        """Annotation ids of a scene, from its depth images (sorted)."""
        folder = self.path("depth", scene=scene).parent
        return sorted(int(p.stem) for p in folder.glob("*.png") if p.stem.isdigit())

    @staticmethod
    def match(relpath: str) -> str | None:
        """The layout key a relative POSIX path belongs to, or None."""
        for key, entry in LAYOUT.items():
            if entry.pattern.match(relpath):
                return key
        return None
