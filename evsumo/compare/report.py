"""The comparison's plots and its self-contained HTML report (PNG images embedded as base64)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from evsumo.compare.tables import completed  # noqa: E402
from evsumo.output.atomic import atomic_path, write_text  # noqa: E402

MODE_COLOURS = {"teleport": "tab:blue", "sumo": "tab:red"}


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def leg_scatter(pairs: pd.DataFrame, max_points: int = 20000) -> bytes:
    """SUMO leg time against the teleport estimate of the same leg, with the y = x line."""
    fig, ax = plt.subplots(figsize=(6, 6))
    shown = pairs.sample(max_points, random_state=0) if len(pairs) > max_points else pairs
    for kind, g in shown.groupby("leg"):
        ax.scatter(g["teleport_s"] / 60.0, g["sumo_s"] / 60.0, s=4, alpha=0.35, label=str(kind))
    top = float(max(shown["teleport_s"].max(), shown["sumo_s"].max()) / 60.0) if len(shown) else 1
    ax.plot([0, top], [0, top], "k--", lw=1, label="y = x")
    ax.set_xlabel("teleport estimate (min)")
    ax.set_ylabel("SUMO (min)")
    ax.set_title(f"Leg times, {len(pairs):,} legs")
    ax.legend(markerscale=3)
    return _png(fig)


def hourly_ratio(by_hour: pd.DataFrame) -> bytes:
    """Median and ratio-of-means SUMO/teleport by hour of day, with the p10-p90 band."""
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(by_hour):
        h = by_hour["hour"].to_numpy()
        ax.fill_between(h, by_hour["ratio_p10"], by_hour["ratio_p90"], color="tab:red",
                        alpha=0.15, label="p10-p90")
        ax.plot(h, by_hour["ratio_median"], "o-", color="tab:red", label="median")
        ax.plot(h, by_hour["ratio_of_means"], "s--", color="tab:gray", label="ratio of means")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("hour of day")
    ax.set_ylabel("SUMO / teleport leg time")
    ax.set_xlim(-0.5, 23.5)
    ax.legend()
    return _png(fig)


def pickup_histograms(teleport: pd.DataFrame, sumo: pd.DataFrame) -> bytes:
    """Overlaid pickup-time histograms (served trips) of both modes."""
    fig, ax = plt.subplots(figsize=(7, 4))
    data = {m: t["pickup_s"].to_numpy(float)[completed(t)] / 60.0
            for m, t in (("teleport", teleport), ("sumo", sumo))}
    finite = np.concatenate([v[np.isfinite(v)] for v in data.values()])
    top = float(np.percentile(finite, 99.5)) if finite.size else 1.0
    bins = np.linspace(0, max(top, 1.0), 50)
    for mode, v in data.items():
        ax.hist(v[np.isfinite(v)], bins=bins, alpha=0.5, color=MODE_COLOURS[mode],
                label=f"{mode} (mean {np.nanmean(v):.2f} min)" if v.size else mode)
    ax.set_xlabel("pickup time (min)")
    ax.set_ylabel("served trips")
    ax.legend()
    return _png(fig)


def service_by_hour_plot(service: pd.DataFrame) -> bytes:
    """Service level by hour of day of the request, both modes."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for mode in ("teleport", "sumo"):
        ax.plot(service["hour"], service[f"{mode}_service_pct"], "o-",
                color=MODE_COLOURS[mode], label=mode)
    ax.set_xlabel("hour of day (request)")
    ax.set_ylabel("service level (%)")
    ax.set_xlim(-0.5, 23.5)
    ax.legend()
    return _png(fig)


def _table_html(df: pd.DataFrame) -> str:
    if df.empty:
        return "<p><em>none</em></p>"
    return df.to_html(index=False, float_format=lambda v: f"{v:,.3f}", border=0,
                      classes="t", na_rep="–")


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _recorded_caveat(source: str) -> str:
    if source == "tlc":
        return "<p>Recorded values are the TLC records of these very trips.</p>"
    return (f"<p><strong>Caveat:</strong> demand source <code>{html.escape(source)}</code>: the "
            "'recorded' columns are not recordings of these trips (tlc_synth: the donor trip's "
            "speed applied to the synthetic distance), so this is a plausibility check only."
            "</p>")


STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table.t{border-collapse:collapse;font-size:90%;margin:0.5em 0 1.5em}
table.t td,table.t th{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}
img{max-width:100%;margin:0.5em 0} code{background:#f4f4f4;padding:1px 3px}"""


def write_report(result, scenario) -> Path:
    """Write ``report.html`` (tables + embedded PNGs) and the PNGs into the compare folder."""
    out: Path = result.out_dir
    t = result.tables
    s_trips = pd.read_parquet(result.sumo.run_dir / "trips.parquet")
    t_trips = pd.read_parquet(result.teleport.run_dir / "trips.parquet")
    images = {
        "compare_leg_times.png": ("SUMO vs teleport leg times", leg_scatter(t["leg_pairs"])),
        "compare_hourly_ratio.png": ("SUMO/teleport ratio by hour",
                                     hourly_ratio(t["ratio_by_hour"])),
        "compare_pickup_hist.png": ("Pickup-time histograms", pickup_histograms(t_trips,
                                                                                s_trips)),
        "compare_service_by_hour.png": ("Service level by hour",
                                        service_by_hour_plot(t["service_by_hour"])),
    }
    for name, (_, png) in images.items():
        with atomic_path(out / name) as part:
            part.write_bytes(png)
    n = result.notes
    traffic = n.get("traffic") or "no calibrated profile"
    bg = result.sumo.kpis.get("background_inserted", 0)
    head = (f"<h1>evsumo compare: {html.escape(str(n.get('scenario')))}</h1>"
            f"<p>Network <code>{html.escape(str(n.get('net')))}</code>, SUMO "
            f"{html.escape(scenario.sumo.mode)} (step {scenario.sumo.step_s:g} s), seed "
            f"{n.get('seed')}, {scenario.duration_h:g} h from {scenario.start:%Y-%m-%d %H:%M}; "
            f"traffic: {html.escape(str(traffic))}; {bg:,} background vehicles inserted.</p>"
            f"<p>Identical inputs: {n.get('trips'):,} trips "
            f"({n.get('trips_dropped_off_network')} dropped off the network in both), "
            f"{n.get('fleet_size'):,} cars (placement {n.get('fleet_placement')}; same "
            f"positions: {n.get('same_fleet_positions')}, same initial energy: "
            f"{n.get('same_initial_energy')}), same chargers: {n.get('same_chargers')}. "
            f"Wall: SUMO {n.get('sumo_wall_s', 0):.1f} s, teleport "
            f"{n.get('teleport_wall_s', 0):.1f} s.</p>"
            "<p>Leg ratios use the SUMO run's legs: SUMO's driven time over the teleport "
            "estimate of the same leg (arrived legs only). Distance bands are teleport-"
            "estimated road miles.</p>")
    def fig(name: str) -> str:
        alt, png = images[name]
        return _img(png, alt)

    err = t["error_vs_recorded"]
    sections = [
        ("KPIs", _table_html(t["kpis_side_by_side"])),
        ("Leg-time ratio SUMO / teleport", _table_html(t["ratio_overall"])
         + fig("compare_leg_times.png")),
        ("By hour of day", _table_html(t["ratio_by_hour"])
         + fig("compare_hourly_ratio.png")),
        ("By trip-distance band", _table_html(t["ratio_by_distance"])),
        ("Pickup times", _table_html(t["pickup_distribution"])
         + fig("compare_pickup_hist.png")),
        ("Service level by hour", fig("compare_service_by_hour.png")
         + _table_html(t["service_by_hour"])),
        ("Error against recorded TLC trips",
         (_recorded_caveat(n.get("demand_source", "")) + _table_html(err)) if len(err)
         else "<p>The demand carries no recorded TLC durations "
         "(use <code>demand.source = \"tlc\"</code>).</p>"),
    ]
    body = head + "".join(f"<h2>{html.escape(h)}</h2>{c}" for h, c in sections)
    path = out / "report.html"
    write_text(path, f"<!doctype html><html><head><meta charset='utf-8'><title>evsumo compare"
               f"</title><style>{STYLE}</style></head><body>{body}</body></html>\n")
    return path
