"""The oracle's day of trips repeated on consecutive days, to run the oracle scenario longer.

    python tools/daily_oracle_repeat.py [--days 2] [--out runs/oracle_repeat]   # EVSUMO_DATA set

Writes ``<out>/trips-<days>days.parquet`` (the 74,291 trips of ``$EVSUMO_DATA/oracle/``, copy k
shifted by k days) and prints the command that runs ``scenarios/oracle/oracle.toml`` (the
authors' 270 station sites and 2,101 cars) over those days. The file is derived from the data
folder: it stays under ``runs/``, outside the repository. Read the run per day with
``tools/daily_balance.py``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import pandas as pd

DAY_S = 86400.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=2, help="days of trips (default 2)")
    parser.add_argument("--out", type=Path, default=Path("runs/oracle_repeat"))
    args = parser.parse_args(argv)
    data = os.environ.get("EVSUMO_DATA")
    if not data:
        print("error: set EVSUMO_DATA to the data folder (it holds oracle/)", file=sys.stderr)
        return 2
    source = Path(data) / "oracle" / "trips-2024-05-01.parquet"
    if not source.is_file():
        print(f"error: {source} not found", file=sys.stderr)
        return 2
    if args.days < 1:
        print("error: --days must be at least 1", file=sys.stderr)
        return 2
    day = pd.read_parquet(source)
    copies = []
    for k in range(args.days):
        copy = day.copy()
        copy["request_time_s"] = copy["request_time_s"] + k * DAY_S
        copies.append(copy)
    args.out.mkdir(parents=True, exist_ok=True)
    target = (args.out / f"trips-{args.days}days.parquet").resolve()
    pd.concat(copies, ignore_index=True).to_parquet(target, index=False)
    print(f"{len(day) * args.days:,} trips over {args.days} days: {target}")
    print(f"evsumo run scenarios/oracle/oracle.toml --hours {24 * args.days} "
          f"--set 'demand.file=\"{target}\"' --no-plots --out {args.out / 'run'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
