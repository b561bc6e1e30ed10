"""The benchmarks run twice in a row (each run in a folder of its own)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from tool_module import load_tool

REPO = Path(__file__).resolve().parents[1]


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


def _git_checkout() -> bool:
    found = subprocess.run(["git", "rev-parse", "--verify", "HEAD"], cwd=REPO,
                           capture_output=True)
    return found.returncode == 0


@pytest.mark.sumo
def test_bench_against_runs_a_revision_and_this_tree_in_turn(data_dir, grid, capsys):
    if not _git_checkout():
        pytest.skip("the project folder is not a git checkout: bench_against needs git")
    against = load_tool("bench_against")
    bench_args = ["--skip-build", "--net", str(grid), "--hours", "0.1", "--fleet", "20",
                  "--trips-per-day", "200000", "--hashes"]
    assert against.main(["HEAD", "--rounds", "2", "--", *bench_args]) == 0
    out = capsys.readouterr().out
    runs = [line for line in out.splitlines() if line.startswith("round ") and "hashes" not in
            line and "simulated s per wall s" in line]
    assert len(runs) == 4
    assert runs[0].startswith("round 1, HEAD") and runs[3].startswith("round 2, HEAD")
    assert len({line.split(") ", 1)[1] for line in runs}) == 1  # same code: same event log
    assert "wall: HEAD / " in out and "cpu: HEAD / " in out


def test_bench_against_reads_the_bench_output_of_older_revisions():
    against = load_tool("bench_against")
    old = ("[meso] 109 simulated s per wall s (132 s wall for 4 h; engine loop 132 s); peak RSS "
           "0.80 GB\n[meso] time: SUMO stepping 28 s (21%), routing 66 s (50%)\n")
    new = ("[meso] 395 simulated s per wall s (36.4 s wall for 4 h; engine loop 36 s), 396 per "
           "CPU s (36.4 CPU s; load average 0.7); peak RSS 0.85 GB\n"
           "[meso] hashes events=d79d0b838a0b legs=6069a5299864 trips=2e8e792923bd\n")
    o, n = against.parse_bench(old), against.parse_bench(new)
    assert (o["rate"], o["wall"], o["hashes"]) == (109, 132.0, "")
    assert o["cpu"] != o["cpu"]  # NaN: that bench printed no CPU time
    assert (n["rate"], n["wall"], n["cpu"]) == (395, 36.4, 36.4)
    assert n["hashes"] == "events=d79d0b838a0b legs=6069a5299864 trips=2e8e792923bd"
    assert against.parse_bench("Traceback (most recent call last):\n") is None
