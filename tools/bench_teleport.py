"""Benchmark the teleport engine at the paper's scale; prints wall time, events/s, growth, memory.

Paper scale: 2101 EVs, 270 chargers × 4 posts, ~225,000 trips over 72 h (synthetic Poisson
demand at 52.2 requests/min), power-of-10, charge idle all the time, interruption on.

    python tools/bench_teleport.py            # 1, 2 and 3 days, each in a fresh process
    python tools/bench_teleport.py --days 3   # one run
    python tools/bench_teleport.py --days 3 --paper   # the same in paper mode (preset = "paper")
    python tools/bench_teleport.py --days 1 --hashes  # also the event log's hashes (untimed)

Paper mode (docs/model.md) matches cars driving to a charger too and sends more of them, so it
makes about twice the events; synthetic demand has no recorded legs, so trip legs are modelled.

Growth: the wall time each extra simulated day adds (2 days − 1 day, 3 days − 2 days) and the
trips it adds; linear = the same seconds per trip every day.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the tables whose hashes ``--hashes`` prints (as tests/test_determinism.py hashes them)
LOG_TABLES = ("events", "legs", "trips")

PAPER = [
    "fleet.size=2101", "chargers.count=270", "chargers.posts=4",
    "matching.policy='power_of_d'", "matching.d=10",
    "charging.threshold='always'", "charging.interruption=true",
    "demand.source='synthetic'", "demand.rate_per_min=52.18",
    "output.progress=false",
]


def log_hashes(run_dir: Path) -> dict[str, str]:
    """sha256 of each event-log table of a run folder, as tests/test_determinism.py hashes it."""
    import pandas as pd

    return {t: hashlib.sha256(pd.read_parquet(run_dir / f"{t}.parquet").to_csv(index=False)
                              .encode()).hexdigest() for t in LOG_TABLES}


def one_run(days: float, plots: bool, paper_mode: bool = False, hashes: bool = False) -> dict:
    """Run the paper-scale scenario for ``days`` in this process and return figures (and the
    event log's hashes, computed after the timed run, if ``hashes``)."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    preset = ["preset='paper'"] if paper_mode else []
    scenario = load_scenario(None, PAPER + preset + [f"duration_h={24 * days}", "name='bench'",
                                                     f"output.plots={str(plots).lower()}"])
    with tempfile.TemporaryDirectory() as out:
        t0, cpu0 = time.perf_counter(), time.process_time()
        result = run_scenario(scenario, out=out)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        digests = log_hashes(Path(out)) if hashes else None
    k = result.kpis
    return {"days": days, "paper_mode": paper_mode, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "sim_wall_s": round(k["wall_s"], 2),
            "requests": k["requests"], "events": k["events"],
            "events_per_s": round(k["events"] / wall), "trips_per_s": round(k["requests"] / wall),
            "peak_rss_mb": round(peak_mb), "service_level": round(k["service_level"], 2),
            "avg_pickup_min": round(k["avg_pickup_time_min"], 2),
            **({"hashes": digests} if hashes else {})}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=float, help="one run of this many days (in-process)")
    parser.add_argument("--plots", action="store_true", help="also write the PNG plots")
    parser.add_argument("--paper", action="store_true", help="paper mode (preset = 'paper')")
    parser.add_argument("--hashes", action="store_true",
                        help="also print the sha256 of the events, legs and trips tables")
    args = parser.parse_args()
    if args.days:
        print(json.dumps(one_run(args.days, args.plots, args.paper, args.hashes)))
        return
    rows = []
    flags = [f"--{name}" for name in ("plots", "paper", "hashes") if getattr(args, name)]
    for days in (1, 2, 3):
        cmd = [sys.executable, __file__, "--days", str(days)] + flags
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]))
    one, three = rows[0], rows[-1]
    print(f"\n1 day: {one['wall_s']} s wall, {one['requests']:,} trips; "
          f"3 days: {three['wall_s']} s wall, {three['requests']:,} trips, "
          f"{three['events_per_s']:,} events/s, peak RSS {three['peak_rss_mb']} MB")
    print(f"growth 1 -> 3 days: wall x{three['wall_s'] / one['wall_s']:.2f} for trips "
          f"x{three['requests'] / one['requests']:.2f}")
    for prev, cur in zip(rows, rows[1:], strict=False):
        wall, trips = cur["wall_s"] - prev["wall_s"], cur["requests"] - prev["requests"]
        print(f"day {cur['days']:.0f} adds {wall:.1f} s for {trips:,} trips "
              f"({1e6 * wall / trips:.0f} us per trip)")
    print(f"day 1: {1e6 * one['wall_s'] / one['requests']:.0f} us per trip (set-up included)")

if __name__ == "__main__":
    main()
