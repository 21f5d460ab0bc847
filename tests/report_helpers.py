"""Helpers for the report tests: read figures and text back out of a report page; a full disk."""

from __future__ import annotations

import base64
import errno
import json
import os
import re
from pathlib import Path

import numpy as np

DTYPES = {"i2": np.int16, "f4": np.float32, "f8": np.float64}


def figure_specs(page: str) -> list[dict]:
    """Every plotly figure of a page (estimator.html_report's JSON blocks), in page order."""
    blocks = re.findall(r"<script type='application/json' id='figure-spec-\d+'>(.*?)</script>", page, re.S)
    return [json.loads(b) for b in blocks]


def values(v) -> np.ndarray:
    """A plotly data array: a list, or {"dtype", "bdata"} typed base64."""
    if isinstance(v, dict):
        return np.frombuffer(base64.b64decode(v["bdata"]), DTYPES[v["dtype"]]).astype(np.float64)
    return np.array([np.nan if x is None else x for x in v], dtype=np.float64)


def text_of(fragment: str) -> str:
    """The text of an HTML fragment: tags become spaces, runs of white space one space."""
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", fragment))


def full_disk_on(monkeypatch, name: str) -> None:
    """Make the fsync of a temporary file for ``name`` fail with ENOSPC after its data was written,
    as a full disk does: the writer must remove its temporary file."""
    real_fsync = os.fsync

    def fsync(fd):
        if Path(os.readlink(f"/proc/self/fd/{fd}")).name.startswith(f".{name}."):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
