"""Durable file replacement shared by every package: run logs, calibration, checkpoints, datasets.

:func:`atomic_write` replaces a file so that a reader (or a crash, or a power cut) sees the old
content or the new one, never a mix or a truncated file:

1. the data goes to ``.NAME.PID.part`` in the same folder (created with mode ``0o666`` minus the
   umask, as any new file; a replaced file's mode is copied onto it);
2. the temporary file is flushed and ``fsync``'ed;
3. it is renamed over ``NAME`` (``os.replace``, atomic on POSIX);
4. the folder is ``fsync``'ed, so the rename itself survives a power cut.

Any error before the rename (a full disk, an encoder failure) removes the temporary file and
leaves the old file untouched.  One writer per path per process (the PID names the temporary).

Example:
    >>> atomic_write("results.json", json.dumps(summary))                   # doctest: +SKIP
    >>> atomic_write("labels.npz", lambda f: np.savez_compressed(f, **arrays))  # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

import numpy as np

__all__ = ["TEMP_SUFFIX", "atomic_write", "atomic_write_text", "check_writable", "fsync_dir", "savez_fast",
           "temp_path", "temp_writer_pid"]

TEMP_SUFFIX = ".part"

Content = bytes | str | Callable[[IO[bytes]], None]


def temp_path(path: str | Path) -> Path:
    """The temporary file :func:`atomic_write` uses for ``path``: ``.NAME.PID.part`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}{TEMP_SUFFIX}")


def temp_writer_pid(path: str | Path) -> int | None:
    """The writer's PID encoded in a temporary file's name, or None if ``path`` is not one."""
    name = Path(path).name
    if not (name.startswith(".") and name.endswith(TEMP_SUFFIX)):
        return None
    pid = name[: -len(TEMP_SUFFIX)].rsplit(".", 1)[-1]
    return int(pid) if pid.isdigit() else None


def fsync_dir(folder: str | Path) -> None:
    """Make the entries of ``folder`` (a rename, a new file) durable."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | Path, content: Content, *, mode: int | None = None) -> Path:
    """Replace ``path`` with ``content`` atomically and durably (module docstring); returns ``path``.

    Args:
        path: the file to write; missing parent folders are created.
        content: bytes, text (UTF-8) or a callable that writes into the open binary file
            (``np.save``, ``torch.save``, ...).
        mode: permission bits of the result; default: those of the file being replaced, or
            ``0o666`` minus the umask for a new file (what ``open(path, "w")`` gives).

    Raises:
        OSError: the folder cannot be written, the disk is full, ...; the old file is intact
            and no temporary file is left.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if mode is None:
        with contextlib.suppress(FileNotFoundError):
            mode = stat.S_IMODE(os.stat(path).st_mode)
    tmp = temp_path(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(content):
                content(f)
            else:
                f.write(content.encode() if isinstance(content, str) else content)
            f.flush()
            if mode is not None:
                os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def check_writable(path: str | Path) -> None:
    """Raise OSError (naming ``path``) unless :func:`atomic_write` could write ``path`` now.

    Creates missing parent folders and a temporary file beside ``path`` (removed at once): the real
    test, right for root and on read-only file systems alike.  An existing read-only file counts as
    not writable (someone protected it).  Use it before work that is long or moves a robot.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if path.exists() and not os.access(path, os.W_OK):
        raise PermissionError(errno.EACCES, "the file is read-only", str(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(temp_path(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write there ({exc.strerror})", str(path)) from None
    os.close(fd)
    os.unlink(temp_path(path))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of UTF-8 text."""
    return atomic_write(path, text)


def savez_fast(file: IO[bytes], **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` at zlib level 1 (``np.load`` reads it the same): on a 640 x 480 RGB-D
    frame 3x faster (14 instead of 43 ms) for a file 30 % larger, which matters where a robot waits."""
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
