"""The benchmarks run twice in a row (each run in a folder of its own)."""

from __future__ import annotations

import pytest
from tool_module import load_tool


@pytest.mark.sumo
def test_bench_sumo_runs_twice_in_a_row(data_dir, grid, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    bench = load_tool("bench_sumo")
    argv = ["--skip-build", "--net", str(grid), "--hours", "0.1", "--fleet", "20",
            "--trips-per-day", "200000", "--hashes"]
    assert bench.main(argv) == 0
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("[meso] requests") == 2
    hashes = [line for line in out.splitlines() if line.startswith("[meso] hashes events=")]
    assert len(hashes) == 2 and hashes[0] == hashes[1]  # the same seed, the same event log
    assert len(list(tmp_path.glob("evsumo-bench-*"))) == 2


def test_bench_sumo_paper_runs_the_paper_scenario_at_full_scale(monkeypatch, tmp_path):
    bench = load_tool("bench_sumo")
    seen = {}

    class Finished:
        kpis: dict = {}

    def run_scenario(scenario, out, progress):
        seen["scenario"] = scenario
        return Finished()

    monkeypatch.setattr("evsumo.engine.run.run_scenario", run_scenario)
    bench.bench_run("meso", 3.0, "2024-05-01T00:00:00", 20, [], tmp_path,
                    paper="table3_1_closest_available")
    s = seen["scenario"]
    assert (s.fleet.size, s.chargers.count, s.matching.policy) == (2101, 67, "closest_available")
    assert s.demand.manhattan_only and s.duration_h == 3.0
    assert (s.travel.model, s.sumo.mode, s.sumo.routing) == ("sumo", "meso", "current")


def test_bench_sumo_names_the_paper_scenarios_it_knows(capsys):
    bench = load_tool("bench_sumo")
    with pytest.raises(SystemExit) as stop:
        bench.main(["--skip-build", "--paper", "table9"])
    assert stop.value.code == 2
    assert "table3_1_closest_available" in capsys.readouterr().err
