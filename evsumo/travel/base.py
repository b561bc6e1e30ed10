"""The travel-model interface: what the engine and the policies may ask of any travel model.

Positions are WGS84 ``(lat, lon)`` everywhere in the engine. A model that needs road positions
(SUMO) keeps them itself, keyed by car id, and snaps points with :meth:`TravelModel.snap`.

A drive is a :class:`Leg`: the engine yields ``leg.done`` and receives a :class:`LegResult`
when the car arrives; :meth:`TravelModel.interrupt` stops a leg early (a car driving to a
charger is dispatched) and tells where the car is and how far it drove; :meth:`TravelModel.where`
tells the same without stopping it (used to rank a car that is still driving), and
:meth:`TravelModel.where_many` for many cars at once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import simpy

from evsumo.errors import EvsumoError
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
    """One drive of one car, from its position to a target."""

    car: int
    kind: str  # "pickup" | "trip" | "to_charger"
    start_s: float
    origin: tuple[float, float]
    dest: tuple[float, float]
    estimate_mi: float
    estimate_s: float
    done: simpy.Event
    extra: dict = field(default_factory=dict)  # model-specific bookkeeping


@dataclass(frozen=True)
class SnapResult:
    """Points moved onto the model's space; ``ok`` is False where a point is off the network."""

    lat: np.ndarray
    lon: np.ndarray
    ok: np.ndarray
    offset_m: np.ndarray


class TravelModel(ABC):
    """Interface shared by :class:`~evsumo.travel.teleport.TeleportTravel` and ``SumoTravel``."""

    name: str = "abstract"
    #: the area trip ends, stations and cars must lie in (None: anywhere); see evsumo.region
    region: Region | None = None

    def start(self, env: simpy.Environment, run_dir=None) -> None:  # noqa: B027 - optional hook
        """Bind to the SimPy environment before the run (SUMO: start libsumo)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources after the run."""

    @abstractmethod
    def estimate(self, lat0, lon0, lat1, lon1) -> tuple[np.ndarray, np.ndarray]:
        """Cheap vectorised ``(distance_mi, time_s)`` estimates; arguments broadcast."""

    def snap(self, lat, lon) -> SnapResult:
        """Move points onto the model's space (identity for teleport)."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        return SnapResult(lat, lon, np.ones(lat.shape, bool), np.zeros(lat.shape))

    def place(self, car: int, lat: float, lon: float) -> None:  # noqa: B027 - optional hook
        """Tell the model a car stands (parked) at ``(lat, lon)``; called before its first drive."""

    @abstractmethod
    def drive(self, car: int, kind: str, origin: tuple[float, float],
              dest: tuple[float, float]) -> Leg:
        """Start a drive now; ``leg.done`` succeeds with a :class:`LegResult` on arrival."""

    def drive_recorded(self, car: int, kind: str, origin: tuple[float, float],
                       dest: tuple[float, float], distance_mi: float, duration_s: float) -> Leg:
        """Start a drive that takes a recorded distance and duration (``travel.trip_legs =
        "recorded"``); models that drive on a network cannot."""
        raise EvsumoError(f"travel model {self.name!r} cannot replay recorded trip legs "
                          "(travel.trip_legs = 'recorded' needs the teleport model)")

    @abstractmethod
    def where(self, leg: Leg) -> LegResult:
        """Where the car of a running ``leg`` is now and how far it has driven; the leg goes on."""

    def where_many(self, cars: np.ndarray, legs: Sequence[Leg | None]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`where` for several cars: ``(lat, lon, distance_mi)`` arrays, one entry per car
        of ``cars``, each on its running leg ``legs[car]`` (the car's latest drive)."""
        now = [self.where(legs[car]) for car in cars.tolist()]
        return (np.array([r.lat for r in now], float), np.array([r.lon for r in now], float),
                np.array([r.distance_mi for r in now], float))

    @abstractmethod
    def interrupt(self, leg: Leg) -> LegResult:
        """Stop ``leg`` now (its ``done`` never fires) and say where the car is."""

    def stats(self) -> dict:
        """Model-specific counters for the KPIs (e.g. SUMO teleports); empty by default."""
        return {}

    def notes(self, run_dir: Path) -> list[str]:
        """Lines for the user once the run is in ``run_dir`` (e.g. where SUMO's warnings are)."""
        return []
