"""Run ``scenarios/paper/`` (paper mode, teleport) with several seeds and print Tables 3 and 4
beside the paper's figures: mean ± std over the seeds, the paper's value and the gap per cell.

Usage::

    python tools/reproduce_paper.py [--seeds 3] [--jobs 2] [--out runs/paper]   # EVSUMO_DATA set
    python tools/reproduce_paper.py --collect --out runs/paper    # re-print from finished runs
    python tools/reproduce_paper.py --only table4_2_closest --seeds 1 --set duration_h=2

Each run is an ordinary run folder ``<out>/<scenario>/seed<k>/`` (seeds 1..N). The tool is
resumable: a run whose ``kpis.json`` exists (and is not partial) is not run again, so an
interrupted reproduction goes on where it stopped; remove a folder to redo it. ``--set``
overrides go into every run; runs made with other overrides are not told apart, so use another
``--out`` for them. The tables are written to ``<out>/tables.md`` and ``<out>/tables.csv``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from itertools import combinations
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios" / "paper"

#: KPI keys of the paper's tables, with their column labels (the paper's definitions).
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


def run_dir(out: Path, name: str, seed: int) -> Path:
    """The run folder of one scenario and seed."""
    return out / name / f"seed{seed}"


def finished(folder: Path) -> dict | None:
    """The KPIs of a complete run in ``folder``, or None (absent or partial)."""
    path = folder / "kpis.json"
    if not path.exists():
        return None
    kpis = json.loads(path.read_text())
    return None if kpis.get("partial") else kpis


def run_one(name: str, seed: int, out: str, overrides: tuple[str, ...] = ()
            ) -> tuple[str, int, dict, float]:
    """Run one paper scenario with ``seed`` in teleport mode into ``out``."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    scenario = load_scenario(SCENARIOS / f"{name}.toml",
                             ["travel.model='teleport'", "output.progress=false",
                              f"seed={seed}", *overrides])
    result = run_scenario(scenario, out=out, progress=False, overwrite=True)
    return name, seed, result.kpis, result.wall_s


def collect(out: Path, seeds: int) -> dict[str, list[dict]]:
    """KPIs of the finished runs under ``out`` (seeds 1..``seeds``), by scenario name."""
    found = {}
    for name in PAPER:
        runs = [k for s in range(1, seeds + 1) if (k := finished(run_dir(out, name, s)))]
        if runs:
            found[name] = runs
    return found


def comparison(kpis: dict[str, list[dict]]) -> pd.DataFrame:
    """One row per (scenario, metric): mean and std over the seeds, the paper's value, the gap."""
    rows = []
    for name, (table, label, paper) in PAPER.items():
        runs = kpis.get(name, [])
        for (key, metric), ref in zip(METRICS, paper, strict=True):
            values = np.array([float(r[key]) for r in runs if r.get(key) is not None])
            mean = float(values.mean()) if values.size else float("nan")
            std = float(values.std(ddof=1)) if values.size > 1 else float("nan")
            rows.append({"table": table, "scenario": name, "policy": label, "metric": metric,
                         "seeds": int(values.size), "mean": mean, "std": std, "paper": ref,
                         "gap": mean - ref})
    return pd.DataFrame(rows)


def orderings(df: pd.DataFrame) -> list[str]:
    """Per table and metric: how many pairs of policies our means order as the paper does."""
    lines = []
    for (table, metric), part in df.groupby(["table", "metric"], sort=False):
        part = part[np.isfinite(part["mean"])]
        pairs = list(combinations(part.itertuples(), 2))
        if not pairs:
            continue
        same = sum(np.sign(a.mean - b.mean) == np.sign(a.paper - b.paper) for a, b in pairs)
        lines.append(f"- Table {table}, {metric}: {same} of {len(pairs)} pairs ordered as in "
                     "the paper")
    return lines


def markdown(df: pd.DataFrame) -> str:
    """Tables 3 and 4 as Markdown: each cell 'mean ± std (paper, gap)'."""
    lines = []
    for table, title in [("3", "Table 3 (67 chargers)"), ("4", "Table 4 (270 chargers)")]:
        part = df[df["table"] == table]
        lines += [f"### {title}", "",
                  "| policy | " + " | ".join(m for _, m in METRICS) + " | seeds |",
                  "|---" * (len(METRICS) + 2) + "|"]
        for _, rows in part.groupby("scenario", sort=False):
            cells = []
            for r in rows.itertuples():
                if not np.isfinite(r.mean):
                    cells.append(f"– ({r.paper:.2f})")
                    continue
                spread = f" ± {r.std:.2f}" if np.isfinite(r.std) else ""
                cells.append(f"{r.mean:.2f}{spread} ({r.paper:.2f}, {r.gap:+.2f})")
            lines.append(f"| {rows.policy.iloc[0]} | " + " | ".join(cells)
                         + f" | {rows.seeds.max()} |")
        lines.append("")
    lines.append("Cells: ours as mean ± std over the seeds (paper, ours − paper).")
    lines += ["", "Orderings (pairs of policies whose order matches the paper's):", ""]
    lines += orderings(df)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the missing paper runs (or just collect) and print the comparison tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "paper")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per column, 1..N (default 3)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--collect", action="store_true", help="only print from finished runs")
    ap.add_argument("--only", nargs="*", default=None, help="scenario names to run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for every run (repeatable)")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.only or ()) - set(PAPER))
    if unknown:
        ap.error(f"unknown scenario(s) {', '.join(unknown)} (known: {', '.join(PAPER)})")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.collect:
        todo = [(n, s) for n in (args.only or list(PAPER)) for s in range(1, args.seeds + 1)
                if finished(run_dir(args.out, n, s)) is None]
        print(f"{len(todo)} run(s) to do", file=sys.stderr, flush=True)
        started = time.perf_counter()
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = [pool.submit(run_one, n, s, str(run_dir(args.out, n, s)), tuple(args.set))
                       for n, s in todo]
            for fut in as_completed(futures):
                name, seed, kpis, wall = fut.result()
                print(f"{name} seed {seed}: {wall:.0f} s wall, service "
                      f"{kpis['service_level']:.2f}%", file=sys.stderr, flush=True)
        print(f"all runs: {time.perf_counter() - started:.0f} s wall", file=sys.stderr)
    df = comparison(collect(args.out, args.seeds))
    text = markdown(df)
    df.to_csv(args.out / "tables.csv", index=False)
    (args.out / "tables.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
