"""A tour of evsumo's Python API, in notebook cells (``# %%``; run it as a script too).

    python docs/examples/python_api_tour.py [OUT_FOLDER]

It runs the quick scenario for one simulated hour in teleport mode, looks at the tables as
DataFrames, sweeps the matching policy's d from Python, and reopens a run folder: a few seconds
in all. The test suite runs this file (tests/test_api.py), so what it shows works.
"""

# %% Set-up: the scenario file and where the runs go
import sys
from pathlib import Path

import pandas as pd

import evsumo

QUICK = Path(__file__).resolve().parents[2] / "scenarios" / "quick.toml"
OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs") / "python-api-tour"

# %% One run: a scenario file plus overrides, into a run folder
result = evsumo.run(QUICK, overrides={"duration_h": 1, "output.plots": False},
                    out=OUT / "quick-1h", overwrite=True)
print(f"run folder: {result.dir}")
print(f"service level {result.kpis['service_level']:.1f} %, "
      f"mean pickup {result.kpis['avg_pickup_time_min']:.2f} min, "
      f"{result.kpis['completed']} of {result.kpis['requests']} requests served")

# %% The tables are DataFrames, read from the run folder when asked for
trips = result.trips
served = trips[trips["outcome"] == "COMPLETED"]
by_quarter = (served.assign(quarter=(served["request_time_s"] // 900).astype(int))
              .groupby("quarter")["pickup_s"].mean().div(60).round(2))
print("mean pickup time (min) per quarter hour:")
print(by_quarter.to_string())

legs = result.legs
print("driven miles by leg kind:")
print(legs.groupby("leg", observed=True)["distance_mi"].sum().round(1).to_string())

# %% A small sweep from Python: the power-of-d policy's d
rows = []
for d in (1, 3):
    run = evsumo.run(QUICK, overrides={"duration_h": 1, "output.plots": False, "matching.d": d},
                     out=OUT / f"d={d}", overwrite=True)
    rows.append({"d": d, "service_level": run.kpis["service_level"],
                 "avg_pickup_time_min": run.kpis["avg_pickup_time_min"]})
sweep = pd.DataFrame(rows)
print(sweep.round(2).to_string(index=False))

# %% A finished run folder opens again later (a new session, another notebook)
again = evsumo.open_run(OUT / "quick-1h")
assert again.kpis["completed"] == result.kpis["completed"] and len(again.trips) == len(trips)
print(f"reopened {again.dir}: scenario {again.scenario.name!r}, "
      f"{again.scenario.duration_h:g} h, seed {again.scenario.seed}")
