"""Shared fixtures: the real data folder (EVSUMO_DATA), the SUMO grid network, Ray set-up."""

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


@pytest.fixture(scope="session")
def grid(tmp_path_factory) -> Path:
    """The SUMO test network, built once per session: an 8×8 netgenerate grid of 200 m blocks
    (1.4 km square, one lane per direction) with its south-west corner at 40.75 N, 73.99 W.
    Tests only read it."""
    from evsumo.network.build import grid_network

    return grid_network(tmp_path_factory.mktemp("grid") / "grid.net.xml", 8, 200.0)


@pytest.fixture(scope="session")
def stub_grid(tmp_path_factory) -> Path:
    """A grid with dead-end stubs and no turnarounds: the inbound stubs cannot be reached."""
    from evsumo.network.build import grid_network

    return grid_network(tmp_path_factory.mktemp("stub") / "stub.net.xml", 4, 200.0,
                        extra=("--no-turnarounds", "--grid.attach-length", "100"))


@pytest.fixture
def grid_run(tmp_path):
    """``grid_run(net, **SumoTravel options)``: a started :class:`GridRun`, closed after the
    test."""
    from sumo_grid import GridRun

    made: list[GridRun] = []

    def make(net: Path, **kwargs) -> GridRun:
        made.append(GridRun(net, tmp_path / f"run{len(made)}", **kwargs))
        return made[-1]

    yield make
    for run in made:
        run.close()
