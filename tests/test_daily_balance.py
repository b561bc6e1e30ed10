"""tools/daily_balance.py on a real multi-day run: the per-day figures add up to the run's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tool_module import load_tool

from evsumo.engine.run import run_scenario
from evsumo.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]




@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    # quick.toml over two and a half days at a low rate: a few thousand requests, three days
    scenario = load_scenario(ROOT / "scenarios" / "quick.toml", [
        "duration_h=60", "demand.rate_per_min=1.5", "fleet.size=60", "chargers.count=6",
        "start=2024-05-01T00:00:00", "output.plots=false"])
    out = tmp_path_factory.mktemp("daily")
    run_scenario(scenario, out=out, progress=False)
    return out


def test_days_add_up_to_the_run(run_dir):
    tool = load_tool("daily_balance")
    table, info = tool.daily_table(run_dir)
    kpis = json.loads((run_dir / "kpis.json").read_text())
    assert list(table.columns) == ["day 1", "day 2", "day 3"]
    requests = table.loc["requests"].astype(int)
    assert requests.sum() == kpis["requests"]
    served = (table.loc["service %"].astype(float) * requests / 100.0).sum()
    assert served == pytest.approx(kpis["completed"], abs=1e-6)
    assert info["fleet"] == kpis["fleet_size"]
    # the last day is 12 h: its 18:00 figures are past the horizon
    assert table.loc["18:00 cars idle", "day 3"] != table.loc["18:00 cars idle", "day 3"]


def test_fleet_energy_carries_from_day_to_day(run_dir):
    """Energy at 00:00 of the next day = energy at 00:00 + charged − driven that day."""
    table, _ = load_tool("daily_balance").daily_table(run_dir)
    energy = table.loc["fleet kWh at 00:00"].astype(float).to_numpy()
    charged = table.loc["kWh charged"].astype(float).to_numpy()
    driven = table.loc["kWh driven: total"].astype(float).to_numpy()
    assert driven[:2].min() > 10 and charged[:2].min() > 10      # the days did something
    for d in range(2):
        assert energy[d + 1] == pytest.approx(energy[d] + charged[d] - driven[d], abs=0.01)


def test_cli_prints_one_table_per_run_and_refuses_an_unfinished_folder(run_dir, tmp_path,
                                                                       capsys):
    tool = load_tool("daily_balance")
    assert tool.main([str(run_dir), "--hourly"]) == 0
    out = capsys.readouterr().out
    assert "| service % |" in out and "| hour |" in out
    assert tool.main([str(tmp_path)]) == 2
    assert "not a finished run folder" in capsys.readouterr().err
