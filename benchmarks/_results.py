"""Write one benchmark's section of benchmarks/RESULTS.md (atomic, other sections kept, one writer at a time)."""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from estimator.io import atomic_write_text

RESULTS = Path(__file__).with_name("RESULTS.md")
REPO = RESULTS.parents[1]
K = TypeVar("K", bound=Hashable)
HEADER = ("# Benchmark results\n\nEach section is rewritten by the script named in it; numbers come from that command, "
          "run by the code its `- code:` line names.\n")


def repo_path(path: str | Path) -> str:
    """A path as the sections show it: relative to the repository when inside it."""
    path = Path(path).resolve()
    return path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else path.as_posix()


def machine() -> str:
    """A one-line description of this machine (CPU model, cores, Python)."""
    model = platform.processor() or platform.machine()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def code_version() -> str:
    """The checkout's commit, so that a section shows which code gave its numbers: ``1a2b3c4``, with
    ``+ uncommitted changes`` when tracked files other than Markdown differ from it; ``unknown``
    outside a git checkout."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()

    # documents (the results file among them, rewritten by every benchmark) say nothing about the code
    exclude = [":(exclude,glob)**/*.md"]
    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", *exclude)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + (" + uncommitted changes" if dirty else "")


# The code this process runs: what the checkout held when the benchmark started, even if it has
# changed (a commit, an edit) by the time the benchmark writes its section.
CODE_AT_START = code_version()


def write_section(name: str, lines: list[str], command: str | None = None) -> None:
    """Replace (or append) the section ``name`` of RESULTS.md with ``lines``, which ``CODE_AT_START`` gave."""
    command = command or "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join(
        [f"<!-- BEGIN {name} -->", f"## {name}", "", f"- command: `{command}`", f"- machine: {machine()}",
         f"- date: {stamp}", f"- code: {CODE_AT_START}", "", *lines, f"<!-- END {name} -->"]
    )
    pattern = re.compile(rf"<!-- BEGIN {re.escape(name)} -->.*?<!-- END {re.escape(name)} -->", re.S)
    with _one_writer():
        text = RESULTS.read_text() if RESULTS.exists() else HEADER
        text = pattern.sub(lambda _: body, text) if pattern.search(text) else text.rstrip("\n") + "\n\n" + body + "\n"
        atomic_write_text(RESULTS, text)


@contextlib.contextmanager
def _one_writer():
    """Holds an exclusive lock on RESULTS.md's folder: benchmarks run side by side, and two of them
    reading and rewriting the file at once would lose one's section.  The folder is locked, not the
    file, because each write replaces the file."""
    fd = os.open(RESULTS.parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


@dataclass(frozen=True)
class Timing:
    """Medians over a function's timed calls: wall and process CPU time [s], and what its last call returned."""

    wall_s: float
    cpu_s: float
    result: Any


def median_times(fns: dict[K, Callable[[], Any]], runs: int, warmup: bool = True) -> dict[K, Timing]:
    """Time each function ``runs`` times.  The functions take turns (one call of each per round), so
    that all see the same machine load; ``warmup``: one untimed call of each first.  Process CPU time
    is the robust number on a shared machine when the work runs on one thread."""
    if warmup:
        for fn in fns.values():
            fn()
    times: dict[K, list[tuple[float, float]]] = {name: [] for name in fns}
    results: dict[K, Any] = {}
    for _ in range(runs):
        for name, fn in fns.items():
            wall, cpu = time.perf_counter(), time.process_time()
            results[name] = fn()
            times[name].append((time.perf_counter() - wall, time.process_time() - cpu))
    return {name: Timing(statistics.median(w for w, _ in t), statistics.median(c for _, c in t), results.get(name))
            for name, t in times.items()}
