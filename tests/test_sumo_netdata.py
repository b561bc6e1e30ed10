"""The network data cache: a run from the cache reads what a run from the network file reads."""

from __future__ import annotations

import numpy as np
import pytest

from evsumo.engine.run import run_scenario
from evsumo.errors import EvsumoError
from evsumo.scenario import scenario_from_dict
from evsumo.travel.sumo_netdata import cache_file, load_net_data

pytestmark = pytest.mark.sumo


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EVSUMO_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "roads"


def _same(a, b) -> None:
    arrays_a, arrays_b = a.roads.arrays(), b.roads.arrays()
    assert arrays_a.keys() == arrays_b.keys()
    for name, value in arrays_a.items():
        assert value.dtype == arrays_b[name].dtype and np.array_equal(value, arrays_b[name]), name
    assert np.array_equal(a.graph.ids, b.graph.ids)
    for name, value in a.graph.arrays().items():
        assert np.array_equal(value, b.graph.arrays()[name]), name
    assert all(np.array_equal(x, y) for x, y in zip(a.graph.successors, b.graph.successors,
                                                    strict=True))
    assert np.array_equal(a.graph.weights, b.graph.weights)
    assert a.region == b.region
    assert list(a.successors.items()) == list(b.successors.items())
    assert list(a.speed.items()) == list(b.speed.items())
    rng = np.random.default_rng(0)
    lat, lon = rng.uniform(40.748, 40.765, 500), rng.uniform(-73.992, -73.972, 500)
    snap_a, snap_b = a.roads.snap(lat, lon, 100.0), b.roads.snap(lat, lon, 100.0)
    for field in ("lat", "lon", "ok", "offset_m"):
        assert np.array_equal(getattr(snap_a.result, field), getattr(snap_b.result, field))
    assert np.array_equal(snap_a.edge, snap_b.edge) and np.array_equal(snap_a.pos, snap_b.pos)
    assert snap_a.result.ok.sum() > 100  # the points do land on the grid
    edge = str(a.roads.edge_ids[3])
    assert a.roads.latlon_at(edge, 17.5) == b.roads.latlon_at(edge, 17.5)


def test_second_load_comes_from_the_cache_and_equals_the_first(grid, cache, monkeypatch):
    first = load_net_data(grid)
    assert cache_file(grid).is_file() and cache_file(grid).parent == cache

    def no_reading(*args, **kwargs):
        raise AssertionError("read the network file although it is cached")

    monkeypatch.setattr("sumolib.net.readNet", no_reading)
    _same(first, load_net_data(grid))


def test_damaged_cache_file_is_rebuilt(grid, cache):
    fresh = load_net_data(grid)
    cache_file(grid).write_bytes(b"not an npz")
    _same(fresh, load_net_data(grid))
    _same(fresh, load_net_data(grid))  # and written again, readable


def test_unwritable_cache_only_costs_time(grid, tmp_path, monkeypatch):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("EVSUMO_CACHE", str(blocker))  # roads/ cannot be made under a file
    data = load_net_data(grid)
    assert not cache_file(grid).exists() and data.roads.edge_ids.size > 0


def test_missing_or_foreign_network_is_an_error(tmp_path, cache):
    with pytest.raises(EvsumoError, match="sumo.net .*not found"):
        load_net_data(tmp_path / "none.net.xml")
    foreign = tmp_path / "foreign.net.xml"
    foreign.write_text("<routes/>")
    with pytest.raises(EvsumoError, match="foreign.net.xml"):
        load_net_data(foreign)
    assert not list(cache.glob("*.npz"))


def test_run_from_the_cache_has_the_event_log_of_a_run_from_the_file(grid, cache, tmp_path):
    scenario = scenario_from_dict({
        "name": "cached", "start": "2024-05-01T08:00:00", "duration_h": 0.5, "seed": 3,
        "fleet": {"size": 20}, "chargers": {"count": 3, "posts": 2},
        "travel": {"model": "sumo"}, "sumo": {"net": str(grid), "snap_max_m": 100.0},
        "demand": {"source": "synthetic", "rate_per_min": 2.0,
                   "bounds": [40.7505, 40.7620, -73.9885, -73.9740]},
        "output": {"plots": False, "progress": False}})
    built = run_scenario(scenario, out=tmp_path / "built")
    assert cache_file(grid).is_file()
    cached = run_scenario(scenario, out=tmp_path / "cached")
    for table in ("events", "legs", "trips"):
        assert built.table(table).equals(cached.table(table)), table
    assert len(built.legs) > 20
