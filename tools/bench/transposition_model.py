"""How fast any controller that sorts by swapping rank neighbours' slots can be: a model, not a simulation.

    python -m fallin.tools.bench.transposition_model [--sizes 8,16,32,64] [--seeds 20] [--seed-base 5001]
                                              [--overheads 0,2,5] [--speed 1.2] [--json]

The exchange controller (agents/controllers/exchange.py) sorts by odd-even transposition: at the shared instants k x 1
s, the rank pairs (r, r + 1) with r = k mod 2 that are out of order swap slots. This model keeps only that rule
and gives the robots everything else for free: a swap starts the instant its pair is out of order and both are
idle, takes `overhead` seconds plus the slot distance over the top speed (no turns, no traffic, no sensing),
and the slots are those of the `random` scenario (a permutation of a 1 m grid) at each seed. The time at
which the last swap ends is then a lower bound on such a controller's convergence time, and `t / bound` its
ratio to the physical bound (the largest distance any robot must travel, over the top speed), as
`fallin sweep` reports it.

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import json
import statistics
import sys

from fallin.agents.controllers.exchange import DECIDE_EVERY
from fallin.tools import bench
from fallin.tools.cli.terminal import table
from fallin.tools.experiments import sweep
from fallin.world import scenario as scenarios


def sort_time(slots: list[float], overhead: float, speed: float) -> float:
    """When odd-even transposition of rank neighbours ends, with `slots[r]` rank r's starting slot (m)."""
    at = list(slots)
    idle_from = [0.0] * len(at)
    t, instant = 0.0, 0
    while any(at[r] > at[r + 1] for r in range(len(at) - 1)):
        for r in range(instant % 2, len(at) - 1, 2):
            if at[r] > at[r + 1] and idle_from[r] <= t and idle_from[r + 1] <= t:
                ends = t + overhead + (at[r] - at[r + 1]) / speed
                at[r], at[r + 1] = at[r + 1], at[r]
                idle_from[r] = idle_from[r + 1] = ends
        instant += 1
        t += DECIDE_EVERY
    return max(idle_from, default=0.0)


def physical_bound(slots: list[float], speed: float) -> float:
    """The largest distance a robot must travel to its sorted slot, over the top speed (as `fallin sweep`'s)."""
    return sweep.largest_travel(slots) / speed


def rows(sizes: list[int], seeds: range, overheads: list[float], speed: float) -> list[dict]:
    result = []
    for n in sizes:
        layouts = [[spec.x for spec in scenarios.load("random", robots=n, seed=seed).robots] for seed in seeds]
        bounds = [physical_bound(slots, speed) for slots in layouts]
        for overhead in overheads:
            times = [sort_time(slots, overhead, speed) for slots in layouts]
            ratios = [t / b for t, b in zip(times, bounds, strict=True) if b > 0]
            result.append(
                {
                    "n": n,
                    "overhead": overhead,
                    "t_median": statistics.median(times),
                    "t_max": max(times),
                    "bound_median": statistics.median(bounds),
                    "t_over_bound": statistics.median(ratios) if ratios else None,
                }
            )
    return result


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("transposition_model", __doc__)
    parser.add_argument("--sizes", default="8,16,32,64")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--seed-base", type=int, default=5001)
    parser.add_argument("--overheads", default="0,2,5", help="seconds each swap costs beyond its travel")
    parser.add_argument("--speed", type=float, default=1.2, help="top speed, m/s (default 1.2)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        sizes = [int(v) for v in args.sizes.split(",")]
        overheads = [float(v) for v in args.overheads.split(",")]
    except ValueError:
        sizes, overheads = [], []
    if not sizes or min(sizes) < 2 or not overheads or min(overheads) < 0 or args.seeds < 1 or args.seed_base < 0:
        print("bench: --sizes of integers >= 2, --overheads >= 0, --seeds >= 1, --seed-base >= 0", file=sys.stderr)
        return 2
    if not args.speed > 0 or args.speed == float("inf"):
        print(f"bench: --speed must be a positive number, got {args.speed}", file=sys.stderr)
        return 2
    measured = rows(sizes, range(args.seed_base, args.seed_base + args.seeds), overheads, args.speed)
    if args.json:
        print(json.dumps(measured))
        return 0
    header = ("n", "overhead s", "t median s", "t max s", "bound s", "t / bound")
    lines = [
        [
            str(row["n"]),
            f"{row['overhead']:g}",
            f"{row['t_median']:.0f}",
            f"{row['t_max']:.0f}",
            f"{row['bound_median']:.1f}",
            "-" if row["t_over_bound"] is None else f"{row['t_over_bound']:.1f}",
        ]
        for row in measured
    ]
    print(table(header, lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
