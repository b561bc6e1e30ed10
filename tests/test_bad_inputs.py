"""Every bad input of tools/bad_inputs.py is refused: exit 2, one error line naming the key or file.

The case table (scenario values, trip tables, site files, calibration files, network files) is
the one the tool runs against any checkout in subprocesses; here each case runs in-process
through the CLI entry point, so a traceback fails the test with its stack.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest
from tool_module import load_tool

from evsumo.cli.main import main
from evsumo.scenario import load_scenario

bad_inputs = load_tool("bad_inputs")


def test_the_table_covers_every_kind_of_input():
    kinds = {case.name.split("/")[0] for case in bad_inputs.CASES}
    assert kinds == {"value", "trips", "sites", "cars", "calibration", "calibrate", "network",
                     "output"}
    assert len(bad_inputs.CASES) >= 40
    assert len({case.name for case in bad_inputs.CASES}) == len(bad_inputs.CASES)


@pytest.mark.parametrize("case", bad_inputs.CASES, ids=[c.name for c in bad_inputs.CASES])
def test_bad_input_is_refused_with_one_line_naming_it(case, tmp_path, grid, capsys,
                                                     monkeypatch):
    argv = bad_inputs.prepare(case, tmp_path / "case", grid)
    monkeypatch.chdir(tmp_path / "case")   # as the tool runs it: --set paths are from here
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert "Traceback" not in err + out
    lines = [line for line in err.splitlines() if line.strip()]
    # notes (info lines such as SUMO's start) may come first; the error is one line, the last
    errors = [line for line in lines if line.startswith("evsumo: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], err
    for needle in case.needles:
        assert needle in errors[0], (needle, errors[0])


# -- inputs that are accepted, on purpose ----------------------------------------------------

def test_the_tool_classifies_exit_codes():
    assert bad_inputs.classify(2, "evsumo: error: x") == "refused"
    assert bad_inputs.classify(1, "Traceback (most recent call last):\n") == "traceback"
    assert bad_inputs.classify(None, "") == "hang"
    assert bad_inputs.classify(0, "") == "silent"


@pytest.mark.parametrize("written, local", [
    ("2024-05-01T10:00:00Z", "2024-05-01T06:00:00"),          # UTC, New York on EDT (-4)
    ("2024-05-01T06:00:00+02:00", "2024-05-01T00:00:00"),
    ("2024-01-15T12:00:00-05:00", "2024-01-15T12:00:00"),     # already New York (EST)
    ("2024-05-01T06:00:00", "2024-05-01T06:00:00"),           # no offset: local as written
])
def test_a_start_with_a_utc_offset_is_converted_to_new_york_time(tmp_path, written, local):
    (tmp_path / "s.toml").write_text(f"start = {written}\n")
    from_file = load_scenario(tmp_path / "s.toml")
    from_set = load_scenario(None, [f"start='{written}'"])
    assert from_file.start.isoformat() == from_set.start.isoformat() == local
    assert from_file.start.tzinfo is None


def test_unsorted_trip_times_are_sorted_not_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rows = bad_inputs.GOOD_TRIPS.splitlines(keepends=True)
    (tmp_path / "trips.csv").write_text(bad_inputs.HEADER + "".join(reversed(rows)))
    case = bad_inputs.Case("accepted/unsorted", bad_inputs.trip_file(
        "--set", "chargers.percentile_bounds=[0, 100]"), ())
    argv = bad_inputs.prepare(case, tmp_path, tmp_path / "unused.net.xml")
    assert main(argv) == 0
    trips = pd.read_parquet(tmp_path / "run" / "trips.parquet")
    assert list(trips["request_time_s"]) == [60.0, 300.0, 600.0]
    assert json.loads((tmp_path / "run" / "kpis.json").read_text())["requests"] == 3


def test_a_region_key_admits_another_city(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "trips.csv").write_text(bad_inputs.HEADER + bad_inputs.BOSTON)
    case = bad_inputs.Case("accepted/boston", bad_inputs.trip_file(
        "--set", "demand.region=[42.2, 42.5, -71.2, -70.9]",
        "--set", "chargers.percentile_bounds=[0, 100]"), ())
    assert main(bad_inputs.prepare(case, tmp_path, tmp_path / "unused.net.xml")) == 0
