"""``evsumo view``'s map: one self-contained HTML file animating the fleet over a backdrop.

Plotly draws it, with plotly.js embedded in the file (several MB), so the file opens without
internet. Each frame shows the chosen cars at one time, one marker colour per car state, over
the grey taxi-zone or road backdrop and the chargers; a slider and play/pause buttons move in
time. Figures are built as plain dicts (``validate=False``): plotly's validation of hundreds of
frames costs far more than drawing them.
"""

from __future__ import annotations

from html import escape
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.domain.states import CarState
from evsumo.output.atomic import write_text
from evsumo.output.plots import BACKDROP_COLOUR, CLOCK_FORMAT, STACK, clock_times, run_title
from evsumo.view.backdrop import Backdrop
from evsumo.view.positions import Frames

STATE_COLOURS = {CarState[column.upper()]: (label, colour) for column, label, colour in STACK}
DIGITS = 5  # coordinates rounded to ~1 m: keeps the file small


def _colour(name: str) -> str:
    """A matplotlib colour name as the hex code plotly reads."""
    from matplotlib.colors import to_hex

    return to_hex(name)


def _rounded(values: np.ndarray) -> list:
    return np.round(values, DIGITS).tolist()


def _state_traces(frames: Frames, f: int) -> list[dict]:
    traces = []
    for state in CarState:
        on = frames.state[f] == state
        if not on.any():  # an empty trace would drop out of the legend
            traces.append({"x": [None], "y": [None], "text": [""]})
            continue
        traces.append({"x": _rounded(frames.lon[f, on]), "y": _rounded(frames.lat[f, on]),
                       "text": [f"car {c}" for c in frames.cars[on]]})
    return traces


def figure(frames: Frames, scenario, chargers: pd.DataFrame | None,
           backdrop: Backdrop | None) -> dict:
    """The plotly figure (a dict) of ``frames``: backdrop, chargers, one trace per car state."""
    data: list[dict] = []
    if backdrop is not None:
        data.append({"type": "scatter", "mode": "lines", "x": _rounded(backdrop.lon),
                     "y": _rounded(backdrop.lat), "name": backdrop.source,
                     "line": {"color": _colour(BACKDROP_COLOUR), "width": 1},
                     "hoverinfo": "skip"})
    if chargers is not None and len(chargers):
        data.append({"type": "scatter", "mode": "markers", "x": _rounded(chargers["lon"]),
                     "y": _rounded(chargers["lat"]), "name": f"chargers ({len(chargers):,})",
                     "marker": {"symbol": "square", "size": 8, "color": "red",
                                "line": {"width": 1, "color": "black"}},
                     "hoverinfo": "skip"})
    first_car_trace = len(data)
    for state, trace in zip(CarState, _state_traces(frames, 0), strict=True):
        label, colour = STATE_COLOURS[state]
        data.append({"type": "scatter", "mode": "markers", "name": label,
                     "marker": {"size": 6, "color": _colour(colour),
                                "line": {"width": 0.5, "color": "#333"}},
                     "hoverinfo": "text", **trace})
    car_traces = list(range(first_car_trace, len(data)))
    labels = [t.strftime(CLOCK_FORMAT) for t in clock_times(scenario.start, frames.times_s)]
    plotly_frames = [{"name": str(f), "traces": car_traces, "data": _state_traces(frames, f)}
                     for f in range(len(frames.times_s))]
    slider = {"active": 0, "currentvalue": {"prefix": "time: "}, "pad": {"t": 40},
              "steps": [{"method": "animate", "label": labels[f],
                         "args": [[str(f)], {"mode": "immediate", "frame": {"duration": 0},
                                             "transition": {"duration": 0}}]}
                        for f in range(len(labels))]}
    play = {"type": "buttons", "direction": "left", "x": 0, "y": 0, "xanchor": "left",
            "yanchor": "top", "pad": {"t": 45, "r": 10}, "showactive": False,
            "buttons": [
                {"label": "play", "method": "animate",
                 "args": [None, {"frame": {"duration": 200, "redraw": True},
                                 "transition": {"duration": 0}, "fromcurrent": True}]},
                {"label": "pause", "method": "animate",
                 "args": [[None], {"mode": "immediate", "frame": {"duration": 0}}]}]}
    lat_mid = float(np.nanmean(frames.lat)) if frames.lat.size else 40.75
    credit = backdrop.attribution if backdrop is not None else ""
    layout = {
        "title": {"text": f"Fleet over time<br><sub>{run_title(scenario)} · "
                          f"{len(frames.cars):,} cars shown</sub>"},
        "xaxis": {"title": {"text": "longitude"}, "showgrid": False},
        "yaxis": {"title": {"text": "latitude"}, "showgrid": False, "scaleanchor": "x",
                  "scaleratio": 1 / float(np.cos(np.radians(lat_mid)))},
        "legend": {"x": 1.02, "y": 1, "xanchor": "left"},
        "plot_bgcolor": "white", "height": 800, "margin": {"r": 220},
        "sliders": [slider], "updatemenus": [play],
        "annotations": [{"text": credit, "showarrow": False, "xref": "paper", "yref": "paper",
                         "x": 1, "y": 0, "xanchor": "right", "yanchor": "bottom",
                         "font": {"size": 10, "color": "#666"}}] if credit else [],
    }
    return {"data": data, "layout": layout, "frames": plotly_frames}


def write_html(fig: dict, path: Path, title: str) -> Path:
    """Write ``fig`` as one HTML file with plotly.js embedded (opens offline)."""
    import plotly.io as pio

    text = pio.to_html(fig, include_plotlyjs=True, full_html=True, validate=False,
                       auto_play=False, config={"responsive": True})
    text = text.replace("<head>", f"<head><title>{escape(title)}</title>", 1)
    write_text(Path(path), text)
    return Path(path)
