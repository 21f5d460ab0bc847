"""Shared test set-up: seeded randomness; hardware tests are opt-in (pytest -m hardware)."""

from __future__ import annotations

import random

import numpy as np
import pytest

# The report tests' session fixtures (a mock run, a mock calibration), shared across test folders.
pytest_plugins = ("tests.report_fixtures",)


def pytest_collection_modifyitems(config, items):
    if "hardware" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="hardware test: run with `pytest -m hardware`")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _seed_everything():
    random.seed(0)
    np.random.seed(0)
    try:
        import torch
    except ImportError:
        return
    torch.manual_seed(0)
