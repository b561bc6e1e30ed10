"""evsumo: an electric ride-hailing fleet simulator (Zhang & Varma) with SUMO co-simulation."""

__version__ = "0.1.0"
