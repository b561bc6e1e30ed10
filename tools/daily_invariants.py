"""Run a scenario with the charging policy's bookkeeping checked at every ``--every``-th arrival.

    python tools/daily_invariants.py SCENARIO OUT [--every 50] [--set KEY=VALUE ...]

After the charging decision of an arrival, checks that

* every station's ``driving_to``, occupancy and queue length equal the number of cars driving
  to it, charging at it and waiting at it (counters that drift would close a station for good);
* when some station passes the alpha rule, no idle car with SoC ≤ C(t) (below the target, not
  stranded) is left unsent (the incremental charging policy does what a scan of the whole
  fleet would).

Prints the number of checks and of violations of each; exit status 1 if any. Slow work for
multi-day runs (tools/, not tests); the run folder is written as usual.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from evsumo.engine import simulation
from evsumo.engine.run import run_scenario
from evsumo.policies.charging import available_chargers
from evsumo.scenario import load_scenario


def violations(sim: simulation.Simulation) -> tuple[bool, int]:
    """(station counters differ from the cars' states, idle cars left unsent) of ``sim`` now."""
    f, ch = sim.fleet, sim.chargers
    n = ch.size
    driving = np.bincount(f.charger[f.state == simulation.TO_CHARGER], minlength=n)
    charging = np.bincount(f.charger[f.state == simulation.CHARGING], minlength=n)
    waiting = np.bincount(f.charger[f.state == simulation.WAITING], minlength=n)
    queued = np.array([len(q) for q in ch.queue])
    counters_off = bool((driving != ch.driving_to).any() or (charging != ch.occupancy).any()
                        or (waiting != queued).any())
    unsent = 0
    if available_chargers(ch, sim.charge_cfg.alpha).any():
        c_t = sim.policies.threshold.value(sim.env.now)
        unsent = int(((f.state == simulation.IDLE) & (f.soc <= c_t)
                      & (f.soc < sim.charge_cfg.target_soc) & ~sim._stranded).sum())
    return counters_off, unsent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("out", type=Path, help="run folder to write")
    parser.add_argument("--every", type=int, default=50, help="check every n-th arrival")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="scenario override (repeatable)")
    args = parser.parse_args(argv)
    stats = {"arrivals": 0, "checks": 0, "counters_off": 0, "unsent_idle_cars": 0,
             "most_unsent": 0}
    original = simulation.Simulation.send_cars_to_chargers

    def checked(sim: simulation.Simulation) -> None:
        original(sim)
        stats["arrivals"] += 1
        if stats["arrivals"] % args.every:
            return
        stats["checks"] += 1
        counters_off, unsent = violations(sim)
        stats["counters_off"] += counters_off
        stats["unsent_idle_cars"] += unsent > 0
        stats["most_unsent"] = max(stats["most_unsent"], unsent)

    simulation.Simulation.send_cars_to_chargers = checked
    try:
        scenario = load_scenario(args.scenario, [*args.overrides, "output.plots=false"])
        started = time.perf_counter()
        result = run_scenario(scenario, out=args.out, progress=False)
    finally:
        simulation.Simulation.send_cars_to_chargers = original
    print(", ".join(f"{k}: {v:,}" for k, v in stats.items()))
    print(f"service {result.kpis['service_level']:.2f} %, wall "
          f"{time.perf_counter() - started:.0f} s, run folder {args.out}")
    return 1 if stats["counters_off"] or stats["unsent_idle_cars"] else 0


if __name__ == "__main__":
    sys.exit(main())
