"""Benchmark the demand pipeline: load+clean a TLC month, and three synthetic days.

    PYTHONPATH=. python tools/bench_demand.py [--rows 3500000] [--file month.parquet]

Writes (once, seeded) a Parquet file in the official 2024 yellow-taxi schema with about
3.5 million rows, then times each stage in a fresh subprocess so its peak memory (max RSS) is
its own. Needs the taxi zones (``--zones`` or ``$EVSUMO_DATA``) and, for the synthetic stage, a
TLC sample to learn from (``--sample``, default the 2025 sample under ``$EVSUMO_DATA``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def write_month(path: Path, rows: int, seed: int = 0) -> None:
    """A May-2024-like month in the official schema: zone ids 1–265 with a Manhattan-heavy
    popularity, lognormal durations, distances from a noisy speed, and ~2% bad rows."""
    rng = np.random.default_rng(seed)
    start = np.datetime64("2024-05-01T00:00:00", "us")
    pickup = start + (rng.random(rows) * 31 * 86400e6).astype("timedelta64[us]")
    duration_s = np.exp(rng.normal(6.6, 0.7, rows)).round()
    speed = np.clip(rng.normal(11.0, 4.0, rows), 2.0, 45.0)
    distance = (duration_s / 3600 * speed).round(2)
    popularity = rng.pareto(1.2, 265) + 0.01
    zone_p = popularity / popularity.sum()
    pu = rng.choice(np.arange(1, 266), rows, p=zone_p).astype(np.int32)
    do = rng.choice(np.arange(1, 266), rows, p=zone_p).astype(np.int32)
    bad = rng.random(rows)
    distance[bad < 0.01] = 0.0
    duration_s[(bad >= 0.01) & (bad < 0.015)] *= -1
    fare = (3 + 2.5 * distance).round(2)
    table = pa.table({
        "VendorID": pa.array(rng.integers(1, 3, rows, dtype=np.int32)),
        "tpep_pickup_datetime": pa.array(pickup, pa.timestamp("us")),
        "tpep_dropoff_datetime": pa.array(pickup + (duration_s * 1e6).astype("timedelta64[us]"),
                                          pa.timestamp("us")),
        "passenger_count": pa.array(rng.integers(1, 5, rows).astype(float)),
        "trip_distance": pa.array(distance),
        "RatecodeID": pa.array(np.ones(rows)),
        "store_and_fwd_flag": pa.array(np.where(rng.random(rows) < 0.99, "N", "Y")),
        "PULocationID": pa.array(pu),
        "DOLocationID": pa.array(do),
        "payment_type": pa.array(rng.integers(1, 5, rows)),
        "fare_amount": pa.array(fare),
        "extra": pa.array(np.full(rows, 1.0)),
        "mta_tax": pa.array(np.full(rows, 0.5)),
        "tip_amount": pa.array((fare * 0.2).round(2)),
        "tolls_amount": pa.array(np.zeros(rows)),
        "improvement_surcharge": pa.array(np.ones(rows)),
        "total_amount": pa.array((fare * 1.2 + 2.5).round(2)),
        "congestion_surcharge": pa.array(np.full(rows, 2.5)),
        "Airport_fee": pa.array(np.zeros(rows)),
    })
    pq.write_table(table, path, row_group_size=1_000_000)


def stage_load(path: str, zones_path: str | None) -> dict:
    """Time TaxiZones.load + load_tlc on the month (May 2024 window)."""
    from evsumo.demand.tlc import load_tlc
    from evsumo.demand.zones import TaxiZones

    t0 = time.perf_counter()
    zones = TaxiZones.load(zones_path)
    t1 = time.perf_counter()
    trips, report = load_tlc(path, start=datetime(2024, 5, 1), end=datetime(2024, 6, 1),
                             zones=zones, rng=np.random.default_rng(0))
    t2 = time.perf_counter()
    return {"zones_s": t1 - t0, "load_clean_s": t2 - t1, "rows_read": report.rows_read,
            "rows_kept": len(trips), "report": report.to_text()}


def stage_synth(sample: str, zones_path: str | None) -> dict:
    """Time learning from the sample and generating 3 days x 75,000 trips."""
    from evsumo.demand.tlc_synth import learn_demand, peak_concurrent_trips
    from evsumo.demand.zones import TaxiZones

    zones = TaxiZones.load(zones_path)
    t0 = time.perf_counter()
    model = learn_demand(sample, zones, rng=np.random.default_rng(0))
    t1 = time.perf_counter()
    trips = model.generate(75_000, 3, datetime(2024, 5, 1), np.random.default_rng(1))
    t2 = time.perf_counter()
    peak = peak_concurrent_trips(trips)
    t3 = time.perf_counter()
    return {"learn_s": t1 - t0, "generate_s": t2 - t1, "peak_s": t3 - t2, "trips": len(trips),
            "peak_concurrent": peak}


def run_stage(name: str, *args: str) -> dict:
    """Run one stage in a fresh interpreter (this script with ``--stage``), return its
    figures with its peak RSS in MB."""
    out = subprocess.run([sys.executable, __file__, "--stage", name, *args], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _stage_main(name: str, args: list[str]) -> int:
    stage = {"load": stage_load, "synth": stage_synth}[name]
    figures = stage(args[0], args[1] if len(args) > 1 else None)
    figures["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(figures))
    return 0


def main() -> int:
    if sys.argv[1:2] == ["--stage"]:
        return _stage_main(sys.argv[2], sys.argv[3:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=3_500_000)
    parser.add_argument("--file", type=Path, help="month file to write/reuse (default: temp)")
    parser.add_argument("--zones", help="taxi-zone file (default: $EVSUMO_DATA)")
    parser.add_argument("--sample", help="TLC sample for the synthetic stage")
    args = parser.parse_args()
    data = os.environ.get("EVSUMO_DATA", "")
    sample = args.sample or str(
        Path(data) / "tlc" / "samples" / "yellow_tripdata_2025-02_sample5k.parquet")
    zones = args.zones or ""
    with tempfile.TemporaryDirectory() as tmp:
        path = args.file or Path(tmp) / "yellow_tripdata_2024-05_bench.parquet"
        if not path.exists():
            t0 = time.perf_counter()
            write_month(path, args.rows)
            print(f"wrote {args.rows:,} rows to {path} ({path.stat().st_size / 1e6:.0f} MB) "
                  f"in {time.perf_counter() - t0:.1f} s")
        load = run_stage("load", str(path), *([zones] if zones else []))
    print(load["report"])
    print(f"load+clean {load['rows_read']:,} rows: {load['load_clean_s']:.1f} s "
          f"(+ zones {load['zones_s']:.1f} s), peak RSS {load['max_rss_mb']:,.0f} MB")
    synth = run_stage("synth", sample, *([zones] if zones else []))
    print(f"synthetic 3 x 75,000: learn {synth['learn_s']:.2f} s, generate "
          f"{synth['generate_s']:.2f} s ({synth['trips']:,} trips), peak concurrent "
          f"{synth['peak_concurrent']:,} in {synth['peak_s']:.2f} s, "
          f"peak RSS {synth['max_rss_mb']:,.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
