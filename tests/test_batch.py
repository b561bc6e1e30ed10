"""Batch runs: grid expansion, parallel runs, failures, resume, summary, the smoke batch."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.batch.plan import RunSpec, plan_batch
from evsumo.batch.runner import run_batch
from evsumo.batch.summary import groups_frame, runs_frame, varied_keys, write_summary
from evsumo.batch.worker import DONE, ERROR, RunOutcome
from evsumo.cli.batch import register
from evsumo.errors import EvsumoError

ROOT = Path(__file__).resolve().parents[1]

TINY = """\
name = "tiny"
duration_h = 0.5
seed = 1
[fleet]
size = 40
[chargers]
count = 4
[matching]
policy = "power_of_d"
d = 3
[demand]
source = "synthetic"
rate_per_min = 2.0
[output]
plots = false
"""


@pytest.fixture
def tiny(tmp_path) -> Path:
    """A scenario that simulates in a fraction of a second."""
    path = tmp_path / "scen" / "tiny.toml"
    path.parent.mkdir()
    path.write_text(TINY)
    return path


def _grid(folder: Path, body: str, name: str = "grid.toml") -> Path:
    path = folder / name
    path.write_text(body)
    return path


def _main(argv: list[str]) -> int:
    """The whole command line, errors included (exit 2 and one line)."""
    from evsumo.cli.main import main

    return main(argv)


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="evsumo")
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


# --- planning ---------------------------------------------------------------------------------

def test_paper_grid_expands_to_d_times_alpha_times_seeds():
    runs = plan_batch([ROOT / "scenarios/batch/paper_grid.toml"])
    assert len(runs) == 5 * 3 * 5
    assert len({r.name for r in runs}) == len(runs)
    assert {r.scenario.name for r in runs} == {"table4_4_power_of_3.toml"}
    by_name = {r.name: r for r in runs}
    run = by_name["table4-matching.d=1.1-charging.alpha=0.5-seed=2"]
    assert run.overrides == ("matching.d=1.1", "charging.alpha=0.5", "seed=2")
    assert run.params == (("matching.d", 1.1), ("charging.alpha", 0.5)) and run.seed == 2
    assert run.group == "table4-matching.d=1.1-charging.alpha=0.5"
    assert len({r.group for r in runs}) == 15


def test_smoke_grid_has_both_travel_modes():
    runs = plan_batch([ROOT / "scenarios/batch/smoke.toml"], ("sumo.net=/x.net.xml",))
    assert len(runs) == 2 * 2 * 2
    assert {dict(r.params)["travel.model"] for r in runs} == {"teleport", "sumo"}
    assert all(r.overrides[-1] == "sumo.net=/x.net.xml" for r in runs)  # --set comes last
    assert runs[0].name == "smoke-travel.model=teleport-matching.policy=closest_available-seed=1"
    with pytest.raises(EvsumoError, match="varies that key"):
        plan_batch([ROOT / "scenarios/batch/smoke.toml"], ('travel.model="teleport"',))


def test_grid_set_and_names_are_deterministic_and_filesystem_safe(tiny):
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\n[batch.grid]\n'
                 '"sumo.outputs" = [["tripinfo", "fcd"]]\n"charging.interruption" = [true, false]\n'
                 '[batch.set]\n"fleet.size" = 10\n')
    runs = plan_batch([grid])
    assert [r.name for r in runs] == [
        "tiny-sumo.outputs=tripinfo,fcd-charging.interruption=true",
        "tiny-sumo.outputs=tripinfo,fcd-charging.interruption=false"]
    assert runs[0].overrides == ("fleet.size=10", 'sumo.outputs=["tripinfo", "fcd"]',
                                 "charging.interruption=true")
    assert runs == plan_batch([grid])


@pytest.mark.parametrize("body, message", [
    ('[batch]\nbase = "tiny.toml"\n[batch.grid]\n"matching.dd" = [1]\n', "unknown scenario key"),
    ('[batch]\nbase = "tiny.toml"\n[batch.grid]\n"matching.d" = []\n', "non-empty list"),
    ('[batch]\nbase = "tiny.toml"\n[batch.grid]\n"matching.d" = [1, 1]\n', "duplicate"),
    ('[batch]\nbase = "nope.toml"\n', "base scenario not found"),
    ('[batch]\nbase = "tiny.toml"\nseeds = [1, -2]\n', "seeds"),
    ('[batch]\nbase = "tiny.toml"\n[batch.grid]\nseed = [1, 2]\n', "seeds"),
    ('[batch]\nbase = "tiny.toml"\nrepeat = 3\n', "unknown [batch] key"),
    ('[batch]\nbase = "tiny.toml"\n[fleet]\nsize = 3\n', "only the [batch] table"),
])
def test_bad_grid_files_are_clear_errors(tiny, body, message):
    with pytest.raises(EvsumoError, match=message.replace("[", r"\[").replace("]", r"\]")):
        plan_batch([_grid(tiny.parent, body)])


def test_folder_finds_scenarios_and_grids_and_rejects_name_clashes(tiny, tmp_path):
    _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2, 3]\n')
    runs = plan_batch([tiny.parent])
    assert sorted(r.name for r in runs) == ["tiny", "tiny-seed=1", "tiny-seed=2", "tiny-seed=3"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "tiny.toml").write_text(TINY)
    with pytest.raises(EvsumoError, match="two runs named 'tiny'"):
        plan_batch([tiny.parent, other])
    with pytest.raises(EvsumoError, match="not found"):
        plan_batch([tmp_path / "missing"])
    (other / "tiny.toml").write_text("[fleet\n")  # not TOML: a run that will fail, not a plan error
    assert plan_batch([other])[0].name == "tiny"


# --- running ----------------------------------------------------------------------------------

def test_failing_run_is_reported_while_the_others_finish(tiny, tmp_path, capsys):
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n'
                 '[batch.grid]\n"fleet.size" = [40, -1]\n')
    out = tmp_path / "out"
    assert _cli(["batch", str(grid), "--jobs", "2", "--out", str(out)]) == 1
    text = capsys.readouterr()
    assert "fleet.size: must be in [0, 1,000,000]" in text.out
    assert "tiny-fleet.size=-1-seed=2" in text.out
    assert text.err.count("  ok  ") == 2 and text.err.count("  failed  ") == 2
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 4
    failed = runs[runs["status"] == "failed"]
    assert sorted(failed["run"]) == ["tiny-fleet.size=-1-seed=1", "tiny-fleet.size=-1-seed=2"]
    assert failed["error"].str.contains("fleet.size").all()
    assert failed["service_level"].isna().all()
    for name in failed["run"]:
        assert "EvsumoError" in (out / name / ERROR).read_text()
        assert not (out / name / DONE).exists()
    ok = runs[runs["status"] == "ok"]
    assert (ok["requests"] > 0).all() and set(ok["seed"]) == {1, 2}
    groups = pd.read_parquet(out / "summary.parquet")
    assert list(groups["ok"]) == [2, 0] and list(groups["runs"]) == [2, 2]
    assert math.isfinite(groups["service_level_std"].iloc[0])
    assert "## Failed runs" in (out / "summary.md").read_text()


def test_resume_reruns_only_unfinished_runs(tiny, tmp_path):
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2, 3]\n')
    out = tmp_path / "out"
    runs = plan_batch([grid])
    first = run_batch(runs, out, jobs=2)
    assert [o.status for o in first] == ["ok"] * 3 and not any(o.reused for o in first)
    a, b, c = (out / r.name for r in runs)
    (a / DONE).unlink()  # a run whose marker is lost
    kpis = json.loads((b / "kpis.json").read_text())  # a run killed mid-way: partial results
    (b / "kpis.json").write_text(json.dumps({**kpis, "partial": True}))
    (b / DONE).unlink()
    kept = (c / DONE).stat().st_mtime_ns
    lines: list[str] = []
    second = run_batch(runs, out, jobs=2, progress=lines.append)
    assert [o.reused for o in second] == [False, False, True]
    assert [o.status for o in second] == ["ok"] * 3
    assert (c / DONE).stat().st_mtime_ns == kept
    assert (a / DONE).exists() and not json.loads((b / "kpis.json").read_text())["partial"]
    assert second[2].kpis == first[2].kpis  # the reused run reports its earlier KPIs
    def same(o):
        return {k: v for k, v in o.kpis.items() if k != "wall_s"}

    assert same(second[0]) == same(first[0])  # and a rerun is reproducible
    assert sum("done earlier" in line for line in lines) == 1
    changed = plan_batch([grid], ("fleet.size=30",))  # another fingerprint: all rerun
    assert not any(o.reused for o in run_batch(changed, out, jobs=2))


FILE_DEMAND = """\
[demand]
source = "file"
file = "trips.csv"
[travel]
calibration = "cal.toml"
"""


def _write_trips(path: Path, rate_per_min: float, seed: int = 0) -> None:
    from evsumo.demand.synthetic import poisson_trips

    rng = np.random.default_rng(seed)
    poisson_trips(rate_per_min, 1800.0, (40.75, 40.77, -73.99, -73.97), rng).to_csv(
        path, index=False)


def _write_calibration(path: Path, factor: float) -> None:
    path.write_text(f"correction_factor = {factor}\nspeed_mph = 11.0\nr2 = 0.9\n"
                    "test_mse = 1.0\nn_train = 80\nn_test = 20\ndistance = \"haversine\"\n")


def test_a_run_whose_input_files_changed_is_rerun(tiny, tmp_path, capsys):
    tiny.write_text(TINY.replace('[demand]\nsource = "synthetic"\nrate_per_min = 2.0\n', "")
                    + FILE_DEMAND)
    trips, cal = tiny.parent / "trips.csv", tiny.parent / "cal.toml"
    _write_trips(trips, 2.0)
    _write_calibration(cal, 1.35)
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n')
    out = tmp_path / "out"
    argv = ["batch", str(grid), "--jobs", "2", "--out", str(out)]

    def batch() -> tuple[list[str], pd.DataFrame]:
        assert _cli(argv) == 0
        err = capsys.readouterr().err
        return ([line.split("  ")[1] for line in err.splitlines() if line.startswith("[")],
                pd.read_csv(out / "runs.csv"))

    how, first = batch()
    assert how == ["ok", "ok"]
    marker = json.loads((out / "tiny-seed=1" / DONE).read_text())
    assert marker["inputs"]["demand.file"]["path"] == str(trips.resolve())
    assert marker["inputs"]["travel.calibration"]["sha256"] is not None
    assert batch()[0] == ["done earlier"] * 2
    os.utime(trips)  # touched, same content: still finished
    assert batch()[0] == ["done earlier"] * 2
    _write_trips(trips, 3.0)  # another trip file under the same name
    how, second = batch()
    assert how == ["ok", "ok"]
    assert (second["requests"] > first["requests"]).all()
    assert batch()[0] == ["done earlier"] * 2
    _write_calibration(cal, 1.5)
    how, third = batch()
    assert how == ["ok", "ok"]
    assert (third["avg_pickup_time_min"] != second["avg_pickup_time_min"]).all()
    assert (third["requests"] == second["requests"]).all()


@pytest.mark.data
def test_run_inputs_follow_the_scenario(tmp_path, monkeypatch, data_dir):
    from evsumo.batch.inputs import input_hashes, run_inputs
    from evsumo.scenario import load_scenario

    monkeypatch.setenv("EVSUMO_NETWORKS", str(tmp_path / "networks"))
    assert run_inputs(load_scenario(None)) == {}  # synthetic teleport: reads no file
    sumo = load_scenario(None, ['travel.model="sumo"', 'sumo.net="grid"'])
    files = run_inputs(sumo)
    assert files == {"sumo.net": tmp_path / "networks/grid/grid.net.xml.gz",
                     "traffic profile": tmp_path / "networks/grid/traffic.toml"}
    assert all(v["sha256"] is None for v in input_hashes(sumo).values())
    with_bg = load_scenario(None, ['travel.model="sumo"', "sumo.background_rate_per_h=100"])
    assert "traffic profile" not in run_inputs(with_bg)  # not read with background traffic
    tlc = load_scenario(None, ['demand.source="tlc"', 'demand.file="tlc/samples/'
                               'yellow_tripdata_2025-02_sample5k.parquet"'])
    files = run_inputs(tlc)
    assert files["demand.file"] == data_dir / "tlc/samples/yellow_tripdata_2025-02_sample5k.parquet"
    assert files["demand.zones"] == data_dir / "tlc" / "taxi_zones"
    hashes = input_hashes(tlc)
    assert all(len(v["sha256"]) == 64 for v in hashes.values())


@pytest.mark.sumo
def test_a_sumo_run_is_rerun_when_its_network_or_traffic_profile_changes(tiny, grid, tmp_path,
                                                                        monkeypatch, capsys):
    import gzip

    from evsumo.network.build import file_sha256, grid_network

    networks = tmp_path / "networks"
    monkeypatch.setenv("EVSUMO_NETWORKS", str(networks))
    net = networks / "grid" / "grid.net.xml.gz"
    net.parent.mkdir(parents=True)
    net.write_bytes(gzip.compress(grid.read_bytes(), mtime=0))
    tiny.write_text(TINY.replace("rate_per_min = 2.0", "rate_per_min = 2.0\n"
                                 "bounds = [40.751, 40.762, -73.989, -73.975]")
                    + '[travel]\nmodel = "sumo"\n[sumo]\nnet = "grid"\n')
    out = tmp_path / "out"
    argv = ["batch", str(tiny), "--jobs", "1", "--out", str(out)]

    def batch() -> tuple[str, float]:
        assert _cli(argv) == 0, capsys.readouterr()
        err = capsys.readouterr().err
        line = next(line for line in err.splitlines() if line.startswith("["))
        return line.split("  ")[1], float(pd.read_csv(out / "runs.csv")["avg_pickup_time_min"][0])

    how, plain_kpi = batch()
    assert how == "ok"
    assert batch()[0] == "done earlier"
    hours = "[hours]\nrate_per_h = [" + ", ".join(["0"] * 24) + "]\nspeed_factor = [" + \
        ", ".join(["0.5"] * 24) + "]\n"
    (net.parent / "traffic.toml").write_text(f'net_sha256 = "{file_sha256(net)}"\n{hours}')
    how, slow_kpi = batch()
    assert how == "ok" and slow_kpi > plain_kpi  # the profile (half speed) is applied
    assert batch()[0] == "done earlier"
    rebuilt = grid_network(tmp_path / "rebuilt.net.xml", 6, 260.0)  # the network, other roads
    net.write_bytes(gzip.compress(rebuilt.read_bytes(), mtime=0))
    assert batch()[0] == "ok"


def test_dry_run_lists_runs_without_running(tiny, tmp_path, capsys):
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n')
    assert _cli(["batch", str(grid), "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    assert "2 runs" in capsys.readouterr().out and not (tmp_path / "o").exists()


def test_ray_without_ray_is_a_clear_error(tiny, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(EvsumoError, match=r"pip install 'evsumo\[ray\]'"):
        run_batch(plan_batch([tiny]), tmp_path / "o", executor="ray")
    with pytest.raises(EvsumoError, match="--ray-address needs --executor ray"):
        _cli(["batch", str(tiny), "--ray-address", "auto"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _same_kpis(a: list[RunOutcome], b: list[RunOutcome]) -> bool:
    def strip(o):
        return {k: v for k, v in o.kpis.items() if k != "wall_s"}

    return [strip(o) for o in a] == [strip(o) for o in b]


@contextlib.contextmanager
def _time_limit(seconds: float):
    """Raise TimeoutError in this (main) thread after ``seconds``: bounds in-process Ray calls."""
    def expire(signum, frame):
        raise TimeoutError(f"over {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_ray_executor_on_a_local_instance(tiny, tmp_path):
    import ray

    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n')
    runs = plan_batch([grid])
    local = run_batch(runs, tmp_path / "local", jobs=2)
    temp = tempfile.mkdtemp(prefix="evsumo-ray-")  # short: Ray's socket paths have a length cap
    try:
        with _time_limit(120):
            ray.init(num_cpus=2, object_store_memory=80 * 2**20, include_dashboard=False,
                     log_to_driver=False, _temp_dir=temp)
            outcomes = run_batch(runs, tmp_path / "ray", jobs=2, executor="ray")
        assert [o.status for o in outcomes] == ["ok", "ok"], [o.error for o in outcomes]
        assert not any(o.reused for o in outcomes)
        assert _same_kpis(outcomes, local)  # a run's results do not depend on the executor
        again = run_batch(runs, tmp_path / "ray", jobs=2, executor="ray")
        assert all(o.reused for o in again)
    finally:
        ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)


def _ray_logs(temp: Path) -> str:
    """The last lines of the Ray session's raylet and error logs, for a failure message."""
    parts = []
    for path in sorted(temp.glob("session_*/logs/*")):
        if path.is_file() and (path.name.startswith("raylet") or path.suffix == ".err"):
            tail = path.read_text(errors="replace").splitlines()[-15:]
            if tail:
                parts.append(f"--- {path.name}\n" + "\n".join(tail))
    return "\n".join(parts)


def test_batch_on_a_ray_head_node_through_the_cli(tiny, tmp_path):
    """`ray start --head` on 127.0.0.1, `evsumo batch --ray-address 127.0.0.1:PORT`, then stop.

    The head runs with ``--block`` in its own process group, so it is stopped by its id: SIGTERM
    to ``ray start`` (which ends the processes it started), then SIGKILL to what is left of the
    group. ``ray stop`` would also end every other Ray instance of the machine.
    """
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n')
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="evsumo-ray-")
    log = tmp_path / "ray-start.log"
    ray_cli = Path(sys.executable).with_name("ray")
    with log.open("w") as out:
        head = subprocess.Popen(
            [str(ray_cli), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
             f"--port={port}", f"--ray-client-server-port={_free_port()}", "--num-cpus=1",
             "--include-dashboard=false", "--object-store-memory=80000000",
             "--disable-usage-stats", f"--temp-dir={temp}"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "Ray runtime started" not in log.read_text():
            assert head.poll() is None, f"ray start ended:\n{log.read_text()}"
            assert time.monotonic() < deadline, f"ray start took over 60 s:\n{log.read_text()}"
            time.sleep(0.2)
        assert "Local node IP: 127.0.0.1" in log.read_text()
        out = tmp_path / "out"
        try:
            done = subprocess.run(
                [sys.executable, "-m", "evsumo", "batch", str(grid), "--executor", "ray",
                 "--ray-address", f"127.0.0.1:{port}", "--out", str(out)],
                capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"evsumo batch on Ray took over 180 s; its stderr:\n{exc.stderr}\n"
                        f"ray start:\n{log.read_text()}\n{_ray_logs(Path(temp))}")
        assert done.returncode == 0, done.stderr[-3000:] + _ray_logs(Path(temp))
        assert "(ray, cluster at a time)" in done.stderr and done.stderr.count("  ok  ") == 2
        runs = pd.read_csv(out / "runs.csv")
        assert list(runs["status"]) == ["ok", "ok"] and (runs["requests"] > 0).all()
    finally:
        head.terminate()
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait(timeout=10)
        time.sleep(0.5)
        try:
            os.killpg(head.pid, signal.SIGKILL)  # anything of the head's group still running
        except ProcessLookupError:
            pass
        shutil.rmtree(temp, ignore_errors=True)
    with socket.socket() as probe:  # the head is gone: nothing listens on its port any more
        assert probe.connect_ex(("127.0.0.1", port)) != 0


# --- summary ----------------------------------------------------------------------------------

def test_summary_has_one_row_per_run_and_mean_std_over_seeds(tmp_path):
    def spec(d, seed):
        return RunSpec(f"s-matching.d={d}-seed={seed}", Path("s.toml"), (),
                       (("matching.d", d),), seed)

    runs = [spec(1, 1), spec(1, 2), spec(3, 1), spec(3, 2)]
    outcomes = [RunOutcome(runs[0].name, "ok", 1.0, {"service_level": 90.0, "requests": 10}),
                RunOutcome(runs[1].name, "ok", 2.0, {"service_level": 94.0, "requests": 12}),
                RunOutcome(runs[2].name, "ok", 1.0, {"service_level": 80.0, "requests": 10}),
                RunOutcome(runs[3].name, "failed", 0.1, error="boom")]
    per_run = runs_frame(runs, outcomes)
    assert len(per_run) == 4 and list(per_run["matching.d"]) == [1, 1, 3, 3]
    assert str(per_run["requests"].dtype) == "Int64"
    groups = groups_frame(per_run, varied_keys(runs))
    assert list(groups["group"]) == ["s-matching.d=1", "s-matching.d=3"]
    assert groups["service_level_mean"].tolist() == [92.0, 80.0]
    assert groups["service_level_std"].iloc[0] == pytest.approx(math.sqrt(8.0))
    assert math.isnan(groups["service_level_std"].iloc[1])  # one ok seed: no spread
    md = write_summary(tmp_path, runs, outcomes)
    assert "| Service level | 92.00% ± 2.83% | 80.00% |" in md
    assert "| Requests simulated | 11 ± 1 | 10 |" in md
    assert "`s-matching.d=3-seed=2`: boom" in md
    for name in ("runs.csv", "runs.parquet", "summary.csv", "summary.parquet", "summary.md"):
        assert (tmp_path / name).is_file()


# --- the CI smoke batch -----------------------------------------------------------------------

@pytest.mark.sumo
def test_smoke_batch_in_both_modes(tmp_path):
    from evsumo.network.build import grid_network

    net = grid_network(tmp_path / "grid.net.xml", 8, 250.0)  # covers smoke.toml's demand box
    runs = plan_batch([ROOT / "scenarios/batch/smoke.toml"], (f"sumo.net={str(net)!r}",))
    started = time.perf_counter()
    outcomes = run_batch(runs, tmp_path / "out", jobs=2)
    assert time.perf_counter() - started < 300
    assert [o.status for o in outcomes] == ["ok"] * 8, [o.error for o in outcomes]
    models = {o.kpis["travel_model"] for o in outcomes}
    assert models == {"teleport", "sumo"}
    assert all(o.kpis["service_level"] > 90 for o in outcomes)


@pytest.mark.parametrize("name", ["..", ".", "", "a/b", "/abs/path", "../up", ".hidden"])
def test_a_batch_run_name_never_leaves_the_batch_folder(tiny, tmp_path, capsys, name):
    """``name = ".."`` used to write the run into the batch folder's parent, over a run there."""
    out = tmp_path / "batch"
    out.mkdir()
    neighbour = tmp_path / "kpis.json"           # what a run in the parent folder would hold
    neighbour.write_text('{"mine": true}')
    grid = _grid(tiny.parent, f'[batch]\nbase = "tiny.toml"\nname = {json.dumps(name)}\n')
    code = _main(["batch", str(grid), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "[batch] name" in err or "run name" in err
    assert neighbour.read_text() == '{"mine": true}' and sorted(tmp_path.iterdir()) == sorted(
        [tiny.parent, out, neighbour])
    assert list(out.iterdir()) == []


def test_a_scenario_file_named_dot_dot_is_refused(tmp_path):
    scenario = tmp_path / "...toml"                  # its stem is ".."
    scenario.write_text(TINY)
    with pytest.raises(EvsumoError, match="not a plain folder name"):
        plan_batch([scenario])
    with pytest.raises(EvsumoError, match="not a plain folder name"):
        run_batch([RunSpec("..", scenario, ())], tmp_path / "out")
