"""Paper mode against the oracle: the paper authors' own code run on one known input.

``$EVSUMO_DATA/oracle/`` holds the input (trips, the authors' car and station sites) and the
authors' KPIs on it (its README). ``scenarios/oracle/oracle.toml`` runs evsumo's paper mode on
the same input; the tolerances are the goal of issue 10 and are not to be widened
(docs/paper-reproduction.md, "The oracle").
"""

from __future__ import annotations

from pathlib import Path

import pytest

from evsumo.engine.run import run_scenario
from evsumo.scenario import load_scenario

ORACLE = Path(__file__).resolve().parents[1] / "scenarios" / "oracle" / "oracle.toml"

#: KPI key -> (the authors' value on the oracle input, tolerance)
AUTHORS = {
    "service_level": (83.82, 1.5),
    "avg_pickup_time_min": (12.60, 1.0),
    "workload_served": (77.60, 2.0),
    "trips_to_charger_per_car_per_hour": (0.211, 0.05),   # drives that arrived
}


@pytest.fixture(scope="module")
def oracle_kpis(data_dir, tmp_path_factory) -> dict:
    scenario = load_scenario(ORACLE, data_dir=data_dir)
    return run_scenario(scenario, out=tmp_path_factory.mktemp("oracle"), progress=False).kpis


@pytest.mark.data
@pytest.mark.parametrize("key", list(AUTHORS))
def test_paper_mode_reproduces_the_authors_code(oracle_kpis, key):
    value, tolerance = AUTHORS[key]
    assert oracle_kpis[key] == pytest.approx(value, abs=tolerance), (
        f"{key}: evsumo {oracle_kpis[key]:.3f}, the authors' code {value}")


@pytest.mark.data
def test_oracle_runs_the_whole_input_with_its_records(oracle_kpis):
    assert oracle_kpis["requests"] == 74_291
    assert oracle_kpis["fleet_size"] == 2101 and oracle_kpis["chargers"] == 270
    assert oracle_kpis["trip_legs_recorded"] == 74_291
