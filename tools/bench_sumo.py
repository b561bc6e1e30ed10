"""Benchmark the SUMO side of evsumo: network build, then a fleet run in meso and/or micro.

    PYTHONPATH=. python tools/bench_sumo.py                      # build + meso, 2 simulated h
    PYTHONPATH=. python tools/bench_sumo.py --mode both --hours 1
    PYTHONPATH=. python tools/bench_sumo.py --skip-build --hours 24
    PYTHONPATH=. python tools/bench_sumo.py --skip-build --hours 1 --hashes  # + event-log hashes
    PYTHONPATH=. python tools/bench_sumo.py --skip-build --hours 12 --start 2024-05-01T00:00:00 \
        --paper table3_1_closest_available           # a paper scenario at full scale

Needs EVSUMO_DATA (osm/manhattan-drive.osm.gz; with --demand tlc_synth also the TLC sample
the demand is calibrated on). The fleet run is the engine's ``run_scenario``: 2101 EVs, 270
chargers of 4 posts, the paper's day/night charging threshold, demand at ``--trips-per-day``
(default 75,000): synthetic Poisson in Manhattan below 59th St., or ``--demand tlc_synth``
(TLC-calibrated, both ends in Manhattan). Prints simulated seconds per wall second and per
CPU second of the process (libsumo runs SUMO inside it, so CPU seconds count SUMO too and are
what to compare on a shared machine), peak memory, and where the wall and CPU time go (SUMO
stepping, routing, the rest: controller and set-up).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SYNTHETIC_KEPT = 0.8  # share of synthetic points in the box that land on the network
#: the tables whose hashes ``--hashes`` prints (as tests/test_determinism.py hashes them)
LOG_TABLES = ("events", "legs", "trips")


def bench_build(data_dir: Path) -> None:
    """Build the Manhattan network from scratch in a scratch folder and print its figures."""
    from evsumo.network.build import build_network

    root = Path(tempfile.mkdtemp(prefix="evsumo-bench-net-"))
    try:
        (root / "manhattan").mkdir()
        shutil.copy(REPO / "networks" / "manhattan" / "network.toml", root / "manhattan")
        result = build_network("manhattan", root=root, data_dir=data_dir, force=True)
        print(f"[build] {result.summary()}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


def demand_overrides(demand: str, trips_per_day: float, sample: str) -> list[str]:
    """TLC-calibrated demand, or synthetic Poisson demand in a box of Manhattan below 59th St.

    About 20% of the box's trips have an end in the rivers (farther than the snapping
    threshold from a road); the rate is raised by that share so ``trips_per_day`` remain.
    """
    if demand == "tlc_synth":
        return ["demand.source=tlc_synth", f"demand.file={sample}",
                f"demand.trips_per_day={trips_per_day}", "demand.manhattan_only=true"]
    per_min = trips_per_day / 1440.0 / SYNTHETIC_KEPT
    return ["demand.source=synthetic", f"demand.rate_per_min={per_min:.2f}",
            "demand.bounds=[40.715, 40.765, -74.005, -73.965]"]


def runs_folder(out: Path | None) -> Path:
    """``out``, or a new temporary folder: a second benchmark never meets the first's runs."""
    return out if out is not None else Path(tempfile.mkdtemp(prefix="evsumo-bench-"))


def bench_run(mode: str, hours: float, start: str, fleet: int, demand: list[str],
              out: Path, net: str = "manhattan", step_s: float | None = None,
              paper: str | None = None) -> dict:
    """One engine run in SUMO ``mode`` (``step_s``: SUMO's step, default 5 s in meso and 1 s
    in micro); returns its KPIs with timing figures added. ``paper``: instead of the bench's
    own fleet, stations and demand, those of ``scenarios/paper/<paper>.toml`` at full scale
    with Manhattan-only demand (``demand`` then only adds overrides)."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario.load import load_scenario

    window = [f"start={start}", f"duration_h={hours}", "travel.model=sumo", f"sumo.net={net}",
              f"sumo.mode={mode}", f"sumo.step_s={step_s or (5.0 if mode == 'meso' else 1.0)}"]
    if paper is not None:
        base: Path | None = REPO / "scenarios" / "paper" / f"{paper}.toml"
        fleet_and_demand = ["demand.manhattan_only=true", "sumo.routing=current"]
    else:
        base = None
        fleet_and_demand = [
            f"fleet.size={fleet}", "chargers.count=270", "chargers.posts=4",
            "charging.threshold=night"]  # the paper's C(t): 0.4 by day, 0.95 at night
    overrides = [*window, *fleet_and_demand, *demand, "output.plots=false",
                 "output.progress=false"]
    scenario = load_scenario(base, overrides)
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_scenario(scenario, out=out / mode, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    k = dict(result.kpis)
    k["bench_wall_s"], k["bench_cpu_s"] = wall, cpu
    k["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    return k


def log_hashes(run_dir: Path) -> dict[str, str]:
    """sha256 of each event-log table of a run folder, as tests/test_determinism.py hashes it."""
    import pandas as pd

    return {t: hashlib.sha256(pd.read_parquet(run_dir / f"{t}.parquet").to_csv(index=False)
                              .encode()).hexdigest() for t in LOG_TABLES}


def report(mode: str, k: dict, hours: float) -> None:
    """Print the figures of one run."""
    sim_s = hours * 3600.0
    wall, cpu = k["bench_wall_s"], k["bench_cpu_s"]
    print(f"[{mode}] {sim_s / wall:.0f} simulated s per wall s ({wall:.1f} s wall for {hours:g} h;"
          f" engine loop {k.get('wall_s', wall):.0f} s), {sim_s / cpu:.0f} per CPU s "
          f"({cpu:.1f} CPU s; load average {os.getloadavg()[0]:.1f}); "
          f"peak RSS {k['peak_rss_gb']:.2f} GB")
    for clock, total in (("wall", wall), ("cpu", cpu)):
        step, route = k.get(f"sumo_step_s_{clock}", 0.0), k.get(f"routing_s_{clock}", 0.0)
        rest = total - step - route
        print(f"[{mode}] {clock}: SUMO stepping {step:.1f} s ({step / total:.0%}), routing "
              f"{route:.1f} s ({route / total:.0%}), controller + setup {rest:.1f} s")
    per_day = k.get("requests", 0) / hours * 24
    print(f"[{mode}] demand {per_day:,.0f} trips/day after snapping "
          f"({k.get('trips_dropped_off_network')} dropped off the network)")
    print(f"[{mode}] requests {k.get('requests')}, completed {k.get('completed')}, legs "
          f"{k.get('sumo_legs')}, teleports {k.get('sumo_teleports')}, unroutable "
          f"{k.get('unroutable_legs')}, vanished {k.get('vanished_vehicles')}, avg trip "
          f"{k.get('avg_trip_time_min', 0):.1f} min / {k.get('avg_trip_distance_mi', 0):.2f} mi, "
          f"avg pickup {k.get('avg_pickup_time_min', 0):.1f} min")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mode", choices=("meso", "micro", "both"), default="meso")
    parser.add_argument("--hours", type=float, default=2.0, help="simulated hours (default 2)")
    parser.add_argument("--start", default="2024-05-01T07:00:00", help="local start time")
    parser.add_argument("--trips-per-day", type=float, default=75000.0)
    parser.add_argument("--fleet", type=int, default=2101)
    parser.add_argument("--demand", choices=("synthetic", "tlc_synth"), default="synthetic")
    parser.add_argument("--sample", default="tlc/samples/yellow_tripdata_2022_sample10k.csv",
                        help="TLC sample (under EVSUMO_DATA) the demand is calibrated on")
    parser.add_argument("--step", type=float, default=None,
                        help="SUMO step length in s (default 5 in meso, 1 in micro)")
    parser.add_argument("--skip-build", action="store_true")
    parser.add_argument("--net", default="manhattan",
                        help="network region or .net.xml file the fleet runs on")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a scenario override for the fleet run, e.g. sumo.routing=astar")
    parser.add_argument("--hashes", action="store_true",
                        help="also print the sha256 of the events, legs and trips tables")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the runs (default: a new temporary folder each time)")
    parser.add_argument("--paper", default=None, metavar="SCENARIO",
                        help="run scenarios/paper/SCENARIO.toml at full scale (Manhattan-only "
                             "demand) instead of the bench's fleet and demand")
    args = parser.parse_args(argv)
    if args.paper is not None and not (REPO / "scenarios" / "paper" / f"{args.paper}.toml"
                                       ).is_file():
        names = sorted(f.stem for f in (REPO / "scenarios" / "paper").glob("*.toml"))
        parser.error(f"no paper scenario {args.paper!r} (known: {', '.join(names)})")
    if not os.environ.get("EVSUMO_DATA"):
        print("set EVSUMO_DATA to the shared data folder", file=sys.stderr)
        return 2
    data_dir = Path(os.environ["EVSUMO_DATA"])
    if not args.skip_build:
        bench_build(data_dir)
    out = runs_folder(args.out)
    print(f"runs in {out}")
    for mode in ("meso", "micro") if args.mode == "both" else (args.mode,):
        demand = (args.set if args.paper else
                  demand_overrides(args.demand, args.trips_per_day, args.sample) + args.set)
        kpis = bench_run(mode, args.hours, args.start, args.fleet, demand, out, args.net,
                         args.step, args.paper)
        report(mode, kpis, args.hours)
        if args.hashes:
            print(f"[{mode}] hashes " + " ".join(f"{t}={h[:12]}"
                                                 for t, h in log_hashes(out / mode).items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
