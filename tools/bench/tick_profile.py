"""Where an in-process tick goes: the world's phases and the controllers, timed apart, at each n.

    python -m fallin.tools.bench.tick_profile [--sizes 10,100,1000] [--ticks 20] [--warmup 20] [--top 0] [--json]

A lifelike `random` world (seed 1) is driven by its own controllers as `fallin sim` drives it. Each phase is
timed by wrapping the function that does it, so the figures are wall-clock medians per tick, not a profiler's:

- `physics`: `World.step` less its sensor phase (commands, pymunk sub-steps, contacts, ground truth);
- `range query`: `spatial.pairs_within`, the neighbour pairs the three sensors share;
- `visibility`: the fiducial finder's range, field of view and sorting (`visible_pairs` less occlusion);
- `occlusion`: `occlusion.occluded`, the segment-box tests on candidates from the index;
- `noise`: the keyed noise of every reading;
- `laser`: `spatial.laser_ranges`;
- `messages`: the rest of the sensor phase: arrays to Python floats, one `Observation` per robot;
- `controllers`: every robot's `controller.step`.

`per robot µs` divides the tick by n: flat means linear cost. `--top K` also prints cProfile's K costliest
functions of the timed ticks (cProfile slows Python code more than numpy's, so read its shares loosely).

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import cProfile
import io
import json
import pstats
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

from fallin.tools import bench
from fallin.tools.bench.world_step import Driven, add_run_arguments, run_sizes
from fallin.tools.cli.terminal import table
from fallin.tools.processes.supervisor import fewer_gc_pauses
from fallin.world import indexed_sensors, keyed_noise, occlusion, spatial
from fallin.world import scenario as scenarios

PHASES = ("physics", "range query", "visibility", "occlusion", "noise", "laser", "messages", "controllers")
WRAPPED = (
    ("range query", spatial, "pairs_within"),
    ("fiducials", indexed_sensors, "fiducials"),
    ("occlusion", occlusion, "occluded"),
    ("noise", keyed_noise, "uniform_noise"),
    ("laser", spatial, "laser_ranges"),
)


class Stopwatch:
    """Seconds spent in each wrapped function during the current tick."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}

    def wrap(self, name: str, function: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.spent[name] = self.spent.get(name, 0.0) + time.perf_counter() - start

        return timed


def _phases(spent: dict[str, float], step: float, sensors: float, controllers: float) -> dict[str, float]:
    fiducials = spent.get("fiducials", 0.0)
    inside_fiducials = spent.get("occlusion", 0.0) + spent.get("noise", 0.0)
    return {
        "physics": step - sensors,
        "range query": spent.get("range query", 0.0),
        "visibility": fiducials - inside_fiducials,
        "occlusion": spent.get("occlusion", 0.0),
        "noise": spent.get("noise", 0.0),
        "laser": spent.get("laser", 0.0),
        "messages": sensors - spent.get("range query", 0.0) - fiducials - spent.get("laser", 0.0),
        "controllers": controllers,
    }


def measure(n: int, ticks: int, warmup: int, profiler: cProfile.Profile | None = None) -> dict[str, Any]:
    """Median seconds per tick of each phase at n robots, and the tick's total."""
    scenario = scenarios.from_dict(scenarios.read("random"), robots=n, seed=1)
    run = Driven(scenario, bulk_drive=True)
    watch = Stopwatch()
    originals = [(module, attr, getattr(module, attr)) for _, module, attr in WRAPPED]
    for (name, module, attr), (_, _, function) in zip(WRAPPED, originals, strict=True):
        setattr(module, attr, watch.wrap(name, function))
    try:
        with fewer_gc_pauses():  # as simulate runs
            rows = _timed_ticks(run, watch, ticks, warmup, profiler)
    finally:
        for module, attr, function in originals:
            setattr(module, attr, function)
    medians = {phase: statistics.median(row[phase] for row in rows) for phase in PHASES}
    tick = statistics.median(sum(row.values()) for row in rows)
    return {"n": n, "ticks": ticks, "tick_s": tick, "real_time": scenario.profile.world.tick / tick, **medians}


def _timed_ticks(
    run: Driven, watch: Stopwatch, ticks: int, warmup: int, profiler: cProfile.Profile | None
) -> list[dict[str, float]]:
    """`warmup` ticks, then `ticks` ticks whose phases are returned, one dict a tick."""
    rows = []
    for k in range(warmup + ticks):
        timed = k >= warmup
        watch.spent = {}
        if timed and profiler is not None:
            profiler.enable()
        start = time.perf_counter()
        commands = run.commands()
        controllers = time.perf_counter() - start
        run.tick_with(commands, timed=True)
        if timed and profiler is not None:
            profiler.disable()
        if timed:
            rows.append(_phases(watch.spent, run.steps[-1], run.sensors[-1], controllers))
    return rows


def format_table(results: list[dict[str, Any]]) -> str:
    headers = ("phase", *(f"n={r['n']} ms" for r in results), *(f"n={r['n']} per robot µs" for r in results))
    body = []
    for phase in (*PHASES, "tick"):
        key = "tick_s" if phase == "tick" else phase
        body.append(
            (
                phase,
                *(f"{r[key] * 1e3:.2f}" for r in results),
                *(f"{r[key] / r['n'] * 1e6:.1f}" for r in results),
            )
        )
    body.append(("x real time", *(f"{r['real_time']:.2f}" for r in results), *("" for _ in results)))
    return table(headers, body, left=1)


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("tick_profile", __doc__)
    add_run_arguments(parser, sizes="10,100,1000", ticks=20)
    parser.add_argument("--top", type=int, default=0, help="also print cProfile's K costliest functions")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    sizes = run_sizes(args)
    if sizes is None or args.top < 0:
        print("bench: --sizes needs robot counts >= 1, --ticks >= 1, --warmup >= 0, --top >= 0", file=sys.stderr)
        return 2
    profiler = cProfile.Profile() if args.top else None
    results = [measure(n, args.ticks, args.warmup, profiler) for n in sizes]
    if args.json:
        print(json.dumps({"results": results}, indent=2))
        return 0
    print("One in-process tick, lifelike random scenario, median per phase (tools/bench/tick_profile.py)")
    print(format_table(results))
    if profiler is not None:
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(args.top)
        print(out.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
