"""Build a SUMO road network from OpenStreetMap with a committed recipe, and cache it.

A region ``NAME`` lives in ``networks/NAME/``: ``network.toml`` is the recipe (committed),
``NAME.net.xml.gz`` the built network and ``build/`` the intermediate files, logs and
``build.json`` (all git-ignored). A build runs netconvert twice:

1. OSM (or a SUMO net) → network, with the recipe's type maps and options;
2. the same network again, keeping only the largest strongly connected part for the recipe's
   vehicle class (so every edge reaches every other) and, optionally, capping edge speeds with an
   edge patch (netconvert 1.28 has no ``--speed.maximum``; capping in the OSM drops guessed
   signals, see docs/sumo.md).

The cache key hashes the source file's bytes, the recipe and the SUMO version: the network is
rebuilt only when one of them changes (or with ``force``).
"""

from __future__ import annotations

import gzip
import hashlib
import importlib.metadata
import json
import logging
import os
import re
import shutil
import subprocess
import time
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from xml.sax.saxutils import quoteattr

import numpy as np
import tomli_w

from evsumo.errors import EvsumoError

logger = logging.getLogger(__name__)

RECIPE_FILE = "network.toml"

#: Options for a region without a recipe of its own (same as ``networks/manhattan`` minus
#: the Manhattan-specific signal guessing); documented in ``networks/manhattan/network.toml``.
DEFAULT_OPTIONS: Mapping[str, object] = MappingProxyType({
    "geometry.remove": True,
    "junctions.join": True,
    "tls.guess-signals": True,
    "tls.discard-simple": True,
    "tls.join": True,
    "remove-edges.isolated": True,
    "keep-edges.by-vclass": "passenger",
})


@dataclass(frozen=True)
class Recipe:
    """How to build one region's network (the contents of ``networks/NAME/network.toml``)."""

    name: str
    place: str = ""
    bounds: tuple[float, ...] = ()  # west, south, east, north (WGS84), used to download by box
    data_file: str = ""  # OSM file relative to $EVSUMO_DATA, tried before a download
    type_files: tuple[str, ...] = ("osmNetconvert.typ.xml",)
    options: Mapping[str, object] = field(default_factory=lambda: dict(DEFAULT_OPTIONS))
    largest_scc: bool = True
    vclass: str = "passenger"
    speed_cap_mps: float = 0.0  # 0 = keep the speeds netconvert assigns

    def to_toml(self) -> dict:
        """The recipe as a TOML document (the inverse of :func:`load_recipe`)."""
        source: dict[str, object] = {"place": self.place, "data_file": self.data_file}
        if self.bounds:
            source["bounds"] = list(self.bounds)
        return {
            "name": self.name,
            "source": source,
            "netconvert": {"type_files": list(self.type_files), "options": dict(self.options)},
            "post": {"largest_scc": self.largest_scc, "vclass": self.vclass,
                     "speed_cap_mps": self.speed_cap_mps},
        }


@dataclass(frozen=True)
class BuildResult:
    """A built (or cached) network and its figures."""

    net: Path
    source: str
    cached: bool
    seconds: float
    counts: dict

    def summary(self) -> str:
        """One line for the terminal."""
        c = self.counts
        how = "cached" if self.cached else f"built in {self.seconds:.1f} s"
        return (f"{self.net}: {c['edges']:,} edges, {c['junctions']:,} junctions, "
                f"{c['traffic_lights']:,} traffic lights, {c['edge_km']:.1f} km "
                f"(largest SCC kept: {c['edges'] / max(c['edges_before_scc'], 1):.1%} of "
                f"{c['edges_before_scc']:,} edges; "
                f"{c['speed_capped_edges']:,} edges speed-capped) — {how}")


# --------------------------------------------------------------------------- SUMO tools


def sumo_home() -> Path:
    """SUMO_HOME of the environment if it holds SUMO's binaries, else the ``eclipse-sumo``
    wheel's (importing libsumo points SUMO_HOME at the binary-less ``sumo_data`` package)."""
    env = os.environ.get("SUMO_HOME")
    if env and (Path(env) / "bin").is_dir():
        return Path(env)
    try:
        import sumo
    except ImportError as exc:
        raise EvsumoError("SUMO not found: pip install eclipse-sumo, or set SUMO_HOME") from exc
    return Path(sumo.SUMO_HOME)


def sumo_env() -> dict[str, str]:
    """Environment for SUMO binaries: SUMO_HOME set and PROJ_LIB pointing at SUMO's proj.db."""
    env = dict(os.environ)
    home = sumo_home()
    env["SUMO_HOME"] = str(home)
    if not env.get("PROJ_LIB") and not env.get("PROJ_DATA"):
        env["PROJ_LIB"] = str(home / "data" / "proj")
    return env


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary (netconvert, netgenerate, sumo, sumo-gui)."""
    path = sumo_home() / "bin" / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if not found:
        raise EvsumoError(f"SUMO binary {name!r} not found under {sumo_home()}/bin or on PATH")
    return found


def run_sumo_tool(args: list[str], log: Path) -> None:
    """Run a SUMO binary, keep its output in ``log``; raise EvsumoError naming the failure."""
    proc = subprocess.run(args, env=sumo_env(), capture_output=True, text=True)
    log.write_text(f"$ {' '.join(args)}\n{proc.stdout}\n{proc.stderr}")
    if proc.returncode != 0:
        errors = [line for line in proc.stderr.splitlines() if line.startswith("Error")]
        detail = errors[-1] if errors else (proc.stderr.strip().splitlines() or ["?"])[-1]
        raise EvsumoError(f"{Path(args[0]).name} failed ({detail}); full log: {log}")


def option_args(options: Mapping[str, object]) -> list[str]:
    """``{"tls.join": True, "keep-edges.by-vclass": "passenger"}`` → netconvert arguments."""
    args: list[str] = []
    for key, value in options.items():
        if value is True:
            args.append(f"--{key}")
        elif value is False:
            args += [f"--{key}", "false"]
        elif isinstance(value, list | tuple):
            args += [f"--{key}", ",".join(str(v) for v in value)]
        else:
            args += [f"--{key}", str(value)]
    return args


# --------------------------------------------------------------------------- recipes


def networks_dir() -> Path:
    """Where regions live: ``$EVSUMO_NETWORKS``, the checkout's ``networks/``, or ./networks."""
    if os.environ.get("EVSUMO_NETWORKS"):
        return Path(os.environ["EVSUMO_NETWORKS"])
    checkout = Path(__file__).resolve().parents[2] / "networks"
    return checkout if checkout.is_dir() else Path.cwd() / "networks"


def load_recipe(path: Path) -> Recipe:
    """Read and validate a ``network.toml``."""
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise EvsumoError(f"cannot read network recipe {path}: {exc}") from exc
    known = {"name", "source", "netconvert", "post"}
    if unknown := set(doc) - known:
        raise EvsumoError(f"{path}: unknown sections/keys {sorted(unknown)}")
    source, conv, post = doc.get("source", {}), doc.get("netconvert", {}), doc.get("post", {})
    bounds = tuple(float(b) for b in source.get("bounds", ()))
    if bounds and len(bounds) != 4:
        raise EvsumoError(f"{path}: source.bounds must be [west, south, east, north]")
    return Recipe(
        name=str(doc.get("name", path.parent.name)),
        place=str(source.get("place", "")),
        bounds=bounds,
        data_file=str(source.get("data_file", "")),
        type_files=tuple(conv.get("type_files", ("osmNetconvert.typ.xml",))),
        options=dict(conv.get("options", DEFAULT_OPTIONS)),
        largest_scc=bool(post.get("largest_scc", True)),
        vclass=str(post.get("vclass", "passenger")),
        speed_cap_mps=float(post.get("speed_cap_mps", 0.0)),
    )


def region_recipe(name: str, root: Path | None = None, place: str = "") -> Recipe:
    """The recipe of region ``name``; a new region gets the defaults (and ``place``)."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise EvsumoError(f"network name {name!r}: use letters, digits, '.', '_' or '-'")
    path = (root or networks_dir()) / name / RECIPE_FILE
    return load_recipe(path) if path.exists() else Recipe(name=name, place=place)


def _type_file(name: str) -> Path:
    path = Path(name)
    if not path.is_absolute() and not path.exists():
        path = sumo_home() / "data" / "typemap" / name
    if not path.exists():
        raise EvsumoError(f"netconvert type map {name!r} not found (looked in {path.parent})")
    return path


# --------------------------------------------------------------------------- sources


def _is_sumo_net(path: Path) -> bool:
    return path.name.endswith((".net.xml", ".net.xml.gz"))


def resolve_source(recipe: Recipe, region_dir: Path, osm: Path | None, place: str,
                   data_dir: Path | None) -> Path:
    """The input file, in order: ``osm``; a download of ``place``; ``$EVSUMO_DATA/data_file``;
    an earlier download; a download of the recipe's place or bounds through osmnx."""
    if osm is not None:
        if not osm.is_file():
            raise EvsumoError(f"OSM file not found: {osm}")
        return osm
    if not place and recipe.data_file and data_dir is not None:
        candidate = data_dir / recipe.data_file
        if candidate.is_file():
            return candidate
    area = place or recipe.place
    download = region_dir / "build" / f"download-{_slug(area or str(recipe.bounds))}.osm.gz"
    if download.is_file():
        return download
    if not area and not recipe.bounds:
        raise EvsumoError(f"no OSM source for network {recipe.name!r}: pass --osm FILE or --place")
    return download_osm(area, recipe.bounds, download, recipe.name, recipe.data_file)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60] or "area"


def download_osm(place: str, bounds: tuple[float, ...], dest: Path, name: str = "",
                 data_file: str = "") -> Path:
    """Download the drive network of ``place`` (or ``bounds``) with osmnx as gzipped OSM XML."""
    hint = (f"pass --osm FILE, or set EVSUMO_DATA to a folder holding {data_file}, "
            if data_file else "pass --osm FILE, ")
    try:
        import osmnx as ox
    except ImportError as exc:
        raise EvsumoError(
            f"no OSM source for network {name!r}: {hint}or install osmnx "
            f"(pip install 'evsumo[osm]') to download {place or bounds!r}") from exc
    ox.settings.all_oneway = True  # save_graph_xml needs one OSM way per directed edge
    logger.info("downloading the drive network of %r with osmnx ...", place or bounds)
    try:
        if place:
            graph = ox.graph_from_place(place, network_type="drive", simplify=False)
        else:
            west, south, east, north = bounds
            graph = ox.graph_from_bbox((west, south, east, north),
                                       network_type="drive", simplify=False)
        dest.parent.mkdir(parents=True, exist_ok=True)
        plain = dest.with_suffix("")
        ox.io.save_graph_xml(graph, filepath=plain)
    except Exception as exc:  # osmnx raises many types (network, geocoding, empty result)
        raise EvsumoError(f"osmnx could not download {place or bounds!r} ({exc}); {hint}"
                          "or check the internet connection") from exc
    with open(plain, "rb") as src, gzip.open(dest, "wb") as out:
        shutil.copyfileobj(src, out)
    plain.unlink()
    return dest


# --------------------------------------------------------------------------- building


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def cache_key(recipe: Recipe, source: Path) -> str:
    """Hash of everything the built network depends on."""
    key = {
        "source_sha256": file_sha256(source),
        "type_files": [file_sha256(_type_file(t)) for t in recipe.type_files],
        "options": sorted((k, repr(v)) for k, v in recipe.options.items()),
        "largest_scc": recipe.largest_scc,
        "vclass": recipe.vclass,
        "speed_cap_mps": recipe.speed_cap_mps,
        "sumo": _sumo_version(),
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _sumo_version() -> str:
    try:
        return importlib.metadata.version("eclipse-sumo")
    except importlib.metadata.PackageNotFoundError:
        return sumo_binary("netconvert")


def net_path(name: str, root: Path | None = None) -> Path:
    """Where region ``name``'s built network is (or will be) written."""
    return (root or networks_dir()) / name / f"{name}.net.xml.gz"


def build_network(name: str, osm: Path | None = None, place: str = "", force: bool = False,
                  root: Path | None = None, data_dir: Path | None = None) -> BuildResult:
    """Build (or reuse the cached) network of region ``name``; see the module docstring."""
    t0 = time.perf_counter()
    root = root or networks_dir()
    if data_dir is None and os.environ.get("EVSUMO_DATA"):
        data_dir = Path(os.environ["EVSUMO_DATA"])
    recipe = region_recipe(name, root, place)
    region = root / name
    build_dir = region / "build"
    source = resolve_source(recipe, region, osm, place, data_dir)
    key = cache_key(recipe, source)
    out = net_path(name, root)
    meta_file = build_dir / "build.json"
    if not force and out.exists() and meta_file.exists():
        meta = json.loads(meta_file.read_text())
        if meta.get("key") == key:
            return BuildResult(out, meta["source"], True, time.perf_counter() - t0, meta["counts"])
    logger.info("building network %r from %s (log files in %s)", name, source, build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    if not (region / RECIPE_FILE).exists():
        if osm is not None and data_dir is not None and osm.resolve().is_relative_to(
                data_dir.resolve()):
            recipe = replace(recipe, data_file=str(osm.resolve().relative_to(data_dir.resolve())))
        (region / RECIPE_FILE).write_text(
            "# Recipe written by `evsumo net build`; options are explained in "
            "networks/manhattan/network.toml\n" + tomli_w.dumps(recipe.to_toml()))

    first = build_dir / "pass1.net.xml.gz"
    input_args = (["--sumo-net-file", str(source)] if _is_sumo_net(source)
                  else ["--osm-files", str(source),
                        "--type-files", ",".join(str(_type_file(t)) for t in recipe.type_files)])
    logger.info("netconvert pass 1: convert and clean")
    run_sumo_tool([sumo_binary("netconvert"), *input_args, *option_args(recipe.options),
                   "--output-file", str(first)], build_dir / "netconvert-pass1.log")

    logger.info("finding the largest strongly connected part and capping speeds")
    second_args, counts = _postprocess_args(recipe, first, build_dir)
    tmp_out = build_dir / "pass2.net.xml.gz"
    if second_args:
        logger.info("netconvert pass 2: keep those edges, apply the speed cap")
        run_sumo_tool([sumo_binary("netconvert"), "--sumo-net-file", str(first), *second_args,
                       "--output-file", str(tmp_out)], build_dir / "netconvert-pass2.log")
    else:
        shutil.copyfile(first, tmp_out)
    logger.info("counting and checking the result")
    counts.update(net_counts(tmp_out, recipe.vclass))
    if recipe.largest_scc and counts["scc_edges"] != counts["edges_vclass"]:
        raise EvsumoError(f"network {name!r} is not strongly connected after pass 2 "
                          f"({counts['scc_edges']} of {counts['edges_vclass']} edges); "
                          f"see {build_dir}")
    os.replace(tmp_out, out)
    seconds = time.perf_counter() - t0
    counts["build_s"] = round(seconds, 2)
    meta = {"key": key, "source": str(source), "recipe": asdict(recipe) | {
        "options": dict(recipe.options)}, "counts": counts}
    meta_file.write_text(json.dumps(meta, indent=2, default=str))
    return BuildResult(out, str(source), False, seconds, counts)


def _postprocess_args(recipe: Recipe, net_file: Path, build_dir: Path) -> tuple[list[str], dict]:
    """Write the keep-list and speed patch for pass 2; return its arguments and counts."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=False, withPrograms=False)
    edges = [e for e in net.getEdges() if e.getFunction() == ""]
    keep = {e.getID() for e in edges}
    args: list[str] = []
    if recipe.largest_scc:
        keep = set(largest_scc(net, recipe.vclass))
        if len(keep) < len(edges):
            keep_file = build_dir / "keep-edges.txt"
            keep_file.write_text("\n".join(sorted(keep)) + "\n")
            args += ["--keep-edges.input-file", str(keep_file)]
    capped = [e for e in edges if e.getID() in keep and e.getSpeed() > recipe.speed_cap_mps]
    if recipe.speed_cap_mps > 0 and capped:
        patch = build_dir / "speed-cap.edg.xml"
        lines = [f'    <edge id={quoteattr(e.getID())} speed="{recipe.speed_cap_mps:.2f}"/>'
                 for e in capped]
        patch.write_text("<edges>\n" + "\n".join(lines) + "\n</edges>\n")
        args += ["--edge-files", str(patch)]
    else:
        capped = []
    return args, {"edges_before_scc": len(edges), "speed_capped_edges": len(capped)}


def largest_scc(net, vclass: str = "passenger") -> list[str]:
    """Ids of the largest strongly connected set of edges a ``vclass`` vehicle can drive.

    Two edges are linked when a connection between lanes that allow ``vclass`` joins them,
    so turn restrictions count.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    usable = [e for e in net.getEdges() if e.getFunction() == "" and e.allows(vclass)]
    index = {e.getID(): i for i, e in enumerate(usable)}
    rows, cols = [], []
    for e in usable:
        for target, conns in e.getOutgoing().items():
            j = index.get(target.getID())
            if j is not None and any(c.getFromLane().allows(vclass) and c.getToLane().allows(vclass)
                                     for c in conns):
                rows.append(index[e.getID()])
                cols.append(j)
    if not usable:
        return []
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(usable), len(usable)))
    _, labels = connected_components(graph, directed=True, connection="strong")
    biggest = np.bincount(labels).argmax()
    return [e.getID() for e, lab in zip(usable, labels, strict=True) if lab == biggest]


def net_counts(path: Path, vclass: str = "passenger") -> dict:
    """Edges, junctions, traffic lights, km and the largest SCC of a built network."""
    import sumolib

    net = sumolib.net.readNet(str(path), withInternal=False, withPrograms=False)
    edges = [e for e in net.getEdges() if e.getFunction() == ""]
    usable = [e for e in edges if e.allows(vclass)]
    scc = largest_scc(net, vclass)
    return {
        "edges": len(edges),
        "edges_vclass": len(usable),
        "junctions": sum(1 for n in net.getNodes() if n.getType() != "internal"),
        "traffic_lights": len(net.getTrafficLights()),
        "edge_km": round(sum(e.getLength() for e in edges) / 1000.0, 1),
        "scc_edges": len(scc),
        "scc_share": len(scc) / len(usable) if usable else 0.0,
    }


def cached_build_info(name: str, root: Path | None = None) -> dict | None:
    """The ``build.json`` of region ``name``'s last build, if any."""
    meta = (root or networks_dir()) / name / "build" / "build.json"
    return json.loads(meta.read_text()) if meta.exists() else None


def grid_network(out: Path, number: int = 6, length: float = 200.0, lat: float = 40.75,
                 lon: float = -73.99, extra: tuple[str, ...] = ()) -> Path:
    """A netgenerate grid georeferenced (UTM) with its south-west corner at ``(lat, lon)``.

    For tests and benchmarks that need a network without OSM data; ``extra`` are further
    netgenerate options.
    """
    import pyproj

    out.parent.mkdir(parents=True, exist_ok=True)
    run_sumo_tool([sumo_binary("netgenerate"), "--grid", "--grid.number", str(number),
                   "--grid.length", str(length), "--default.lanenumber", "1", *extra,
                   "--output-file", str(out)], out.with_suffix(".log"))
    zone = int((lon + 180) // 6) + 1
    proj = f"+proj=utm +zone={zone} +ellps=WGS84 +datum=WGS84 +units=m +no_defs"
    east, north = pyproj.Proj(proj)(lon, lat)
    text = out.read_text()
    location = re.search(r"<location [^>]*/>", text).group(0)  # type: ignore[union-attr]
    conv = re.search(r'convBoundary="([^"]*)"', location).group(1)  # type: ignore[union-attr]
    fixed = (f'<location netOffset="{-east:.2f},{-north:.2f}" convBoundary="{conv}" '
             f'origBoundary="{lon:.6f},{lat:.6f},{lon:.6f},{lat:.6f}" projParameter="{proj}"/>')
    out.write_text(text.replace(location, fixed))
    return out


def resolve_net(name_or_path: str, data_dir: Path | None = None,
                root: Path | None = None) -> Path:
    """The ``.net.xml(.gz)`` a scenario names: a file path, or a region built (now if needed)."""
    if name_or_path.endswith((".net.xml", ".net.xml.gz")) or Path(name_or_path).is_file():
        path = Path(name_or_path)
        if not path.is_file():
            raise EvsumoError(f"SUMO network file not found: {path}")
        return path
    root = root or networks_dir()
    built = net_path(name_or_path, root)
    if not (root / name_or_path / RECIPE_FILE).exists() and not built.exists():
        known = sorted(p.parent.name for p in root.glob(f"*/{RECIPE_FILE}"))
        raise EvsumoError(f"unknown network {name_or_path!r}: no recipe in {root / name_or_path} "
                          f"(known: {', '.join(known) or 'none'}); build one with "
                          f"`evsumo net build {name_or_path} --osm FILE` or give a .net.xml path")
    try:
        result = build_network(name_or_path, root=root, data_dir=data_dir)
    except EvsumoError as exc:
        if built.exists():  # the source is gone but an earlier build is there: use it
            logger.warning("note: using the existing %s (%s)", built, exc)
            return built
        raise EvsumoError(f"network {name_or_path!r} is not built and cannot be: {exc}") from exc
    if not result.cached:
        logger.info("%s", result.summary())
    return result.net
