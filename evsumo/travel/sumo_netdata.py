"""What the co-simulation reads from a SUMO network file, cached by the file's content.

Reading the whole-island Manhattan network with sumolib takes ~3 CPU s, indexing its lanes
for snapping ~1 s and building its routing graph ~0.3 s, at every run start.
:func:`load_net_data` keeps the result in ``$EVSUMO_CACHE/roads`` (default
``~/.cache/evsumo/roads``), one ``.npz`` per network content (SHA-256 of the file's bytes),
sumolib version and format, and reads it back in ~0.1 s. The
arrays are stored as they were computed, so a run from the cache is the run from the file.
A cache file that cannot be read is rebuilt; one that cannot be written is skipped (the run
goes on from the file).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from evsumo import paths
from evsumo.errors import EvsumoError
from evsumo.network.load import net_region, read_net
from evsumo.output.atomic import atomic_path
from evsumo.region import Region
from evsumo.travel.sumo_routing import EdgeGraph
from evsumo.travel.sumo_snap import RoadIndex

logger = logging.getLogger(__name__)

#: bump when what is cached, or how it is computed, changes
FORMAT = 3
_GRAPH = "graph_"  # prefix of the routing graph's arrays in the file
_LOCATION = ("netOffset", "convBoundary", "origBoundary", "projParameter")


@dataclass(frozen=True)
class NetData:
    """The network as the co-simulation uses it."""

    roads: RoadIndex  # drivable lanes, for snapping
    graph: EdgeGraph  # drivable edges and their connections, for routing
    region: Region  # the network's lat/lon box, widened
    successors: dict[str, tuple[str, ...]]  # normal edge -> the edges it leads to
    speed: dict[str, float]  # normal edge -> its speed limit (m/s)


def cache_dir() -> Path:
    """Where network data is cached: ``$EVSUMO_CACHE/roads`` or ``~/.cache/evsumo/roads``."""
    return paths.cache_dir("roads")


def cache_file(net_file: Path) -> Path:
    """The cache file of ``net_file``'s content."""
    digest = hashlib.sha256(Path(net_file).read_bytes()).hexdigest()[:24]
    return cache_dir() / f"{digest}-sumolib{version('sumolib')}-v{FORMAT}.npz"


def load_net_data(net_file: Path, what: str = "sumo.net") -> NetData:
    """The :class:`NetData` of ``net_file``, from the cache when it holds it; an
    :class:`EvsumoError` naming ``what`` when the file is no usable network."""
    net_file = Path(net_file)
    if not net_file.is_file():
        raise EvsumoError(f"{what} {net_file}: file not found")
    cached = cache_file(net_file)
    try:
        return _read(cached, net_file)
    except FileNotFoundError:
        pass
    except (OSError, ValueError, KeyError, EOFError) as exc:  # damaged or foreign: rebuild
        logger.info("rebuilding the network cache %s (%s)", cached, exc)
    data = _from_net(net_file, what)
    try:
        _write(cached, data, _location(net_file))
    except (OSError, ValueError, ET.ParseError, EvsumoError) as exc:
        logger.info("network cache not written (%s); the next run reads the network again", exc)
    return data


def _from_net(net_file: Path, what: str) -> NetData:
    net = read_net(net_file, what)
    try:
        roads = RoadIndex(net)
    except EvsumoError as exc:
        raise EvsumoError(f"{what} {net_file}: {exc}") from None
    normal = [e for e in net.getEdges() if e.getFunction() == ""]
    return NetData(roads, EdgeGraph(net, roads.edge_ids, roads.edge_length),
                   net_region(net, net_file),
                   {e.getID(): tuple(t.getID() for t in e.getOutgoing()) for e in normal},
                   {e.getID(): e.getSpeed() for e in normal})


def _location(net_file: Path) -> dict[str, str]:
    """The attributes of the network's ``<location>`` element as written (sumolib has no
    getter for them); the element comes first, so the file is not read further."""
    opener = gzip.open if net_file.suffix == ".gz" else open
    with opener(net_file, "rb") as fh:
        for _, element in ET.iterparse(fh, events=("start",)):
            if element.tag == "location":
                return {key: element.get(key, "") for key in _LOCATION}
    raise ValueError(f"{net_file} has no <location> element")


def _write(path: Path, data: NetData, location: dict[str, str]) -> None:
    arrays: dict[str, Any] = dict(data.roads.arrays())
    arrays.update({_GRAPH + name: value for name, value in data.graph.arrays().items()})
    meta = {"location": location, "successors": data.successors, "speed": data.speed}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as part, open(part, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def _read(path: Path, net_file: Path) -> NetData:
    import sumolib

    with np.load(path, allow_pickle=False) as saved:
        arrays = {name: saved[name] for name in RoadIndex.SAVED}
        graph = {name[len(_GRAPH):]: saved[name] for name in saved.files
                 if name.startswith(_GRAPH)}
        meta = json.loads(str(saved["meta"]))
    location = meta["location"]
    net = sumolib.net.Net()
    net.setLocation(*(location[key] for key in _LOCATION))
    roads = RoadIndex.from_arrays(arrays, location["projParameter"])
    return NetData(roads, EdgeGraph.from_arrays(roads.edge_ids, roads.edge_length, graph),
                   net_region(net, net_file),
                   {e: tuple(to) for e, to in meta["successors"].items()},
                   {e: float(v) for e, v in meta["speed"].items()})
