"""Teleport against SUMO on the same demand, fleet, chargers, policies and seed."""

from evsumo.compare.run import CompareResult, run_compare

__all__ = ["CompareResult", "run_compare"]
