"""Batch runs: grid expansion, parallel runs, failures, resume, summary, the smoke batch."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from evsumo.batch.plan import RunSpec, plan_batch
from evsumo.batch.runner import DONE, ERROR, RunOutcome, run_batch
from evsumo.batch.summary import groups_frame, runs_frame, varied_keys, write_summary
from evsumo.cli_batch import register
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


def test_ray_executor_on_a_local_instance(tiny, tmp_path):
    pytest.importorskip("ray")
    grid = _grid(tiny.parent, '[batch]\nbase = "tiny.toml"\nseeds = [1, 2]\n')
    outcomes = run_batch(plan_batch([grid]), tmp_path / "o", jobs=2, executor="ray")
    assert [o.status for o in outcomes] == ["ok", "ok"]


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
    assert "| Requests | 11 ± 1 | 10 |" in md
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
