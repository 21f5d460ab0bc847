"""estimator.io.atomic_write, the one durable writer: fsync of file and folder, modes from the umask, no
temporary left behind; and the run log, the calibration, checkpoints and datagen all write through it."""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import torch

import estimator.io as eio
from estimator.io import atomic_write, savez_fast, temp_writer_pid


@contextlib.contextmanager
def umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture()
def synced(monkeypatch) -> list[str]:
    """Paths that os.fsync was called on (files and folders), in order."""
    calls: list[str] = []
    real = os.fsync

    def record(fd: int) -> None:
        calls.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(eio.os, "fsync", record)
    return calls


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    with umask(0o022):
        assert mode(atomic_write(tmp_path / "a.txt", "x")) == 0o644
    with umask(0o077):
        assert mode(atomic_write(tmp_path / "b.txt", b"x")) == 0o600
        (tmp_path / "a.txt").chmod(0o640)
        atomic_write(tmp_path / "a.txt", "y")  # replacing keeps the file's mode, whatever the umask
        assert mode(tmp_path / "a.txt") == 0o640 and (tmp_path / "a.txt").read_text() == "y"
        assert mode(atomic_write(tmp_path / "c.txt", "z", mode=0o664)) == 0o664


def test_file_and_folder_are_synced_before_and_after_the_rename(tmp_path, synced):
    path = atomic_write(tmp_path / "sub" / "f.npy", lambda f: np.save(f, np.arange(3)))
    np.testing.assert_array_equal(np.load(path), np.arange(3))
    # the temporary file is synced (it has been renamed since, so /proc shows its old name), then the folder
    assert len(synced) == 2 and Path(synced[0].removesuffix(" (deleted)")).name.startswith(".f.npy.")
    assert synced[1] == str(tmp_path / "sub")


def test_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text("old")

    def full(f) -> None:
        f.write(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write(path, full)
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_temporary_names_carry_the_writer_pid(tmp_path):
    assert temp_writer_pid(eio.temp_path(tmp_path / "0001.png")) == os.getpid()
    assert temp_writer_pid(tmp_path / ".0001.png.123.part") == 123
    assert temp_writer_pid(tmp_path / "0001.png") is None


def test_hand_eye_file_and_backup_are_readable_by_the_lab(tmp_path):
    from calibration.io import write_hand_eye
    from tests.calibration.test_io import _result

    path = tmp_path / "hand_eye.yaml"
    path.write_text("T_flange_camera: old\n")
    path.chmod(0o644)
    with umask(0o022):
        backup = write_hand_eye(path, _result())
        assert mode(path) == 0o644 and mode(backup) == 0o644
        fresh = tmp_path / "new" / "hand_eye.yaml"
        write_hand_eye(fresh, _result())
        assert mode(fresh) == 0o644


def test_checkpoints_follow_the_umask(tmp_path):
    from estimator.model.checkpoint import save_checkpoint
    from estimator.model.config import load_estimator_config
    from estimator.model.network import CrossViewGraspNet

    cfg = load_estimator_config(Path(__file__).resolve().parents[2] / "configs/estimator/tiny.yaml")
    with umask(0o022):
        path = save_checkpoint(tmp_path / "m.pt", CrossViewGraspNet(cfg.model), cfg)
    assert mode(path) == 0o644 and sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]
    assert torch.load(path, weights_only=True)["format"]


def test_run_log_calibration_checkpoint_and_datagen_all_sync_through_it(tmp_path, synced):
    from calibration.io import write_hand_eye
    from robot_app.runlog import RunLog
    from sim.datagen.files import write_npy
    from tests.calibration.test_io import _result

    log = RunLog(tmp_path / "run")
    log.write_json("summary.json", {"a": 1})
    log.save_frame(0, "ref", np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2)), np.eye(3), np.eye(4))
    log.close()
    write_hand_eye(tmp_path / "cal" / "hand_eye.yaml", _result())
    write_npy(tmp_path / "data" / "camK.npy", np.eye(3))
    folders = [p for p in synced if not Path(p.removesuffix(" (deleted)")).name.startswith(".")]
    for folder in (tmp_path / "run", tmp_path / "run" / "frames", tmp_path / "cal", tmp_path / "data"):
        assert str(folder) in folders, folder


def test_savez_fast_is_an_npz_that_np_load_reads_back_exactly(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {"color": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
              "depth_m": np.full((48, 64), 0.6, np.float32), "scale": np.float64(1.01)}
    path = atomic_write(tmp_path / "frame.npz", lambda f: savez_fast(f, **arrays))
    with np.load(path) as back:
        assert sorted(back.files) == sorted(arrays)
        for name, value in arrays.items():
            assert back[name].dtype == np.asarray(value).dtype
            np.testing.assert_array_equal(back[name], value)
    assert path.stat().st_size < arrays["color"].nbytes + arrays["depth_m"].nbytes  # compressed
