"""A user matching policy, loaded as a plugin: the most charged feasible car among the d nearest.

Run it from the repository's folder:

    evsumo run scenarios/quick.toml --plugin docs/examples/my_selector.py \\
        --set matching.policy=most_charged_nearby --set matching.d=5

or name the file in a scenario (``plugins = ["my_selector.py"]``, relative to the scenario file).
`evsumo policies --plugin docs/examples/my_selector.py` lists it with the keys it reads.
"""

from evsumo.policies.registry import SELECTORS


@SELECTORS.register("most_charged_nearby")
class MostChargedNearby:
    """The most charged car able to make the trip among the ``matching.d`` nearest."""

    def __init__(self, cfg, rng):   # cfg: the [matching] section, rng: a seeded Generator
        self.k = int(cfg.d)

    def select(self, cand):         # cand: Candidates (car, pickup_mi, pickup_s, soc, feasible)
        idx = cand.nearest(self.k)
        ok = idx[cand.feasible[idx]]
        return int(ok[cand.soc[ok].argmax()]) if ok.size else -1
