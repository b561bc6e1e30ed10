"""Spatial traffic calibration: fitting logic on synthetic data, per-edge factors in real SUMO on
the grid fixture, the profile file's validation, and a split that never leaks held-out rows."""

from __future__ import annotations

import warnings
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.calibration import spatial
from evsumo.calibration.records import last_week, split_by_date
from evsumo.calibration.replay import replay_trips
from evsumo.calibration.spatial import fit_routes, route_times
from evsumo.errors import EvsumoError
from evsumo.network.traffic import load_spatial_profile, spatial_path
from evsumo.travel.sumo_speed import EdgeSpeedFactors, HourlySpeedFactor
from evsumo.travel.teleport import TeleportTravel

# ---------------------------------------------------------------- fitting logic (no SUMO)


def test_route_times_sum_free_flow_seconds_per_cell():
    edge_cell = np.array([0, 0, 1, -1])
    free_s = np.array([10.0, 30.0, 60.0, 100.0])
    times = route_times([[0, 1, 2, 3], [0, 2], []], edge_cell, free_s, 2)
    assert times[0] == pytest.approx([40.0, 60.0, 100.0])  # last column: edges of no cell
    assert times[1] == pytest.approx([10.0, 60.0, 0.0])
    assert times[2] == pytest.approx([0.0, 0.0, 0.0])


def _synthetic(n: int, rng: np.random.Generator, cell_speed: tuple[float, float],
               curb_s: float, hour: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trips crossing two cells (free-flow seconds at random), their recorded durations made
    by the model itself with 5% log-normal noise."""
    times = np.column_stack([rng.uniform(50, 600, n), rng.uniform(50, 600, n), np.zeros(n)])
    exact = curb_s + times[:, 0] / cell_speed[0] + times[:, 1] / cell_speed[1]
    return times, np.full(n, hour), exact * np.exp(rng.normal(0, 0.05, n))


def test_fit_recovers_the_cells_speeds_and_the_curb_time():
    rng = np.random.default_rng(3)
    times, hours, recorded = _synthetic(600, rng, (0.5, 0.8), 150.0)
    model = fit_routes(times, hours, recorded, cell_prior=0.0, hour_prior=0.0)
    g = model.hour_group[12]
    assert model.base[12] * model.factor[0, g] == pytest.approx(0.5, rel=0.05)
    assert model.base[12] * model.factor[1, g] == pytest.approx(0.8, rel=0.05)
    assert model.curb_s == pytest.approx(150.0, rel=0.15)
    with_curb = spatial.mdape(model.durations(times, hours), recorded)
    assert with_curb < 5.0  # the noise: MdAPE of 5% log-normal errors is ~3.4%
    without = fit_routes(times, hours, recorded, curb=False, cell_prior=0.0, hour_prior=0.0)
    assert without.curb_s == 0.0
    assert spatial.mdape(without.durations(times, hours), recorded) > 1.2 * with_curb


def test_outliers_barely_move_the_fit():
    rng = np.random.default_rng(4)
    times, hours, recorded = _synthetic(600, rng, (0.6, 0.6), 100.0)
    spoiled = recorded.copy()
    spoiled[:30] *= 10.0  # 5% of trips recorded 10x too long (meter left running)
    clean = fit_routes(times, hours, recorded, cell_prior=0.0, hour_prior=0.0)
    robust = fit_routes(times, hours, spoiled, cell_prior=0.0, hour_prior=0.0)
    assert robust.durations(times, hours) == pytest.approx(clean.durations(times, hours),
                                                           rel=0.05)


def test_shrinkage_moves_a_sparse_cell_less():
    rng = np.random.default_rng(5)
    n = 1000
    times = np.zeros((n, 4))
    times[:500, 0] = rng.uniform(100, 600, 500)      # dense cell, recorded slower
    times[500:995, 2] = rng.uniform(100, 600, 495)   # dense cell, exact
    times[995:, 1] = rng.uniform(100, 600, 5)        # 5 trips: sparse, as slow as cell 0
    recorded = times.sum(axis=1) * np.where(times[:, 2] > 0, 1.0, 1.5)
    model = fit_routes(times, np.full(n, 8), recorded, cell_prior=10.0, hour_prior=0.0,
                       curb=False)
    g = model.hour_group[8]
    assert model.factor[0, g] < model.factor[1, g] < model.factor[2, g]


def test_hour_without_trips_takes_its_groups_speed():
    rng = np.random.default_rng(6)
    times, h17, rec17 = _synthetic(100, rng, (0.5, 0.5), 0.0, hour=17)
    times18, h18, rec18 = _synthetic(100, rng, (0.7, 0.7), 0.0, hour=18)
    model = fit_routes(np.r_[times, times18], np.r_[h17, h18], np.r_[rec17, rec18],
                       cell_prior=1e6, hour_prior=20.0, curb=False)
    # 16 and 19 have no trips: their group's (16-19) mean; 17 and 18 are shrunk towards it
    assert model.base[17] < model.base[16] < model.base[18]
    assert model.base[16] == pytest.approx(model.base[19])
    assert 0.5 < model.base[17] and model.base[18] < 0.7


def test_split_by_date_is_disjoint_and_complete():
    pickup = pd.date_range("2025-02-01", "2025-02-28 23:00", freq="7h")
    trips = pd.DataFrame({"pickup": pickup, "x": np.arange(len(pickup))})
    cut = last_week(trips)
    assert cut == datetime(2025, 2, 22)
    train, held = split_by_date(trips, cut)
    assert train["pickup"].max() < pd.Timestamp(cut) <= held["pickup"].min()
    assert sorted([*train["x"], *held["x"]]) == list(range(len(trips)))
    with pytest.raises(EvsumoError, match="both must be non-empty"):
        split_by_date(trips, datetime(2026, 1, 1))


def test_zone_areas_split_bands_east_and_west(data_dir: Path):
    from evsumo.demand.zones import TaxiZones

    zones = TaxiZones.load(data_dir / "tlc" / "taxi_zones")
    areas = spatial.zone_areas(zones, 4)
    assert sorted(set(areas.values())) == list(range(8))
    # Battery Park (12) is in the southern band, Inwood (128) in the northern one
    assert areas[12] // 2 == 0 and areas[128] // 2 == 3
    # Upper West Side South (239) west, Upper East Side South (237) east, same band
    assert areas[239] // 2 == areas[237] // 2 and areas[239] % 2 == 0 and areas[237] % 2 == 1


# ---------------------------------------------------------------- per-edge factors in SUMO


def _grid_trips(grid: Path) -> pd.DataFrame:
    """Trips along the grid's west column and its east column, each way, at 08:10."""
    import sumolib

    net = sumolib.net.readNet(str(grid))
    xs = [n.getCoord()[0] for n in net.getNodes()]
    ys = [n.getCoord()[1] for n in net.getNodes()]
    rows = []
    for x in (min(xs) + 2.0, max(xs) - 2.0):
        south = net.convertXY2LonLat(x, min(ys) + 100.0)
        north = net.convertXY2LonLat(x, max(ys) - 100.0)
        rows.append((south[1], south[0], north[1], north[0]))
        rows.append((north[1], north[0], south[1], south[0]))
    t = pd.DataFrame(rows, columns=["pickup_lat", "pickup_lon", "dropoff_lat", "dropoff_lon"])
    t["depart_s"] = 8 * 3600 + 600.0
    return t


def _west_cells(grid: Path) -> dict[str, int]:
    """Cell 0 for the edges of the grid's western half, cell 1 for the others."""
    import sumolib

    net = sumolib.net.readNet(str(grid))
    xmid = np.mean([n.getCoord()[0] for n in net.getNodes()])
    out = {}
    for e in net.getEdges():
        if e.getFunction() == "":
            x = (e.getFromNode().getCoord()[0] + e.getToNode().getCoord()[0]) / 2
            out[e.getID()] = 0 if x < xmid else 1
    return out


@pytest.mark.sumo
def test_a_slowed_area_slows_its_trips_only(grid: Path):
    trips = _grid_trips(grid)
    cells = _west_cells(grid)
    groups = spatial.HOUR_GROUPS
    same = EdgeSpeedFactors(cells, [1.0] * 24, [[1.0] * 5, [1.0] * 5], groups)
    slowed_west = [[1.0] * 5, [1.0] * 5]
    slowed_west[0][groups[8]] = 0.4
    slow = EdgeSpeedFactors(cells, [1.0] * 24, slowed_west, groups)
    est = TeleportTravel()
    base = replay_trips(grid, trips, est, speed_factor=same).trips
    after = replay_trips(grid, trips, est, speed_factor=slow).trips
    hourly = replay_trips(grid, trips, est, speed_factor=HourlySpeedFactor([1.0] * 24)).trips
    assert base["ok"].all() and after["ok"].all()
    ratio = after["sim_s"] / base["sim_s"]
    assert (ratio[:2] > 1.5).all(), ratio          # western trips: 0.4 x the speed
    assert ratio[2:].to_numpy() == pytest.approx(1.0, abs=0.1), ratio  # eastern: unchanged
    # all cells at 1 is the hourly profile at 1: the same durations within SUMO's spread
    assert (base["sim_s"] / hourly["sim_s"]).to_numpy() == pytest.approx(1.0, abs=0.15)


@pytest.mark.sumo
def test_edge_speeds_change_with_the_hour(grid: Path):
    import libsumo
    import simpy

    from evsumo.travel.sumo import SumoTravel

    cells = _west_cells(grid)
    west = next(e for e, c in cells.items() if c == 0)
    base = [1.0] * 24
    base[9] = 0.5
    factors = EdgeSpeedFactors(cells, base, [[2.0] * 5, [1.0] * 5], spatial.HOUR_GROUPS,
                               start_hour=8.5)
    travel = SumoTravel(grid, TeleportTravel(), speed_factor=factors, seed=1)
    env = simpy.Environment()
    travel.start(env, None)  # 08:30: base 1 x cell 2
    try:
        free = travel._speed[west]
        seen = [libsumo.lane.getMaxSpeed(f"{west}_0")]
        env.run(until=1805)
        travel._advance_to(env.now)  # 09:00:05: base 0.5 x cell 2
        seen.append(libsumo.lane.getMaxSpeed(f"{west}_0"))
        assert libsumo.vehicletype.getSpeedFactor("evsumo_fleet") == 1.0
    finally:
        travel.close()
    assert seen == pytest.approx([2.0 * free, 1.0 * free])


def test_edge_factors_follow_the_hour_and_the_edges_asked_for():
    hour_group = [0] * 12 + [1] * 12
    base = [1.0] * 9 + [0.5] * 15
    factors = EdgeSpeedFactors({"a": 0, "b": 1}, base, [[2.0, 3.0], [1.0, 0.25]], hour_group,
                               start_hour=8.0)
    ids = np.array(["a", "b", "c"])  # c: no cell, factor 1 x the hour's
    assert factors.edge_factors(ids, 0.0).tolist() == [2.0, 1.0, 1.0]          # 08:00
    assert factors.edge_factors(ids, 1800.0).tolist() == [2.0, 1.0, 1.0]       # 08:30
    assert factors.edge_factors(ids, 3600.0).tolist() == [1.0, 0.5, 0.5]       # 09:00
    assert factors.edge_factors(ids, 4 * 3600.0).tolist() == [1.5, 0.125, 0.5]  # 12:00
    assert factors.edge_factors(ids[::-1], 4 * 3600.0).tolist() == [0.5, 0.125, 1.5]


# ---------------------------------------------------------------- the profile file


def _write_profile(path: Path, sha: str, factor: str = "[[1.0, 1.0, 0.5, 1.0, 1.0]]") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'net_sha256 = "{sha}"\nhour_group = {list(spatial.HOUR_GROUPS)}\n'
                    f"base_factor = {[1.0] * 24}\n[cells]\nname = [\"c\"]\n"
                    f"factor = {factor}\n[edges]\nid = [\"e1\"]\ncell = [0]\n")


def test_profile_file_is_keyed_to_the_network(tmp_path: Path, grid: Path):
    from evsumo.network.build import file_sha256

    root = tmp_path / "networks"
    assert load_spatial_profile("g", grid, root) is None  # absent
    _write_profile(spatial_path("g", root), file_sha256(grid))
    profile = load_spatial_profile("g", grid, root)
    assert profile.edge_cell == {"e1": 0} and profile.cell_factor[0][2] == 0.5
    assert "1 cells x 5 hour groups" in profile.describe()
    _write_profile(spatial_path("g", root), "0" * 64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert load_spatial_profile("g", grid, root) is None
    assert any("another build" in str(w.message) for w in caught)


@pytest.mark.parametrize("factor", ["[[1.0, 1.0]]", "[[1.0, 1.0, -1.0, 1.0, 1.0]]", "oops"])
def test_malformed_profile_is_a_clear_error(tmp_path: Path, grid: Path, factor: str):
    root = tmp_path / "networks"
    _write_profile(spatial_path("g", root), "x", factor)
    with pytest.raises(EvsumoError, match="not a spatial traffic profile"):
        load_spatial_profile("g", grid, root)


def test_bad_edge_factors_are_rejected():
    with pytest.raises(EvsumoError):
        EdgeSpeedFactors({"e": 3}, [1.0] * 24, [[1.0] * 5], spatial.HOUR_GROUPS)
    with pytest.raises(EvsumoError):
        EdgeSpeedFactors({}, [1.0] * 23, [[1.0] * 5], spatial.HOUR_GROUPS)


# ---------------------------------------------------------------- the fit never sees held-out rows


@pytest.mark.sumo
def test_fit_uses_training_rows_only(tmp_path: Path, grid: Path, data_dir: Path, monkeypatch):
    from evsumo.calibration import replay

    trips = _grid_trips(grid)
    rows = []
    for day in range(1, 29):  # one trip a day each way on both columns, 4 weeks
        for k, t in enumerate(trips.itertuples()):
            pick = pd.Timestamp(f"2015-01-{day:02d} 08:{10 + k:02d}")
            rows.append({"tpep_pickup_datetime": pick,
                         "tpep_dropoff_datetime": pick + pd.Timedelta(minutes=3 + day % 3),
                         "trip_distance": 0.8, "pickup_latitude": t.pickup_lat,
                         "pickup_longitude": t.pickup_lon, "dropoff_latitude": t.dropoff_lat,
                         "dropoff_longitude": t.dropoff_lon})
    sample = tmp_path / "sample.csv"
    pd.DataFrame(rows).to_csv(sample, index=False)
    seen: list[pd.Timestamp] = []
    real = replay.replay_trips

    def spy(net, t, *a, **kw):
        seen.extend(t["pickup"])
        return real(net, t, *a, **kw)

    monkeypatch.setattr(replay, "replay_trips", spy)
    root = tmp_path / "networks"
    result = spatial.calibrate_spatial("g", sample, iterations=1, bands=1, root=root,
                                       data_dir=data_dir, net_file=grid)
    assert seen and max(seen) < pd.Timestamp("2015-01-22")  # the last week is held out
    assert len(seen) == 2 * 4 * 21 and len(result.history) == 2
    profile = load_spatial_profile("g", grid, root)
    assert profile is not None and len(profile.edge_cell) > 0


def test_cli_rejects_a_bad_holdout_date(capsys):
    from evsumo.cli.main import main

    code = main(["net", "calibrate-spatial", "g", "--trips", "x.csv", "--holdout-from", "soon"])
    assert code == 2 and "--holdout-from 'soon'" in capsys.readouterr().err


def test_routing_sees_each_edges_factor():
    base = [1.0] * 24
    base[8] = 0.5
    f = EdgeSpeedFactors({"w": 0, "e": 1}, base, [[0.4] * 5, [2.0] * 5], spatial.HOUR_GROUPS)
    assert f.edge_factors(["w", "e", "other"], 8 * 3600.0) == pytest.approx([0.2, 1.0, 0.5])
    assert HourlySpeedFactor(base).edge_factors(["w"], 8 * 3600.0) == 0.5


@pytest.mark.sumo
def test_curb_time_ends_every_trip_leg_later(grid: Path):
    trips = _grid_trips(grid)
    cells = _west_cells(grid)
    est = TeleportTravel()

    def factors(curb_s: float) -> EdgeSpeedFactors:
        return EdgeSpeedFactors(cells, [1.0] * 24, [[1.0] * 5, [1.0] * 5], spatial.HOUR_GROUPS,
                                sumo_args=spatial.SUMO_ARGS, curb_s=curb_s)

    plain = replay_trips(grid, trips, est, speed_factor=factors(0.0)).trips
    curbed = replay_trips(grid, trips, est, speed_factor=factors(120.0)).trips
    assert plain["ok"].all() and curbed["ok"].all()
    assert (curbed["sim_s"] - plain["sim_s"]).to_numpy() == pytest.approx(120.0)
    assert curbed["sim_mi"].to_numpy() == pytest.approx(plain["sim_mi"].to_numpy())


def test_profile_sumo_args_reach_sumo_and_the_scenario_wins(grid: Path):
    from evsumo.travel.sumo import SumoTravel

    f = EdgeSpeedFactors({}, [1.0] * 24, [[1.0] * 5], spatial.HOUR_GROUPS,
                         sumo_args=spatial.SUMO_ARGS)
    assert SumoTravel(grid, TeleportTravel(), speed_factor=f).extra_args == spatial.SUMO_ARGS
    mine = SumoTravel(grid, TeleportTravel(), speed_factor=f,
                      extra_args=("--meso-junction-control", "true"))
    assert mine.extra_args == ("--default.speeddev", "0", "--meso-junction-control", "true")


def test_profile_file_carries_curb_time_and_sumo_args(tmp_path: Path, grid: Path):
    from evsumo.network.build import file_sha256

    path = spatial_path("g", tmp_path)
    _write_profile(path, file_sha256(grid))
    path.write_text('curb_s = 95.5\nsumo_args = ["--meso-junction-control", "false"]\n'
                    + path.read_text())
    profile = load_spatial_profile("g", grid, tmp_path)
    assert profile.curb_s == 95.5 and profile.sumo_args == ("--meso-junction-control", "false")
    f = EdgeSpeedFactors.from_profile(profile)
    assert f.curb_s == 95.5 and f.sumo_args == profile.sumo_args
    assert "curb time 96 s" in profile.describe()
    path.write_text("curb_s = -1\n" + path.read_text().split("\n", 1)[1])
    with pytest.raises(EvsumoError, match="curb_s"):
        load_spatial_profile("g", grid, tmp_path)


def test_a_profile_cannot_make_sumo_write_outside_the_run(grid: Path):
    from evsumo.travel.sumo import SumoTravel

    f = EdgeSpeedFactors({}, [1.0] * 24, [[1.0] * 5], spatial.HOUR_GROUPS,
                         sumo_args=("--tripinfo-output", "/tmp/elsewhere.xml"))
    with pytest.raises(EvsumoError, match="outside the run folder"):
        SumoTravel(grid, TeleportTravel(), speed_factor=f)
