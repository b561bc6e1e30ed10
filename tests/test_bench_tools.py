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
