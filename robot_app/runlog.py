"""Run logs that lose nothing: ``runs/<timestamp>/`` with events, frames, candidates, summary, report.

* ``events.jsonl``: one JSON object per line, appended, flushed and fsync'ed per event, so a
  crash keeps every earlier event and the file always parses up to its last complete line.
* ``frames/cycle_XXX_{ref,aux}.npz``: colour (uint8 RGB), depth [m], K, T_base_camera.
* ``candidates/cycle_XXX.npy``: the estimator's grasps in the reference camera frame, (N, 17)
  GraspNet rows; ``chosen`` index and status go into the events.
* ``summary.json`` and ``report.html`` (see ``robot_app.report``).

Every file but the events is written with ``estimator.io.atomic_write`` (temporary file, fsync,
rename, folder fsync).
"""

from __future__ import annotations

import datetime
import json
import os
import time
from dataclasses import asdict, is_dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from estimator.grasp import GraspSet
from estimator.io import atomic_write, atomic_write_text, savez_fast

__all__ = ["RunLog", "read_events"]


def _jsonable(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return _jsonable(asdict(value))
    if isinstance(value, Enum):
        return value.name
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def read_events(path: Path) -> list[dict]:
    """Parse ``events.jsonl``; a torn last line (crash mid-write) is ignored, anything else raises."""
    lines = Path(path).read_text().splitlines()
    events = []
    for i, line in enumerate(lines):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break
            raise
    return events


class RunLog:
    """Append-only log of one run in ``run_dir`` (created; must not already hold a log)."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.events_path = self.run_dir / "events.jsonl"
        if self.events_path.exists():
            raise FileExistsError(f"{self.events_path} exists: refusing to mix two runs in one folder")
        (self.run_dir / "frames").mkdir(exist_ok=True)
        (self.run_dir / "candidates").mkdir(exist_ok=True)
        self._file = open(self.events_path, "a")  # noqa: SIM115 - held open for the run, closed in close()
        self._t0 = time.monotonic()

    @staticmethod
    def new_run_dir(root: Path) -> Path:
        """``root/<UTC timestamp>``, made unique with a suffix if needed."""
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
        path = Path(root) / stamp
        i = 1
        while path.exists():
            path = Path(root) / f"{stamp}-{i}"
            i += 1
        return path

    def event(self, kind: str, **fields: Any) -> dict:
        """Append one event (``kind`` plus fields) and make it durable before returning."""
        record = {"t_s": round(time.monotonic() - self._t0, 6), "kind": kind, **_jsonable(fields)}
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        return record

    def save_frame(self, cycle: int, view: str, color: np.ndarray, depth_m: np.ndarray, K: np.ndarray,
                   T_base_camera: np.ndarray, T_base_camera_kinematic: np.ndarray | None = None,
                   depth_scale: float = 1.0) -> Path:
        """Store one capture as the sensor gave it, with the pose the app used (``T_base_camera``),
        the one kinematics gave (default: the same) and the depth scale the app divided the depth
        by (``robot_app.table_refine``); returns its path (relative paths go into the events)."""
        path = self.run_dir / "frames" / f"cycle_{cycle:03d}_{view}.npz"
        kinematic = T_base_camera if T_base_camera_kinematic is None else T_base_camera_kinematic
        return atomic_write(path, lambda f: savez_fast(
            f, color=color, depth_m=depth_m.astype(np.float32), K=K, T_base_camera=T_base_camera,
            T_base_camera_kinematic=kinematic, depth_scale=np.float64(depth_scale)))

    def save_candidates(self, cycle: int, grasps: GraspSet) -> Path:
        path = self.run_dir / "candidates" / f"cycle_{cycle:03d}.npy"
        return atomic_write(path, lambda f: np.save(f, grasps.to_array(np.float64)))

    def write_json(self, name: str, data: Any) -> Path:
        return atomic_write_text(self.run_dir / name, json.dumps(_jsonable(data), indent=2) + "\n")

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
