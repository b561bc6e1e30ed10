"""Calibrations that run the simulator: SUMO's traffic against the TLC trip speeds."""
