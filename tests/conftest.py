"""Shared fixtures. Tests that need the compiled evogym are marked `evogym`; they are skipped only
if evogym is not importable (CI installs it, so there they always run)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

HAVE_EVOGYM = importlib.util.find_spec("evogym") is not None


def pytest_collection_modifyitems(config, items):
    if HAVE_EVOGYM:
        return
    skip = pytest.mark.skip(reason="evogym is not installed (run `make setup`)")
    for item in items:
        if "evogym" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
