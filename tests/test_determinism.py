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


#: numpy's SIMD dispatch targets, turned off in a child process (numpy 2 names, then numpy 1's;
#: numpy ignores names it does not know)
NUMPY_SIMD = ("X86_V3 X86_V4 AVX512_ICL AVX512_SPR AVX2 FMA3 AVX512F AVX512CD AVX512_SKX "
              "AVX512_CLX AVX512_CNL")
CHILD = """
import hashlib, json, sys
from pathlib import Path
import numpy as np, pandas as pd
from evsumo.engine.run import run_scenario
from evsumo.scenario import load_scenario
out = Path(sys.argv[1])
run_scenario(load_scenario(Path(sys.argv[2]), sys.argv[3:]), out=out, progress=False)
ties = np.arange(64.0) % 3   # which tied indices argpartition keeps follows the SIMD kernel
hashes = {t: hashlib.sha256(pd.read_parquet(out / f"{t}.parquet").to_csv(index=False)
                            .encode()).hexdigest() for t in ("events", "legs", "trips")}
print(json.dumps({"hashes": hashes,
                  "argpartition": sorted(np.argpartition(ties, 30)[:31].tolist())}))
"""


def child_run(tmp_path: Path, tag: str, env: dict[str, str]) -> dict:
    """Run the quick scenario (2 h, seed 5) in a new Python process with ``env`` added."""
    import os
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(tmp_path / tag), str(QUICK), *SHORT, "seed=5"],
        env={**os.environ, **env}, capture_output=True, text=True, timeout=300, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_event_log_does_not_depend_on_numpys_simd_kernels(tmp_path):
    # A run on a laptop and on a cluster node with another CPU must agree: numpy's kernels for
    # AVX2 and AVX-512 give other last bits for arcsin (the cars' and stations' positions) and
    # keep other tied indices in argpartition than its baseline ones.
    native = child_run(tmp_path, "native", {})
    baseline = child_run(tmp_path, "baseline", {"NPY_DISABLE_CPU_FEATURES": NUMPY_SIMD})
    if native["argpartition"] == baseline["argpartition"]:
        pytest.skip("this CPU has no numpy SIMD kernels to turn off (no AVX2): nothing to compare")
    assert native["hashes"] == baseline["hashes"]
