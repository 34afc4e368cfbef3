"""How often and how fast runs converge, beside the paper's figures: `python -m tools.bench_convergence`.

Runs each scenario in one process (`fallin sim`) for a range of seeds, in both profiles, on every core, and
prints the share of seeds that ended sorted and converged and the quartiles of their convergence times.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from tools.sim import simulate
from world import scenario as scenarios

# The paper's Section 5: approximate convergence times (s) of its Fig. 4 rows.
PAPER = {"paper-a": (10, 90), "paper-e": (10, 300), "paper-i": (7, 250)}
CASES = (("paper-a", None), ("paper-e", None), ("paper-i", None), ("random", 6), ("random", 8))


def _one(job: tuple[str, int | None, str, int]) -> tuple[bool, float | None, float]:
    name, robots, profile, seed = job
    start = time.perf_counter()
    report = simulate(scenarios.load(name, robots=robots, profile=profile, seed=seed))
    return report.succeeded(), report.convergence_time, time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..N per scenario (default 20)")
    parser.add_argument("--profiles", default="ideal,lifelike", help="comma-separated (default both)")
    parser.add_argument("--workers", type=int, default=multiprocessing.cpu_count())
    args = parser.parse_args(argv)
    profiles = args.profiles.split(",")
    jobs = [(name, robots, profile, seed) for name, robots in CASES for profile in profiles
            for seed in range(1, args.seeds + 1)]
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = dict(zip(jobs, pool.map(_one, jobs), strict=True))

    print(f"{'scenario':10s} {'profile':9s} {'converged':>10s} {'t25':>7s} {'median':>7s} {'t75':>7s} "
          f"{'max':>7s} {'paper':>6s} {'wall/run':>9s}")
    for name, robots in CASES:
        label = name if robots is None else f"{name}-{robots}"
        for profile in profiles:
            rows = [results[(name, robots, profile, seed)] for seed in range(1, args.seeds + 1)]
            times = sorted(t for ok, t, _ in rows if ok and t is not None)
            quartiles = statistics.quantiles(times, n=4, method="inclusive") if len(times) >= 2 else [float("nan")] * 3
            paper = PAPER.get(name, (None, None))[0 if profile == "ideal" else 1]
            print(
                f"{label:10s} {profile:9s} {len(times):4d}/{len(rows):<5d} {quartiles[0]:7.1f} {quartiles[1]:7.1f} "
                f"{quartiles[2]:7.1f} {max(times, default=float('nan')):7.1f} {paper or '-':>6} "
                f"{statistics.mean(w for _, _, w in rows):8.1f}s"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
