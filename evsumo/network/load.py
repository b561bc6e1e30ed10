"""Reading a SUMO network file, with a clear error for a missing, truncated or foreign file."""

from __future__ import annotations

from pathlib import Path

from evsumo.errors import EvsumoError
from evsumo.region import NETWORK_MARGIN_KM, Region


def read_net(path: Path, what: str = "SUMO network"):
    """The ``sumolib.net.Net`` in ``path`` (no internal edges, no programs).

    Any failure to read it — no file, a truncated ``.gz``, not XML, XML that is not a SUMO
    network — is an :class:`EvsumoError` naming ``what`` and the file.
    """
    import sumolib

    path = Path(path)
    if not path.is_file():
        raise EvsumoError(f"{what} {path}: file not found")
    try:
        net = sumolib.net.readNet(str(path), withInternal=False, withPrograms=False)
    except Exception as exc:  # noqa: BLE001 - sumolib raises gzip, SAX and key errors alike
        detail = str(exc) or type(exc).__name__
        raise EvsumoError(f"{what} {path}: not a readable SUMO network (truncated, corrupt or "
                          f"not a .net.xml: {type(exc).__name__}: {detail})") from None
    if not net.getEdges():
        raise EvsumoError(f"{what} {path}: not a SUMO network (no edges)")
    return net


def net_region(net, path: Path) -> Region:
    """The network's lat/lon bounding box widened by :data:`NETWORK_MARGIN_KM` (needs a
    geo-referenced network)."""
    xmin, ymin, xmax, ymax = net.getBoundary()
    corners = [net.convertXY2LonLat(x, y) for x in (xmin, xmax) for y in (ymin, ymax)]
    lons, lats = zip(*corners, strict=True)
    box = Region(min(lats), max(lats), min(lons), max(lons), "")
    return box.widened(NETWORK_MARGIN_KM, f"the area of network {Path(path).name} widened by "
                       f"{NETWORK_MARGIN_KM:g} km")
