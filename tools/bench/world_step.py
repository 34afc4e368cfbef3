"""A whole `World.step`, the bulk drive against the callback drive, in one process on one core.

    python -m fallin.tools.bench.world_step [--sizes 100,1000] [--ticks 10] [--warmup 20] [--spacing 1.0] [--json]

For each n, two lifelike `random` worlds with the same seed: one drives every body through a pymunk velocity
callback (`World(bulk_drive=False)`, the baseline: how World drove before), the other drives the bodies that
touch nobody with one `pymunk.batch` velocity write per sub-step (world/world.py's docstring). Each is driven by
its own controllers (not timed) for `--warmup` ticks, then for `--ticks` ticks whose `step` is timed, the two
worlds taking turns tick by tick so that a machine shared with other work slows both alike. Both read poses and
ground truth in bulk (`fallin.world.bodies`), so the ratio is the drive's alone.

Figures are medians: `step ms` the whole tick (commands, 10 physics sub-steps, sensors, ground truth), `sensors
ms` its sensor phase, `physics ms` the rest, `x real time` the tick (0.1 s) over `step ms`, `contacts` the
contacts begun by the end. `same` says whether the two worlds ended on the same floats (they should: the
drives are the same physics). `--spacing` packs the start line (0.45 m: the crowd collides at once).

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

from fallin.agents.controllers import registry as controllers
from fallin.agents.wire import Command
from fallin.tools import bench
from fallin.tools.cli.terminal import table
from fallin.tools.processes.supervisor import fewer_gc_pauses
from fallin.world import scenario as scenarios
from fallin.world.scenario import Scenario
from fallin.world.world import World

DRIVES = (("callbacks", False), ("bulk", True))


class Driven:
    """A World, its robots' controllers, and the time of each timed step and of its sensor phase."""

    def __init__(self, scenario: Scenario, bulk_drive: bool) -> None:
        self.world = World(scenario, bulk_drive=bulk_drive)
        self.params = scenario.profile.controller
        self.brain = controllers.get(self.params.name)
        self.memories = {spec.id: self.brain.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
        self.steps: list[float] = []
        self.sensors: list[float] = []
        model = self.world._sensor_model
        observe = model.observe

        def timed_observe(*args: Any) -> Any:
            start = time.perf_counter()
            result = observe(*args)
            self.sensors.append(time.perf_counter() - start)
            return result

        model.observe = timed_observe  # type: ignore[method-assign]

    def commands(self) -> dict[int, Command]:
        commands = {}
        for rid, obs in self.world.observe().items():
            commands[rid], self.memories[rid] = self.brain.step(obs, self.memories[rid], self.params)
        return commands

    def tick(self, timed: bool) -> None:
        self.tick_with(self.commands(), timed)

    def tick_with(self, commands: dict[int, Command], timed: bool) -> None:
        """Step the world with `commands`; if `timed`, keep the step's time and its sensor phase's."""
        start = time.perf_counter()
        self.world.step(commands)
        if timed:
            self.steps.append(time.perf_counter() - start)
        else:
            self.sensors.pop()


def measure(n: int, ticks: int, warmup: int, spacing: float) -> list[dict[str, Any]]:
    data = scenarios.read("random")
    data["random"] = {**data["random"], "spacing": spacing}
    scenario = scenarios.from_dict(data, robots=n, seed=1)
    runs = [Driven(scenario, bulk) for _, bulk in DRIVES]
    with fewer_gc_pauses():  # as simulate runs
        for k in range(warmup + ticks):
            for run in runs:
                run.tick(timed=k >= warmup)
    same = runs[0].world.state() == runs[1].world.state()
    rows = []
    for (name, _), run in zip(DRIVES, runs, strict=True):
        step, sense = statistics.median(run.steps), statistics.median(run.sensors)
        rows.append(
            {
                "n": n,
                "drive": name,
                "step_ms": step * 1e3,
                "sensors_ms": sense * 1e3,
                "physics_ms": (step - sense) * 1e3,
                "real_time": scenario.profile.world.tick / step,
                "contacts": run.world.collisions,
                "same": same,
            }
        )
    rows[1]["speedup"] = rows[0]["step_ms"] / rows[1]["step_ms"]
    rows[1]["physics_speedup"] = rows[0]["physics_ms"] / rows[1]["physics_ms"]
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    headers = ("n", "drive", "step ms", "sensors ms", "physics ms", "x real time", "contacts", "same", "step ratio")
    body = [
        (
            str(r["n"]),
            r["drive"],
            f"{r['step_ms']:.2f}",
            f"{r['sensors_ms']:.2f}",
            f"{r['physics_ms']:.2f}",
            f"{r['real_time']:.2f}",
            str(r["contacts"]),
            str(r["same"]),
            f"{r['speedup']:.2f}x (physics {r['physics_speedup']:.1f}x)" if "speedup" in r else "baseline",
        )
        for r in rows
    ]
    return table(headers, body, left=2)


def add_run_arguments(parser: argparse.ArgumentParser, sizes: str, ticks: int) -> None:
    """--sizes, --ticks and --warmup, as every in-process world benchmark takes them."""
    parser.add_argument("--sizes", default=sizes, help="robot counts (default %(default)s)")
    parser.add_argument("--ticks", type=int, default=ticks, help="timed ticks per world (default %(default)s)")
    parser.add_argument("--warmup", type=int, default=20, help="untimed ticks first (default %(default)s)")


def run_sizes(args: argparse.Namespace) -> list[int] | None:
    """The robot counts of --sizes, or None if they, --ticks or --warmup are unusable."""
    try:
        sizes = [int(part) for part in args.sizes.split(",") if part.strip()]
    except ValueError:
        return None
    return sizes if sizes and min(sizes) >= 1 and args.ticks >= 1 and args.warmup >= 0 else None


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("world_step", __doc__)
    add_run_arguments(parser, sizes="100,1000", ticks=10)
    parser.add_argument("--spacing", type=float, default=1.0, help="start-line spacing, m (default %(default)s)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    sizes = run_sizes(args)
    if sizes is None or not args.spacing > 0:
        print("bench: --sizes needs robot counts >= 1, --ticks >= 1, --warmup >= 0, --spacing > 0", file=sys.stderr)
        return 2
    rows = [row for n in sizes for row in measure(n, args.ticks, args.warmup, args.spacing)]
    if args.json:
        print(json.dumps({"cpus": os.cpu_count(), "spacing": args.spacing, "rows": rows}, indent=2))
        return 0
    print(f"World.step, lifelike random scenario (spacing {args.spacing} m), one process ({os.cpu_count()} CPUs)")
    print(format_table(rows))
    if not all(r["same"] for r in rows):
        print("warning: the two drives ended on different floats", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
