"""Named sets of scenario defaults (``preset = "paper"``): each sets keys the user did not set.

Every rule of a preset is an ordinary, separately documented scenario key; the preset only
changes its default, so any of them can still be overridden in the file or with ``--set``.
"""

from __future__ import annotations

from typing import NamedTuple


class PresetRule(NamedTuple):
    """One key a preset sets, its value, and where the value comes from."""

    key: str
    value: object
    source: str


#: The paper authors' semantics (their published code, smv30/spatial_queueing; the paper's
#: text where it says the same). docs/model.md, "Paper mode", lists them with the quotes.
PAPER = (
    PresetRule("matching.available", "idle_charging_waiting_driving",
               "authors' default IDLE_CHARGING_DRIVING_TO_CHARGER; paper §7 (Table 3): "
               "\"the system considers not only the idle vehicles, but also those driving to "
               "chargers, charging, and waiting for chargers\""),
    PresetRule("matching.max_pickup_min", 45.0, "authors' constant pickup threshold, 45 min"),
    PresetRule("matching.reserve_factor", 1.5,
               "authors' SoC feasibility: 1.5 × the miles to the nearest station"),
    PresetRule("matching.min_soc", 0.05, "authors' SoC feasibility: SoC stays above 0.05"),
    PresetRule("charging.alpha", 0.5, "authors' n_cars_driving_to_charger_discounter 0.5; "
               "paper §5.2 tests alpha in {0, 0.5, 1}"),
    PresetRule("charging.alpha_check", "per_arrival",
               "authors' code: station availability computed once per arrival"),
    PresetRule("charging.snapshot", True, "authors' code: one snapshot of the fleet per "
               "arrival, the charging decision before matching"),
    PresetRule("travel.trip_legs", "recorded", "authors' code: the trip leg takes the recorded "
               "duration (whole minutes) and distance; teleport only (SUMO keeps 'model')"),
    PresetRule("fleet.battery_kwh", 51.75,
               "authors' code (Tesla Model 3, 51.75 kWh usable; the paper's text says 51.25)"),
    PresetRule("fleet.initial_soc_max", 0.9, "authors' code: initial SoC uniform in [0.7, 0.9] "
               "(the lower end is evsumo's default already)"),
    PresetRule("chargers.placement", "uniform_near_pickups",
               "authors' code: uniform over the pickup area, rejecting points farther than "
               "2 min of straight-line Manhattan driving from every pickup; paper §6.2: \"chosen "
               "randomly and uniformly across the NYC range\""),
)

PRESETS = {"paper": PAPER}


def apply_preset(data: dict) -> dict:
    """``data`` (a scenario as TOML data) with its preset's values for the keys it lacks."""
    name = data.get("preset", "")
    if not isinstance(name, str) or name not in PRESETS:
        return data    # an unknown name is reported by the scenario checks
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    sumo = out.get("travel", {}).get("model") == "sumo" if isinstance(
        out.get("travel"), dict) else False
    for rule in PRESETS[name]:
        if rule.key == "travel.trip_legs" and sumo:
            continue    # a SUMO run drives the trip leg on the network
        section, key = rule.key.split(".")
        table = out.setdefault(section, {})
        if isinstance(table, dict):
            table.setdefault(key, rule.value)
    return out
