"""Run ``scenarios/paper/`` in teleport mode and print Tables 3 and 4 beside the paper's figures.

Usage::

    EVSUMO_DATA=/work/shared/data python tools/reproduce_paper.py [--jobs 2] [--out runs/paper]
    python tools/reproduce_paper.py --collect --out runs/paper   # re-print from finished runs
    python tools/reproduce_paper.py --out runs/paper_fleet2101 \
        --set fleet.size_from_demand=false --set fleet.size=2101    # the paper's fleet size

Each scenario becomes ``<out>/<name>/`` (a normal run folder). The tables are printed as
Markdown and written to ``<out>/tables.md`` and ``<out>/tables.csv``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios" / "paper"

#: KPI keys of the paper's tables, with their column labels.
METRICS = [
    ("avg_pickup_time_min", "pickup min"),
    ("avg_time_to_charger_min", "to charger min"),
    ("service_level", "service %"),
    ("workload_served", "workload %"),
]

#: scenario name -> (table, column label, paper's four figures in METRICS order).
PAPER = {
    "table3_1_closest_available": ("3", "closest available", (8.14, 23.67, 88.48, 83.55)),
    "table3_2_closest": ("3", "power-of-1 (closest)", (5.20, 21.65, 79.67, 76.52)),
    "table3_3_power_of_5": ("3", "power-of-5", (7.20, 28.07, 89.63, 85.34)),
    "table3_4_power_of_10": ("3", "power-of-10", (8.12, 27.35, 91.12, 86.27)),
    "table3_5_adaptive_d": ("3", "adaptive d", (8.10, 26.80, 91.54, 86.41)),
    "table3_6_power_of_10_night": ("3", "power-of-10 night", (7.18, 18.69, 91.58, 86.51)),
    "table3_7_power_of_10_night_no_interrupt": (
        "3", "power-of-10 night, no interruption", (9.81, 30.19, 88.52, 83.73)),
    "table4_1_closest_available": ("4", "closest available", (6.83, 10.84, 94.18, 89.15)),
    "table4_2_closest": ("4", "closest", (6.73, 10.64, 93.53, 88.68)),
    "table4_3_power_of_1.1": ("4", "power-of-1.1", (6.72, 10.57, 94.01, 88.96)),
    "table4_4_power_of_3": ("4", "power-of-3", (7.77, 10.93, 93.01, 88.03)),
    "table4_5_power_of_5": ("4", "power-of-5", (8.29, 11.16, 92.59, 87.75)),
}


def run_one(path: str, out: str, overrides: tuple[str, ...] = ()) -> tuple[str, dict, float]:
    """Run one paper scenario in teleport mode into ``out``; returns (name, kpis, wall s)."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    scenario = load_scenario(path, ["travel.model='teleport'", "output.progress=false",
                                    *overrides])
    result = run_scenario(scenario, out=out, progress=False)
    return scenario.name, result.kpis, result.wall_s


def collect(out: Path) -> dict[str, dict]:
    """KPIs of the finished runs under ``out``, by scenario name."""
    found = {}
    for name in PAPER:
        path = out / name / "kpis.json"
        if path.exists():
            found[name] = json.loads(path.read_text())
    return found


def comparison(kpis: dict[str, dict]) -> pd.DataFrame:
    """One row per (scenario, metric): ours, the paper's and the difference."""
    rows = []
    for name, (table, label, paper) in PAPER.items():
        ours = kpis.get(name)
        for (key, metric), ref in zip(METRICS, paper, strict=True):
            value = float(ours[key]) if ours is not None else float("nan")
            rows.append({"table": table, "scenario": name, "policy": label, "metric": metric,
                         "ours": value, "paper": ref, "diff": value - ref})
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame, kpis: dict[str, dict]) -> str:
    """Tables 3 and 4 as Markdown: each cell 'ours (paper, ±diff)'."""
    lines = []
    for table, title in [("3", "Table 3 (67 chargers)"), ("4", "Table 4 (270 chargers)")]:
        part = df[df["table"] == table]
        lines += [f"### {title}", "",
                  "| policy | " + " | ".join(m for _, m in METRICS) + " | fleet | requests |",
                  "|---" * (len(METRICS) + 3) + "|"]
        for name, rows in part.groupby("scenario", sort=False):
            cells = []
            for _, r in rows.iterrows():
                cells.append(f"{r.ours:.2f} ({r.paper:.2f}, {r['diff']:+.2f})")
            k = kpis.get(name, {})
            lines.append(f"| {rows.policy.iloc[0]} | " + " | ".join(cells)
                         + f" | {k.get('fleet_size', '-')} | {k.get('requests', '-')} |")
        lines.append("")
    lines.append("Cells: ours (paper, ours − paper).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run (or just collect) the paper scenarios and print the comparison tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "paper")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--collect", action="store_true", help="only print from finished runs")
    ap.add_argument("--only", nargs="*", default=None, help="scenario names to run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for every run (repeatable)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.collect:
        names = args.only or list(PAPER)
        started = time.perf_counter()
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(run_one, str(SCENARIOS / f"{n}.toml"), str(args.out / n),
                                   tuple(args.set)): n for n in names}
            for fut in as_completed(futures):
                name, kpis, wall = fut.result()
                print(f"{name}: {wall:.0f} s wall, service {kpis['service_level']:.2f}%",
                      file=sys.stderr, flush=True)
        print(f"all runs: {time.perf_counter() - started:.0f} s wall", file=sys.stderr)
    kpis = collect(args.out)
    df = comparison(kpis)
    text = markdown(df, kpis)
    df.to_csv(args.out / "tables.csv", index=False)
    (args.out / "tables.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
