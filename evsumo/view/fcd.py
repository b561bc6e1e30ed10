"""The fleet's legs along the roads, from SUMO's floating-car data of a run (``sumo.outputs``
with ``fcd``: ``sumo_fcd.xml.gz``).

SUMO names a fleet vehicle ``f<car>.<leg number>`` (one vehicle per leg, of type
``evsumo_fleet``); each ``<timestep>`` lists every vehicle's position, in network metres unless
the run passed ``--fcd-output.geo true`` (then lon/lat). The file is read as a stream: a
quick micro run on Manhattan writes hundreds of MB of XML.
"""

from __future__ import annotations

import gzip
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError

#: ``evsumo.travel.sumo``'s names, repeated so that reading a run does not load the SUMO layer
#: (tests/test_view.py checks they agree)
FCD_FILE = "sumo_fcd.xml.gz"
FLEET_TYPE = "evsumo_fleet"


def _geo(path: Path) -> bool:
    """Whether the file's positions are lon/lat (SUMO copies its options into a header)."""
    with gzip.open(path, "rt") as fh:
        head = fh.read(20000)
    return '<fcd-output.geo value="true"/>' in head


def read_fleet_fcd(path: Path, cars: set[int] | None = None) -> pd.DataFrame:
    """Rows ``vehicle, car, time_s, x, y`` of the fleet's vehicles (of ``cars`` if given)."""
    vehicles, times, xs, ys = [], [], [], []
    t = 0.0
    try:
        with gzip.open(path) as fh:
            for event, el in ET.iterparse(fh, events=("start", "end")):
                if el.tag == "timestep":
                    if event == "start":
                        t = float(el.get("time"))
                    else:
                        el.clear()  # the step's vehicles are read: keep memory flat
                elif el.tag == "vehicle" and event == "end" and el.get("type") == FLEET_TYPE:
                    vid = el.get("id")
                    if cars is None or int(vid[1:].split(".")[0]) in cars:
                        vehicles.append(vid)
                        times.append(t)
                        xs.append(float(el.get("x")))
                        ys.append(float(el.get("y")))
    except (OSError, EOFError, ET.ParseError, TypeError, ValueError) as exc:
        raise EvsumoError(f"{path}: not a readable SUMO fcd file ({type(exc).__name__}: "
                          f"{exc})") from None
    return pd.DataFrame({"vehicle": vehicles,
                         "car": [int(v[1:].split(".")[0]) for v in vehicles],
                         "time_s": np.asarray(times, float), "x": np.asarray(xs, float),
                         "y": np.asarray(ys, float)})


def fleet_fcd_lonlat(path: Path, net_file: Path | None,
                     cars: set[int] | None = None) -> pd.DataFrame:
    """:func:`read_fleet_fcd` with ``lon``/``lat`` (network metres converted with the net)."""
    points = read_fleet_fcd(path, cars)
    if _geo(path):
        return points.assign(lon=points["x"], lat=points["y"])
    if net_file is None:
        raise EvsumoError(f"{path} holds network coordinates and the run's SUMO network is "
                          "not at hand to convert them")
    from evsumo.network.load import read_net

    net = read_net(Path(net_file))
    xy = points[["x", "y"]].to_numpy() - np.asarray(net.getLocationOffset(), float)
    lon, lat = net.getGeoProj()(xy[:, 0], xy[:, 1], inverse=True)
    return points.assign(lon=np.asarray(lon, float), lat=np.asarray(lat, float))
