"""tools/reproduce_paper.py --net: the batch plan it writes, and docs/congestion-results.md
written from run folders (fabricated here: kpis.json, done, scenario.toml)."""

import json

import numpy as np
import pytest
import tomli_w
from tool_module import load_tool

from evsumo.batch import plan_batch
from evsumo.errors import EvsumoError
from evsumo.scenario import load_scenario
from evsumo.scenario.load import fields_table

tool = load_tool("reproduce_paper")

PICKUPS = {  # (column, scenario) -> pickup minutes of seeds 1..3
    ("teleport", "table3_1_closest_available"): [3.0, 3.5, 4.0],
    ("teleport", "table3_4_power_of_10"): [8.0, 8.5, 9.0],
    ("estimate", "table3_1_closest_available"): [6.0, 6.2, 6.4],
    ("estimate", "table3_4_power_of_10"): [12.0, 12.5, 13.0],
    ("network", "table3_4_power_of_10"): [10.0, 10.2, 10.4],
    ("teleport", "table4_5_power_of_5"): [8.0, 8.2, 8.4],
    ("teleport", "table4_2_closest"): [6.0, 6.1, 6.2],
    ("estimate", "table4_5_power_of_5"): [5.0, 5.1, 5.2],
    ("estimate", "table4_2_closest"): [7.0, 7.2, 7.4],
}


def fabricated_run(folder, column, scenario, pickup, seed, duration_h=4.0, partial=False,
                   extra=None, cpu_s=None):
    folder.mkdir(parents=True)
    kpis = {"partial": partial, "avg_pickup_time_min": pickup, "service_level": 90.0 + seed,
            "workload_served": 88.0, "requests_in_demand": 2000 + seed,
            "trips_dropped_off_network": 0 if column == "teleport" else seed,
            "avg_time_to_charger_min": None if column == "teleport"
            else 7.0 + seed, "traffic_profile": "" if column == "teleport"
            else "/somewhere/evsumo/networks/manhattan/traffic.toml (per local hour)"}
    (folder / "kpis.json").write_text(json.dumps(kpis | (extra or {})))
    marker = {"wall_s": 10.0 * seed} | ({} if cpu_s is None else {"cpu_s": cpu_s})
    (folder / "done").write_text(json.dumps(marker))
    travel = ({"model": "teleport", "correction_factor": 1.38, "speed_mph": 11.21}
              if column == "teleport" else {"model": "sumo"})
    scenario_toml = {"name": scenario, "start": "2024-05-01 16:00:00", "duration_h": duration_h,
                     "fleet": {"size": 210}, "chargers": {"count": 7, "posts": 4},
                     "demand": {"trips_per_day": 7513.9, "manhattan_only": True},
                     "travel": travel, "sumo": {"net": "manhattan", "mode": "meso"}}
    (folder / "scenario.toml").write_text(tomli_w.dumps(scenario_toml))


@pytest.fixture
def runs_dir(tmp_path):
    runs = tmp_path / "runs"
    for (column, scenario), pickups in PICKUPS.items():
        for seed, pickup in enumerate(pickups, 1):
            fabricated_run(runs / f"{scenario}-{column}-seed={seed}", column, scenario, pickup,
                           seed)
    # not finished: a killed run (partial) and one without its done marker
    fabricated_run(runs / "table4_1_closest_available-estimate-seed=1", "estimate",
                   "table4_1_closest_available", 99.0, 1, partial=True)
    fabricated_run(runs / "table4_3_power_of_1.1-estimate-seed=1", "estimate",
                   "table4_3_power_of_1.1", 99.0, 1)
    (runs / "table4_3_power_of_1.1-estimate-seed=1" / "done").unlink()
    return runs


def row(text, label):
    """The cells of the first table row of ``text`` whose policy is ``label``."""
    line = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_document_from_run_folders(runs_dir, tmp_path):
    kpis = tool.collect_congestion(runs_dir, seeds=3)
    assert sorted(kpis) == sorted(PICKUPS)  # the partial and the unmarked run are not collected
    text = tool.congestion_markdown(kpis, "manhattan", tmp_path / "absent.json",
                                    tmp_path / "no-calls.json",
                                    tool.kept_discussion(tmp_path / "absent.md"))
    pickups = np.array(PICKUPS["estimate", "table3_4_power_of_10"])
    cells = row(text, "power-of-10")  # the first power-of-10 row is Table 3's pickup table
    assert cells == ["power-of-10", "8.12", "8.50 ± 0.50",
                     f"{pickups.mean():.2f} ± {pickups.std(ddof=1):.2f}", "10.20 ± 0.20",
                     "-2.30 *"]  # Welch's t-test tells network from estimate apart
    assert row(text, "closest available")[2:] == ["3.50 ± 0.50", "6.20 ± 0.20", "not run", "–"]
    assert "| power-of-5 | 7.20 | not run | not run | not run | – |" in text
    # teleport runs have no drive to a charger in the fabricated KPIs: undefined, not missing
    to_charger = text.split("**to charger min**")[1]
    assert row(to_charger, "power-of-10")[2:4] == ["n/a", "9.00 ± 1.00"]
    # the fabricated runs all have 7 stations, the Table 4 ones too
    assert "4 h from 2024-05-01 16:00:00, 210 EVs, 7 (Table 3) / 7 (Table 4) stations × 4 posts" \
        in text
    assert "traffic profile: networks/manhattan/traffic.toml (per local hour)." in text
    assert "2,002 requests per run, 2.0 of them dropped off the network" in text
    assert "**SUMO, network dispatch**: SUMO" in text
    # power-of-10 vs closest available: the same service in every seed, so no difference
    conclusion = next(line for line in text.splitlines()
                      if "power-of-10 serves more than closest available" in line)
    assert conclusion.endswith("| service % | +2.64 | +0.00 (not told apart) | "
                               "+0.00 (not told apart) | – |")
    # closest has no runs: nothing to compare
    pickups_row = next(line for line in text.splitlines() if "shorter pickups" in line)
    assert pickups_row.endswith("| pickup min | -2.94 | – | – | – |")
    # power-of-5 minus closest pickups: +2.10 in teleport as in the paper, -2.10 in SUMO
    pickups_row = next(line for line in text.splitlines() if "has longer pickups" in line)
    assert pickups_row.endswith("| pickup min | +1.56 | +2.10 * (holds) | -2.10 * (reversed) | – |")


def test_discussion_is_kept_and_tables_rewritten(runs_dir, tmp_path):
    doc = tmp_path / "congestion-results.md"
    doc.write_text(f"old tables\n{tool.DISCUSSION_START}\nMy reading of the numbers.\n"
                   f"{tool.DISCUSSION_END}\nold tail\n")
    kpis = tool.collect_congestion(runs_dir, seeds=3)
    text = tool.congestion_markdown(kpis, "manhattan", tmp_path / "absent.json",
                                    tmp_path / "no-calls.json", tool.kept_discussion(doc))
    assert "My reading of the numbers." in text
    assert "old tables" not in text and "old tail" not in text


def test_one_column_of_two_scales_is_an_error(runs_dir):
    fabricated_run(runs_dir / "table4_4_power_of_3-teleport-seed=1", "teleport",
                   "table4_4_power_of_3", 5.0, 1, duration_h=24.0)
    with pytest.raises(SystemExit, match="several scales"):
        tool.scale_lines(tool.collect_congestion(runs_dir, seeds=3))


def test_eta_cost_section(tmp_path):
    record = {"command": "c", "scenario": "table4_3_power_of_1.1", "seed": 1, "settings": "s",
              "measured": "2026-12-15 01:50", "load_before": 6.0, "load_after": 7.0,
              "runs": {"estimate": {"avg_pickup_time_min": 4.0, "p90_pickup_time_min": 8.0,
                                    "service_level": 99.0, "cpu_s": 40.0, "wall_s": 100.0},
                       "network": {"avg_pickup_time_min": 3.0, "p90_pickup_time_min": 6.0,
                                   "service_level": 99.5, "cpu_s": 50.0, "wall_s": 120.0}}}
    (tmp_path / "eta_cost.json").write_text(json.dumps([record]))
    text = "\n".join(tool.eta_cost_lines(tmp_path / "eta_cost.json"))
    assert "| network | 3.00 | 6.00 | 99.50 | 50.0 | 120.0 |" in text
    assert "mean pickup 0.750, CPU 1.25×" in text


def test_plan_validates_and_scales_the_paper(tmp_path):
    scale = tool.Scale()
    names = list(tool.PAPER)
    for column in ("teleport", "estimate"):
        runs = plan_batch(tool.write_plan(tmp_path, column, names, 3, scale, "manhattan"))
        assert len(runs) == 36
        assert {r.name for r in runs} == {f"{n}-{column}-seed={s}" for n in names
                                          for s in (1, 2, 3)}
        by_name = {r.name: r for r in runs}
        for name, fleet, chargers in [("table3_2_closest", 210, 7),
                                      ("table4_2_closest", 210, 27)]:
            spec = by_name[f"{name}-{column}-seed=2"]
            scenario = load_scenario(spec.scenario, spec.overrides)
            assert (scenario.fleet.size, scenario.chargers.count, scenario.seed) == (
                fleet, chargers, 2)
            assert scenario.demand.trips_per_day == pytest.approx(7513.9)
            assert scenario.demand.manhattan_only and scenario.duration_h == 4.0
            assert scenario.travel.model == ("teleport" if column == "teleport" else "sumo")
            assert scenario.preset == "paper"
            # both SUMO columns route on current edge times, whatever the default becomes
            assert column == "teleport" or scenario.sumo.routing == "current"
        spec = by_name[f"table3_5_adaptive_d-{column}-seed=1"]
        adaptive = load_scenario(spec.scenario, spec.overrides)
        assert adaptive.matching.adaptive_window == 100  # the paper's 1000 arrivals × 0.1
        assert "matching.adaptive_window" not in " ".join(
            by_name[f"table3_4_power_of_10-{column}-seed=1"].overrides)
    network = tool.write_plan(tmp_path, "network", names[:1], 3, scale, "manhattan")
    if "matching.eta" in {key for key, _, _ in fields_table()}:
        spec = plan_batch(network)[0]
        assert load_scenario(spec.scenario, spec.overrides).matching.eta == "network"
    else:  # before network ETAs exist the column's plan is refused, naming the key
        with pytest.raises(EvsumoError, match="matching.eta"):
            plan_batch(network)


def test_run_plan_records_the_call_and_each_runs_cpu(data_dir, tmp_path):
    """A real (tiny) teleport column through ``evsumo batch``: the call's record and each
    run's CPU seconds reach the document."""
    scale = tool.Scale(fraction=0.01, hours=0.25)
    tool.run_plan(tmp_path, ["teleport"], ["table4_2_closest"], 2, scale, "manhattan", jobs=1)
    calls = json.loads((tmp_path / tool.CALLS).read_text())
    assert [(c["jobs"], c["runs"], c["ran"], c["failed"]) for c in calls] == [(1, 2, 2, 0)]
    tool.run_plan(tmp_path, ["teleport"], ["table4_2_closest"], 2, scale, "manhattan", jobs=1)
    calls = json.loads((tmp_path / tool.CALLS).read_text())
    assert [c["ran"] for c in calls] == [2, 0]  # resumed: nothing to run the second time
    kpis = tool.collect_congestion(tmp_path / "runs", seeds=2)
    runs = kpis["teleport", "table4_2_closest"]
    assert len(runs) == 2 and all(r["cpu_s"] > 0 for r in runs)
    text = tool.congestion_markdown(kpis, "manhattan", tmp_path / "absent.json",
                                    tmp_path / tool.CALLS, tool.kept_discussion(tmp_path / "x"))
    assert "s CPU (min" in text
    assert len([line for line in text.splitlines() if line.startswith("- **Call**")]) == 1
    assert "2 of 2 runs made (teleport), `--jobs 1`" in text
    # a quarter hour from 16:00 is not the whole peak: the peak's own service and pickups too
    assert all({"peak_service_level", "peak_at_charger_pct"} <= set(r["kpis"]) for r in runs)
    assert "**16–20 h requests: service % (of those on the network)**" in text


def test_peak_kpis_count_only_the_evening_peak(tmp_path):
    from datetime import datetime

    import pandas as pd

    from evsumo.domain.states import TripState

    hours = np.array([0.5, 1.5, 2.0, 4.9, 5.5, 25.5])   # from 15:00: 15:30 ... next day 16:30
    served, lost = int(TripState.COMPLETED), int(TripState.RENEGED)
    pd.DataFrame({"request_time_s": hours * 3600.0,
                  "state": [served, served, lost, served, served, lost],
                  "pickup_s": [60.0, 120.0, np.nan, 240.0, 600.0, np.nan]}
                 ).to_parquet(tmp_path / "trips.parquet")
    minutes = np.arange(0, 27 * 60) * 60.0
    at_charger = np.where((minutes >= 3600.0) & (minutes < 5 * 3600.0), 3, 1)
    pd.DataFrame({"time_s": minutes, "driving_to_charger": at_charger,
                  "waiting_for_charger": 0, "charging": 1,
                  "avg_soc": np.linspace(0.9, 0.5, minutes.size)}
                 ).to_parquet(tmp_path / "timeseries.parquet")
    peak = tool.peak_kpis(tmp_path, datetime(2024, 5, 1, 15), fleet=10)
    # in the peak: 16:30 served (2 min), 17:00 lost, 19:54 served (4 min), next day 16:30 lost
    assert peak["peak_service_level"] == pytest.approx(50.0)
    assert peak["peak_pickup_time_min"] == pytest.approx(3.0)
    # 4 of 10 cars in the first peak's 240 minutes, 2 in the 120 of the second (the series
    # ends at 18:00)
    assert peak["peak_at_charger_pct"] == pytest.approx(100.0 * (4 * 240 + 2 * 120) / 360 / 10)
    assert peak["peak_start_soc"] == pytest.approx(np.linspace(0.9, 0.5, minutes.size)[60])


def test_runs_without_a_call_record_say_so(runs_dir, tmp_path):
    text = tool.congestion_markdown(tool.collect_congestion(runs_dir, seeds=3), "manhattan",
                                    tmp_path / "absent.json", tmp_path / "no-calls.json",
                                    tool.kept_discussion(tmp_path / "absent.md"))
    assert "- **Calls**: none recorded" in text
    assert "CPU not recorded" in text  # the fabricated done markers have no cpu_s


def test_detail_tables_and_paired_cpu(tmp_path):
    runs = tmp_path / "runs"
    name = "table4_2_closest"
    for seed, (estimate_cpu, network_cpu) in enumerate([(40.0, 50.0), (40.0, 70.0)], 1):
        fabricated_run(runs / f"{name}-estimate-seed={seed}", "estimate", name, 5.0, seed,
                       cpu_s=estimate_cpu, extra={"energy_charged_kwh": 100.0 * seed})
        fabricated_run(runs / f"{name}-network-seed={seed}", "network", name, 4.0, seed,
                       cpu_s=network_cpu, extra={"eta_match_requests": 200,
                                                 "eta_match_first_changed": 40 + 20 * seed})
    kpis = tool.collect_congestion(runs, seeds=3)
    details = "\n".join(tool.detail_tables(kpis))
    changed = details.split("**network ETA changed the first car")[1]
    # 30% and 40% of 200 re-ranked requests; no re-ranking under estimate dispatch
    assert row(changed, "4 | closest")[2:] == ["not run", "n/a", "35.00 ± 7.07"]
    energy = details.split("**energy charged, kWh**")[1]
    assert row(energy, "4 | closest")[2:] == ["not run", "150.00 ± 70.71", "n/a"]
    assert tool.paired_cpu_lines(kpis)[0].startswith(
        "From the batch: CPU seconds of network over estimate dispatch, run by run (same "
        "scenario and seed, 2 pairs): median 1.50×, range 1.25–1.75×")


def test_the_documents_commands_repeat_the_calls_options(monkeypatch):
    calls = []
    monkeypatch.setattr(tool, "congestion_main", lambda args: calls.append(args) or 0)

    def options(*argv):
        tool.main(["--net", "manhattan", *argv])
        return tool.call_options(calls[-1])

    assert options() == ""
    assert options("--seeds", "2", "--jobs", "1") == ""
    assert options("--only", "table3_4_power_of_10", "table3_6_power_of_10_night",
                   "--columns", "teleport", "estimate", "--start", "2024-05-01T00:00:00",
                   "--hours", "20", "--out", "runs/congestion-night",
                   "--doc", "docs/congestion-night.md") == (
        " --start 2024-05-01T00:00:00 --hours 20 --only table3_4_power_of_10 "
        "table3_6_power_of_10_night --columns teleport estimate --out runs/congestion-night "
        "--doc docs/congestion-night.md")


def test_network_against_estimate_is_paired_by_seed(tmp_path):
    runs = tmp_path / "runs"
    estimate = {"table4_2_closest": [5.0, 7.0, 9.0], "table4_5_power_of_5": [6.0, 8.0, 10.0],
                "table3_6_power_of_10_night": [4.0, 4.5, 5.0],
                "table3_7_power_of_10_night_no_interrupt": [4.0, 4.5, 5.0]}  # identical runs
    lower = {"table4_2_closest": [0.5, 0.6, 0.4], "table4_5_power_of_5": [0.5, 0.3, 0.7],
             "table3_6_power_of_10_night": [0.1, -0.2, 0.4],
             "table3_7_power_of_10_night_no_interrupt": [0.1, -0.2, 0.4]}
    for name, pickups in estimate.items():
        for seed, (pickup, less) in enumerate(zip(pickups, lower[name], strict=True), 1):
            fabricated_run(runs / f"{name}-estimate-seed={seed}", "estimate", name, pickup, seed)
            fabricated_run(runs / f"{name}-network-seed={seed}", "network", name, pickup - less,
                           seed)
    text = "\n".join(tool.paired_lines(tool.collect_congestion(runs, seeds=3)))
    # the seeds' spread (std 2 min) would hide a 0.5-min gain from an unpaired test
    assert "| Table 4 | pickup min | 6 | -0.50 ± 0.14 | < 0.001 | 6 |" in text
    # the two identical night scenarios count once: 3 pairs, not 6
    assert "| Table 3 | pickup min | 3 | -0.10 ± 0.30 | 0.622 | 2 |" in text
    assert "| both tables | pickup min | 9 | -0.37 ± 0.27 | 0.004 | 8 |" in text


def test_the_documents_commands_carry_the_seeds_it_was_run_with(runs_dir, tmp_path):
    kpis = tool.collect_congestion(runs_dir, seeds=3)
    args = ("manhattan", tmp_path / "absent.json", tmp_path / "no-calls.json",
            tool.kept_discussion(tmp_path / "absent.md"), "runs/congestion-full", " --scale 1")
    one = tool.congestion_markdown(kpis, *args, seeds=1)
    assert "python tools/reproduce_paper.py --net manhattan --scale 1 --seeds 1 --jobs 1" in one
    assert "--seeds 3" not in one
    assert "--scale 1 --seeds 3 --jobs 1" in tool.congestion_markdown(kpis, *args)
