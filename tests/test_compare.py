"""`evsumo compare` on a small netgenerate grid with real SUMO: both modes' KPIs and the tables."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from evsumo.compare import run_compare
from evsumo.errors import EvsumoError
from evsumo.network.build import grid_network

pytestmark = pytest.mark.sumo

SCENARIO = """\
name = "grid_small"
start = 2024-05-01T07:40:00
duration_h = 0.5
seed = 3
[fleet]
size = 10
[chargers]
count = 3
[demand]
source = "synthetic"
rate_per_min = 1.5
bounds = [40.7505, 40.7585, -73.9895, -73.979]
[output]
progress = false
"""


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """One comparison (SUMO run + teleport replay) on a 6×6 grid of 200 m blocks."""
    tmp = tmp_path_factory.mktemp("compare")
    net = grid_network(tmp / "grid.net.xml", 6, 200.0)
    scenario = tmp / "grid.toml"
    scenario.write_text(SCENARIO)
    return run_compare(scenario, [], net=str(net), out=tmp / "cmp")


def test_both_modes_have_kpis(compared):
    k = compared.tables["kpis_side_by_side"].set_index("kpi")
    assert compared.sumo.kpis["travel_model"] == "sumo"
    assert compared.teleport.kpis["travel_model"] == "teleport"
    assert k.loc["requests", "teleport"] == k.loc["requests", "sumo"] > 0
    assert k.loc["fleet_size", "teleport"] == k.loc["fleet_size", "sumo"] == 10
    for mode in ("teleport", "sumo"):
        assert 0 < k.loc["service_level", mode] <= 100


def test_identical_inputs(compared):
    n = compared.notes
    assert n["same_trips"] and n["same_chargers"] and n["same_fleet_positions"]
    assert n["same_initial_energy"]
    s = pd.read_parquet(compared.sumo.run_dir / "trips.parquet")
    t = pd.read_parquet(compared.teleport.run_dir / "trips.parquet")
    pd.testing.assert_series_equal(s["requested_s"], t["requested_s"])  # same estimates


def test_ratio_tables(compared):
    t = compared.tables
    overall = t["ratio_overall"].set_index("legs_of")
    assert {"all", "pickup", "trip"} <= set(overall.index)
    assert overall.loc["all", "legs"] == t["leg_pairs"].shape[0] > 0
    assert overall.loc["all", "ratio_median"] > 0
    by_hour = t["ratio_by_hour"]
    assert set(by_hour["hour"]) <= {7, 8} and by_hour["legs"].sum() == overall.loc["all", "legs"]
    assert t["ratio_by_distance"]["legs"].sum() == overall.loc["all", "legs"]
    pairs = t["leg_pairs"]
    assert (pairs["sumo_s"] > 0).all() and (pairs["teleport_s"] > 0).all()
    assert list(t["pickup_distribution"]["mode"]) == ["teleport", "sumo"]
    assert t["error_vs_recorded"].empty  # synthetic demand has no recorded durations


def test_folder_and_report(compared):
    out: Path = compared.out_dir
    for name in ("kpis_side_by_side", "ratio_overall", "ratio_by_hour", "ratio_by_distance",
                 "pickup_distribution", "service_by_hour", "error_vs_recorded"):
        assert (out / f"{name}.csv").is_file()
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4 and "src=\"http" not in html
    assert "© OpenStreetMap contributors" in html
    requests = compared.sumo.kpis["requests"]  # a count: shown as an integer, not 45.000
    assert "<td>Requests simulated</td>" in html and f"<td>{requests:,}</td>" in html
    assert "sumo_minus_teleport" not in html and "SUMO − teleport" in html
    notes = json.loads((out / "compare.json").read_text())["notes"]
    assert notes["fleet_size"] == 10
    assert (out / "inputs" / "trips.parquet").is_file()


def test_error_against_recorded_durations(compared):
    from evsumo.compare.tables import error_vs_recorded

    trips = pd.read_parquet(compared.sumo.run_dir / "trips.parquet")
    trips["trip_duration_s"] = trips["requested_s"]  # a "recording" equal to the estimate
    err = error_vs_recorded(trips).set_index("model")
    assert err.loc["teleport", "mdape_pct"] == pytest.approx(0.0)
    assert err.loc["sumo", "n"] == err.loc["teleport", "n"] > 0


def test_existing_folder_refused(compared):
    with pytest.raises(EvsumoError, match="already holds runs"):
        run_compare(None, [], out=compared.out_dir)
