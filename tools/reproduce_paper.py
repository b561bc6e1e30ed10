"""Run ``scenarios/paper/`` (paper mode, teleport) with several seeds and print Tables 3 and 4
beside the paper's figures: mean ± std over the seeds, the paper's value and the gap per cell.
With ``--net NAME``: the same twelve scenarios at a chosen scale (default 1/10) in teleport and
SUMO meso mode (estimate and network dispatch), run through ``evsumo batch``, and
``docs/congestion-results.md`` (``--doc``: another document).

Usage::

    python tools/reproduce_paper.py [--seeds 3] [--jobs 2] [--out runs/paper]   # EVSUMO_DATA set
    python tools/reproduce_paper.py --collect --out runs/paper    # re-print from finished runs
    python tools/reproduce_paper.py --only table4_2_closest --seeds 1 --set duration_h=2
    python tools/reproduce_paper.py --net manhattan [--columns teleport estimate network]
        [--scale 0.1] [--start 2024-05-01T16:00:00] [--hours 4] [--out runs/congestion]
    python tools/reproduce_paper.py --net manhattan --collect      # only rewrite the document
    python tools/reproduce_paper.py --net manhattan --eta-cost table4_3_power_of_1.1
    python tools/reproduce_paper.py --net manhattan --start 2024-05-01T00:00:00 --hours 20
        --only table3_4_power_of_10 table3_6_power_of_10_night
        table3_7_power_of_10_night_no_interrupt --columns teleport estimate
        --out runs/congestion-night --doc docs/congestion-night.md   # a window with a night

Each run is an ordinary run folder ``<out>/<scenario>/seed<k>/`` (seeds 1..N). The tool is
resumable: a run whose ``kpis.json`` exists (and is not partial) is not run again, so an
interrupted reproduction goes on where it stopped; remove a folder to redo it. ``--set``
overrides go into every run; runs made with other overrides are not told apart, so use another
``--out`` for them. The tables are written to ``<out>/tables.md`` and ``<out>/tables.csv``.

With ``--net``, the tool writes a batch plan (one grid file per column and scenario under
``<out>/plan/<column>/``: the paper scenario scaled down, the column's travel model and dispatch,
seeds 1..N) and runs it with ``evsumo batch`` into ``<out>/runs/``, so finished runs are reused and
an interrupted call resumes (``evsumo batch <out>/plan --out <out>/runs`` runs the same plan).
A column whose plan does not validate (a scenario key this evsumo lacks) is reported and
skipped. The document is written from the run folders only; its discussion block (between the
``discussion`` markers) is kept from the existing document. ``--eta-cost SCENARIO`` runs one
scenario (seed 1) with estimate then network dispatch in child processes and records their
mean pickup time and CPU seconds in ``<out>/eta_cost.json``, which the document shows.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import datetime
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w
from scipy import stats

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


# ---------------------------------------------------------------------------------------------
# --net: the paper's tables under congestion (docs/congestion-results.md)

DOC = ROOT / "docs" / "congestion-results.md"
DISCUSSION_START = "<!-- discussion: hand-written, kept by the tool -->"
DISCUSSION_END = "<!-- end of discussion -->"

#: Columns beside the paper's figures: name -> heading. Every column runs at the same scale.
COLUMNS = {
    "teleport": "teleport",
    "estimate": "SUMO, estimate dispatch",
    "network": "SUMO, network dispatch",
}

#: The paper's conclusions the document checks in every column: (table, scenario A, scenario B,
#: metric key, what the paper says of A - B).
CONCLUSIONS = [
    ("3", "table3_4_power_of_10", "table3_1_closest_available", "service_level",
     "few chargers: power-of-10 serves more than closest available"),
    ("3", "table3_4_power_of_10", "table3_2_closest", "service_level",
     "few chargers: power-of-10 serves more than closest (power-of-1)"),
    ("3", "table3_2_closest", "table3_1_closest_available", "avg_pickup_time_min",
     "few chargers: closest has shorter pickups than closest available"),
    ("3", "table3_5_adaptive_d", "table3_1_closest_available", "service_level",
     "few chargers: adaptive d serves more than closest available"),
    ("3", "table3_6_power_of_10_night", "table3_4_power_of_10", "avg_time_to_charger_min",
     "night charging shortens the drive to a charger"),
    ("3", "table3_6_power_of_10_night", "table3_4_power_of_10", "avg_pickup_time_min",
     "night charging shortens pickups"),
    ("3", "table3_6_power_of_10_night", "table3_7_power_of_10_night_no_interrupt",
     "service_level", "interrupting charges serves more"),
    ("4", "table4_5_power_of_5", "table4_1_closest_available", "service_level",
     "many chargers: power-of-5 serves fewer than closest available"),
    ("4", "table4_5_power_of_5", "table4_2_closest", "avg_pickup_time_min",
     "many chargers: power-of-5 has longer pickups than closest"),
]

#: Scenario keys the document reads from each run's scenario.toml to state the scale.
SCALE_KEYS = ["start", "duration_h", "fleet.size", "chargers.count", "chargers.posts",
              "demand.trips_per_day", "demand.manhattan_only"]


@dataclass(frozen=True)
class Scale:
    """The reduced scale of every congestion run: counts × ``fraction``, one time window."""

    fraction: float = 0.1
    start: datetime = datetime(2024, 5, 1, 16)
    hours: float = 4.0

    def settings(self, scenario: Path) -> dict:
        """The overrides that scale the paper scenario file ``scenario`` down.

        Fleet, stations and daily trips are multiplied by ``fraction`` together; the demand is
        Manhattan-only, so that SUMO (whose network is the island) and teleport serve the same
        requests. Adaptive d's window (arrivals per adjustment) is scaled too, so that it spans
        the same time as the paper's: unscaled, a 1/10-scale window of four hours would hold
        two adjustments at most.
        """
        paper = tomllib.loads(scenario.read_text())
        settings = {"start": self.start, "duration_h": self.hours,
                    "fleet.size": max(1, round(paper["fleet"]["size"] * self.fraction)),
                    "chargers.count": max(1, round(paper["chargers"]["count"] * self.fraction)),
                    "demand.trips_per_day": round(paper["demand"]["trips_per_day"]
                                                  * self.fraction, 1),
                    "demand.manhattan_only": True, "output.plots": False}
        if paper["matching"]["policy"] == "adaptive_d":
            from evsumo.scenario.model import MatchingSection

            window = paper["matching"].get("adaptive_window", MatchingSection.adaptive_window)
            settings["matching.adaptive_window"] = max(1, round(window * self.fraction))
        return settings


def column_settings(column: str, net: str) -> dict:
    """The travel model and dispatch ETAs of ``column``.

    Both SUMO columns pin ``sumo.routing = "current"`` (drives routed on SUMO's current edge
    times), so that they differ in dispatch only, whatever the default routing becomes.
    """
    if column == "teleport":
        return {"travel.model": "teleport"}
    sumo = {"travel.model": "sumo", "sumo.net": net, "sumo.mode": "meso",
            "sumo.routing": "current"}
    if column == "network":
        sumo |= {"matching.eta": "network", "charging.eta": "network"}
    return sumo


def group_name(scenario: str, column: str) -> str:
    """The batch group (run name without its seed) of one scenario in one column."""
    return f"{scenario}-{column}"


def write_plan(out: Path, column: str, names: list[str], seeds: int, scale: Scale,
               net: str) -> list[Path]:
    """The grid files of ``column`` (one per scenario) under ``out/plan/<column>/``."""
    folder = out / "plan" / column
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for name in names:
        base = SCENARIOS / f"{name}.toml"
        plan = {"batch": {"base": os.path.relpath(base, folder),
                          "name": group_name(name, column),
                          "seeds": list(range(1, seeds + 1)),
                          "set": scale.settings(base) | column_settings(column, net)}}
        path = folder / f"{name}.toml"
        path.write_text(f"# written by tools/reproduce_paper.py --net {net}: {name}, "
                        f"column {column}\n" + tomli_w.dumps(plan))
        files.append(path)
    return files


def run_plan(out: Path, columns: list[str], names: list[str], seeds: int, scale: Scale,
             net: str, jobs: int) -> None:
    """Write the plan of every column and run the columns whose plan validates, as one batch."""
    from evsumo.batch import plan_batch, run_batch, write_summary
    from evsumo.errors import EvsumoError

    runs = []
    for column in columns:
        try:
            files: list[str | Path] = [*write_plan(out, column, names, seeds, scale, net)]
            runs += plan_batch(files)
        except EvsumoError as exc:
            print(f"column {column}: not run: {exc}", file=sys.stderr, flush=True)
    if not runs:
        return
    # seed 1 of every scenario first: a run stopped early still has a full table of one seed
    runs.sort(key=lambda run: run.seed or 0)
    print(f"{len(runs)} run(s) in the plan", file=sys.stderr, flush=True)
    loads = [os.getloadavg()[0]]
    started = time.time()

    def progress(line: str) -> None:
        if "done earlier" not in line:
            loads.append(os.getloadavg()[0])
        print(line, file=sys.stderr, flush=True)

    outcomes = run_batch(runs, out / "runs", jobs=jobs, progress=progress)
    write_summary(out / "runs", runs, outcomes)
    record_call(out / CALLS, {
        "started": started, "finished": time.time(), "jobs": jobs, "cpus": os.cpu_count(),
        "columns": columns, "runs": len(runs), "ran": sum(not o.reused for o in outcomes),
        "failed": sum(o.status != "ok" for o in outcomes),
        "load_min": min(loads), "load_max": max(loads), "load_mean": float(np.mean(loads))})


#: The record of every call that ran runs: when, with how many jobs, under what load.
CALLS = "calls.json"


def record_call(path: Path, call: dict) -> None:
    """Append one call's record to ``path`` (a JSON list)."""
    earlier = json.loads(path.read_text()) if path.exists() else []
    path.write_text(json.dumps([*earlier, call], indent=2) + "\n")


def call_lines(path: Path) -> list[str]:
    """One line per recorded call that ran at least one run (``record_call``)."""
    calls = [c for c in (json.loads(path.read_text()) if path.exists() else []) if c["ran"]]
    if not calls:
        return ["- **Calls**: none recorded (runs made before the tool recorded its calls)."]
    lines = []
    for c in calls:
        day = time.strftime("%Y-%m-%d", time.gmtime(c["started"]))
        hours = "–".join(time.strftime("%H:%M", time.gmtime(c[k])) for k in ("started", "finished"))
        failed = f", {c['failed']} failed" if c["failed"] else ""
        lines.append(f"- **Call** {day} {hours} UTC: {c['ran']} of {c['runs']} runs made "
                     f"({', '.join(c['columns'])}{failed}), `--jobs {c['jobs']}` on "
                     f"{c['cpus']} CPUs; load average (1 min) {c['load_min']:.1f}–"
                     f"{c['load_max']:.1f}, mean {c['load_mean']:.1f}, sampled as runs ended.")
    return lines


def _flat(table: dict, prefix: str = "") -> dict:
    """A nested TOML table as ``{"a.b": value}``."""
    flat: dict[str, object] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            flat |= _flat(value, f"{prefix}{key}.")
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def read_run(folder: Path) -> dict | None:
    """A finished batch run in ``folder`` (``done`` marker, complete ``kpis.json``): its KPIs,
    its scenario's keys (flattened) and its wall time; None otherwise."""
    kpis = finished(folder)
    if kpis is None or not (folder / "done").exists():
        return None
    scenario = _flat(tomllib.loads((folder / "scenario.toml").read_text()))
    marker = json.loads((folder / "done").read_text())
    start = scenario["start"]
    peak = peak_kpis(folder, start if isinstance(start, datetime)
                     else datetime.fromisoformat(str(start)), int(scenario["fleet.size"]))
    return {"kpis": kpis | peak, "scenario": scenario,
            "wall_s": marker.get("wall_s", kpis.get("wall_s")), "cpu_s": marker.get("cpu_s"),
            "finished": (folder / "done").stat().st_mtime}


#: The evening peak (local hours, end exclusive) of the peak KPIs.
PEAK_HOURS = (16, 20)


def peak_kpis(folder: Path, start: datetime, fleet: int) -> dict:
    """KPIs of the evening peak of every simulated day, from a run's trips and time series:
    service and mean pickup of the requests made in it, the share of the fleet driving to,
    queued at or plugged in at a charger, and the fleet's mean SoC when the first peak starts.
    Empty if the run folder has no such tables."""
    from evsumo.compare.tables import hour_of_day
    from evsumo.domain.states import TripState

    trips_file, series_file = folder / "trips.parquet", folder / "timeseries.parquet"
    if not (trips_file.exists() and series_file.exists()):
        return {}
    low, high = PEAK_HOURS
    trips = pd.read_parquet(trips_file, columns=["request_time_s", "state", "pickup_s"])
    hour = hour_of_day(start, trips["request_time_s"].to_numpy())
    trips = trips[(hour >= low) & (hour < high)]
    series = pd.read_parquet(series_file)
    hour = hour_of_day(start, series["time_s"].to_numpy())
    series = series[(hour >= low) & (hour < high)]
    if trips.empty or series.empty:
        return {}
    served = trips["state"].to_numpy() == TripState.COMPLETED
    charging = series[["driving_to_charger", "waiting_for_charger", "charging"]].sum(axis=1)
    return {"peak_service_level": 100.0 * served.mean(),
            "peak_pickup_time_min": float(trips["pickup_s"][served].mean() / 60.0),
            "peak_at_charger_pct": 100.0 * float(charging.mean()) / fleet,
            "peak_start_soc": float(series["avg_soc"].iloc[0])}


def collect_congestion(runs_dir: Path, seeds: int) -> dict[tuple[str, str], list[dict]]:
    """The finished runs under ``runs_dir`` by (column, scenario), seeds 1..``seeds``."""
    found = {}
    for column in COLUMNS:
        for name in PAPER:
            runs = [r | {"seed": s} for s in range(1, seeds + 1)
                    if (r := read_run(runs_dir / f"{group_name(name, column)}-seed={s}"))]
            if runs:
                found[column, name] = runs
    return found


def _share_changed(kpis: dict) -> float | None:
    """Per cent of the re-ranked requests whose first car by network time is not the
    estimate's nearest."""
    requests = kpis.get("eta_match_requests")
    return 100.0 * kpis.get("eta_match_first_changed", 0) / requests if requests else None


#: KPIs that explain the tables: (key, label); a key of DERIVED is computed from the KPIs.
DETAILS = [
    ("avg_pickup_estimate_min", "pickup the dispatch expected, min (mean over served trips)"),
    ("p90_pickup_time_min", "p90 pickup min"),
    ("eta_changed_pct", "network ETA changed the first car, % of re-ranked requests"),
    ("drives_to_charger_started_per_car_per_hour", "drives to a charger started per car-hour"),
    ("energy_charged_kwh", "energy charged, kWh"),
    ("peak_at_charger_pct", "16–20 h: share of the fleet driving to, queued at or plugged in at "
                            "a charger, % (mean over the minutes)"),
    ("peak_start_soc", "fleet mean SoC when the first 16–20 h peak starts"),
]
#: DETAILS of runs whose window is more than the peak: the peak's own service and pickups.
PEAK_DETAILS = [
    ("peak_service_level", "16–20 h requests: service % (of those on the network)"),
    ("peak_pickup_time_min", "16–20 h requests: pickup min"),
]
DERIVED = {"eta_changed_pct": _share_changed}


def _values(runs: list[dict], key: str) -> np.ndarray:
    values = [DERIVED[key](r["kpis"]) if key in DERIVED else r["kpis"].get(key) for r in runs]
    return np.array([float(v) for v in values if v is not None])


def _mean_std(runs: list[dict], key: str) -> str:
    """``mean ± std`` of ``key`` over ``runs``; ``not run``, or ``n/a`` where it is undefined."""
    values = _values(runs, key)
    if not runs:
        return "not run"
    if not values.size:
        return "n/a"
    spread = f" ± {values.std(ddof=1):.2f}" if values.size > 1 else ""
    return f"{values.mean():.2f}{spread}"


def _told_apart(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether Welch's t-test tells the seeds of ``a`` and ``b`` apart at 5% (2+ seeds each)."""
    if a.size < 2 or b.size < 2:
        return False
    if np.allclose(a, a[0]) and np.allclose(b, b[0]):
        return bool(a[0] != b[0])
    return bool(stats.ttest_ind(a, b, equal_var=False).pvalue < 0.05)


def _difference(a: np.ndarray, b: np.ndarray) -> str:
    """Mean of ``a`` minus mean of ``b``, starred when the seeds tell them apart."""
    if not a.size or not b.size:
        return "–"
    return f"{a.mean() - b.mean():+.2f}" + (" *" if _told_apart(a, b) else "")


def _verdict(a: np.ndarray, b: np.ndarray, paper: float) -> str:
    """``_difference`` of A and B, and whether it agrees with the paper's difference."""
    text = _difference(a, b)
    if text == "–":
        return text
    if not _told_apart(a, b):
        return f"{text} (not told apart)"
    return f"{text} ({'holds' if np.sign(a.mean() - b.mean()) == np.sign(paper) else 'reversed'})"


def _relative(text: str) -> str:
    """``text`` with a path into the project (``.../networks/NAME/traffic.toml``) made relative."""
    return re.sub(r"\S*/(networks/)", r"\1", text)


def scale_lines(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """What the runs were, read from their scenario files: the scale, per column the travel
    model, the traffic profile, runs and wall time. An error if one column mixes scales."""
    lines = []
    for column, heading in COLUMNS.items():
        runs = [r for (c, _), rs in kpis.items() if c == column for r in rs]
        if not runs:
            lines.append(f"- **{heading}**: not run.")
            continue
        seen = {k: sorted({str(r["scenario"].get(k)) for r in runs}) for k in SCALE_KEYS}
        mixed = [k for k in ("start", "duration_h", "demand.trips_per_day",
                             "demand.manhattan_only") if len(seen[k]) > 1]
        if mixed:
            raise SystemExit(f"column {column}: runs of several scales ({mixed[0]}: "
                             f"{', '.join(seen[mixed[0]])}); use another --out")
        first = runs[0]["scenario"]
        travel = first.get("travel.model")
        if travel == "sumo":
            routing = " / ".join(sorted({str(r["scenario"].get("sumo.routing")) for r in runs}))
            travel = (f"SUMO {first.get('sumo.mode')} on `{first.get('sumo.net')}`, "
                      f"sumo.routing = {routing!r}, "
                      f"matching.eta = {first.get('matching.eta', 'estimate')!r}, "
                      f"charging.eta = {first.get('charging.eta', 'estimate')!r}")
            profiles = sorted({_relative(r["kpis"].get("traffic_profile") or "none")
                               for r in runs})
            travel += "; traffic profile: " + " / ".join(profiles)
        else:
            travel = (f"teleport, Haversine × {first.get('travel.correction_factor')} at "
                      f"{first.get('travel.speed_mph')} mph")
        walls = np.array([float(r["wall_s"]) for r in runs])
        cpus = np.array([float(r["cpu_s"]) for r in runs if r.get("cpu_s") is not None])
        cpu = (f"{cpus.mean():.1f} s CPU (min {cpus.min():.1f}, max {cpus.max():.1f})"
               if cpus.size else "CPU not recorded")
        process = "the worker process" + (", SUMO included" if first.get("travel.model") == "sumo"
                                          else "")
        requests = np.mean([float(r["kpis"].get("requests_in_demand", np.nan)) for r in runs])
        dropped = np.mean([float(r["kpis"].get("trips_dropped_off_network") or 0) for r in runs])
        ended = [time.strftime("%Y-%m-%d %H:%M", time.gmtime(r["finished"])) for r in runs]
        lines.append(f"- **{heading}**: {travel}. {len(runs)} runs, finished {min(ended)} to "
                     f"{max(ended)} UTC; per run on average {walls.mean():.1f} s wall and "
                     f"{cpu} of {process}; {requests:,.0f} requests "
                     f"per run, {dropped:.1f} of them dropped off the network by the snap "
                     "(counted as not served: the service level is over every request).")
    runs = [r for rs in kpis.values() for r in rs]
    if runs:
        s = runs[0]["scenario"]
        fleets = sorted({int(r["scenario"]["fleet.size"]) for r in runs})
        by_table: dict[str, set[int]] = {}
        for (_, name), rs in kpis.items():
            by_table.setdefault(PAPER[name][0], set()).update(
                int(r["scenario"]["chargers.count"]) for r in rs)
        chargers = " / ".join(f"{'/'.join(map(str, sorted(counts)))} (Table {table})"
                              for table, counts in sorted(by_table.items()))
        lines.insert(0, f"- **Scale** (read from the runs): {s['duration_h']:g} h from "
                        f"{s['start']}, "
                        f"{', '.join(map(str, fleets))} EVs, "
                        f"{chargers} stations × {s['chargers.posts']} "
                        f"posts, {s['demand.trips_per_day']:,} trips per day "
                        f"(TLC-calibrated synthetic"
                        f"{', Manhattan-only' if s['demand.manhattan_only'] else ''}).")
    return lines


def congestion_tables(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """Per paper table and metric: a Markdown table of the policies, paper beside each column."""
    lines = []
    heads = ["policy", "paper", *COLUMNS.values(), "network − estimate"]
    for table, title in [("3", "Table 3 (67 chargers at full scale)"),
                         ("4", "Table 4 (270 chargers at full scale)")]:
        lines += [f"### {title}", ""]
        for index, (key, metric) in enumerate(METRICS):
            lines += [f"**{metric}**", "", "| " + " | ".join(heads) + " |",
                      "|---" * len(heads) + "|"]
            for name, (t, label, paper) in PAPER.items():
                if t != table:
                    continue
                runs = {c: kpis.get((c, name), []) for c in COLUMNS}
                cells = [label, f"{paper[index]:.2f}", *(_mean_std(r, key) for r in runs.values()),
                         _difference(_values(runs["network"], key),
                                     _values(runs["estimate"], key))]
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
    return lines


def detail_tables(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """Per KPI of DETAILS: a Markdown table of the twelve scenarios in every column."""
    lines = []
    heads = ["table", "policy", *COLUMNS.values()]
    windows = {(str(r["scenario"]["start"])[11:16], float(r["scenario"]["duration_h"]))
               for runs in kpis.values() for r in runs}
    peak = (f"{PEAK_HOURS[0]:02d}:00", float(PEAK_HOURS[1] - PEAK_HOURS[0]))
    for key, label in DETAILS + (PEAK_DETAILS if windows - {peak} else []):
        lines += [f"**{label}**", "", "| " + " | ".join(heads) + " |", "|---" * len(heads) + "|"]
        for name, (table, policy, _) in PAPER.items():
            cells = [table, policy, *(_mean_std(kpis.get((c, name), []), key) for c in COLUMNS)]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def paired_lines(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """Network − estimate dispatch run by run (same scenario and seed, so the same demand),
    pooled per paper table and over both: mean ± std of the differences and a paired t-test.
    A pair whose runs have the same seed and table KPIs as one already counted (two scenarios
    whose runs do not differ) is counted once."""
    def fingerprint(run: dict) -> tuple:
        return tuple(run["kpis"].get(k) for k, _ in METRICS)

    heads = ["pairs of", "metric", "pairs", "network − estimate, mean ± std", "p (paired t)",
             "network lower in"]
    lines = ["| " + " | ".join(heads) + " |", "|---" * len(heads) + "|"]
    for key, metric in METRICS:
        for tables, title in [("3", "Table 3"), ("4", "Table 4"), ("34", "both tables")]:
            seen, diffs = set(), []
            for name, (table, _, _) in PAPER.items():
                if table not in tables:
                    continue
                estimate = {r["seed"]: r for r in kpis.get(("estimate", name), [])}
                for r in kpis.get(("network", name), []):
                    e = estimate.get(r["seed"])
                    if e is None or None in (e["kpis"].get(key), r["kpis"].get(key)):
                        continue
                    same = (r["seed"], fingerprint(e), fingerprint(r))
                    if same not in seen:
                        seen.add(same)
                        diffs.append(r["kpis"][key] - e["kpis"][key])
            d = np.array(diffs, float)
            if d.size < 2:
                continue
            test = stats.ttest_1samp(d, 0.0).pvalue if np.ptp(d) > 0 else float("nan")
            shown = "< 0.001" if test < 0.001 else f"{test:.3f}"
            lines.append(f"| {title} | {metric} | {d.size} | {d.mean():+.2f} ± "
                         f"{d.std(ddof=1):.2f} | {shown} | {np.count_nonzero(d < 0)} |")
    return lines


def conclusion_lines(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """The paper's conclusions, each as the difference A − B per column."""
    heads = ["paper's conclusion", "metric", "paper A − B", *COLUMNS.values()]
    labels = dict(METRICS)
    lines = ["| " + " | ".join(heads) + " |", "|---" * len(heads) + "|"]
    for table, a, b, key, text in CONCLUSIONS:
        index = [k for k, _ in METRICS].index(key)
        paper = PAPER[a][2][index] - PAPER[b][2][index]
        cells = [f"Table {table}: {text} (A = {PAPER[a][1]}, B = {PAPER[b][1]})", labels[key],
                 f"{paper:+.2f}"]
        cells += [_verdict(_values(kpis.get((c, a), []), key),
                           _values(kpis.get((c, b), []), key), paper) for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def paired_cpu_lines(kpis: dict[tuple[str, str], list[dict]]) -> list[str]:
    """CPU seconds of network over estimate dispatch, run by run (same scenario and seed)."""
    ratios = []
    for (column, name), runs in kpis.items():
        if column != "network":
            continue
        estimate = {r["seed"]: r["cpu_s"] for r in kpis.get(("estimate", name), [])}
        ratios += [r["cpu_s"] / estimate[r["seed"]] for r in runs
                   if r.get("cpu_s") and estimate.get(r["seed"])]
    if not ratios:
        return ["From the batch: no pair of runs with their CPU seconds recorded.", ""]
    q = np.percentile(ratios, [0, 50, 100])
    return [f"From the batch: CPU seconds of network over estimate dispatch, run by run (same "
            f"scenario and seed, {len(ratios)} pairs): median {q[1]:.2f}×, range "
            f"{q[0]:.2f}–{q[2]:.2f}× (CPU seconds of the worker process, SUMO included: less "
            "sensitive to the other sessions' load than wall seconds).", ""]


def eta_cost_lines(path: Path) -> list[str]:
    """The network-vs-estimate measurements of ``--eta-cost`` (``eta_cost.json``), if made."""
    if not path.exists():
        return ["No separate back-to-back pair (`--eta-cost SCENARIO` makes one)."]
    lines = []
    for cost in json.loads(path.read_text()):
        lines += [f"`{cost['command']}`: {cost['scenario']}, seed {cost['seed']}, "
                  f"{cost['settings']}; measured {cost['measured']} (UTC) on this machine, load "
                  f"average {cost['load_before']:.1f} before and {cost['load_after']:.1f} after; "
                  "CPU seconds of the child process (SUMO runs inside it through libsumo).", "",
                  "| dispatch | mean pickup min | p90 pickup min | service % | CPU s | wall s |",
                  "|---|---|---|---|---|---|"]
        for eta in ("estimate", "network"):
            r = cost["runs"].get(eta)
            lines.append(f"| {eta} | not run | | | | |" if r is None else
                         f"| {eta} | {r['avg_pickup_time_min']:.2f} | "
                         f"{r['p90_pickup_time_min']:.2f} | {r['service_level']:.2f} | "
                         f"{r['cpu_s']:.1f} | {r['wall_s']:.1f} |")
        if all(e in cost["runs"] for e in ("estimate", "network")):
            est, net = cost["runs"]["estimate"], cost["runs"]["network"]
            lines.append(f"\nNetwork / estimate: mean pickup "
                         f"{net['avg_pickup_time_min'] / est['avg_pickup_time_min']:.3f}, "
                         f"CPU {net['cpu_s'] / est['cpu_s']:.2f}×.")
        lines.append("")
    return lines


def kept_discussion(doc: Path) -> list[str]:
    """The hand-written discussion block of the existing document (markers included)."""
    if doc.exists():
        text = doc.read_text()
        start, end = text.find(DISCUSSION_START), text.find(DISCUSSION_END)
        if 0 <= start < end:
            return text[start:end + len(DISCUSSION_END)].splitlines()
    return [DISCUSSION_START, "", "(No discussion written yet.)", "", DISCUSSION_END]


def congestion_markdown(kpis: dict[tuple[str, str], list[dict]], net: str, eta_cost: Path,
                        calls: Path, discussion: list[str], out: str = "runs/congestion",
                        options: str = "", seeds: int = 3) -> str:
    """The whole of docs/congestion-results.md from the collected runs, the recorded
    ``--eta-cost`` measurements and calls; ``out`` (relative to the project) and ``options``
    (the call's options other than --net, --seeds, --jobs, --collect) and ``seeds`` go into its
    commands."""
    lines = [
        "# The paper's tables under congestion",
        "",
        "<!-- Written by tools/reproduce_paper.py --net from run folders: edit the tool, or the "
        "discussion block, not the tables. -->",
        "",
        "Tables 3 and 4 of the paper (Zhang & Varma) beside its scenarios "
        "(`scenarios/paper/`, paper mode) run by evsumo at the scale and over the window "
        "stated under *The runs*, in up to three columns: "
        "teleport (the paper's travel model), SUMO meso with dispatch on the teleport estimate, "
        "and SUMO meso with dispatch on network travel times (`matching.eta = \"network\"`, "
        "`charging.eta = \"network\"`). Regenerate it with",
        "",
        "```",
        f"python tools/reproduce_paper.py --net {net}{options} --seeds {seeds} --jobs 1"
        "   # with EVSUMO_DATA set",
        f"python tools/reproduce_paper.py --net {net}{options} --collect   # only this document",
        "```",
        "",
        f"The runs are an `evsumo batch` plan (`{out}/plan/`, one grid file per column "
        f"and scenario) run into `{out}/runs/`; finished runs are reused and an "
        "interrupted call resumes. Everything below the runs' description is computed from "
        "those run folders, except the discussion at the end, which is hand-written.",
        "",
        "## The runs",
        "",
        *scale_lines(kpis),
        *call_lines(calls),
        "",
        "## Tables 3 and 4",
        "",
        "Cells: mean ± sample standard deviation over the seeds; *paper* is the paper's "
        "three-day figure at full scale. *network − estimate*: difference of the means, `*` "
        "when Welch's t-test tells the two apart at 5%; – where either is missing. *n/a*: the "
        "KPI is undefined in those runs (no drive to a charger arrived).",
        "",
        *congestion_tables(kpis),
        "## Network against estimate dispatch, run by run",
        "",
        "The two SUMO columns run the same scenarios with the same seeds, so the same requests: "
        "their difference per run is free of the demand's seed-to-seed spread that the "
        "tables' standard deviations carry. *network lower in*: pairs whose network value is "
        "the lower one.",
        "",
        *paired_lines(kpis),
        "",
        "## What the dispatch expected, and charging at the peak",
        "",
        "KPIs that explain the tables, mean ± std over the seeds as above. *n/a*: undefined in "
        "those runs (no network ETA in a column dispatching on the estimate; no charge).",
        "",
        *detail_tables(kpis),
        "## The paper's conclusions, column by column",
        "",
        "Difference of the means A − B in each column. *holds*: the seeds tell A and B apart "
        "(Welch's t-test at 5%) and the difference has the paper's sign; *reversed*: told apart, "
        "the other sign; *not told apart*: no conclusion at this number of seeds.",
        "",
        *conclusion_lines(kpis),
        "",
        "## The cost of network ETAs",
        "",
        *paired_cpu_lines(kpis),
        *eta_cost_lines(eta_cost),
        "",
        "## Discussion",
        "",
        *discussion,
        "",
    ]
    return "\n".join(lines)


def measure_eta_cost(out: Path, name: str, scale: Scale, net: str, seed: int = 1) -> None:
    """Run ``name`` with estimate then network dispatch in child processes; write their KPIs,
    CPU and wall seconds to ``out/eta_cost.json``."""
    base = SCENARIOS / f"{name}.toml"
    settings = scale.settings(base) | {"output.plots": False}
    record: dict[str, Any] = {"scenario": name, "seed": seed,
              "settings": ", ".join(f"{k} = {v}" for k, v in settings.items()
                                    if k != "output.plots"),
              "command": f"python tools/reproduce_paper.py --net {net} --eta-cost {name}",
              "measured": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
              "load_before": os.getloadavg()[0], "runs": {}}
    from evsumo.batch.plan import toml_value

    for eta in ("estimate", "network"):
        folder = out / "eta_cost" / f"{name}-{scale.fraction:g}-{scale.hours:g}h-{eta}"
        sets = settings | column_settings(eta, net) | {"seed": seed}
        cmd = [sys.executable, "-m", "evsumo", "run", str(base), "-q", "--out", str(folder),
               "--overwrite"]
        cmd += [a for k, v in sets.items() for a in ("--set", f"{k}={toml_value(v)}")]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode:
            print(f"--eta-cost {eta}: exit {done.returncode}: {done.stderr.strip()[-500:]}",
                  file=sys.stderr)
            continue
        kpis = json.loads((folder / "kpis.json").read_text())
        record["runs"][eta] = {
            "cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
            "wall_s": wall, **{k: kpis[k] for k in ("avg_pickup_time_min", "p90_pickup_time_min",
                                                     "service_level")}}
    record["load_after"] = os.getloadavg()[0]
    path = out / "eta_cost.json"
    earlier = json.loads(path.read_text()) if path.exists() else []
    same = [(r["scenario"], r["settings"]) for r in earlier]
    kept = [r for r, key in zip(earlier, same, strict=True) if key != (name, record["settings"])]
    path.write_text(json.dumps([*kept, record], indent=2) + "\n")


def _in_project(path: Path) -> str:
    """``path`` relative to the project if it is inside it, else as given."""
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(path)


def call_options(args: argparse.Namespace) -> str:
    """The options of a ``--net`` call that choose its runs and document, where not defaults."""
    defaults = {"start": "2024-05-01T16:00:00", "hours": 4.0, "scale": 0.1}
    options = [f"--{key} {getattr(args, key):g}" if isinstance(value, float)
               else f"--{key} {getattr(args, key)}"
               for key, value in defaults.items() if getattr(args, key) != value]
    if args.only:
        options.append("--only " + " ".join(args.only))
    if sorted(args.columns) != sorted(COLUMNS):
        options.append("--columns " + " ".join(args.columns))
    if _in_project(args.out) != "runs/congestion":
        options.append(f"--out {_in_project(args.out)}")
    if args.doc.resolve() != DOC:
        options.append(f"--doc {_in_project(args.doc)}")
    return "".join(f" {o}" for o in options)


def congestion_main(args: argparse.Namespace) -> int:
    """``--net``: run the plan (unless ``--collect``), then write the document."""
    scale = Scale(args.scale, datetime.fromisoformat(args.start), args.hours)
    names = args.only or list(PAPER)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.eta_cost:
        measure_eta_cost(args.out, args.eta_cost, scale, args.net)
    elif not args.collect:
        run_plan(args.out, args.columns, names, args.seeds, scale, args.net, args.jobs)
    kpis = collect_congestion(args.out / "runs", args.seeds)
    text = congestion_markdown(kpis, args.net, args.out / "eta_cost.json", args.out / CALLS,
                               kept_discussion(args.doc), _in_project(args.out),
                               call_options(args), args.seeds)
    args.doc.write_text(text)
    print(f"wrote {args.doc} from {sum(map(len, kpis.values()))} run(s)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the missing paper runs (or just collect) and print the comparison tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/paper, with --net runs/congestion)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per column, 1..N (default 3)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--collect", action="store_true", help="only print from finished runs")
    ap.add_argument("--only", nargs="*", default=None, help="scenario names to run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for every run (repeatable)")
    ap.add_argument("--net", default=None, help="SUMO network: run the congestion tables")
    ap.add_argument("--columns", nargs="+", default=list(COLUMNS), choices=list(COLUMNS),
                    help="--net: columns to run (default all)")
    ap.add_argument("--scale", type=float, default=0.1,
                    help="--net: fleet, stations and trips as a fraction of the paper's")
    ap.add_argument("--start", default="2024-05-01T16:00:00", help="--net: window start")
    ap.add_argument("--hours", type=float, default=4.0, help="--net: window length, hours")
    ap.add_argument("--doc", type=Path, default=DOC, help="--net: the document to write")
    ap.add_argument("--eta-cost", default=None, metavar="SCENARIO",
                    help="--net: time one scenario with estimate and network dispatch")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.only or ()) - set(PAPER))
    if unknown:
        ap.error(f"unknown scenario(s) {', '.join(unknown)} (known: {', '.join(PAPER)})")
    if args.net is not None:
        args.out = args.out or ROOT / "runs" / "congestion"
        if args.set:
            ap.error("--set is not used with --net (the scale has its own options)")
        return congestion_main(args)
    args.out = args.out or ROOT / "runs" / "paper"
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
