"""Background-traffic calibration on a small grid with real SUMO, and the profile's use in runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.errors import EvsumoError
from evsumo.network.build import grid_network
from evsumo.network.traffic import (
    ProbeResult,
    calibrate_traffic,
    load_profile,
    parse_hours,
    rate_for_speed,
)
from evsumo.travel.sumo_background import BackgroundTraffic

pytestmark = pytest.mark.sumo


def _tlc_csv(path: Path, n: int = 240, seed: int = 0) -> Path:
    """A TLC-format (2015 coordinate schema) file of trips inside the grid, slow by day."""
    rng = np.random.default_rng(seed)
    t0 = pd.Timestamp("2015-01-15 00:00:00")
    start = t0 + pd.to_timedelta(rng.uniform(0, 24 * 3600, n), unit="s")
    lat = rng.uniform(40.7505, 40.7585, (n, 2))
    lon = rng.uniform(-73.9895, -73.979, (n, 2))
    miles = 0.5 + rng.uniform(0, 0.4, n)
    mph = np.where(start.hour < 6, 30.0, 6.0)  # night fast (free flow), day unreachable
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


def test_rate_for_speed_interpolates_and_flags():
    curve = [ProbeResult(0, 20.0, 10, 0, 0, 0), ProbeResult(1000, 15.0, 10, 0, 0, 0),
             ProbeResult(2000, 10.0, 10, 0, 0, 0)]
    assert rate_for_speed(curve, 12.5) == (1500.0, "interpolated")
    assert rate_for_speed(curve, 25.0) == (0.0, "free-flow")
    assert rate_for_speed(curve, 5.0) == (2000.0, "unreachable")


def test_hourly_profile_rate():
    bg = BackgroundTraffic(None, 0.0, 0, [float(h) for h in range(24)], start_hour=22.0)
    assert bg.active and bg.rate_at(0.0) == 22.0 and bg.rate_at(3 * 3600.0) == 1.0
    with pytest.raises(EvsumoError):
        BackgroundTraffic(None, 0.0, 0, [1.0] * 23)


def test_calibrate_on_grid(tmp_path, data_dir):
    root = tmp_path / "networks"
    net = grid_network(root / "grid" / "grid.net.xml", 6, 200.0)
    trips = _tlc_csv(tmp_path / "tlc.csv")
    result = calibrate_traffic("grid", trips, hours=[2, 12], probes=20, iterations=2,
                               max_rate=600.0, curve_rates=(0.0, 600.0), budget_s=60.0,
                               root=root, data_dir=data_dir, net_file=net, warmup_s=120.0,
                               window_s=120.0)
    assert result.path == root / "grid" / "traffic.toml" and result.path.is_file()
    h = result.hours.set_index("hour")
    assert h.loc[2, "status"] in ("within", "outside") and h.loc[2, "probe_runs"] >= 1
    assert h.loc[2, "rate_per_h"] == 0.0  # 30 mph: faster than the empty grid, no traffic
    assert h.loc[12, "status"] == "unreachable" and h.loc[12, "rate_per_h"] == 600.0
    profile = load_profile("grid", net, root)
    assert profile is not None and len(profile.rate_per_h) == 24
    assert profile.rate_per_h[12] == 600.0
    net.write_text(net.read_text() + "\n")  # another build: the profile no longer applies
    with pytest.warns(UserWarning, match="another build"):
        assert load_profile("grid", net, root) is None


def test_run_uses_profile_beside_network(tmp_path, monkeypatch, capsys):
    import gzip

    from evsumo.engine.run import run_scenario
    from evsumo.network.traffic import file_sha256
    from evsumo.scenario import load_scenario

    root = tmp_path / "networks"
    plain = grid_network(tmp_path / "g.net.xml", 5, 200.0)
    net = root / "gridtown" / "gridtown.net.xml.gz"
    net.parent.mkdir(parents=True)
    net.write_bytes(gzip.compress(plain.read_bytes()))
    rates = [0.0] * 24
    rates[8] = 3600.0
    (net.parent / "traffic.toml").write_text(
        f'net_sha256 = "{file_sha256(net)}"\n[hours]\nrate_per_h = {rates}\n')
    monkeypatch.setenv("EVSUMO_NETWORKS", str(root))
    scenario = load_scenario(None, [
        "travel.model='sumo'", "sumo.net='gridtown'", "start=2024-05-01T08:00:00",
        "duration_h=0.25", "fleet.size=5", "chargers.count=2", "demand.rate_per_min=1.0",
        "demand.bounds=[40.7505, 40.7580, -73.9895, -73.9800]", "output.plots=false"])
    kpis = run_scenario(scenario, out=tmp_path / "run", progress=False).kpis
    assert "background traffic from" in capsys.readouterr().out
    assert kpis["background_profile"].endswith("traffic.toml")
    assert kpis["background_inserted"] > 0  # 3600 veh/h at 08:00: ~1 per second
    explicit = load_scenario(None, [
        "travel.model='sumo'", "sumo.net='gridtown'", "sumo.background_rate_per_h=1.0",
        "duration_h=0.1", "fleet.size=2", "chargers.count=1", "output.plots=false",
        "demand.bounds=[40.7505, 40.7580, -73.9895, -73.9800]"])
    kpis = run_scenario(explicit, out=tmp_path / "run2", progress=False).kpis
    assert kpis["background_profile"] == ""  # an explicit rate wins over the profile
