"""Traffic calibration (speed factor, background) on small grids with real SUMO; its use in runs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.calibration.traffic import (
    ProbeResult,
    calibrate_traffic,
    factor_for_speed,
    fit_curve,
    parse_hours,
    probe_speed,
)
from evsumo.errors import EvsumoError
from evsumo.network.build import file_sha256, grid_network
from evsumo.network.traffic import load_profile
from evsumo.travel.sumo_background import BackgroundTraffic
from evsumo.travel.sumo_speed import SPEED_FACTOR_RANGE

pytestmark = pytest.mark.sumo


def _tlc_csv(path: Path, n: int = 240, seed: int = 0) -> Path:
    """A TLC-format (2015 coordinate schema) file of trips inside the grid, slow by day."""
    rng = np.random.default_rng(seed)
    t0 = pd.Timestamp("2015-01-15 00:00:00")
    start = t0 + pd.to_timedelta(rng.uniform(0, 24 * 3600, n), unit="s")
    lat = rng.uniform(40.7505, 40.7585, (n, 2))
    lon = rng.uniform(-73.9895, -73.979, (n, 2))
    miles = 0.5 + rng.uniform(0, 0.4, n)
    # the empty 6x6 grid gives ~24 mph at factor 1 and ~1 mph per 0.04 of factor: night
    # needs ~0.8, the day's 2 mph would need a factor below the 0.3 allowed
    mph = np.where(start.hour < 6, 19.0, 2.0)
    end = start + pd.to_timedelta(miles / mph * 3600, unit="s")
    pd.DataFrame({"VendorID": 1, "tpep_pickup_datetime": start.strftime("%Y-%m-%d %H:%M:%S"),
                  "tpep_dropoff_datetime": end.strftime("%Y-%m-%d %H:%M:%S"),
                  "passenger_count": 1, "trip_distance": miles,
                  "pickup_longitude": lon[:, 0], "pickup_latitude": lat[:, 0],
                  "dropoff_longitude": lon[:, 1], "dropoff_latitude": lat[:, 1]}
                 ).to_csv(path, index=False)
    return path


def test_parse_hours():
    assert parse_hours("all") == list(range(24))
    assert parse_hours("0-2,17") == [0, 1, 2, 17]
    with pytest.raises(EvsumoError):
        parse_hours("25")


def test_curve_fit_and_factor_for_speed():
    curve = [ProbeResult(0, f, 10.0 * f ** 0.6, 10, 0, 0, 0) for f in (0.5, 1.0, 1.5)]
    a, e = fit_curve(curve)
    assert np.exp(a) == pytest.approx(10.0) and e == pytest.approx(0.6)
    assert factor_for_speed(a, e, 10.0 * 0.8 ** 0.6) == (pytest.approx(0.8), False)
    assert factor_for_speed(a, e, 1.0) == (SPEED_FACTOR_RANGE[0], True)
    assert factor_for_speed(a, e, 100.0) == (SPEED_FACTOR_RANGE[1], True)


def test_hourly_background_rate():
    bg = BackgroundTraffic(None, 0.0, 0, [float(h) for h in range(24)], start_hour=22.0)
    assert bg.active and bg.rate_at(0.0) == 22.0 and bg.rate_at(3 * 3600.0) == 1.0
    with pytest.raises(EvsumoError):
        BackgroundTraffic(None, 0.0, 0, [1.0] * 23)


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    return grid_network(tmp_path_factory.mktemp("grid") / "grid.net.xml", 6, 200.0)


def _od(n: int = 20, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"pickup_lat": rng.uniform(40.7505, 40.7585, n),
                         "pickup_lon": rng.uniform(-73.9895, -73.979, n),
                         "dropoff_lat": rng.uniform(40.7505, 40.7585, n),
                         "dropoff_lon": rng.uniform(-73.9895, -73.979, n)})


def test_speed_factor_lowers_probe_speed_monotonically(grid):
    speeds = [probe_speed(grid, _od(), speed_factor=f, warmup_s=0.0, window_s=120.0,
                          drain_s=600.0).median_mph for f in (0.4, 0.7, 1.0, 1.4)]
    assert speeds == sorted(speeds) and speeds[0] < 0.6 * speeds[2]
    assert speeds[3] > 1.2 * speeds[2]  # above 1: faster than the speed limit


def test_calibrate_on_grid(tmp_path, data_dir, grid):
    root = tmp_path / "networks"
    grid = Path(shutil.copy(grid, tmp_path / "grid.net.xml"))  # changed at the end
    trips = _tlc_csv(tmp_path / "tlc.csv")
    result = calibrate_traffic("grid", trips, hours=[2, 12], probes=20, iterations=3,
                               budget_s=60.0, root=root, data_dir=data_dir, net_file=grid,
                               warmup_s=0.0, window_s=120.0)
    assert result.path == root / "grid" / "traffic.toml" and result.path.is_file()
    assert [p.speed_factor for p in result.curve] == [0.6, 1.0, 1.5]
    h = result.hours.set_index("hour")
    assert h.loc[2, "status"] == "within" and 1 <= h.loc[2, "probe_runs"] <= 3
    assert 0.5 < h.loc[2, "speed_factor"] < 1.0  # slower than the empty grid
    assert abs(h.loc[2, "measured_mph"] - 19.0) <= 0.1 * 19.0
    assert h.loc[12, "status"] == "unreachable"
    assert h.loc[12, "speed_factor"] == SPEED_FACTOR_RANGE[0]
    assert h.loc[20, "status"] == "unreachable"  # not verified, and the curve says so
    assert h.loc[1, "status"] == "predicted" and np.isnan(h.loc[1, "measured_mph"])
    assert (h["rate_per_h"] == 0).all()  # no background asked for
    profile = load_profile("grid", grid, root)
    assert profile is not None and len(profile.speed_factor) == 24
    assert profile.speed_factor[2] == pytest.approx(h.loc[2, "speed_factor"], abs=1e-4)
    assert profile.rate_per_h == (0.0,) * 24 and profile.status[12] == "unreachable"
    assert "speed factor 0.30-" in profile.describe()
    grid.write_text(grid.read_text() + "\n")  # another build: the profile no longer applies
    with pytest.warns(UserWarning, match="another build"):
        assert load_profile("grid", grid, root) is None


def test_profile_file_format(tmp_path):
    net = tmp_path / "n" / "n.net.xml"
    net.parent.mkdir()
    net.write_text("<net/>")
    path = tmp_path / "n" / "traffic.toml"
    path.write_text(f'net_sha256 = "{file_sha256(net)}"\n[hours]\nspeed_factor = {[0.8] * 24}\n')
    profile = load_profile("n", net, tmp_path)
    assert profile.rate_per_h == (0.0,) * 24 and profile.speed_factor == (0.8,) * 24
    path.write_text(f'net_sha256 = "{file_sha256(net)}"\n[hours]\nspeed_factor = [1.0]\n')
    with pytest.raises(EvsumoError, match="24 values"):
        load_profile("n", net, tmp_path)


def _tripinfo_factors(run_dir: Path) -> dict[str, list[float]]:
    """Speed factors SUMO's tripinfo records, of fleet (``f...``) and background (``bg...``)."""
    import gzip
    import xml.etree.ElementTree as ET

    out: dict[str, list[float]] = {"fleet": [], "background": []}
    with gzip.open(run_dir / "sumo_tripinfo.xml.gz") as fh:
        root = ET.parse(fh).getroot()
    for t in root.iter("tripinfo"):
        kind = "background" if t.get("id").startswith("bg") else "fleet"
        out[kind].append(float(t.get("speedFactor")))
    return out


def test_run_uses_profile_beside_network(tmp_path, monkeypatch, caplog):
    import gzip

    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    root = tmp_path / "networks"
    plain = grid_network(tmp_path / "g.net.xml", 5, 200.0)
    net = root / "gridtown" / "gridtown.net.xml.gz"
    net.parent.mkdir(parents=True)
    net.write_bytes(gzip.compress(plain.read_bytes()))
    rates, factors = [0.0] * 24, [1.0] * 24
    rates[8], factors[8] = 3600.0, 0.5
    (net.parent / "traffic.toml").write_text(
        f'net_sha256 = "{file_sha256(net)}"\n[hours]\nrate_per_h = {rates}\n'
        f"speed_factor = {factors}\ntarget_mph = {[float(h) for h in range(24)]}\n")
    monkeypatch.setenv("EVSUMO_NETWORKS", str(root))
    base = ["travel.model='sumo'", "sumo.net='gridtown'", "start=2024-05-01T08:00:00",
            "duration_h=0.25", "fleet.size=5", "chargers.count=2", "demand.rate_per_min=1.0",
            "demand.bounds=[40.7505, 40.7580, -73.9895, -73.9800]", "output.plots=false",
            "sumo.outputs=['tripinfo']"]
    with caplog.at_level("INFO", logger="evsumo"):   # the note is logged at info level
        kpis = run_scenario(load_scenario(None, base), out=tmp_path / "run", progress=False).kpis
    note = caplog.text
    assert "traffic from" in note and "speed factor 0.50-1.00" in note
    assert "background 0-3,600 veh/h" in note
    assert kpis["traffic_profile"].startswith(str(net.parent / "traffic.toml (per local hour"))
    assert kpis["background_inserted"] > 0  # 3600 veh/h at 08:00: ~1 per second
    got = _tripinfo_factors(tmp_path / "run")
    assert got["fleet"] and got["background"]
    for values in got.values():  # the 08:00 mean of 0.5, with SUMO's 10% spread
        assert 0.45 < np.mean(values) < 0.55
    by_hour = pd.read_csv(tmp_path / "run" / "sumo_speed_by_hour.csv")
    first = by_hour.iloc[0]
    assert (first["local_hour"], first["speed_factor"], first["target_mph"]) == (8, 0.5, 8.0)
    assert first["trip_legs"] > 0 and first["trip_median_mph"] > 0
    for extra, out in [("sumo.background_rate_per_h=1.0", "run2"),
                       ("sumo.traffic_profile=false", "run3")]:
        kpis = run_scenario(load_scenario(None, [*base, extra]), out=tmp_path / out,
                            progress=False).kpis
        assert kpis["traffic_profile"] == ""  # an explicit rate or the switch wins
        assert 0.9 < np.mean(_tripinfo_factors(tmp_path / out)["fleet"]) < 1.1
