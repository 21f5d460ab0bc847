"""Calibration files: the hand-eye result YAML (written atomically, previous one kept) and capture folders.

Hand-eye YAML (read by ``robot_app.kinematics.read_T_flange_camera``; only ``T_flange_camera`` is required):

    T_flange_camera: 4x4 list, maps camera-frame points to the flange (Link6) frame [m]
    translation_m: [x, y, z]
    quaternion_xyzw: [x, y, z, w]          (scalar last)
    method, pose_count, date, residuals, board_consistency, methods (every method's numbers), capture_dir

A capture folder holds ``capture.yaml`` (board, intrinsics, the mount configured at capture time, the
backend that took it (``mock`` or ``real``) and, for the mock, its true mount, one record per pose with
its joints and flange pose, and why the run was interrupted if it was) and per pose ``NNN_color.png``
(RGB saved as PNG) and ``NNN_depth.png`` (uint16 mm).  ``capture.yaml`` is rewritten atomically after
every pose, so an interrupted run leaves a solvable folder.
"""

from __future__ import annotations

import datetime
import stat
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from calibration.board import BoardSpec
from calibration.solve import HandEyeResult, HandEyeSolution
from estimator.config import ConfigError, load_config, to_dict
from estimator.geometry import quat_xyzw_from_matrix
from estimator.io import atomic_write
from robot_app.backends.base import CameraIntrinsics, RGBDFrame

__all__ = [
    "CAPTURE_FILE",
    "CaptureRecord",
    "CaptureManifest",
    "CaptureWriter",
    "atomic_write_text",
    "hand_eye_document",
    "load_capture",
    "read_color",
    "write_hand_eye",
]

CAPTURE_FILE = "capture.yaml"
BACKUP_SUFFIX = ".bak"


def atomic_write_text(path: str | Path, text: str, *, keep_backup: bool = True) -> Path | None:
    """Replace ``path`` with ``text`` so that readers see the old file or the new one, never a mix.

    ``estimator.io.atomic_write`` does the writing (temporary file, fsync, rename, folder fsync; a
    replaced file keeps its mode, a new one gets 0o666 minus the umask).  With ``keep_backup`` the
    previous file is first copied (atomically too, with its mode) to ``<path>.bak``.  On any error
    before the rename the old file is untouched and the temporary removed.

    Returns:
        The backup path, or None when there was no previous file (or no backup wanted).
    """
    path = Path(path)
    backup = None
    if keep_backup and path.is_file():
        backup = path.with_name(path.name + BACKUP_SUFFIX)
        atomic_write(backup, path.read_bytes(), mode=stat.S_IMODE(path.stat().st_mode))
    atomic_write(path, text)
    return backup


class _Dumper(yaml.SafeDumper):
    """Lists of plain numbers/strings in flow style: a 4x4 matrix reads as four rows."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = all(isinstance(v, (int, float, str, bool)) or v is None for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def _dump(data: dict) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=120)


def _floats(a: ArrayLike) -> list:
    return np.round(np.asarray(a, dtype=np.float64), 9).tolist()


def _stats(stats: object) -> dict:
    """A statistics dataclass as a mapping, floats rounded to 6 digits (nm / micro-degrees: plenty)."""
    return {k: round(v, 6) if isinstance(v, float) else v for k, v in to_dict(stats).items()}


def hand_eye_document(
    result: HandEyeResult,
    *,
    solution: HandEyeSolution | None = None,
    capture_dir: str | Path | None = None,
    date: datetime.datetime | None = None,
) -> dict:
    """The YAML mapping for ``solution`` (default: the best), with every method's numbers beside it."""
    chosen = solution or result.best
    X = chosen.T_flange_camera
    date = date or datetime.datetime.now(datetime.timezone.utc)
    return {
        "T_flange_camera": _floats(X),
        "translation_m": _floats(X[:3, 3]),
        "quaternion_xyzw": _floats(quat_xyzw_from_matrix(X[:3, :3])),
        "method": chosen.method,
        "pose_count": result.pose_count,
        "date": date.isoformat(timespec="seconds"),
        "residuals": _stats(chosen.residuals),
        "board_consistency": _stats(chosen.consistency),
        "methods": {
            s.method: {"score_mm": round(s.score_mm, 6), "residuals": _stats(s.residuals),
                       "board_consistency": _stats(s.consistency), "translation_m": _floats(s.T_flange_camera[:3, 3]),
                       "quaternion_xyzw": _floats(quat_xyzw_from_matrix(s.T_flange_camera[:3, :3]))}
            for s in result.solutions
        },
        "failed_methods": dict(result.failed),
        "capture_dir": None if capture_dir is None else str(capture_dir),
    }


def write_hand_eye(path: str | Path, result: HandEyeResult, **document_kwargs) -> Path | None:
    """Write ``hand_eye_document(result, ...)`` to ``path`` atomically; returns the backup of the old file."""
    header = ("# Hand-eye calibration written by hand-eye-calibrate (do not edit by hand).\n"
              "# T_flange_camera maps points in the camera (OpenCV: x right, y down, z forward) frame to the\n"
              "# flange (Link6) frame, metres; quaternion order is (x, y, z, w).\n")
    text = header + _dump(hand_eye_document(result, **document_kwargs))
    return atomic_write_text(path, text)


# --- capture folders ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CaptureRecord:
    """One calibration pose: image files (relative to the folder), joints [rad], FK flange pose (4x4 list)."""

    index: int
    color: str
    depth: str | None
    q_rad: tuple[float, float, float, float, float, float]
    T_base_flange: list[list[float]]

    @property
    def T_base_flange_array(self) -> NDArray[np.float64]:
        return np.asarray(self.T_base_flange, dtype=np.float64)


@dataclass(frozen=True)
class CaptureManifest:
    """``capture.yaml``: what is needed to re-solve offline, and where the images came from.

    Attributes:
        backend: ``mock`` (simulated: its result must not become the lab's calibration) or ``real``;
            None in captures older than this record (treated as "not known to be real").
        T_flange_camera_true: the mock's true mount (4x4, metres), to report the calibration error.
        interrupted: why the run stopped before its last pose (a signal, a device fault), if it did.
    """

    board: BoardSpec
    intrinsics: CameraIntrinsics
    T_flange_camera_configured: list[list[float]]
    records: list[CaptureRecord] = field(default_factory=list)
    backend: Literal["mock", "real"] | None = None
    T_flange_camera_true: list[list[float]] | None = None
    interrupted: str | None = None


def read_color(folder: str | Path, record: CaptureRecord) -> NDArray[np.uint8]:
    """(H, W, 3) RGB image of ``record``; a missing or unreadable file is a ConfigError naming it."""
    path = Path(folder) / record.color
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigError("cannot read image", source=str(path))
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _write_png(path: Path, image: NDArray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    atomic_write(path, buf.tobytes())


class CaptureWriter:
    """Saves every pose of a run into ``folder`` as it is taken."""

    def __init__(
        self, folder: str | Path, board: BoardSpec, intrinsics: CameraIntrinsics, T_flange_camera_configured: ArrayLike,
        *, backend: Literal["mock", "real"] | None = None, T_flange_camera_true: ArrayLike | None = None,
    ) -> None:
        self.folder = Path(folder)
        if (self.folder / CAPTURE_FILE).exists():
            raise FileExistsError(f"{self.folder} already holds a capture; choose a new folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        true = None if T_flange_camera_true is None else _floats(T_flange_camera_true)
        self._manifest = CaptureManifest(board, intrinsics, _floats(T_flange_camera_configured), [], backend, true)
        self._flush()

    @property
    def manifest(self) -> CaptureManifest:
        return self._manifest

    def add(self, frame: RGBDFrame, q: ArrayLike, T_base_flange: ArrayLike) -> CaptureRecord:
        """Write the frame's images and append its record (capture.yaml is rewritten atomically)."""
        index = len(self._manifest.records)
        color, depth = f"{index:03d}_color.png", f"{index:03d}_depth.png"
        _write_png(self.folder / color, cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
        _write_png(self.folder / depth,
                   np.clip(np.rint(np.nan_to_num(frame.depth_m) * 1000.0), 0, 65535).astype(np.uint16))
        record = CaptureRecord(index, color, depth, tuple(_floats(q)), _floats(T_base_flange))
        self._manifest.records.append(record)
        self._flush()
        return record

    def mark_interrupted(self, reason: str) -> None:
        """Record in capture.yaml why the run stopped early (the poses taken so far stay solvable)."""
        self._manifest = replace(self._manifest, interrupted=reason)
        self._flush()

    def _flush(self) -> None:
        atomic_write_text(self.folder / CAPTURE_FILE, _dump(to_dict(self._manifest)), keep_backup=False)


def load_capture(folder: str | Path) -> CaptureManifest:
    """Read ``<folder>/capture.yaml``; errors name the file and key."""
    path = Path(folder) / CAPTURE_FILE
    if not path.is_file():
        raise ConfigError(f"no {CAPTURE_FILE} here: not a capture folder", source=str(folder))
    try:
        return load_config(path, CaptureManifest)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(str(exc), source=str(path), key="intrinsics") from None
