"""The fleet controller's per-request arithmetic as compiled loops (numba).

A request looks at a few to a few hundred cars: numpy's per-call overhead (about a microsecond
a call, a few dozen calls a request), not the arithmetic, was the cost. Each kernel does one
step of :class:`~evsumo.engine.simulation.Simulation` in one call, with numpy's operations in
numpy's order, so the results keep numpy's bits (no fused multiply-adds: numba compiles without
fast-math). Arguments are arrays and floats; results go into arrays the caller allocated
(an array handed back from compiled code costs more than allocating it in Python).
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, error_model="numpy")   # numpy's float division: x / 0 is inf


@_jit
def candidates_now(cars, state, lat, lon, soc, charge_start_s, now_s, charging, to_charger,
                   charge_kw, target_soc, battery_kwh, out, moving):  # pragma: no cover
    """Into rows ``lat, lon, soc`` of ``out``: ``cars`` now, plugged cars credited with what
    they charged so far (rate × time plugged, up to the target, not below zero); into
    ``moving``, the indices (into ``cars``) of the cars driving to a charger, whose positions
    the travel model knows. Returns how many those are."""
    n = cars.size
    m = 0
    for i in range(n):
        car = cars[i]
        out[0, i], out[1, i], s = lat[car], lon[car], soc[car]
        if state[car] == charging:
            kwh = min(charge_kw * (now_s - charge_start_s[car]) / 3600.0,
                      (target_soc - s) * battery_kwh)
            s = s + max(kwh, 0.0) / battery_kwh
        elif state[car] == to_charger:
            moving[m] = i
            m += 1
        out[2, i] = s
    return m


@_jit
def place_moving(lat, lon, soc, moving, now_lat, now_lon, miles, kwh_per_mi,
                 battery_kwh):  # pragma: no cover - compiled
    """Put the cars at ``moving`` where the travel model says they are, less the energy of the
    miles they drove so far (in place)."""
    for j in range(moving.size):
        i = moving[j]
        lat[i], lon[i] = now_lat[j], now_lon[j]
        soc[i] = soc[i] - miles[j] * kwh_per_mi / battery_kwh


@_jit
def feasible(soc, pickup_mi, pickup_s, battery_kwh, kwh_per_mi, need_kwh, max_pickup_s,
             out):  # pragma: no cover - compiled
    """Into ``out``: cars whose spare energy after the pickup covers ``need_kwh`` and whose
    pickup takes at most ``max_pickup_s`` (inf: no limit)."""
    for i in range(soc.size):
        spare = soc[i] * battery_kwh - pickup_mi[i] * kwh_per_mi
        out[i] = spare >= need_kwh and pickup_s[i] <= max_pickup_s


@_jit
def cars_to_charge(cars, soc, stranded, threshold, target_soc):  # pragma: no cover - compiled
    """Of ``cars`` (in car order), those with SoC at most ``threshold`` and below the target
    that are not stranded, the emptiest batteries first (equal SoC: car order)."""
    keep = np.empty(cars.size, np.intp)
    m = 0
    for car in cars:
        if soc[car] <= threshold and soc[car] < target_soc and not stranded[car]:
            keep[m] = car
            m += 1
    keep = keep[:m]
    if m > 1:
        keep = keep[np.argsort(soc[keep], kind="mergesort")]   # mergesort: a stable sort
    return keep


@_jit
def free_posts(posts, occupancy, available):  # pragma: no cover - compiled
    """Free posts over the available stations."""
    total = 0
    for j in range(posts.size):
        if available[j]:
            total += posts[j] - occupancy[j]
    return total


@_jit
def k_smallest_rows(values, k, out):  # pragma: no cover - compiled
    """Into ``out[r]``, ascending, the columns of the ``k`` smallest of row ``r`` of
    ``values`` (2-D, no NaN, more than ``k`` columns); of equal values at the cut, the lowest
    columns. Not ``np.argpartition``: which of equal values it keeps depends on the CPU's SIMD
    kernels (AVX-512 or not), and so would the run; the k-th smallest value does not."""
    smallest = np.empty(k)   # the k smallest values of the row so far, ascending
    for r in range(values.shape[0]):
        row = values[r]
        m = 0
        for j in range(row.size):
            v = row[j]
            if m == k and v >= smallest[k - 1]:
                continue
            at = min(m, k - 1)   # insertion sort into smallest[:m], dropping its last if full
            while at > 0 and smallest[at - 1] > v:
                smallest[at] = smallest[at - 1]
                at -= 1
            smallest[at] = v
            m = min(m + 1, k)
        cut = smallest[k - 1]
        room = k
        for j in range(row.size):
            if row[j] < cut:
                room -= 1
        i = 0
        for j in range(row.size):
            v = row[j]
            if v < cut or (v == cut and room > 0):
                if v == cut:
                    room -= 1
                out[r, i] = j
                i += 1
