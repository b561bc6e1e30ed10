"""Paper mode on the oracle input, switching one rule at a time back to evsumo's default.

    python tools/oracle_ablation.py [--jobs 2] [--out runs/oracle_ablation]   # EVSUMO_DATA set

Runs ``scenarios/oracle/oracle.toml`` as it is, then once per rule of the paper preset with that
rule set back to evsumo's default, and prints one Markdown row per run: the KPIs the oracle
README gives for the authors' code. Finished runs (``kpis.json`` present) are not run again.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ORACLE = ROOT / "scenarios" / "oracle" / "oracle.toml"

#: label -> overrides that switch one paper-mode behaviour back to evsumo's default
VARIANTS = {
    "paper mode (oracle.toml)": [],
    "available: idle_charging_waiting": ["matching.available='idle_charging_waiting'"],
    "no pickup cap": ["matching.max_pickup_min=0"],
    "trip legs modelled": ["travel.trip_legs='model'"],
    "no charging snapshot": ["charging.snapshot=false"],
    "alpha checked per car": ["charging.alpha_check='per_car'"],
    "alpha 1": ["charging.alpha=1.0"],
    "reserve 1 ×, min SoC 0": ["matching.reserve_factor=1.0", "matching.min_soc=0.0"],
    "battery 51.25 kWh": ["fleet.battery_kwh=51.25"],
}

#: (KPI key, column label, the authors' value from the oracle README)
COLUMNS = [
    ("service_level", "service %", 83.82),
    ("workload_served", "workload %", 77.60),
    ("avg_pickup_time_min", "pickup min", 12.60),
    ("avg_time_to_charger_min", "to charger min (arrived)", 13.96),
    ("trips_to_charger_per_car_per_hour", "arrived /car-h", 0.211),
    ("drives_to_charger_started_per_car_per_hour", "started /car-h", 1.170),
    ("avg_requested_trip_time_min", "trip min (all)", 17.59),
    ("avg_requested_trip_distance_mi", "trip mi (all)", 3.377),
    ("matched_from_idle", "from idle", 7607),
    ("matched_from_driving_to_charger", "from driving", 47912),
    ("matched_from_charging", "from charging", 6735),
    ("matched_from_waiting_for_charger", "from waiting", 16),
    ("charges_full", "charges full", 3304),
    ("charges_interrupted", "charges interrupted", 6735),
]


def run_variant(label: str, out: str) -> tuple[str, dict]:
    """Run the oracle scenario with one variant's overrides into ``out``."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    kpis_file = Path(out) / "kpis.json"
    if kpis_file.exists():
        return label, json.loads(kpis_file.read_text())
    scenario = load_scenario(ORACLE, VARIANTS[label])
    return label, run_scenario(scenario, out=out, progress=False, overwrite=True).kpis


def cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:,}" if isinstance(value, int) else f"{value:.3g}" if value < 1 else \
        f"{value:.2f}"


def main(argv: list[str] | None = None) -> int:
    """Run every variant (in parallel) and print the Markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "oracle_ablation")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    folders = {label: str(args.out / f"v{i}") for i, label in enumerate(VARIANTS)}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = dict(pool.map(run_variant, folders, folders.values()))
    print("| run | " + " | ".join(label for _, label, _ in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    print("| **authors' code** | " + " | ".join(cell(v) for _, _, v in COLUMNS) + " |")
    for label, kpis in results.items():
        print(f"| {label} | " + " | ".join(cell(kpis.get(k, 0)) for k, _, _ in COLUMNS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
