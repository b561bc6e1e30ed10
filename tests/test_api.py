"""The Python API (evsumo.run, load_scenario, open_run, compare, batch) and its executed example."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import evsumo
from evsumo.errors import EvsumoError
from evsumo.output import manifest

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quick.toml"
EXAMPLE = ROOT / "docs" / "examples" / "python_api_tour.py"
SHORT = {"duration_h": 0.25, "output.plots": False}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    scenario = evsumo.load_scenario(QUICK, SHORT)
    return evsumo.run(scenario, out=tmp_path_factory.mktemp("api") / "run")


def test_run_returns_the_kpis_the_folder_and_the_tables(result):
    assert result.dir.is_dir() and (result.dir / "kpis.json").is_file()
    on_disk = json.loads((result.dir / "kpis.json").read_text())
    assert result.kpis["requests"] == on_disk["requests"] == len(result.trips) > 0
    assert result.kpis["service_level"] == on_disk["service_level"]
    for table in ("events", "legs", "trips", "charging_sessions", "timeseries", "chargers"):
        (name, *_) = manifest.table_files(table)
        expected = (pd.read_csv if name.endswith(".csv") else pd.read_parquet)(result.dir / name)
        pd.testing.assert_frame_equal(getattr(result, table), expected)
        pd.testing.assert_frame_equal(result.table(table), expected)
    assert result.scenario.duration_h == 0.25


def test_a_table_the_run_has_not_is_a_readable_error(result):
    with pytest.raises(EvsumoError, match="no run table named 'nope'"):
        result.table("nope")
    with pytest.raises(EvsumoError, match="d_trajectory.csv"):   # adaptive d only
        result.table("d_trajectory")


def test_overrides_as_a_mapping_or_as_command_line_strings():
    as_mapping = evsumo.load_scenario(QUICK, {"matching.d": 2.5, "duration_h": 1,
                                              "charging.schedule": [[0, 0.9], [8, 0.5]],
                                              "name": "x"})
    as_strings = evsumo.load_scenario(QUICK, ["matching.d=2.5", "duration_h=1",
                                              "charging.schedule=[[0, 0.9], [8, 0.5]]",
                                              "name='x'"])
    assert as_mapping == as_strings and as_mapping.matching.d == 2.5
    with pytest.raises(EvsumoError, match="not the string"):
        evsumo.load_scenario(QUICK, "duration_h=1")
    with pytest.raises(EvsumoError, match="unknown|no such|not a"):
        evsumo.load_scenario(QUICK, {"matching.nope": 1})


def test_open_run_reads_a_finished_folder_and_refuses_others(result, tmp_path):
    again = evsumo.open_run(result.dir)
    assert again.dir == result.dir and again.kpis["completed"] == result.kpis["completed"]
    assert len(again.legs) == len(result.legs)
    with pytest.raises(EvsumoError, match="no kpis.json"):
        evsumo.open_run(tmp_path)


def test_a_loaded_scenario_runs_as_is_and_takes_no_overrides(result, tmp_path):
    # the module's run is of a loaded scenario (the example runs scenario files with overrides)
    assert result.trips["request_time_s"].max() < 0.25 * 3600
    with pytest.raises(EvsumoError, match="loaded already"):
        evsumo.run(result.scenario, overrides={"seed": 2}, out=tmp_path / "other")
    assert not (tmp_path / "other").exists()


def test_batch_through_the_api(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(f'[batch]\nbase = {str(QUICK)!r}\nseeds = [1]\n'
                    '[batch.set]\nduration_h = 0.25\n"output.plots" = false\n')
    done = evsumo.batch(grid, out=tmp_path / "batch")
    assert [o.status for o in done.outcomes] == ["ok"]
    assert len(done.runs) == 1 and set(done.runs["status"]) == {"ok"}
    assert len(done.summary) == 1
    first = done.run(done.outcomes[0].name)
    assert first.kpis["requests"] == len(first.trips) > 0


def test_import_evsumo_is_cheap():
    code = ("import sys, evsumo\n"
            "print([m for m in ('pandas', 'numpy', 'simpy', 'libsumo', 'evsumo.api') "
            "if m in sys.modules])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_compare_and_batch_stay_callable_once_their_packages_are_imported():
    import evsumo.batch.runner
    import evsumo.compare.run  # noqa: F401 - the point: the packages are loaded

    assert callable(evsumo.compare) and callable(evsumo.batch) and callable(evsumo.run)
    assert evsumo.compare.run_compare is evsumo.compare.run.run_compare


def test_the_python_api_example_runs(tmp_path):
    """docs/examples/python_api_tour.py, as a user runs it (docs/python-api.md)."""
    proc = subprocess.run([sys.executable, str(EXAMPLE), str(tmp_path / "tour")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "service level" in proc.stdout and "reopened" in proc.stdout
    for folder in ("quick-1h", "d=1", "d=3"):
        assert (tmp_path / "tour" / folder / "kpis.json").is_file(), folder
