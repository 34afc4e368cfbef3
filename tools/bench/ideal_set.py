"""How far the ideal profile's robots end from their initial set, at gain 1 and at the scenario's ramped gain.

    python -m fallin.tools.bench.ideal_set [--sizes 16,32,48,64] [--seeds 3] [--seed-base 1] [--max-time 900]
                                    [--workers N] [--json]

For each n and seed, the `random` scenario in the ideal profile, run as its robots run it: the sorter's flow
with the robots' scheme (AB4) on the profile's tick, at the gain schedule the scenario gives the controller
(`fallin.world.scenario._with_flow_gain`), and, as the baseline in the same run, at gain 1 throughout. A world run
equals the sorter's flow float for float (tests/test_sim.py), at a fraction of the cost, so 64 robots take
seconds. Each row gives the start gain, how many runs ended sorted, the largest and the median final set
error (max |x_final - sorted x_initial|), the median time until every |y'| < 1e-4 (the settle time; "-" if
no run settled), and the ratios of the baseline's to the ramp's.

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fallin.tools.cli.terminal import table
from fallin.tools.experiments import sorter
from fallin.world import scenario as scenarios

SETTLED = 1e-4  # |y'| below which a pair counts as exchanged for good
SAMPLE = 1.0  # s between the rows that the settle time is read from


def run(job: tuple[int, int, float, bool]) -> dict:
    """One run: (n, seed, max time, ramped) to its start gain, sorted, set error (m) and settle time (s)."""
    n, seed, max_time, ramped = job
    scenario = scenarios.load("random", robots=n, seed=seed, profile="ideal")
    controller, tick = scenario.profile.controller, scenario.profile.world.tick
    gain = {"gain_min": controller.flow_gain_min, "gain_rate": controller.flow_gain_rate} if ramped else {}
    x0 = np.array([r.x for r in scenario.robots])
    times, x, yp = sorter.robot_flow_trajectory(
        x0,
        scenario.initial_offset + scenario.epsilon,
        dt=tick,
        steps=round(max_time / tick),
        integrator=controller.integration,
        every=max(1, round(SAMPLE / tick)),
        **gain,
    )
    settled = np.all(np.abs(yp) < SETTLED, axis=1) & np.all(np.diff(x, axis=1) > 0, axis=1)
    unsettled_after = np.flatnonzero(~settled)
    last = unsettled_after[-1] + 1 if unsettled_after.size else 0
    return {
        "start_gain": gain.get("gain_min", 1.0),
        "sorted": bool(np.all(np.diff(x[-1]) > 0)),
        "set_error": float(np.max(np.abs(np.sort(x[-1]) - np.sort(x0)))),
        "settle_time": float(times[last]) if last < len(times) else None,
    }


def summary(n: int, baseline: list[dict], ramped: list[dict]) -> dict:
    """The row of size n from its runs at gain 1 (`baseline`) and at the ramped gain."""

    def side(runs: list[dict]) -> dict:
        errors = [r["set_error"] for r in runs]
        settles = [r["settle_time"] for r in runs if r["settle_time"] is not None]
        return {
            "sorted": sum(r["sorted"] for r in runs),
            "set_max": max(errors),
            "set_median": statistics.median(errors),
            "settle_median": statistics.median(settles) if settles else None,
        }

    before, after = side(baseline), side(ramped)
    time_ratio = None
    if before["settle_median"] and after["settle_median"]:
        time_ratio = after["settle_median"] / before["settle_median"]
    return {
        "n": n,
        "runs": len(ramped),
        "start_gain": ramped[0]["start_gain"],
        "gain_1": before,
        "ramped": after,
        "set_ratio": before["set_max"] / after["set_max"] if after["set_max"] > 0 else math.inf,
        "time_ratio": time_ratio,
    }


def format_table(rows: list[dict]) -> str:
    def metres(value: float) -> str:
        return f"{value * 100:.3g} cm" if value < 1 else f"{value:.3g} m"

    def seconds(value: float | None) -> str:
        return "-" if value is None else f"{value:.0f}"

    lines = []
    for row in rows:
        before, after = row["gain_1"], row["ramped"]
        lines.append(
            [
                str(row["n"]),
                f"{row['start_gain']:.2f}",
                f"{before['sorted']}/{row['runs']}",
                metres(before["set_max"]),
                seconds(before["settle_median"]),
                f"{after['sorted']}/{row['runs']}",
                metres(after["set_max"]),
                metres(after["set_median"]),
                seconds(after["settle_median"]),
                f"{row['set_ratio']:.3g}x",
                "-" if row["time_ratio"] is None else f"{row['time_ratio']:.2f}x",
            ]
        )
    header = [
        *("n", "start gain", "gain 1: sorted", "set max", "settle s"),
        *("ramped: sorted", "set max", "set median", "settle s", "set error / ramped", "time / gain 1"),
    ]
    return table(header, lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fallin.tools.bench.ideal_set", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="16,32,48,64", help="comma-separated team sizes (default 16,32,48,64)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per size (default 3)")
    parser.add_argument("--seed-base", type=int, default=1, help="the first seed (default 1)")
    parser.add_argument("--max-time", type=float, default=900.0, help="simulated seconds per run (default 900)")
    parser.add_argument("--workers", type=int, default=multiprocessing.cpu_count())
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    try:
        sizes = [int(size) for size in args.sizes.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 2 or args.seeds < 1 or args.seed_base < 0 or args.workers < 1:
        print("bench: --sizes of integers >= 2, --seeds and --workers >= 1, --seed-base >= 0", file=sys.stderr)
        return 2
    if not (math.isfinite(args.max_time) and args.max_time > 0):
        print(f"bench: --max-time must be a positive number of seconds, got {args.max_time}", file=sys.stderr)
        return 2
    seeds = range(args.seed_base, args.seed_base + args.seeds)
    jobs = [(n, seed, args.max_time, ramped) for n in sizes for ramped in (False, True) for seed in seeds]
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = dict(zip(jobs, pool.map(run, jobs), strict=True))
    rows = [
        summary(n, *([results[(n, seed, args.max_time, ramped)] for seed in seeds] for ramped in (False, True)))
        for n in sizes
    ]
    print(json.dumps(rows) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
