"""The paper's figures: the demand-curve stack plot, pickup histogram, charger scatter."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

STACK = [  # (column, label, colour) in the paper's order and colours
    ("driving_with_passenger", "driving with passenger", "tab:blue"),
    ("driving_without_passenger", "driving to pickup", "tab:orange"),
    ("idle", "idle", "lightgreen"),
    ("driving_to_charger", "driving to charger", "tab:purple"),
    ("waiting_for_charger", "waiting for charger", "darkgreen"),
    ("charging", "charging", "gold"),
]


def demand_in_progress(trips: pd.DataFrame, times_s: np.ndarray) -> np.ndarray:
    """Requests whose (estimated) ride would be under way at each time: the paper's pink line."""
    start = np.sort(trips["request_time_s"].to_numpy())
    end = np.sort(trips["request_time_s"].to_numpy() + trips["requested_s"].to_numpy())
    return np.searchsorted(start, times_s, "right") - np.searchsorted(end, times_s, "right")


def stack_plot(samples: pd.DataFrame, trips: pd.DataFrame, path: Path, title: str) -> None:
    """Cars by state (stacked), average SoC (right axis) and potential trips in progress."""
    minutes = samples["time_s"].to_numpy() / 60.0
    fig, ax = plt.subplots(figsize=(12, 5))
    ax.stackplot(minutes, *[samples[c].to_numpy() for c, _, _ in STACK],
                 labels=[label for _, label, _ in STACK], colors=[c for _, _, c in STACK])
    ax.plot(minutes, demand_in_progress(trips, samples["time_s"].to_numpy()), color="deeppink",
            lw=1.2, label="potential trips in progress")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("cars")
    ax.set_xlim(minutes[0], minutes[-1])
    soc = ax.twinx()
    soc.plot(minutes, samples["avg_soc"].to_numpy(), color="black", lw=1.5, label="average SoC")
    soc.set_ylim(0, 1)
    soc.set_ylabel("average SoC")
    handles, labels = ax.get_legend_handles_labels()
    h2, l2 = soc.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="upper left", fontsize=8, ncol=2)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pickup_histogram(pickup_min: np.ndarray, path: Path) -> None:
    """Frequency of pickup times (minutes)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    x = pickup_min[np.isfinite(pickup_min)]
    ax.hist(x, bins=np.arange(0, max(5.0, np.ceil(x.max() if x.size else 5)) + 1, 1.0),
            color="tab:orange", edgecolor="white")
    ax.set_xlabel("pickup time (min)")
    ax.set_ylabel("trips")
    ax.set_title("Pickup time frequency")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def charger_scatter(trips: pd.DataFrame, lat: np.ndarray, lon: np.ndarray, path: Path) -> None:
    """Charger sites (red) over a sample of pickup points (grey)."""
    fig, ax = plt.subplots(figsize=(5, 6))
    sample = trips.iloc[:: max(1, len(trips) // 5000)]
    ax.scatter(sample.pickup_lon, sample.pickup_lat, s=1, color="0.75", label="pickups")
    ax.scatter(lon, lat, s=12, color="red", label="chargers")
    ax.set_xlabel("longitude")
    ax.set_ylabel("latitude")
    ax.set_aspect(1 / np.cos(np.radians(np.mean(lat))))
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Charger locations")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
