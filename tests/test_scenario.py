"""Scenarios: loading, overrides, round trips, and the clear error for every bad input."""

from __future__ import annotations

import dataclasses
import tomllib
from datetime import datetime
from pathlib import Path

import pytest

from evsumo.engine.run import run_scenario
from evsumo.errors import EvsumoError
from evsumo.scenario import load_scenario
from evsumo.scenario.load import fields_table, scenario_from_dict, write_scenario
from evsumo.scenario.model import SECTIONS, Scenario

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"


def sections(s: Scenario) -> dict:
    """The user-visible content of a scenario (without the folders it was loaded from)."""
    return {f.name: getattr(s, f.name) for f in dataclasses.fields(s)
            if not f.metadata.get("internal")}


# -- loading ----------------------------------------------------------------------------------

def test_quick_scenario_loads_what_the_file_says():
    raw = tomllib.loads(QUICK.read_text())
    s = load_scenario(QUICK)
    for key, value in raw.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                got = getattr(getattr(s, key), sub)
                assert got == (tuple(v) if isinstance(v, list) else v), f"{key}.{sub}"
        else:
            assert getattr(s, key) == value, key
    assert s.base_dir == QUICK.parent


def test_defaults_when_no_file():
    s = load_scenario(None)
    assert sections(s) == sections(Scenario())


def test_overrides_are_toml_values_and_the_last_one_wins():
    s = load_scenario(QUICK, [
        "fleet.size=50", "fleet.size=60", "matching.policy=closest_available",
        "matching.d=2.5", "charging.interruption=false", "start=2024-05-01T22:00:00",
        "charging.schedule=[[0, 0.9], [6, 0.3]]", "chargers.percentile_bounds=[10, 90]",
    ])
    assert s.fleet.size == 60
    assert s.matching.policy == "closest_available"       # a bare word is a string
    assert s.matching.d == 2.5
    assert s.charging.interruption is False
    assert s.start == datetime(2024, 5, 1, 22, 0)
    assert s.charging.schedule == ((0.0, 0.9), (6.0, 0.3))
    assert s.chargers.percentile_bounds == (10.0, 90.0)
    assert s.chargers.count == load_scenario(QUICK).chargers.count   # untouched keys stay


def test_overrides_do_not_change_the_callers_dict():
    data = {"fleet": {"size": 10}}
    scenario_from_dict(data, ["fleet.size=20", "chargers.count=3"])
    assert data == {"fleet": {"size": 10}}


def test_integers_are_accepted_for_float_fields():
    s = scenario_from_dict({"duration_h": 2, "matching": {"d": 3}})
    assert isinstance(s.duration_h, float) and isinstance(s.matching.d, float)


def test_write_and_load_round_trip(tmp_path):
    s = load_scenario(QUICK, ["charging.schedule=[[0, 0.9], [6, 0.3]]", "matching.d=1.3",
                              "sumo.outputs=['tripinfo']"])
    path = tmp_path / "again.toml"
    write_scenario(s, path)
    assert sections(load_scenario(path)) == sections(s)


def test_scenario_is_frozen():
    s = load_scenario(QUICK)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.fleet.size = 3  # type: ignore[misc]


def test_every_field_is_documented():
    rows = fields_table()
    keys = {k for k, _, _ in rows}
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert f"{name}.{f.name}" in keys
    assert all(doc.strip() for _, _, doc in rows)


# -- bad scenarios: EvsumoError naming the key ------------------------------------------------

BAD_OVERRIDES = [
    (["fleet.size=-5"], "fleet.size"),
    (["fleet.size=0"], "fleet.size"),
    (["fleet.sise=5"], "fleet.sise"),
    (["flet.size=5"], "flet"),
    (["colour=5"], "colour"),
    (["fleet.size='many'"], "fleet.size"),
    (["fleet.size=2.5"], "fleet.size"),
    (["fleet.size=true"], "fleet.size"),
    (["charging.interruption='yes'"], "charging.interruption"),
    (["charging.alpha='high'"], "charging.alpha"),
    (["charging.alpha=1.5"], "charging.alpha"),
    (["matching.d=0.5"], "matching.d"),
    (["matching.policy=3"], "matching.policy"),
    (["name=[1, 2]"], "name"),
    (["start='yesterday'"], "start"),
    (["chargers.percentile_bounds=[95, 5]"], "chargers.percentile_bounds"),
    (["chargers.percentile_bounds=[5, 50, 95]"], "chargers.percentile_bounds"),
    (["demand.bounds='manhattan'"], "demand.bounds"),
    (["fleet.placement='nowhere'"], "fleet.placement"),
    (["travel.model='rocket'"], "travel.model"),
    (["charging.night_start_h=24"], "charging.night_start_h"),
    (["fleet.initial_soc_min=0.9", "fleet.initial_soc_max=0.5"], "fleet.initial_soc_min"),
    (["charging.schedule=[[1, 0.9]]"], "charging.schedule"),
    (["charging.schedule=[[0, 0.9], [6, 0.3], [5, 0.5]]"], "charging.schedule"),
    (["charging.schedule=[[0, 1.9]]"], "charging.schedule"),
    (["fleet=3"], "fleet"),
    (["demand.source='file'"], "demand.file"),
    (["fleet.placement='file'"], "fleet.placement_file"),
]


@pytest.mark.parametrize("overrides, key", BAD_OVERRIDES,
                         ids=[" ".join(o) for o, _ in BAD_OVERRIDES])
def test_bad_values_name_the_key(overrides, key):
    with pytest.raises(EvsumoError) as info:
        load_scenario(QUICK, overrides)
    message = str(info.value)
    assert key in message
    assert "\n" not in message


def test_override_without_equals_sign():
    with pytest.raises(EvsumoError, match="fleet.size"):
        load_scenario(QUICK, ["fleet.size"])


def test_bad_scenario_files_name_the_file(tmp_path):
    with pytest.raises(EvsumoError, match="nope.toml"):
        load_scenario(tmp_path / "nope.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[fleet\nsize = 3\n")
    with pytest.raises(EvsumoError, match="broken.toml"):
        load_scenario(broken)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[fleet]\nsize = 3\nbatery_kwh = 40\n")
    with pytest.raises(EvsumoError, match="fleet.batery_kwh"):
        load_scenario(unknown)


@pytest.mark.parametrize("key, value", [
    ("matching.policy", "nearest_please"), ("matching.available", "everyone"),
    ("charging.threshold", "sometimes"), ("charging.charger_choice", "random"),
])
def test_unknown_policy_names_are_reported_with_the_known_ones(key, value):
    with pytest.raises(EvsumoError) as info:
        load_scenario(QUICK, [f"{key}='{value}'"])
    message = str(info.value)
    assert key in message and value in message and "known:" in message


# -- bad trip files: EvsumoError naming the file and the problem ------------------------------

HEADER = "request_time_s,pickup_lat,pickup_lon,dropoff_lat,dropoff_lon\n"
GOOD_ROW = "10,40.75,-73.98,40.76,-73.97\n"
BAD_TRIP_FILES = {
    "missing_column": ("trips.csv", "request_time_s,pickup_lat,pickup_lon,dropoff_lat\n"
                       "10,40.75,-73.98,40.76\n", "dropoff_lon"),
    "empty_file": ("trips.csv", "", "empty"),
    "header_only": ("trips.csv", HEADER, "no trips"),
    "nan_coordinates": ("trips.csv", HEADER + GOOD_ROW + "20,40.75,,40.76,-73.97\n",
                        "pickup_lon"),
    "not_numeric": ("trips.csv", HEADER + GOOD_ROW + "20,north,-73.98,40.76,-73.97\n",
                    "pickup_lat"),
    "out_of_range": ("trips.csv", HEADER + "20,140.75,-73.98,40.76,-73.97\n", "pickup_lat"),
    "garbage_parquet": ("trips.parquet", "this is not parquet", "cannot read"),
    "after_the_horizon": ("trips.csv", HEADER + "99999,40.75,-73.98,40.76,-73.97\n",
                          "no trips"),
}


def bad_trip_scenario(folder: Path, name: str) -> Path:
    """A scenario file in ``folder`` whose demand is the bad trip file ``name``."""
    filename, text, _ = BAD_TRIP_FILES[name]
    (folder / filename).write_text(text)
    scenario = folder / "scenario.toml"
    scenario.write_text(f'duration_h = 1.0\n[fleet]\nsize = 5\n[chargers]\ncount = 2\n'
                        f'[demand]\nsource = "file"\nfile = "{filename}"\n'
                        f'[output]\nplots = false\nprogress = false\n')
    return scenario


@pytest.mark.parametrize("name", list(BAD_TRIP_FILES))
def test_bad_trip_files_name_the_file_and_the_problem(tmp_path, name):
    filename, _, problem = BAD_TRIP_FILES[name]
    s = load_scenario(bad_trip_scenario(tmp_path, name))
    with pytest.raises(EvsumoError) as info:
        run_scenario(s, out=tmp_path / "run")
    message = str(info.value)
    assert problem in message
    if name != "after_the_horizon":
        assert filename in message
    assert "\n" not in message


def test_missing_trip_file_is_named(tmp_path):
    """Found missing when the scenario loads, before any run folder is made."""
    with pytest.raises(EvsumoError, match="demand.file: .*gone.csv' not found"):
        load_scenario(QUICK, ["demand.source='file'", f"demand.file='{tmp_path / 'gone.csv'}'"])
    assert not (tmp_path / "run").exists()


def test_a_good_trip_file_runs(tmp_path):
    # two trips: the default 5-95 percentile window for charger sites holds no pickup point,
    # so the sites are drawn from all of them
    (tmp_path / "trips.csv").write_text(HEADER + GOOD_ROW + "600,40.76,-73.97,40.75,-73.99\n")
    (tmp_path / "s.toml").write_text('[fleet]\nsize = 3\n[chargers]\ncount = 1\n'
                                     'percentile_bounds = [0, 100]\n'
                                     '[demand]\nsource = "file"\nfile = "trips.csv"\n')
    result = run_scenario(load_scenario(tmp_path / "s.toml", ["output.plots=false"]),
                          out=tmp_path / "run", progress=False)
    assert result.kpis["requests"] == 2
    assert result.kpis["completed"] + result.kpis["reneged"] == 2


@pytest.mark.parametrize("override", ["fleet.size='12'", "duration_h='2'", "charging.alpha='0.5'"])
def test_numbers_written_as_strings_are_rejected(override):
    key = override.split("=")[0]
    with pytest.raises(EvsumoError, match=key):
        load_scenario(QUICK, [override])
