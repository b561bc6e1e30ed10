"""Demand: every source produces the one trip table of :mod:`evsumo.demand.schema`."""
