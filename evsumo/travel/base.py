"""The travel-model interface: what the engine and the policies may ask of any travel model.

Modelled on RidePy's ``TransportSpace`` (``d``/``t``, ``interp_*``, ``random_point``): a travel
model is a space of WGS84 ``(lat, lon)`` points with

* distances and times between points: :meth:`TravelModel.estimate` (cheap, vectorised), and
  over the network with its current travel times, :meth:`TravelModel.eta_to` (many cars to one
  point) and :meth:`TravelModel.eta_from` (one car to many points);
* its points: :meth:`TravelModel.snap` moves points onto it, :meth:`TravelModel.random_points`
  draws points uniformly on it, :attr:`TravelModel.region` bounds it, and
  :attr:`TravelModel.ranking_minkowski_p` names the plane geometry that ranks stations;
* drives: a :class:`Leg`, which the engine waits on (``leg.done`` fires a :class:`LegResult`
  on arrival); :meth:`TravelModel.where` tells where a driving car is (RidePy's
  ``interp_time``), :meth:`TravelModel.interrupt` stops it there;
* reporting: :meth:`TravelModel.stats`, :meth:`TravelModel.notes` and the files it writes into
  the run folder, :meth:`TravelModel.run_files`.

A model that needs road positions (SUMO) keeps them itself, keyed by car id, and may return
its own subclass of :class:`Leg` to keep per-leg state. Every method a model may leave out has
a default here; the engine calls them all without asking which model runs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import simpy
from numpy.typing import ArrayLike

from evsumo.errors import EvsumoError
from evsumo.geo import uniform_on_sphere
from evsumo.region import Region


class LegResult(NamedTuple):
    """How a leg ended: distance driven, time taken, where the car is now.

    ``failed`` is ``None`` for a normal arrival, else a short reason (``"unroutable"``,
    ``"vanished"``, ...); the car then stands at ``(lat, lon)``, which may not be the target.
    """

    distance_mi: float
    duration_s: float
    lat: float
    lon: float
    failed: str | None = None


@dataclass(eq=False, slots=True)
class Leg:
    """One drive of one car, from its position to a target (a model may subclass it to keep
    its own per-leg state, as :class:`~evsumo.travel.sumo.SumoLeg`)."""

    car: int
    kind: str  # "pickup" | "trip" | "to_charger"
    start_s: float
    origin: tuple[float, float]
    dest: tuple[float, float]
    estimate_mi: float
    estimate_s: float
    done: simpy.Event


@dataclass(frozen=True)
class SnapResult:
    """Points moved onto the model's space; ``ok`` is False where a point is off the network."""

    lat: np.ndarray
    lon: np.ndarray
    ok: np.ndarray
    offset_m: np.ndarray


class TravelModel(ABC):
    """Interface shared by :class:`~evsumo.travel.teleport.TeleportTravel`,
    :class:`~evsumo.travel.sumo.SumoTravel` and any model a user adds."""

    #: the model's name, as ``travel.model`` and the KPI ``travel_model`` give it
    name: str = "abstract"
    #: the area trip ends, stations and cars must lie in (None: anywhere); see evsumo.region
    region: Region | None = None

    @property
    def ranking_minkowski_p(self) -> int:
        """The Minkowski p of the local-plane miles that rank stations by closeness
        (:class:`~evsumo.domain.fleet.Chargers`): 1 for Manhattan-like distances, 2 for
        Euclidean. Default: 2."""
        return 2

    # ------------------------------------------------------------------ lifecycle

    def start(self, env: simpy.Environment, run_dir: Path | None = None) -> None:  # noqa: B027
        """Bind to the SimPy environment before the run (SUMO: start libsumo); files the model
        writes go to ``run_dir`` (None: nowhere)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources after the run and write the model's last files; idempotent."""

    # ------------------------------------------------------------------ the space

    @abstractmethod
    def estimate(self, lat0: ArrayLike, lon0: ArrayLike, lat1: ArrayLike, lon1: ArrayLike
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Cheap vectorised ``(distance_mi, time_s)`` estimates from ``(lat0, lon0)`` to
        ``(lat1, lon1)``; arguments broadcast like numpy arrays. Matching, reserves and fleet
        sizing rank with these; a drive may take longer (SUMO)."""

    def snap(self, lat: ArrayLike, lon: ArrayLike) -> SnapResult:
        """Move points onto the model's space; ``ok`` is False where a point is too far from
        it. Default: every point as it is (a model that drives anywhere)."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        return SnapResult(lat, lon, np.ones(lat.shape, bool), np.zeros(lat.shape))

    def random_points(self, count: int, bounds: tuple[float, float, float, float],
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``count`` points uniform on the sphere over the part of ``bounds``
        ``(lat_min, lat_max, lon_min, lon_max)`` that :meth:`snap` accepts (uniform
        placement of cars and stations). Default: uniform over the whole box."""
        return uniform_on_sphere(count, bounds, rng)

    def eta_to(self, cars: np.ndarray, lat: np.ndarray, lon: np.ndarray, dest_lat: float,
               dest_lon: float) -> tuple[np.ndarray, np.ndarray]:
        """``(distance_mi, time_s)`` over the network *now* (current travel times) from each of
        ``cars``, standing or driving at ``(lat, lon)``, to one point (``matching.eta =
        "network"`` re-ranks the nearest candidates of a request with it). Default: the
        :meth:`estimate`, for a model whose estimate is its network."""
        return self.estimate(lat, lon, dest_lat, dest_lon)

    def eta_from(self, car: int, lat: float, lon: float, dest_lat: np.ndarray,
                 dest_lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(distance_mi, time_s)`` over the network *now* from ``car`` at ``(lat, lon)`` to
        each of several points (``charging.eta = "network"`` re-ranks stations with it).
        Default: the :meth:`estimate`."""
        return self.estimate(lat, lon, dest_lat, dest_lon)

    # ------------------------------------------------------------------ drives

    def place(self, car: int, lat: float, lon: float) -> None:  # noqa: B027 - optional hook
        """Tell the model a car stands (parked) at ``(lat, lon)``; called before its first drive."""

    @abstractmethod
    def drive(self, car: int, kind: str, origin: tuple[float, float],
              dest: tuple[float, float]) -> Leg:
        """Start a drive of ``car`` now (``kind``: ``"pickup"``, ``"trip"`` or
        ``"to_charger"``); ``leg.done`` succeeds with a :class:`LegResult` on arrival."""

    def drive_recorded(self, car: int, kind: str, origin: tuple[float, float],
                       dest: tuple[float, float], distance_mi: float, duration_s: float) -> Leg:
        """Start a drive that takes a recorded distance and duration (``travel.trip_legs =
        "recorded"``); models that drive on a network cannot (default: an error)."""
        raise EvsumoError(f"travel model {self.name!r} cannot replay recorded trip legs "
                          "(travel.trip_legs = 'recorded' needs the teleport model)")

    @abstractmethod
    def where(self, leg: Leg) -> LegResult:
        """Where the car of a running ``leg`` is now and how far it has driven; the leg goes
        on (RidePy's ``interp_time``)."""

    def where_many(self, cars: np.ndarray, legs: Sequence[Leg | None]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`where` for several cars: ``(lat, lon, distance_mi)`` arrays, one entry per car
        of ``cars``, each on its running leg ``legs[car]`` (the car's latest drive).
        Default: :meth:`where` car by car."""
        now = [self.where(legs[car]) for car in cars.tolist()]
        return (np.array([r.lat for r in now], float), np.array([r.lon for r in now], float),
                np.array([r.distance_mi for r in now], float))

    @abstractmethod
    def interrupt(self, leg: Leg) -> LegResult:
        """Stop ``leg`` now (its ``done`` never fires) and say where the car is and how far it
        drove; its next drive starts there."""

    # ------------------------------------------------------------------ reporting

    @classmethod
    def run_files(cls) -> Mapping[str, str]:
        """Every file a model of this kind may write into the run folder, with what it holds
        (the run's manifest lists those it did write). Default: none."""
        return {}

    def stats(self) -> dict:
        """Model-specific counters for the KPIs (e.g. SUMO teleports). Default: none."""
        return {}

    def notes(self, run_dir: Path) -> list[str]:
        """Lines for the user once the run is in ``run_dir`` (e.g. where SUMO's warnings are).
        Default: none."""
        return []
