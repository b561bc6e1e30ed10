"""The command line: a quick run writes its folder, help covers every flag, errors are one line."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from evsumo.cli.main import build_parser, main
from evsumo.cli.overrides import scenario_overrides
from evsumo.cli.verbosity import terminal_logging
from evsumo.output import manifest
from evsumo.output.manifest import MANIFEST
from evsumo.policies import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS
from evsumo.scenario import load_scenario
from evsumo.scenario.load import fields_table

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"


def run_args(out: Path, *extra: str) -> list[str]:
    return ["run", str(QUICK), "--hours", "1", "--no-progress", "--out", str(out), *extra]


# -- run --------------------------------------------------------------------------------------

def test_quick_run_writes_the_run_folder(tmp_path, capsys):
    out = tmp_path / "quick"
    assert main(run_args(out)) == 0
    stdout, _ = capsys.readouterr()
    for name in manifest.EVERY_RUN + manifest.PLOTS:
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    # the manifest lists every file written, and each is a known run file (the help names them)
    written = sorted(f.name for f in out.iterdir() if f.name != MANIFEST)
    assert json.loads((out / MANIFEST).read_text())["files"] == written
    assert set(written) <= set(manifest.RUN_FILES)
    kpis = json.loads((out / "kpis.json").read_text())
    assert load_scenario(out / "scenario.toml").duration_h == 1.0
    trips = pd.read_parquet(out / "trips.parquet")
    assert len(trips) == kpis["requests"] > 0
    assert trips["request_time_s"].max() < 3600.0
    assert f"{kpis['requests']:,} requests" in stdout
    assert "Service level" in stdout and f"results: {out}" in stdout
    # teleport mode drops nothing: both service levels are over the same requests
    assert kpis["trips_dropped_off_network"] == 0
    assert kpis["requests_in_demand"] == kpis["requests"]
    assert kpis["service_level"] == kpis["service_level_on_network"]
    assert "Requests in the demand" in stdout and "Requests dropped off the network" in stdout


def test_flags_become_scenario_values_and_set_comes_last(tmp_path, capsys):
    out = tmp_path / "flags"
    code = main(run_args(out, "--seed", "3", "--fleet-size", "30", "--chargers", "4",
                         "--matching", "closest_available", "--d", "2", "--no-plots",
                         "--set", "charging.alpha=0", "--set", "fleet.size=40"))
    assert code == 0
    s = load_scenario(out / "scenario.toml")
    assert (s.seed, s.fleet.size, s.chargers.count) == (3, 40, 4)
    assert (s.matching.policy, s.matching.d, s.charging.alpha) == ("closest_available", 2.0, 0.0)
    assert s.output.plots is False
    assert not any((out / name).exists() for name in manifest.PLOTS)
    assert json.loads((out / "kpis.json").read_text())["fleet_size"] == 40


def test_out_holding_a_run_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "again"
    assert main(run_args(out, "--no-plots", "--matching", "adaptive_d")) == 0
    assert (out / "d_trajectory.csv").is_file()
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(run_args(out, "--no-plots")) == 2
    err = capsys.readouterr().err.strip()
    assert "already holds run files" in err and "--overwrite" in err and len(err.splitlines()) == 1
    assert (out / "d_trajectory.csv").is_file()               # nothing touched
    assert main(run_args(out, "--no-plots", "--overwrite")) == 0
    assert not (out / "d_trajectory.csv").exists()            # the earlier run's file is gone
    assert (out / "notes.txt").read_text() == "mine"          # the user's file is kept
    assert load_scenario(out / "scenario.toml").matching.policy == "power_of_d"


# -- help and listings ------------------------------------------------------------------------

DOCUMENTED_RUN_FLAGS = ["--travel", "--net", "--sumo-mode", "--gui", "--sumo-output", "--seed",
                        "--fleet-size", "--chargers", "--hours", "--matching", "--d", "--set",
                        "--out", "--overwrite", "--no-progress", "--no-plots"]


def run_parser_flags() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return [o for a in sub.choices["run"]._actions for o in a.option_strings
            if o.startswith("--")]


def test_run_help_mentions_every_flag(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for flag in set(DOCUMENTED_RUN_FLAGS) | set(run_parser_flags()):
        assert flag in text, flag
    assert "--set KEY=VALUE" in text


def test_top_level_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for command in ("run", "policies", "scenario"):
        assert command in text


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def listed_policies(text: str) -> dict[str, dict[str, tuple[str, str]]]:
    """``evsumo policies`` output as {key: {name: (description, parameters)}}."""
    out: dict[str, dict[str, tuple[str, str]]] = {}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.startswith(" "):
            key = line.split(" ", 1)[0]
            out[key] = {}
        elif not line.strip().startswith("parameters: "):
            name, description = line.strip().split("  ", 1)
            params = lines[i + 1].strip().removeprefix("parameters: ")
            out[key][name] = (description.strip(), params)
    return out


def test_policies_lists_names_descriptions_and_parameters(capsys):
    assert main(["policies"]) == 0
    listed = listed_policies(capsys.readouterr().out)
    expected = {
        "matching.available": {"idle", "idle_charging_waiting", "idle_charging_waiting_driving",
                               "charging_min_time"},
        "matching.policy": {"closest", "closest_available", "power_of_d", "adaptive_d"},
        "charging.threshold": {"always", "night", "schedule"},
        "charging.charger_choice": {"closest_available", "power_of_d"},
    }
    registries = {"matching.available": AVAILABLE_SETS, "matching.policy": SELECTORS,
                  "charging.threshold": THRESHOLDS, "charging.charger_choice": CHARGER_CHOICES}
    for key, names in expected.items():
        assert names <= set(listed[key]), key
        assert set(listed[key]) == set(registries[key].names()), key
        for name, (description, _) in listed[key].items():
            doc = registries[key].get(name).__doc__.strip().splitlines()[0]
            assert description == doc, (key, name)
    # the scenario keys each reads: found in its source, only fields of its section
    assert listed["matching.policy"]["power_of_d"][1] == "matching.d"
    assert listed["matching.policy"]["closest"][1] == "none"
    assert listed["matching.policy"]["adaptive_d"][1] == ", ".join(
        f"matching.adaptive_{k}" for k in ("high_soc", "max_d", "start_d", "threshold", "window"))
    assert listed["matching.available"]["charging_min_time"][1] == "matching.min_charging_min"
    assert listed["charging.charger_choice"]["power_of_d"][1] == "charging.charger_d"
    assert listed["charging.threshold"]["night"][1] == ", ".join(
        f"charging.{k}" for k in ("day_value", "night_end_h", "night_start_h", "night_value"))


def test_scenario_fields_lists_every_key(capsys):
    assert main(["scenario", "fields"]) == 0
    text = capsys.readouterr().out
    for key, _, _ in fields_table():
        assert key in text


# -- errors: exit code 2, one readable line on stderr -----------------------------------------

HEADER = "request_time_s,pickup_lat,pickup_lon,dropoff_lat,dropoff_lon\n"
TRIP_FILES = {
    "missing_column": ("request_time_s,pickup_lat,pickup_lon,dropoff_lat\n10,40.75,-73.98,40.76\n",
                       "dropoff_lon"),
    "empty": ("", "empty"),
    "header_only": (HEADER, "no trips"),
    "nan": (HEADER + "10,40.75,-73.98,,-73.97\n", "dropoff_lat"),
    "malformed": (HEADER + "10,40.75,-73.98,40.76,-73.97,7,8\n\"oops\n", "trips.csv"),
}


def assert_one_line_error(capsys, code: int, *needles: str) -> str:
    out, err = capsys.readouterr()
    assert code == 2
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("evsumo: error: ")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize("extra, needle", [
    (["--matching", "nearest_please"], "nearest_please"),
    (["--set", "charging.charger_choice=random"], "random"),
    (["--fleet-size", "-3"], "fleet.size"),
    (["--hours", "0"], "duration_h"),
    (["--d", "0.5"], "matching.d"),
    (["--set", "fleet.sise=3"], "fleet.sise"),
    (["--set", "fleet.size=many"], "fleet.size"),
    (["--set", "charging.interruption=maybe"], "charging.interruption"),
    (["--set", "charging.alpha=2"], "charging.alpha"),
    (["--set", "fleet.size"], "fleet.size"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else v)
def test_bad_options_fail_with_one_line(tmp_path, capsys, extra, needle):
    code = main(run_args(tmp_path / "run", *extra))
    assert_one_line_error(capsys, code, needle)


def test_missing_scenario_file(tmp_path, capsys):
    code = main(["run", str(tmp_path / "nope.toml"), "--no-progress"])
    assert_one_line_error(capsys, code, "nope.toml")


@pytest.mark.parametrize("name", list(TRIP_FILES))
def test_bad_trip_files_fail_with_one_line(tmp_path, capsys, name):
    text, needle = TRIP_FILES[name]
    (tmp_path / "trips.csv").write_text(text)
    scenario = tmp_path / "s.toml"
    scenario.write_text('[demand]\nsource = "file"\nfile = "trips.csv"\n')
    code = main(["run", str(scenario), "--no-progress", "--out", str(tmp_path / "run")])
    assert_one_line_error(capsys, code, "trips.csv", needle)


def test_argparse_errors_exit_2_without_traceback(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", str(QUICK), "--hours", "soon"])
    assert info.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_fleet_size_flag_wins_over_sizing_from_demand():
    for command in (["run"], ["compare"]):
        args = build_parser().parse_args(command + ["--fleet-size", "77"])
        s = load_scenario(None, ["fleet.size_from_demand=true", *scenario_overrides(args)])
        assert s.fleet.size == 77 and not s.fleet.size_from_demand


# -- what reaches the terminal: results on stdout, notes and progress on stderr ---------------

LEAF_COMMANDS = [["run"], ["policies"], ["scenario", "fields"], ["data", "tlc"],
                 ["data", "calibrate"], ["data", "synth"], ["net", "build"], ["net", "info"],
                 ["net", "calibrate-traffic"], ["batch"], ["compare"]]
GRID_SCENARIO = """\
name = "grid_small"
start = 2024-05-01T07:40:00
duration_h = 0.25
[fleet]
size = 10
[chargers]
count = 3
[demand]
source = "synthetic"
rate_per_min = 1.5
bounds = [40.7505, 40.7585, -73.9895, -73.979]
"""


def evsumo(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m evsumo ARGS`` in a fresh process, stdout and stderr apart."""
    env = dict(os.environ, PYTHONPATH=str(QUICK.parents[1]))
    return subprocess.run([sys.executable, "-m", "evsumo", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("command", LEAF_COMMANDS, ids=" ".join)
def test_every_command_has_quiet_and_verbose(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([*command, "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "-q, --quiet" in text and "-v, --verbose" in text


@pytest.mark.parametrize("argv, level", [
    (["policies"], logging.INFO), (["policies", "-q"], logging.WARNING),
    (["-q", "policies"], logging.WARNING), (["policies", "--verbose"], logging.DEBUG),
    (["scenario", "fields", "-v"], logging.DEBUG)])
def test_quiet_and_verbose_set_the_logging_level(argv, level):
    logger = logging.getLogger("evsumo")
    before = logger.level
    with terminal_logging(build_parser().parse_args(argv)):
        assert logger.getEffectiveLevel() == level
    assert logger.level == before   # a library user's logging is left as it was


def test_quiet_and_verbose_together_are_refused(capsys):
    with pytest.raises(SystemExit) as info:
        main(["policies", "-q", "-v"])
    assert info.value.code == 2


def test_quiet_run_prints_results_on_stdout_and_nothing_on_stderr(tmp_path):
    args = ["run", str(QUICK), "--hours", "0.5", "--no-plots"]
    quiet = evsumo(*args, "-q", "--out", "q", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert "Service level" in quiet.stdout and "results: q\n" in quiet.stdout
    normal = evsumo(*args, "--out", "n", cwd=tmp_path)
    assert normal.returncode == 0
    assert "sim-min" in normal.stderr                       # the progress bar, on stderr
    assert "sim-min" not in normal.stdout
    table = [line for line in quiet.stdout.splitlines() if "Service level" in line]
    assert table == [line for line in normal.stdout.splitlines() if "Service level" in line]


@pytest.mark.sumo
def test_compare_shows_progress_and_sumo_says_it_starts(tmp_path):
    from evsumo.network.build import grid_network

    net = grid_network(tmp_path / "grid.net.xml", 6, 200.0)
    (tmp_path / "grid.toml").write_text(GRID_SCENARIO)
    done = evsumo("compare", "grid.toml", "--net", str(net), "--out", "cmp", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    err = done.stderr
    for stage in ("compare 1/3: the SUMO run", "compare 2/3: the teleport run",
                  "compare 3/3: tables and report"):
        assert stage in err and stage not in done.stdout
    assert err.count("sim-min") >= 2                          # a bar for each run
    assert f"starting SUMO (libsumo, meso, step 5 s) on {net}" in err
    assert "report: " in done.stdout and "leg time SUMO / teleport" in done.stdout


@pytest.mark.sumo
def test_net_build_prints_its_stages(tmp_path):
    from evsumo.network.build import grid_network

    source = grid_network(tmp_path / "grid.net.xml", 3, 100.0)
    done = evsumo("net", "build", "tiny", "--osm", "grid.net.xml", "--networks", "nets",
                  cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for stage in (f"building network 'tiny' from {source}", "netconvert pass 1",
                  "counting and checking the result"):
        assert stage in done.stderr, done.stderr
    assert "source: " in done.stdout
    quiet = evsumo("net", "build", "tiny", "--osm", "grid.net.xml", "--networks", "nets",
                   "--force", "-q", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    verbose = evsumo("net", "build", "tiny", "--osm", "grid.net.xml", "--networks", "nets",
                     "--force", "-v", cwd=tmp_path)
    assert "evsumo.network.build: netconvert pass 1" in verbose.stderr   # -v names the logger
