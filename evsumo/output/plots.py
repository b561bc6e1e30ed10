"""The paper's figures: the demand-curve stack plot, pickup histogram, charger map.

Time axes show the scenario's local clock time ("Wed 08:00"), legends sit outside the data, each
title names the scenario, its policies and travel model, and the map has the taxi zones or the
SUMO network as a grey backdrop (:mod:`evsumo.view.backdrop`) when one is at hand.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.dates as mdates  # noqa: E402 - the backend must be chosen first
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from evsumo.view.backdrop import Backdrop  # noqa: E402

STACK = [  # (column, label, colour) in the paper's order and colours
    ("driving_with_passenger", "driving with passenger", "tab:blue"),
    ("driving_without_passenger", "driving to pickup", "tab:orange"),
    ("idle", "idle", "lightgreen"),
    ("driving_to_charger", "driving to charger", "tab:purple"),
    ("waiting_for_charger", "waiting for charger", "darkgreen"),
    ("charging", "charging", "gold"),
]
CLOCK_FORMAT = "%a %H:%M"
BACKDROP_COLOUR = "0.8"


def run_title(scenario) -> str:
    """``scenario · matching … · charging … · … travel``: what a figure of this run shows."""
    m, c = scenario.matching, scenario.charging
    matching = m.policy + (f" (d={m.d:g})" if m.policy == "power_of_d" else "")
    travel = scenario.travel.model
    if travel == "sumo":
        travel = f"SUMO {scenario.sumo.mode} on {Path(scenario.sumo.net).name}"
    return (f"{scenario.name} · matching {matching} · charging {c.threshold}, "
            f"alpha {c.alpha:g} · {travel} travel")


def clock_times(start, seconds) -> pd.DatetimeIndex:
    """Local clock times of ``seconds`` after the scenario's ``start``."""
    return pd.Timestamp(start) + pd.to_timedelta(np.asarray(seconds, float), unit="s")


def clock_axis(ax, label: str = "local time") -> None:
    """Format the x axis of ``ax`` (datetimes) as weekday and clock time."""
    ax.xaxis.set_major_locator(mdates.AutoDateLocator(minticks=4, maxticks=10))
    ax.xaxis.set_major_formatter(mdates.DateFormatter(CLOCK_FORMAT))
    ax.set_xlabel(label)


def draw_backdrop(ax, backdrop: Backdrop | None) -> None:
    """The grey zone or road lines under a map, credited in the corner."""
    if backdrop is None:
        return
    ax.plot(backdrop.lon, backdrop.lat, color=BACKDROP_COLOUR, lw=0.5, zorder=0,
            label=backdrop.source)
    ax.annotate(backdrop.attribution, (1, 0), xycoords="axes fraction", ha="right",
                va="bottom", fontsize=6, color="0.4", xytext=(-2, 2),
                textcoords="offset points")


def demand_in_progress(trips: pd.DataFrame, times_s: np.ndarray) -> np.ndarray:
    """Requests whose (estimated) ride would be under way at each time: the paper's pink line."""
    start = np.sort(trips["request_time_s"].to_numpy())
    end = np.sort(trips["request_time_s"].to_numpy() + trips["requested_s"].to_numpy())
    return np.searchsorted(start, times_s, "right") - np.searchsorted(end, times_s, "right")


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)


def stack_plot(samples: pd.DataFrame, trips: pd.DataFrame, path: Path, scenario) -> None:
    """Write :func:`stack_figure` to ``path`` (PNG)."""
    _save(stack_figure(samples, trips, scenario), path)


def stack_figure(samples: pd.DataFrame, trips: pd.DataFrame, scenario) -> plt.Figure:
    """Cars by state (stacked), average SoC (right axis) and potential trips in progress."""
    seconds = samples["time_s"].to_numpy()
    clock = clock_times(scenario.start, seconds)
    fig, ax = plt.subplots(figsize=(12, 5))
    ax.stackplot(clock, *[samples[c].to_numpy() for c, _, _ in STACK],
                 labels=[label for _, label, _ in STACK], colors=[c for _, _, c in STACK])
    ax.plot(clock, demand_in_progress(trips, seconds), color="deeppink", lw=1.2,
            label="potential trips in progress")
    ax.set_ylabel("cars")
    ax.set_xlim(clock[0], clock[-1])
    clock_axis(ax)
    soc = ax.twinx()
    soc.plot(clock, samples["avg_soc"].to_numpy(), color="black", lw=1.5, label="average SoC")
    soc.set_ylim(0, 1)
    soc.set_ylabel("average SoC")
    handles, labels = ax.get_legend_handles_labels()
    h2, l2 = soc.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="upper center", bbox_to_anchor=(0.5, -0.13),
              fontsize=8, ncol=4, frameon=False)
    ax.set_title(f"Fleet states — {run_title(scenario)}", fontsize=10)
    return fig


def pickup_histogram(pickup_min: np.ndarray, path: Path, scenario) -> None:
    """Frequency of pickup times (minutes)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    x = pickup_min[np.isfinite(pickup_min)]
    ax.hist(x, bins=np.arange(0, max(5.0, np.ceil(x.max() if x.size else 5)) + 1, 1.0).tolist(),
            color="tab:orange", edgecolor="white", label=f"served trips ({x.size:,})")
    ax.set_xlabel("pickup time (min)")
    ax.set_ylabel("trips")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False)
    ax.set_title(f"Pickup times\n{run_title(scenario)}", fontsize=9)
    _save(fig, path)


def charger_scatter(trips: pd.DataFrame, lat: np.ndarray, lon: np.ndarray, path: Path,
                    scenario, backdrop: Backdrop | None = None) -> None:
    """Write :func:`charger_figure` to ``path`` (PNG)."""
    _save(charger_figure(trips, lat, lon, scenario, backdrop), path)


def charger_figure(trips: pd.DataFrame, lat: np.ndarray, lon: np.ndarray, scenario,
                   backdrop: Backdrop | None = None) -> plt.Figure:
    """Charger sites (red) over a sample of pickup points (blue), on the backdrop."""
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_backdrop(ax, backdrop)
    sample = trips.iloc[:: max(1, len(trips) // 5000)]
    ax.scatter(sample.pickup_lon, sample.pickup_lat, s=1, color="tab:blue", alpha=0.4,
               label="pickups (sample)")
    ax.scatter(lon, lat, s=14, color="red", label=f"chargers ({len(lat):,})", zorder=3)
    points_lon = np.concatenate([sample.pickup_lon.to_numpy(float), lon])
    points_lat = np.concatenate([sample.pickup_lat.to_numpy(float), lat])
    pad = 0.005
    ax.set_xlim(np.nanmin(points_lon) - pad, np.nanmax(points_lon) + pad)
    ax.set_ylim(np.nanmin(points_lat) - pad, np.nanmax(points_lat) + pad)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("longitude")
    ax.set_ylabel("latitude")
    ax.set_aspect(1 / np.cos(np.radians(np.nanmean(points_lat))))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False,
              markerscale=2)
    ax.set_title(f"Charger locations\n{run_title(scenario)}", fontsize=9)
    return fig
