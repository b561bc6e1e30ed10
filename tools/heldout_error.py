"""Held-out travel-time error of teleport, SUMO with the hourly profile and SUMO spatial.

    PYTHONPATH=. python tools/heldout_error.py                 # the three held-out splits
    PYTHONPATH=. python tools/heldout_error.py --train --skip-before --spatial FILE
    PYTHONPATH=. python tools/heldout_error.py --other-max 1000 --csv errors.csv

Needs EVSUMO_DATA and the network ``--net`` (default manhattan) with its
``networks/NAME/traffic.toml`` (hourly, "before") and ``traffic_spatial.toml`` (spatial, "after";
its row is left out when the file is absent; ``--spatial FILE`` scores another such file, made
for the same network; ``--skip-before`` leaves the hourly profile out). Held-out splits
(``evsumo.calibration.records``):
the 2025-02 sample's trips picked up from ``--holdout-from`` on (default its last week, the
rows ``evsumo net calibrate-spatial`` leaves out by default), and the Manhattan trips of another
year's sample (``--other``; ``--other-max`` of them at random, seeded). Every trip is replayed in
SUMO meso once per profile (``evsumo.calibration.replay``: recorded pick-up time of day, zone ends
at random points of the zones, seed ``--seed``); the teleport model is Haversine × 1.38 at 11.21
mph on the same snapped points; all models are scored on the trips every SUMO replay drove.

``--train`` also scores the training split (the rows the fits saw), first.

Reference rows (no SUMO): "teleport, fitted like SUMO" is the teleport estimate with a factor
per local hour and the curb time fitted to the training split exactly as the spatial
calibration fits SUMO's routes (``evsumo.calibration.spatial.fit_routes``, no cells): what the
spatial profile's hourly factors and curb time would give the teleport model, so the rest of
SUMO's gain is the network's; "recorded distance / hour speed" is the recorded distance at the
training split's median speed of the hour, what a model with perfect distances but one speed per
hour scores; "log-linear on Haversine" is a least-squares fit of log duration on log Haversine
miles, hour and zone dummies on the training split, the best a point-to-point model of the noisy
zone ends does without a network. "diagnostic: ... x recorded / SUMO miles" is the last SUMO
profile's driving time (its duration less the curb time) scaled by recorded over driven miles,
plus the curb time: its error with the distance error taken out. With ``--noise-floor``,
"floor: ..." is SUMO on the same trips with the zone ends drawn again, scored against the
first draw: the error that zone ends alone give a model that is
exact between exact points; "zone-end noise x one-speed-per-hour noise" multiplies each trip's
"recorded distance / hour speed" time by its redrawn / first SUMO ratio (both noises on one trip),
and "mean of both draws" scores the mean of the two SUMO times (less
of SUMO's own per-trip spread). Prints markdown tables: overall, by hour group, by recorded
distance band, each with trip counts, and the wall and CPU seconds of every replay.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
DISTANCE_BANDS = (0.1, 1.0, 2.0, 3.0, 5.0, np.inf)
SAMPLE_2025 = "tlc/samples/yellow_tripdata_2025-02_sample5k.parquet"
SAMPLE_2022 = "tlc/samples/yellow_tripdata_2022_sample10k.csv"
SAMPLE_2015 = "tlc/samples/yellow_tripdata_2015-01_sample1k.csv"


def scores(model_s, rec_s, model_mi, rec_mi) -> dict:
    """Duration MdAPE and median bias, distance MdAPE (%), trip count."""
    rel_t, rel_d = model_s / rec_s - 1.0, model_mi / rec_mi - 1.0
    return {"trips": int(rel_t.size), "duration_mdape": np.median(np.abs(rel_t)) * 100,
            "duration_bias": np.median(rel_t) * 100,
            "distance_mdape": np.median(np.abs(rel_d)) * 100 if rel_d.size else np.nan,
            "distance_bias": np.median(rel_d) * 100 if rel_d.size else np.nan}


def table(frame: pd.DataFrame, models: dict[str, tuple], by: str | None):
    """One row per (group, model) of :func:`scores`; a model is (duration column, distance
    column or None[, reference duration column, reference distance column]), the references
    defaulting to the recorded values."""
    rows = []
    groups = [("all", frame)] if by is None else list(frame.groupby(by, observed=True))
    for key, part in groups:
        for name, (t_col, d_col, *ref) in models.items():
            ref_t, ref_d = ref or ("trip_duration_s", "trip_distance_mi")
            rec_mi = part[ref_d].to_numpy(float)
            mi = part[d_col].to_numpy(float) if d_col else np.full(len(part), np.nan)
            row = scores(part[t_col].to_numpy(float), part[ref_t].to_numpy(float), mi, rec_mi)
            rows.append({"group": str(key), "model": name, **row})
    return pd.DataFrame(rows)


def loglinear(train: pd.DataFrame, test: pd.DataFrame, hav) -> np.ndarray:
    """Durations of ``test`` from a ridge-regularised log-linear fit on ``train``."""
    zones = sorted(set(train["pickup_zone"]) | set(train["dropoff_zone"]))

    def design(t: pd.DataFrame) -> np.ndarray:
        h = hav(t)
        cols = [np.ones(len(t)), np.log(np.maximum(h, 0.05))]
        cols += [(t["hour"].to_numpy() == k).astype(float) for k in range(1, 24)]
        cols += [(t["pickup_zone"].to_numpy() == z).astype(float)
                 + (t["dropoff_zone"].to_numpy() == z).astype(float) for z in zones]
        return np.column_stack(cols)

    x = design(train)
    ridge = np.eye(x.shape[1]) * 3.0
    ridge[0, 0] = ridge[1, 1] = 0.0
    beta = np.linalg.solve(x.T @ x + ridge, x.T @ np.log(train["trip_duration_s"].to_numpy()))
    return np.exp(design(test) @ beta)


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(REPO))
    from evsumo.calibration.records import last_week, load_records, split_by_date
    from evsumo.calibration.replay import replay_trips
    from evsumo.calibration.spatial import HOUR_GROUP_NAMES, HOUR_GROUPS, fit_routes
    from evsumo.geo import haversine_mi
    from evsumo.network.build import resolve_net
    from evsumo.network.traffic import load_profile, load_spatial_profile, read_spatial_profile
    from evsumo.travel.sumo_speed import EdgeSpeedFactors, HourlySpeedFactor
    from evsumo.travel.teleport import TeleportTravel

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--net", default="manhattan")
    ap.add_argument("--sample", default=SAMPLE_2025, help="sample split by date")
    ap.add_argument("--holdout-from", default="", help="YYYY-MM-DD (default: last week)")
    ap.add_argument("--other", default=SAMPLE_2022, help="another year's sample, held out whole"
                    " ('' to skip)")
    ap.add_argument("--other-max", type=int, default=2000, help="its trips at most (random)")
    ap.add_argument("--exact", default=SAMPLE_2015, help="a sample with recorded coordinates "
                    "(no zone noise), held out whole ('' to skip)")
    ap.add_argument("--noise-floor", action="store_true",
                    help="also replay the zone splits with the points drawn again (seed + 1): "
                         "the error of SUMO against itself is the floor zone ends alone give")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--routing", default="", help="sumo.routing of the replays (default: "
                    "SumoTravel's; the docs' figures: astar)")
    ap.add_argument("--train", action="store_true", help="also score the training split")
    ap.add_argument("--spatial", type=Path, help="a spatial profile file to score instead of "
                    "the network's traffic_spatial.toml")
    ap.add_argument("--skip-before", action="store_true",
                    help="leave out SUMO with the hourly profile")
    ap.add_argument("--csv", type=Path, help="also write every table row here")
    args = ap.parse_args(argv)
    data = Path(os.environ["EVSUMO_DATA"])
    zones_dir = data / "tlc" / "taxi_zones"
    net = resolve_net(args.net, data)
    hourly = load_profile(args.net, net)
    spatial = (read_spatial_profile(args.spatial, net, args.net) if args.spatial
               else load_spatial_profile(args.net, net))
    if hourly is None and not args.skip_before:
        raise SystemExit(f"no hourly profile for {args.net}: run `evsumo net calibrate-traffic`")
    estimator = TeleportTravel("haversine", 1.38, 11.21)
    records = load_records(data / args.sample, zones_dir, seed=args.seed)
    cut = pd.Timestamp(args.holdout_from).to_pydatetime() if args.holdout_from \
        else last_week(records)
    train, week = split_by_date(records, cut)
    splits = {f"{Path(args.sample).name} before {cut:%Y-%m-%d} (training)": train} \
        if args.train else {}
    splits[f"{Path(args.sample).name} from {cut:%Y-%m-%d}"] = week
    if args.other:
        other = load_records(data / args.other, zones_dir, seed=args.seed)
        if len(other) > args.other_max:
            pick = np.random.default_rng(args.seed).choice(len(other), args.other_max,
                                                           replace=False)
            other = other.iloc[np.sort(pick)]
        splits[Path(args.other).name] = other
    if args.exact:
        splits[f"{Path(args.exact).name} (recorded coordinates)"] = load_records(
            data / args.exact, zones_dir, seed=args.seed)
    redraw = {}
    if args.noise_floor:
        again = load_records(data / args.sample, zones_dir, seed=args.seed + 1)
        redraw[f"{Path(args.sample).name} from {cut:%Y-%m-%d}"] = again[
            again["pickup"] >= pd.Timestamp(cut)]
        if args.other:
            other2 = load_records(data / args.other, zones_dir, seed=args.seed + 1)
            redraw[Path(args.other).name] = other2.loc[other.index]

    def hav(t: pd.DataFrame) -> np.ndarray:
        return haversine_mi(t["pickup_lat"].to_numpy(), t["pickup_lon"].to_numpy(),
                            t["dropoff_lat"].to_numpy(), t["dropoff_lon"].to_numpy())

    train_mph = (train["trip_distance_mi"] / (train["trip_duration_s"] / 3600)).groupby(
        train["hour"]).median()
    # the teleport estimate with an hourly factor and a curb time fitted as SUMO's routes are
    tele_train = estimator.estimate(train["pickup_lat"].to_numpy(), train["pickup_lon"].to_numpy(),
                                    train["dropoff_lat"].to_numpy(),
                                    train["dropoff_lon"].to_numpy())[1]
    tele_fit = fit_routes(tele_train[:, None], train["hour"].to_numpy(int),
                          train["trip_duration_s"].to_numpy(float))
    profiles = {} if args.skip_before else {
        "SUMO hourly (before)": HourlySpeedFactor(hourly.speed_factor)}
    if spatial is not None:
        profiles["SUMO spatial (after)"] = EdgeSpeedFactors.from_profile(spatial)
    if not profiles:
        raise SystemExit("nothing to score: no spatial profile and --skip-before")
    if hourly is not None and not args.skip_before:
        print(f"network {net.name}; hourly: {hourly.path.name} ({hourly.describe()})")
    if spatial is not None:
        print(f"spatial: {spatial.path.name} ({spatial.describe()})")
    out = []
    for split, trips in splits.items():
        trips = trips.reset_index(drop=True)
        frame = trips.copy()
        ok = np.ones(len(trips), bool)
        for k, (name, speed) in enumerate(profiles.items()):
            t0 = time.perf_counter()
            r = replay_trips(net, trips, estimator, speed_factor=speed, seed=args.seed,
                             routing=args.routing or None)
            print(f"[{split}] {name}: {len(trips):,} trips replayed, {r.wall_s:.0f} s wall, "
                  f"{r.cpu_s:.0f} s CPU, {r.unfinished} unfinished "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
            frame[f"m{k}_s"], frame[f"m{k}_mi"] = r.trips["sim_s"], r.trips["sim_mi"]
            frame["tele_s"], frame["tele_mi"] = r.trips["tele_s"], r.trips["tele_mi"]
            ok &= r.trips["ok"].to_numpy() & (r.trips["sim_s"] > 0).to_numpy() & (
                r.trips["sim_mi"] > 0).to_numpy()
        if split in redraw:  # the last profile again, on points drawn again in the same zones
            again = redraw[split].reset_index(drop=True)
            r = replay_trips(net, again, estimator, speed_factor=speed, seed=args.seed,
                             routing=args.routing or None)
            print(f"[{split}] {name} on redrawn points: {r.wall_s:.0f} s wall, "
                  f"{r.cpu_s:.0f} s CPU", flush=True)
            frame["redraw_s"], frame["redraw_mi"] = r.trips["sim_s"], r.trips["sim_mi"]
            ok &= r.trips["ok"].to_numpy() & (r.trips["sim_s"] > 0).to_numpy()
        frame["ref_tele_fit_s"] = tele_fit.durations(frame["tele_s"].to_numpy()[:, None],
                                                     frame["hour"].to_numpy(int))
        frame["ref_dist_s"] = (frame["trip_distance_mi"]
                               / train_mph.reindex(frame["hour"]).to_numpy() * 3600)
        frame["ref_loglin_s"] = loglinear(train, frame, hav)
        frame = frame[ok]
        frame["hours"] = pd.Categorical(
            [HOUR_GROUP_NAMES[HOUR_GROUPS[h]] for h in frame["hour"]], HOUR_GROUP_NAMES)
        frame["distance"] = pd.cut(frame["trip_distance_mi"], DISTANCE_BANDS, right=False,
                                   labels=["0.1-1", "1-2", "2-3", "3-5", ">=5"])
        models = {"teleport (Haversine x 1.38 / 11.21 mph)": ("tele_s", "tele_mi"),
                  **{name: (f"m{k}_s", f"m{k}_mi") for k, name in enumerate(profiles)},
                  "reference: teleport, fitted like SUMO (hour factor, curb "
                  f"{tele_fit.curb_s:.0f} s)": ("ref_tele_fit_s", None),
                  "reference: recorded distance / hour speed": ("ref_dist_s", None),
                  "reference: log-linear on Haversine": ("ref_loglin_s", None)}
        last = len(profiles) - 1  # diagnostic: the last profile's speed on recorded miles
        curb = list(profiles.values())[last].curb_s  # the curb time does not scale
        frame["speed_only_s"] = curb + (frame[f"m{last}_s"] - curb) * frame[
            "trip_distance_mi"] / frame[f"m{last}_mi"]
        models[f"diagnostic: {list(profiles)[last]} x recorded / SUMO miles"] = (
            "speed_only_s", None)
        if split in redraw:  # scored against the first draw's SUMO times, not the records
            models[f"floor: {name}, redrawn ends vs first draw"] = (
                "redraw_s", "redraw_mi", f"m{k}_s", f"m{k}_mi")
            frame["both_noises_s"] = frame["ref_dist_s"] * frame["redraw_s"] / frame[f"m{k}_s"]
            models["floor: zone-end noise x one-speed-per-hour noise"] = ("both_noises_s", None)
            frame["two_draws_s"] = (frame[f"m{k}_s"] + frame["redraw_s"]) / 2
            frame["two_draws_mi"] = (frame[f"m{k}_mi"] + frame["redraw_mi"]) / 2
            models[f"diagnostic: {name}, mean of both draws"] = ("two_draws_s", "two_draws_mi")
        for by, title in ((None, "all"), ("hours", "by local hour of pick-up"),
                          ("distance", "by recorded distance (mi)")):
            t = table(frame, models, by)
            t.insert(0, "split", split)
            t.insert(1, "by", title)
            out.append(t)
            print(f"\n### {split}: {title}\n")
            print("| group | model | trips | duration MdAPE | median bias | distance MdAPE "
                  "| median bias |")
            print("|---|---|---:|---:|---:|---:|---:|")
            for row in t.itertuples():
                dist = ("| |" if np.isnan(row.distance_mdape) else
                        f"| {row.distance_mdape:.1f}% | {row.distance_bias:+.1f}% |")
                print(f"| {row.group} | {row.model} | {row.trips:,} | {row.duration_mdape:.1f}%"
                      f" | {row.duration_bias:+.1f}% {dist}")
    if args.csv:
        pd.concat(out).to_csv(args.csv, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
