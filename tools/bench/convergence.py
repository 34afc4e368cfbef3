"""How often and how fast runs converge, beside the paper's figures: `python -m fallin.tools.bench.convergence`.

Runs each scenario in one process (`fallin sim`) for a range of seeds, in both profiles, on every core, and
prints the share of seeds that ended sorted and converged and the quartiles of their convergence times.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from fallin.tools.cli.terminal import table
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as scenarios

# The paper's Section 5: approximate convergence times (s) of its Fig. 4 rows.
PAPER = {"paper-a": (10, 90), "paper-e": (10, 300), "paper-i": (7, 250)}
CASES = (("paper-a", None), ("paper-e", None), ("paper-i", None), ("random", 6), ("random", 8))


def _one(job: tuple[str, int | None, str, int]) -> tuple[bool, float | None, float]:
    name, robots, profile, seed = job
    start = time.perf_counter()
    report = simulate(scenarios.load(name, robots=robots, profile=profile, seed=seed))
    return report.succeeded(), report.convergence_time, time.perf_counter() - start


def _row(label: str, profile: str, paper: int | None, rows: list[tuple[bool, float | None, float]]) -> dict:
    times = sorted(t for ok, t, _ in rows if ok and t is not None)
    quartiles = statistics.quantiles(times, n=4, method="inclusive") if len(times) >= 2 else [math.nan] * 3
    return {
        "scenario": label,
        "profile": profile,
        "converged": len(times),
        "seeds": len(rows),
        "t25": quartiles[0],
        "median": quartiles[1],
        "t75": quartiles[2],
        "max": max(times, default=math.nan),
        "paper": paper,
        "wall_per_run": statistics.mean(w for _, _, w in rows),
    }


def format_table(rows: list[dict]) -> str:
    headers = ("scenario", "profile", "converged", "t25", "median", "t75", "max", "paper", "median/paper", "wall/run")
    body = [
        (
            row["scenario"],
            row["profile"],
            f"{row['converged']}/{row['seeds']}",
            *(f"{row[key]:.1f}" for key in ("t25", "median", "t75", "max")),
            str(row["paper"] or "-"),
            f"{row['median'] / row['paper']:.2f}x" if row["paper"] else "-",
            f"{row['wall_per_run']:.1f}s",
        )
        for row in rows
    ]
    return table(headers, body, left=2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m fallin.tools.bench.convergence", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..N per scenario (default 20)")
    parser.add_argument("--profiles", default="ideal,lifelike", help="comma-separated (default both)")
    parser.add_argument("--workers", type=int, default=multiprocessing.cpu_count())
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    profiles = args.profiles.split(",")
    if args.seeds < 1 or args.workers < 1 or not set(profiles) <= set(scenarios.PROFILES):
        print(f"bench: --seeds and --workers >= 1, --profiles among {sorted(scenarios.PROFILES)}", file=sys.stderr)
        return 2
    jobs = [(name, robots, profile, seed) for name, robots in CASES for profile in profiles
            for seed in range(1, args.seeds + 1)]  # fmt: skip
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = dict(zip(jobs, pool.map(_one, jobs), strict=True))
    rows = []
    for name, robots in CASES:
        label = name if robots is None else f"{name}-{robots}"
        for profile in profiles:
            paper = PAPER.get(name, (None, None))[0 if profile == "ideal" else 1]
            rows.append(
                _row(label, profile, paper, [results[(name, robots, profile, s)] for s in range(1, args.seeds + 1)])
            )
    print(json.dumps(rows) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
