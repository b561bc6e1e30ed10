"""Shared fixtures: the real data folder (EVSUMO_DATA) and small scenario builders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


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
