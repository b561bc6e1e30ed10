"""One rule for paths: the command line from the current folder, a scenario file from its folder,
then ``$EVSUMO_DATA``; an error names every place looked (docs/scenario.md, "Paths")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.cli.main import main
from evsumo.errors import EvsumoError
from evsumo.paths import find_input, places
from evsumo.scenario import load_scenario

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"


def trip_table(path: Path, n: int = 400, seed: int = 0) -> Path:
    """A trip table in Midtown with recorded distances and durations (calibration input)."""
    rng = np.random.default_rng(seed)
    lat0, lon0 = rng.uniform(40.74, 40.76, n), rng.uniform(-73.99, -73.975, n)
    lat1, lon1 = rng.uniform(40.74, 40.76, n), rng.uniform(-73.99, -73.975, n)
    straight = np.hypot((lat1 - lat0) * 69.0, (lon1 - lon0) * 52.4)
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"request_time_s": np.sort(rng.uniform(0, 3600, n)),
                  "pickup_lat": lat0, "pickup_lon": lon0, "dropoff_lat": lat1,
                  "dropoff_lon": lon1, "trip_distance_mi": 1.3 * straight + 0.05,
                  "trip_duration_s": (1.3 * straight + 0.05) / 10.0 * 3600}).to_parquet(path)
    return path


@pytest.fixture
def study(tmp_path, monkeypatch) -> Path:
    """A working folder with the scenario in a sub-folder and an empty data folder."""
    work = tmp_path / "work"
    (work / "scn").mkdir(parents=True)
    (work / "scn" / "scenario.toml").write_text(QUICK.read_text())
    (tmp_path / "data").mkdir()
    monkeypatch.setenv("EVSUMO_DATA", str(tmp_path / "data"))
    monkeypatch.chdir(work)
    return work


def test_places_and_the_error_naming_them(tmp_path):
    data = tmp_path / "data"
    assert places("/abs/x.csv", tmp_path, data) == [Path("/abs/x.csv")]
    assert places("x.csv", tmp_path, data) == [tmp_path / "x.csv", data / "x.csv"]
    (data / "x.csv").parent.mkdir()
    (data / "x.csv").write_text("")
    assert find_input("x.csv", tmp_path, data, "--trips") == data / "x.csv"
    (tmp_path / "x.csv").write_text("")
    assert find_input("x.csv", tmp_path, data, "--trips") == tmp_path / "x.csv"  # base first
    with pytest.raises(EvsumoError) as info:
        find_input("y.csv", tmp_path, data, "--trips")
    assert str(info.value) == (f"--trips: 'y.csv' not found (looked in: {tmp_path / 'y.csv'}, "
                               f"{data / 'y.csv'})")
    with pytest.raises(EvsumoError, match="EVSUMO_DATA is not set"):
        find_input("y.csv", tmp_path, None, "--trips")


def test_calibrate_then_run_with_command_line_paths(study, capsys):
    """The issue's sequence: files written into the current folder are found by --set."""
    trip_table(study / "trips.parquet")
    assert main(["data", "calibrate", "trips.parquet", "--out", "cal.toml"]) == 0
    assert main(["run", "scn/scenario.toml", "--set", "demand.source='file'",
                 "--set", "demand.file='trips.parquet'", "--set", "travel.calibration='cal.toml'",
                 "--hours", "1", "--no-plots", "-q", "--out", "run"]) == 0
    scenario = load_scenario("run/scenario.toml")
    assert scenario.travel.correction_factor == pytest.approx(
        load_scenario("scn/scenario.toml", ["travel.calibration='cal.toml'"]
                      ).travel.correction_factor)
    assert Path(scenario.demand.file) == study / "trips.parquet"   # made absolute at load
    assert len(pd.read_parquet("run/trips.parquet")) == 400


def test_a_set_path_is_not_looked_up_beside_the_scenario(study, capsys):
    trip_table(study / "scn" / "trips.parquet")   # beside the scenario file, not in the cwd
    code = main(["run", "scn/scenario.toml", "--set", "demand.source='file'",
                 "--set", "demand.file='trips.parquet'", "--no-plots", "-q", "--out", "run"])
    err = capsys.readouterr().err
    assert code == 2
    data = Path.cwd().parent / "data"
    assert err.strip() == (f"evsumo: error: --set demand.file: 'trips.parquet' not found "
                           f"(looked in: {study / 'trips.parquet'}, {data / 'trips.parquet'})")


def test_a_scenario_file_path_is_beside_the_file_then_in_the_data_folder(study, capsys):
    scenario = study / "scn" / "scenario.toml"
    scenario.write_text(QUICK.read_text().replace(
        'source = "synthetic"', 'source = "file"\nfile = "trips.parquet"'))
    with pytest.raises(EvsumoError) as info:
        load_scenario(scenario)
    assert str(info.value) == (
        f"scenario key demand.file: 'trips.parquet' not found (looked in: "
        f"{scenario.parent / 'trips.parquet'}, {study.parent / 'data' / 'trips.parquet'})")
    trip_table(study / "trips.parquet")   # the current folder does not count for a file's path
    with pytest.raises(EvsumoError, match="not found"):
        load_scenario(scenario)
    trip_table(study.parent / "data" / "trips.parquet")
    in_data = study.parent / "data" / "trips.parquet"
    assert load_scenario(scenario).resolve("trips.parquet") == in_data
    trip_table(scenario.parent / "trips.parquet")
    assert load_scenario(scenario).resolve("trips.parquet") == scenario.parent / "trips.parquet"


def test_command_line_inputs_fall_back_to_the_data_folder(study, capsys):
    """``data calibrate`` (as ``data tlc`` and ``net calibrate-traffic --trips``) looks in the
    current folder, then in EVSUMO_DATA."""
    trip_table(study.parent / "data" / "samples" / "t.parquet")
    assert main(["data", "calibrate", "samples/t.parquet", "--out", "cal.toml"]) == 0
    assert (study / "cal.toml").is_file()
    assert main(["data", "calibrate", "samples/none.parquet", "--out", "cal.toml"]) == 2
    assert "looked in: " + str(study / "samples" / "none.parquet") in capsys.readouterr().err
    assert main(["net", "calibrate-traffic", "grid", "--trips", "samples/none.parquet"]) == 2
    assert "--trips: 'samples/none.parquet' not found (looked in:" in capsys.readouterr().err


def test_the_issue_sequence_on_a_real_tlc_sample(data_dir, tmp_path, monkeypatch, capsys):
    """`data tlc` on a sample named relative to $EVSUMO_DATA, then calibrate, then run."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scn").mkdir()
    (tmp_path / "scn" / "scenario.toml").write_text(QUICK.read_text())
    sample = "tlc/samples/yellow_tripdata_2025-02_sample5k.parquet"
    if not (data_dir / sample).is_file():
        pytest.skip(f"{sample} is not in EVSUMO_DATA")
    assert main(["data", "tlc", sample, "--out", "trips.parquet", "--manhattan-only"]) == 0
    assert main(["data", "calibrate", "trips.parquet", "--out", "cal.toml"]) == 0
    assert main(["run", "scn/scenario.toml", "--set", "demand.source='file'",
                 "--set", "demand.file='trips.parquet'", "--set", "travel.calibration='cal.toml'",
                 "--set", "start=2025-02-03T08:00:00", "--hours", "1", "--no-plots", "-q",
                 "--out", "run"]) == 0
    out = capsys.readouterr().out
    assert "results: run" in out and (tmp_path / "run" / "kpis.json").is_file()
