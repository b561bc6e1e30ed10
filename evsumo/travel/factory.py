"""Build the travel model a scenario names; the files travel models write."""

from __future__ import annotations

from collections.abc import Mapping

from evsumo.region import Region
from evsumo.scenario.model import Scenario
from evsumo.travel.base import TravelModel
from evsumo.travel.teleport import TeleportTravel


def teleport_from_scenario(scenario: Scenario) -> TeleportTravel:
    """The paper's model with the scenario's distance, factor, speed and region."""
    t = scenario.travel
    return TeleportTravel(t.distance, t.correction_factor, t.speed_mph,
                          Region(*scenario.demand.region, "demand.region"))


def make_travel(scenario: Scenario, seed: int) -> TravelModel:
    """Teleport, or SUMO co-simulation (which ranks with the teleport estimate)."""
    teleport = teleport_from_scenario(scenario)
    if scenario.travel.model == "teleport":
        return teleport
    from evsumo.travel.sumo import SumoTravel  # libsumo is loaded only when asked for

    return SumoTravel.from_scenario(scenario, estimator=teleport, seed=seed)


def travel_files() -> Mapping[str, str]:
    """Every file a travel model may write into a run folder, with what it holds."""
    from evsumo.travel.sumo import SumoTravel

    return {**TeleportTravel.run_files(), **SumoTravel.run_files()}
