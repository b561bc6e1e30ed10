"""Why the synthetic days' peak of concurrent trips (the paper's fleet size) differs from 2101.

The paper sizes its fleet to the peak number of concurrent trips of its real records: 2101 for
225,418 trips in three days (May 1-3, 2024, Wednesday to Friday). The figure compared here is
the peak per daily trip (peak / trips per day), so that volumes cancel. For every TLC sample in
``$EVSUMO_DATA/tlc/samples`` it prints what drives the peak (durations, airport and
outer-borough trips, the weekday profile), the ratio of the sample's own trips redrawn onto
three Wednesday-Friday days at the paper's volume (``resample_days``: recorded durations, real
hour of day), the ratio of TLC-calibrated synthetic days (the generator before and after the
changes of docs/demand.md), and then switches one factor at a time.

    PYTHONPATH=. EVSUMO_DATA=... python tools/fleet_peak_study.py [--seeds 5] [--boot 20]
"""

from __future__ import annotations

import argparse
import os
import time
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

import evsumo.demand.tlc_synth as tlc_synth
from evsumo.demand.tlc import load_tlc
from evsumo.demand.tlc_synth import learn_demand, peak_concurrent_trips, resample_days
from evsumo.demand.zones import TaxiZones

PAPER_FLEET = 2101
PAPER_TRIPS = 225_418
PAPER_DAYS = 3
PAPER_SPEED_MPH = 11.21
PAPER_MEAN_MI = 3.32  # the paper's table of the sample run (mean trip distance)
START = datetime(2024, 5, 1)  # a Wednesday
VOLUME = PAPER_TRIPS / PAPER_DAYS
AIRPORTS = (1, 132, 138)  # EWR, JFK, LaGuardia
SAMPLES = {
    "2025-02 (5k)": "yellow_tripdata_2025-02_sample5k.parquet",
    "2022 (10k)": "yellow_tripdata_2022_sample10k.csv",
    "2015-01 (1k)": "yellow_tripdata_2015-01_sample1k.csv",
    "2013-05-08 (137)": "yellow_tripdata_2013-05-08_sample137.csv",
}


def ratio(trips: pd.DataFrame, days: int = PAPER_DAYS) -> float:
    """Peak of concurrent trips per daily trip."""
    return peak_concurrent_trips(trips) / (len(trips) / days)


def real_ratio(sample, start, seeds, volume=VOLUME) -> np.ndarray:
    return np.array([ratio(resample_days(sample, start, volume, PAPER_DAYS, START,
                                         np.random.default_rng(s))) for s in seeds])


def synthetic_ratio(model, seeds, volume=VOLUME, days=PAPER_DAYS) -> np.ndarray:
    return np.array([ratio(model.generate(volume, days, START, np.random.default_rng(s)), days)
                     for s in seeds])


def bootstrap(sample, start, resamples) -> np.ndarray:
    """The real ratio of resamples (with replacement) of the sample: its sampling noise."""
    out = []
    for b in range(resamples):
        rng = np.random.default_rng(1000 + b)
        redrawn = sample.iloc[rng.integers(0, len(sample), len(sample))]
        out.append(ratio(resample_days(redrawn, start, VOLUME, PAPER_DAYS, START, rng)))
    return np.array(out)


@contextmanager
def generator(min_donor_speed: float, od_period_h: int):
    """The generator with its donor-speed floor and OD period set (the study's switches)."""
    saved = tlc_synth.MIN_DONOR_SPEED_MPH, tlc_synth.OD_PERIOD_H
    tlc_synth.MIN_DONOR_SPEED_MPH, tlc_synth.OD_PERIOD_H = min_donor_speed, od_period_h
    try:
        yield
    finally:
        tlc_synth.MIN_DONOR_SPEED_MPH, tlc_synth.OD_PERIOD_H = saved


def weekdays(sample: pd.DataFrame, start: datetime) -> np.ndarray:
    """Day of the week of each trip's pickup (Monday 0)."""
    day = np.datetime64(start, "D") + (sample["request_time_s"].to_numpy() // 86400).astype(
        "timedelta64[D]")
    return (day.astype(np.int64) + 3) % 7


def fmt(values: np.ndarray) -> str:
    values = np.atleast_1d(values)
    spread = f" ± {values.std():.5f}" if len(values) > 1 else ""
    return f"{values.mean():.5f}{spread} (peak {values.mean() * VOLUME:,.0f})"


def describe(name, sample, start, zones) -> dict:
    when = np.datetime64(start, "s") + sample["request_time_s"].to_numpy().astype(
        "timedelta64[s]")
    weekday = (when.astype("datetime64[D]").astype(np.int64) + 3) % 7 < 5
    hour = ((when - when.astype("datetime64[D]")) // np.timedelta64(1, "h")).astype(int)
    minutes = sample["trip_duration_s"].to_numpy() / 60
    miles = sample["trip_distance_mi"].to_numpy()
    manhattan = zones.borough_ids("Manhattan")
    pu, do = sample["pickup_zone"].to_numpy(), sample["dropoff_zone"].to_numpy()
    share = np.bincount(hour[weekday], minlength=24) / max(weekday.sum(), 1)
    return {
        "sample": name, "trips": len(sample), "weekday": int(weekday.sum()),
        "days": len(np.unique(when.astype("datetime64[D]"))),
        "mean min": minutes.mean(), "median": np.median(minutes),
        "p99": np.quantile(minutes, 0.99), ">60 min %": 100 * (minutes > 60).mean(),
        "<1 mph": int((miles / (minutes / 60) < 1).sum()),
        "mph": miles.mean() / minutes.mean() * 60,
        "airport %": 100 * (np.isin(pu, AIRPORTS) | np.isin(do, AIRPORTS)).mean(),
        "outside Manh. %": 100 * (~(np.isin(pu, manhattan) & np.isin(do, manhattan))).mean(),
        "peak h": int(share.argmax()), "peak h %": 100 * share.max(),
        "mean conc/V": minutes[weekday].mean() / 1440,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds per synthetic figure")
    parser.add_argument("--boot", type=int, default=20, help="bootstrap resamples of a sample")
    args = parser.parse_args()
    data = Path(os.environ.get("EVSUMO_DATA", ""))
    if not (data / "tlc" / "samples").is_dir():
        parser.error("set EVSUMO_DATA to the data folder (tlc/samples, tlc/taxi_zones)")
    t0 = time.perf_counter()
    seeds = range(args.seeds)
    zones = TaxiZones.load(data / "tlc" / "taxi_zones")
    folder = data / "tlc" / "samples"

    def load(name, **kw):
        return load_tlc(folder / SAMPLES[name], start=None, zones=zones,
                        rng=np.random.default_rng(0), **kw)

    paper_ratio = PAPER_FLEET / VOLUME
    paper_minutes = PAPER_MEAN_MI / PAPER_SPEED_MPH * 60
    print(f"paper: {PAPER_FLEET} / ({PAPER_TRIPS:,} / {PAPER_DAYS}) = {paper_ratio:.5f} per daily "
          f"trip; mean trip {paper_minutes:.2f} min ({PAPER_MEAN_MI} mi at {PAPER_SPEED_MPH} mph)"
          f" -> peak / mean concurrency {paper_ratio / (paper_minutes / 1440):.2f}")

    print("\n1. the samples (default load_tlc filters: <= 3 h, <= 80 mph, known zones)")
    rows, loaded = [], {}
    for name in SAMPLES:
        sample, report = load(name)
        loaded[name] = (sample, report.start)
        rows.append(describe(name, sample, report.start, zones))
    print(pd.DataFrame(rows).set_index("sample").round(4).to_string())

    print(f"\n2. peak per daily trip, 3 Wed-Fri days at {VOLUME:,.0f} trips/day "
          f"(mean ± sd over {args.seeds} seeds; bootstrap: over {args.boot} resamples of the "
          "sample)")
    for name in list(SAMPLES)[:2]:
        sample, start = loaded[name]
        real = real_ratio(sample, start, seeds)
        boot = bootstrap(sample, start, args.boot)
        conc = describe(name, sample, start, zones)["mean conc/V"]
        print(f"  {name}: real trips redrawn {fmt(real)}; bootstrap {fmt(boot)}; "
              f"peak / mean concurrency {real.mean() / conc:.2f}")
        for label, speed, period in (("generator before", 0.0, 24),
                                     ("  slow donors dropped only", 1.0, 24),
                                     ("  hourly OD only", 0.0, 1),
                                     ("generator now", 1.0, 1)):
            with generator(speed, period):
                model = learn_demand(sample, zones, start=start)
                synth = synthetic_ratio(model, seeds)
            print(f"    {label:<28} {fmt(synth)}  ({100 * (synth.mean() / real.mean() - 1):+.1f}% "
                  "against the real trips)")
    print("  2015-01 and 2013-05-08: no ratio (the 2015 trips cluster in a few hours of 20 days,"
          " the 2013 ones are a 4-minute slice)")

    print("\n3. one factor at a time (real trips redrawn, unless it says generator)")
    s25, start25 = loaded["2025-02 (5k)"]
    s22, start22 = loaded["2022 (10k)"]
    base25, base22 = real_ratio(s25, start25, seeds).mean(), real_ratio(s22, start22, seeds).mean()

    def line(label, values, base):
        print(f"  {label:<58} {fmt(values)} {100 * (values.mean() / base - 1):+6.1f}%")

    for key, base in (("2025-02 (5k)", base25), ("2022 (10k)", base22)):
        sample, start = loaded[key]
        name = key[:4]
        dow = weekdays(sample, start)
        wed_fri = sample[(dow >= 2) & (dow <= 4)]
        line(f"{name}: Wednesday-Friday trips only (the paper's days)",
             real_ratio(wed_fri, start, seeds), base)
        spread = bootstrap(wed_fri, start, args.boot)
        print(f"  {'':<58} bootstrap over its {len(wed_fri):,} trips: ± {spread.std():.5f}")
        air = np.isin(sample["pickup_zone"], AIRPORTS) | np.isin(sample["dropoff_zone"], AIRPORTS)
        line(f"{name}: without airport trips", real_ratio(sample[~air], start, seeds), base)
        manhattan, _ = load(key, manhattan_only=True)
        line(f"{name}: Manhattan-only trips", real_ratio(manhattan, start, seeds), base)
        speed = sample["trip_distance_mi"].mean() / (sample["trip_duration_s"].mean() / 3600)
        slower = sample.assign(trip_duration_s=sample["trip_duration_s"] * speed / PAPER_SPEED_MPH)
        line(f"{name}: durations x {speed / PAPER_SPEED_MPH:.3f} (mean speed "
             f"{PAPER_SPEED_MPH} mph)", real_ratio(slower, start, seeds), base)
        model = learn_demand(sample, zones, start=start)
        scaled = []
        for seed in seeds:
            trips = model.generate(VOLUME, PAPER_DAYS, START, np.random.default_rng(seed))
            mph = trips["trip_distance_mi"].mean() / (trips["trip_duration_s"].mean() / 3600)
            scaled.append(ratio(trips.assign(
                trip_duration_s=trips["trip_duration_s"] * mph / PAPER_SPEED_MPH)))
        line(f"{name}: generator, durations x {mph / PAPER_SPEED_MPH:.3f} ({PAPER_SPEED_MPH} mph)",
             np.array(scaled), base)
        line(f"{name}: generator, smoothing 0 (no independence prior)",
             synthetic_ratio(learn_demand(sample, zones, start=start, smoothing=0.0), seeds), base)
        line(f"{name}: generator, one day (not the max of three)",
             synthetic_ratio(model, seeds, days=1), base)
        line(f"{name}: generator at 5,000 trips/day (a 5k-sample-sized day)",
             synthetic_ratio(model, range(4 * args.seeds), volume=5000.0), base)
    for hours in (24.0, 1e9):
        longer, report = load("2022 (10k)", max_duration_h=hours)
        extra = int((longer["trip_duration_s"] > 3 * 3600).sum())
        line(f"2022: meters left running kept (<= {hours:g} h: {extra} trips > 3 h)",
             real_ratio(longer, report.start, seeds), base22)
    day = np.datetime64(start22, "D") + (s22["request_time_s"].to_numpy() // 86400).astype(
        "timedelta64[D]")
    month = day.astype("datetime64[M]").astype(np.int64) % 12 + 1
    spring = (month >= 4) & (month <= 6)
    line(f"2022: April-June trips only ({spring.sum():,}; small: see 4.)",
         real_ratio(s22[spring], start22, seeds), base22)
    longer, report = load("2022 (10k)", max_duration_h=24.0)
    speed = longer["trip_distance_mi"].mean() / (longer["trip_duration_s"].mean() / 3600)
    line(f"2022: <= 24 h kept and mean speed {speed:.2f} -> {PAPER_SPEED_MPH} mph",
         real_ratio(longer.assign(trip_duration_s=longer["trip_duration_s"] * speed
                                  / PAPER_SPEED_MPH), report.start, seeds), base22)
    dow = weekdays(longer, report.start)
    line("2022: the same, Wednesday-Friday trips only",
         real_ratio(longer[(dow >= 2) & (dow <= 4)].assign(
             trip_duration_s=longer["trip_duration_s"] * speed / PAPER_SPEED_MPH),
             report.start, seeds), base22)

    print("\n4. sample size: the 2022 sample cut to n trips (10 random cuts each; mean ± sd)")
    for n in (5000, 2500, 1000):
        real, synth = [], []
        for cut in range(10):
            rng = np.random.default_rng(2000 + cut)
            part = s22.iloc[np.sort(rng.choice(len(s22), n, replace=False))]
            real.append(real_ratio(part, start22, range(1)).mean())
            synth.append(synthetic_ratio(learn_demand(part, zones, start=start22), range(1)).mean())
        real, synth = np.array(real), np.array(synth)
        print(f"  n = {n:>5,}: real trips redrawn {fmt(real)}; generator {fmt(synth)}; "
              f"generator - real {np.mean(synth - real):+.5f} ± {np.std(synth - real):.5f}")
    print(f"\npaper {paper_ratio:.5f}; measured {datetime.now():%Y-%m-%d %H:%M}, "
          f"load {os.getloadavg()[0]:.1f}, {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
