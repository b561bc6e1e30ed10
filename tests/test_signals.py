"""Ctrl-C and SIGTERM on a real ``evsumo run`` process keep what was computed (partial results,
exit 130 / 143), in teleport and in SUMO mode."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pandas as pd
import pytest

from evsumo.output import manifest
from evsumo.output.atomic import PART_MARK
from evsumo.output.manifest import MANIFEST
from evsumo.output.run_folder import STAGING_MARK

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"
#: the Parquet tables every run writes, from the run-file manifest
TABLES = [name for name in manifest.EVERY_RUN if name.endswith(".parquet")]


def _default_sigint() -> None:
    # a shell starting a background job may have ignored SIGINT; a user's Ctrl-C is not ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt_run(argv: list[str], sig: int, cwd: Path, minutes: int = 5,
                  env: dict[str, str] | None = None) -> tuple[int, str]:
    """Start ``evsumo`` with ``argv``, send ``sig`` once its progress bar shows ``minutes``
    simulated minutes, and return its exit code and stderr."""
    proc = subprocess.Popen([sys.executable, "-m", "evsumo", *argv], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_default_sigint)
    err = bytearray()
    started = threading.Event()

    def read() -> None:
        for chunk in iter(lambda: proc.stderr.read1(4096), b""):
            err.extend(chunk)
            done = [int(n) for n in re.findall(rb"(\d+)/\d+ \[", bytes(err))]
            if done and max(done) >= minutes:
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert started.wait(timeout=300), bytes(err).decode(errors="replace")
    proc.send_signal(sig)
    code = proc.wait(timeout=300)
    reader.join(timeout=30)
    return code, bytes(err).decode(errors="replace")


def assert_partial_run(out: Path, err: str, hours: float) -> dict:
    last = err.strip().splitlines()[-1].split("\r")[-1]
    assert last == f"evsumo: interrupted ({'SIGTERM' if 'SIGTERM' in last else 'Ctrl-C'}); " \
                   f"results so far in {out}", err[-2000:]
    assert "Traceback" not in err
    kpis = json.loads((out / "kpis.json").read_text())
    assert kpis["partial"] is True
    assert 0 < kpis["sim_time_s"] < hours * 3600
    for name in TABLES:
        pd.read_parquet(out / name)               # readable, not truncated
    events = pd.read_parquet(out / "events.parquet")
    assert len(events) == kpis["events"] > 0 and events["time_s"].max() <= kpis["sim_time_s"]
    assert json.loads((out / MANIFEST).read_text())["files"] == sorted(
        f.name for f in out.iterdir() if f.name != MANIFEST)
    leftovers = [p.name for p in out.parent.rglob("*")
                 if STAGING_MARK in p.name or PART_MARK in p.name]
    assert leftovers == []
    return kpis


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_teleport_run_interrupted_keeps_partial_results(tmp_path, sig, code):
    out = tmp_path / "run"
    got, err = interrupt_run(["run", str(QUICK), "--hours", "48", "--no-plots", "--out",
                              str(out)], sig, tmp_path)
    assert got == code, err[-2000:]
    assert_partial_run(out, err, 48)


@pytest.mark.sumo
def test_sumo_run_terminated_keeps_partial_results(tmp_path, grid):
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        'name = "sumo_sig"\nstart = 2024-05-01T08:00:00\nduration_h = 12.0\nseed = 3\n'
        '[fleet]\nsize = 30\n[chargers]\ncount = 4\nposts = 2\n'
        f'[travel]\nmodel = "sumo"\n[sumo]\nnet = {str(grid)!r}\nsnap_max_m = 100.0\n'
        '[demand]\nsource = "synthetic"\nrate_per_min = 2.0\n'
        'bounds = [40.7505, 40.7620, -73.9885, -73.9740]\n[output]\nplots = false\n')
    out = tmp_path / "run"
    tmp = tmp_path / "tmp"        # SUMO's working folder (evsumo-sumo-*) is made under TMPDIR
    tmp.mkdir()
    got, err = interrupt_run(["run", str(scenario), "--out", str(out)], signal.SIGTERM,
                             tmp_path, minutes=10, env={**os.environ, "TMPDIR": str(tmp)})
    assert got == 143, err[-2000:]
    kpis = assert_partial_run(out, err, 12)
    assert kpis["travel_model"] == "sumo" and (out / "sumo_log.txt").is_file()
    assert list(tmp.iterdir()) == []


def test_second_ctrl_c_while_writing_leaves_no_half_written_file(tmp_path, monkeypatch):
    """A Ctrl-C during the partial write: written files are complete, the rest absent."""
    from evsumo.engine import simulation
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    def run_then_interrupt(self, *args, **kwargs):
        self.env.run(until=600)     # ten simulated minutes, then the first Ctrl-C
        raise KeyboardInterrupt

    real_to_parquet = pd.DataFrame.to_parquet
    calls = []

    def interrupted_write(self, path, *args, **kwargs):
        calls.append(path)
        real_to_parquet(self, path, *args, **kwargs)
        if len(calls) == 2:          # the second table: the bytes are there, the rename is not
            raise KeyboardInterrupt

    monkeypatch.setattr(simulation.Simulation, "run", run_then_interrupt)
    monkeypatch.setattr(pd.DataFrame, "to_parquet", interrupted_write)
    scenario = load_scenario(QUICK, ["duration_h=1", "output.plots=false",
                                     "output.progress=false"])
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt, match=f"results so far in {out}"):
        run_scenario(scenario, out=out)
    assert sorted(f.name for f in out.iterdir()) == ["events.parquet", MANIFEST, "scenario.toml"]
    pd.read_parquet(out / "events.parquet")
    assert [p.name for p in tmp_path.rglob("*") if STAGING_MARK in p.name or PART_MARK in p.name
            ] == []
