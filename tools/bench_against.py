"""The SUMO benchmark on another revision and on this tree in turn: a speed-up as ratios.

    PYTHONPATH=. python tools/bench_against.py 2d2ba0e --rounds 3 -- \
        --skip-build --hours 4 --start 2024-05-01T16:00:00 --demand tlc_synth

Checks ``REV`` out into a temporary git worktree and runs ``tools/bench_sumo.py`` with the
arguments after ``--`` there and in this tree, one run at a time, alternating which goes first
in each round so that a machine whose speed drifts favours neither. Each run is a fresh
process on its own tree's code (same Python, same EVSUMO_DATA and EVSUMO_NETWORKS). Prints
each run's simulated seconds per wall second and CPU seconds (where its bench prints them),
the ratio of every round's pair (REV over this tree: above 1 means this tree is faster), and
their median and range.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_RATE = re.compile(r"\[\w+\] (\d+) simulated s per wall s \(([\d.]+) s wall")
_CPU = re.compile(r"\(([\d.]+) CPU s")  # older revisions' bench prints no CPU time
_HASHES = re.compile(r"hashes (.+)")


def bench_once(tree: Path, bench_args: list[str]) -> dict:
    """One ``tools/bench_sumo.py`` run on the code of ``tree``; its rate, wall and CPU s."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run([sys.executable, str(tree / "tools" / "bench_sumo.py"), *bench_args],
                          cwd=tree, env=env, capture_output=True, text=True)
    figures = parse_bench(done.stdout) if done.returncode == 0 else None
    if figures is None:
        raise SystemExit(f"bench_sumo.py failed on {tree} (exit {done.returncode}):\n"
                         f"{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return {**figures, "load": os.getloadavg()[0]}


def parse_bench(stdout: str) -> dict | None:
    """The first run's figures in what ``tools/bench_sumo.py`` printed (None: no run line):
    simulated s per wall s, wall s, CPU s (NaN where the bench prints none) and hashes."""
    found = _RATE.search(stdout)
    if found is None:
        return None
    hashes, cpu = _HASHES.search(stdout), _CPU.search(stdout)
    return {"rate": int(found[1]), "wall": float(found[2]),
            "cpu": float(cpu[1]) if cpu else math.nan, "hashes": hashes[1] if hashes else ""}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rev", help="the revision to compare with (a commit, tag or branch)")
    parser.add_argument("--rounds", type=int, default=3, help="pairs of runs (default 3)")
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    args = parser.parse_args(argv[:cut])
    bench_args = argv[cut + 1:]  # after --: the arguments of tools/bench_sumo.py
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    if not os.environ.get("EVSUMO_DATA"):
        print("set EVSUMO_DATA to the shared data folder", file=sys.stderr)
        return 2
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                          capture_output=True, text=True)
    if head.returncode != 0:
        print(f"{REPO} is not a git checkout: {head.stderr.strip()}", file=sys.stderr)
        return 2
    here = head.stdout.strip()
    with tempfile.TemporaryDirectory(prefix="evsumo-against-") as tmp:
        other = Path(tmp) / "tree"
        added = subprocess.run(["git", "worktree", "add", "--detach", "-q", str(other),
                                args.rev], cwd=REPO, capture_output=True, text=True)
        if added.returncode != 0:
            print(f"cannot check {args.rev!r} out: {added.stderr.strip()}", file=sys.stderr)
            return 2
        try:
            ratios: dict[str, list[float]] = {"wall": [], "cpu": []}
            for round_ in range(1, args.rounds + 1):
                order = [("rev", args.rev, other), ("here", here, REPO)]
                if round_ % 2 == 0:
                    order.reverse()
                runs = {}
                for role, name, tree in order:
                    r = runs[role] = bench_once(tree, bench_args)
                    print(f"round {round_}, {name}: {r['rate']} simulated s per wall s, "
                          f"{r['wall']:.1f} s wall, {r['cpu']:.1f} CPU s (load average "
                          f"{r['load']:.1f}) {r['hashes']}", flush=True)
                for clock in ratios:
                    ratios[clock].append(runs["rev"][clock] / runs["here"][clock])
                print(f"round {round_}: {args.rev} / {here} = {ratios['wall'][-1]:.2f}x wall, "
                      f"{ratios['cpu'][-1]:.2f}x CPU (nan: a bench without CPU times)",
                      flush=True)
            for clock, values in ratios.items():
                if any(math.isnan(v) for v in values):
                    continue
                print(f"{clock}: {args.rev} / {here} median {statistics.median(values):.2f}x "
                      f"(range {min(values):.2f}-{max(values):.2f}x, {len(values)} rounds)")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=REPO,
                           check=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
