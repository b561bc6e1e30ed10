"""The frozen scenario object and its TOML loader."""

from evsumo.scenario.load import load_scenario, scenario_from_dict, write_scenario
from evsumo.scenario.model import Scenario

__all__ = ["Scenario", "load_scenario", "scenario_from_dict", "write_scenario"]
