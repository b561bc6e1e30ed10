"""The batch summary: one row per run, and mean ± spread over seeds shaped like the paper's tables.

Files written to the batch folder:

- ``runs.csv`` / ``runs.parquet``: one row per run — name, group, the varied scenario keys, seed,
  status, wall time, error, and every KPI of :data:`evsumo.output.kpis.TABLE`;
- ``summary.csv`` / ``summary.parquet``: one row per group (the runs that differ only in the seed)
  with ``<kpi>_mean`` and ``<kpi>_std`` over its successful runs;
- ``summary.md``: the groups as columns and the KPIs as rows (the layout of the paper's Tables 3
  and 4), then the failed runs with their errors, then the runs one by one.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.batch.plan import RunSpec
from evsumo.batch.worker import RunOutcome
from evsumo.output.atomic import atomic_path, write_text
from evsumo.output.kpis import TABLE

KPI_KEYS = [key for key, _, _ in TABLE]
UNITS = {key: unit for key, _, unit in TABLE}
LABELS = {key: label for key, label, _ in TABLE}
PAPER_KPIS = ["avg_pickup_time_min", "avg_time_to_charger_min", "service_level",
              "workload_served"]


def varied_keys(runs: list[RunSpec]) -> list[str]:
    """The scenario keys some grid varies, in order of first appearance."""
    return list(dict.fromkeys(key for run in runs for key, _ in run.params))


def _cell(value: object) -> object:
    """A grid value as a table cell: numbers stay numbers, the rest becomes text."""
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return value
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(str(_cell(v)) for v in value) + "]"
    return str(value)


def runs_frame(runs: list[RunSpec], outcomes: list[RunOutcome]) -> pd.DataFrame:
    """One row per run, in plan order."""
    keys = varied_keys(runs)
    rows = []
    for spec, out in zip(runs, outcomes, strict=True):
        params = dict(spec.params)
        row: dict[str, object] = {"run": spec.name, "group": spec.group,
                                  "scenario": str(spec.scenario)}
        row.update({key: _cell(params.get(key)) for key in keys})
        row.update({"seed": spec.seed if spec.seed is not None else out.seed,
                    "status": out.status, "reused": out.reused, "wall_s": out.wall_s,
                    "error": out.error})
        row.update({key: out.kpis.get(key, math.nan) for key in KPI_KEYS})
        rows.append(row)
    frame = pd.DataFrame(rows)
    for key in keys:  # a column mixing numbers and text is stored as text
        if frame[key].map(lambda v: isinstance(v, str)).any():
            frame[key] = frame[key].map(lambda v: None if v is None else str(v))
    for key in KPI_KEYS:  # counts stay whole numbers beside failed runs' gaps
        values = [out.kpis[key] for out in outcomes if key in out.kpis]
        if values and all(isinstance(v, int) for v in values):
            frame[key] = frame[key].astype("Int64")
    frame["seed"] = frame["seed"].astype("Int64")
    return frame


def groups_frame(runs: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """One row per group: its varied keys, seeds, run counts and KPI mean/std over its ok runs."""
    rows = []
    for group, part in runs.groupby("group", sort=False):
        ok = part[part["status"] == "ok"]
        row = {"group": group}
        row.update({key: part[key].iloc[0] for key in keys})
        row.update({"seeds": ",".join(str(s) for s in part["seed"].dropna()),
                    "runs": len(part), "ok": len(ok), "wall_s_mean": ok["wall_s"].mean()})
        for key in KPI_KEYS:
            values = pd.to_numeric(ok[key], errors="coerce")
            row[f"{key}_mean"] = values.mean() if len(values) else math.nan
            row[f"{key}_std"] = values.std(ddof=1) if len(values) > 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _number(value: float, unit: str, whole: bool) -> str:
    text = f"{value:,.0f}" if whole else f"{value:.2f}"
    return text + ("%" if unit == "%" else "")


def _mean_std(mean: float, std: float, unit: str, whole: bool) -> str:
    if not np.isfinite(mean):
        return "–"
    text = _number(mean, unit, whole)
    return text if not np.isfinite(std) else f"{text} ± {_number(std, unit, whole)}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), line(["---"] * len(header)), *map(line, rows)])


def groups_markdown(groups: pd.DataFrame, runs: pd.DataFrame, keys: list[str]) -> str:
    """The groups as columns and the KPIs as rows, cells ``mean ± std`` over seeds."""
    header = ["", *groups["group"]]
    rows = [[key, *(("" if pd.isna(v) else v) for v in groups[key])] for key in keys]
    rows.append(["seeds (ok/runs)", *(f"{s or '–'} ({o}/{n})" for s, o, n in
                                      zip(groups["seeds"], groups["ok"], groups["runs"],
                                          strict=True))])
    for key in KPI_KEYS:
        whole = pd.api.types.is_integer_dtype(runs[key])
        label = LABELS[key] + (f" ({UNITS[key]})" if UNITS[key] not in ("", "%") else "")
        rows.append([label, *(_mean_std(m, s, UNITS[key], whole) for m, s in
                              zip(groups[f"{key}_mean"], groups[f"{key}_std"], strict=True))])
    rows.append(["wall time per run (s)", *(_mean_std(w, math.nan, "", False)
                                            for w in groups["wall_s_mean"])])
    return _table(header, rows)


def runs_markdown(runs: pd.DataFrame) -> str:
    """The runs one by one with the paper's headline KPIs."""
    header = ["run", "status", "seed", "wall (s)", *(LABELS[k] for k in PAPER_KPIS)]
    rows = [[r.run, r.status + (" (earlier)" if r.reused else ""),
             "" if pd.isna(r.seed) else r.seed, f"{r.wall_s:.1f}",
             *(_mean_std(getattr(r, k), math.nan, UNITS[k], False) for k in PAPER_KPIS)]
            for r in runs.itertuples()]
    return _table(header, rows)


def failures_markdown(runs: pd.DataFrame) -> str:
    """The failed runs with their one-line errors ('' when none failed)."""
    failed = runs[runs["status"] != "ok"]
    return "\n".join(f"- `{r.run}`: {r.error}" for r in failed.itertuples())


def write_summary(out_dir: Path, runs: list[RunSpec], outcomes: list[RunOutcome]) -> str:
    """Write the run and group tables (CSV, Parquet, Markdown); return the group Markdown."""
    keys = varied_keys(runs)
    per_run = runs_frame(runs, outcomes)
    groups = groups_frame(per_run, keys)
    for df, name in ((per_run, "runs"), (groups, "summary")):
        with atomic_path(out_dir / f"{name}.csv") as part:
            df.to_csv(part, index=False)
        with atomic_path(out_dir / f"{name}.parquet") as part:
            df.to_parquet(part, index=False)
    table = groups_markdown(groups, per_run, keys)
    failures = failures_markdown(per_run)
    ok = int((per_run["status"] == "ok").sum())
    parts = [f"# Batch {out_dir.name}: {ok}/{len(per_run)} runs ok", "", table]
    if failures:
        parts += ["", "## Failed runs", "", failures]
    parts += ["", "## Runs", "", runs_markdown(per_run), ""]
    write_text(out_dir / "summary.md", "\n".join(parts))
    return table + (f"\n\nFailed runs:\n{failures}" if failures else "")
