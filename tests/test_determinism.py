"""Same scenario + seed ⇒ the same event log, whatever else ran in the process before."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pandas as pd
import pytest

from evsumo.engine.run import build_run, run_scenario
from evsumo.output import manifest
from evsumo.scenario import load_scenario

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"
SHORT = ["duration_h=2", "output.plots=false"]
# fractional d and adaptive d both draw on the matching random stream
FRACTIONAL = ["matching.d=2.5"]
ADAPTIVE = ["matching.policy='adaptive_d'", "matching.adaptive_window=40",
            "matching.available='idle_charging_waiting_driving'"]
#: the tables every run writes as Parquet (from the run-file manifest)
TABLES = [t for t in manifest.tables() if any(
    f.endswith(".parquet") and f in manifest.EVERY_RUN for f in manifest.table_files(t))]


def table_hash(df: pd.DataFrame) -> str:
    return hashlib.sha256(df.to_csv(index=False).encode()).hexdigest()


def run_hashes(tmp_path: Path, tag: str, *overrides: str) -> dict[str, str]:
    scenario = load_scenario(QUICK, [*SHORT, *overrides])
    out = tmp_path / tag
    run_scenario(scenario, out=out, progress=False)
    hashes = {t: table_hash(pd.read_parquet(out / f"{t}.parquet")) for t in TABLES}
    kpis = json.loads((out / "kpis.json").read_text())
    kpis.pop("wall_s")
    hashes["kpis"] = hashlib.sha256(json.dumps(kpis, sort_keys=True).encode()).hexdigest()
    return hashes


@pytest.mark.parametrize("policy", [[], FRACTIONAL, ADAPTIVE], ids=["power3", "d2.5", "adaptive"])
def test_same_seed_same_outputs(tmp_path, policy):
    first = run_hashes(tmp_path, "a", "seed=5", *policy)
    second = run_hashes(tmp_path, "b", "seed=5", *policy)
    assert first == second


def test_another_seed_another_event_log(tmp_path):
    one = run_hashes(tmp_path, "a", "seed=5")
    other = run_hashes(tmp_path, "b", "seed=6")
    assert one["events"] != other["events"]
    assert one["trips"] != other["trips"]


def test_fractional_d_draws_follow_the_seed(tmp_path):
    # the demand does not depend on d: only the matching stream can make these differ
    base = run_hashes(tmp_path, "a", "seed=5", *FRACTIONAL)
    integer = run_hashes(tmp_path, "b", "seed=5", "matching.d=2")
    assert base["events"] != integer["events"]


def test_runs_in_one_process_do_not_leak_into_each_other(tmp_path):
    alone = run_hashes(tmp_path, "a", "seed=5", *ADAPTIVE)
    run_hashes(tmp_path, "b", "seed=9", *FRACTIONAL, "charging.threshold='night'")
    run_hashes(tmp_path, "c", "seed=5", "matching.policy='closest'")
    again = run_hashes(tmp_path, "d", "seed=5", *ADAPTIVE)
    assert alone == again


def test_reserve_none_leaves_no_charger_reserve_in_the_feasibility_check():
    with_reserve = build_run(load_scenario(QUICK, ["duration_h=0.5"])).sim
    without = build_run(load_scenario(QUICK, ["duration_h=0.5", "matching.reserve='none'"])).sim
    assert (with_reserve.demand.reserve_mi > 0).mean() > 0.9
    assert not without.demand.reserve_mi.any()
