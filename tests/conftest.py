"""Shared fixtures: the real data folder (EVSUMO_DATA) and small scenario builders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Ray in the tests stays on the loopback and sends nothing out: with cluster mode off, Ray takes
# 127.0.0.1 as this node's address instead of the machine's network address (Ray reads both
# variables when it is imported, so they are set before any test imports it).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared real-data folder; tests needing it skip with the reason when it is absent."""
    path = os.environ.get("EVSUMO_DATA")
    if not path:
        pytest.skip("EVSUMO_DATA is not set: real OSM/TLC data unavailable")
    folder = Path(path)
    if not folder.is_dir():
        pytest.skip(f"EVSUMO_DATA={path} is not a directory")
    return folder
