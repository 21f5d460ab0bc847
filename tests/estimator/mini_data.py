"""The mini dataset shared by the data tests: generated once per test session (~10 s)."""

import tempfile
from functools import cache
from pathlib import Path

from sim.datagen import generate, load_preset

_TMP = tempfile.TemporaryDirectory(prefix="crossgrasp-mini-")  # removed when the session ends


@cache
def mini_root() -> Path:
    """Root of a generated ``mini`` preset (do not modify it; copy it first)."""
    root = Path(_TMP.name) / "mini"
    generate(root, load_preset("mini"))
    return root
