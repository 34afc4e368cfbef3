"""Command-line options that several commands share: the scenario's (sim, world, run) and the run's (world, run)."""

from __future__ import annotations

import argparse
import math

from fallin.tools.cli.outputs import add_force_argument
from fallin.world import scenario as scenarios
from fallin.world.clocks import CLOCKS


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every command that builds a scenario shares (sim, world, run)."""
    parser.add_argument("--scenario", default="paper-a", help="built-in name or a .toml path (default paper-a)")
    parser.add_argument("--profile", choices=sorted(scenarios.PROFILES), help="override the scenario's profile")
    parser.add_argument("--robots", type=int, help="number of robots (random: any n; paper-*: the first n)")
    parser.add_argument("--seed", type=int, help="seed of the layout (random), the noise and the controllers")
    parser.add_argument("--max-time", type=float, help="simulated seconds before giving up (default 900)")
    parser.add_argument("--controller", help="the robots' controller by name (controller.name; default paper)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def scenario_from_args(args: argparse.Namespace) -> scenarios.Scenario:
    return scenarios.load(
        args.scenario,
        profile=args.profile,
        robots=args.robots,
        seed=args.seed,
        max_time=args.max_time,
        controller=getattr(args, "controller", None),
    )


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options `fallin world` shares with `fallin run` (besides the scenario's)."""
    parser.add_argument(
        "--clock",
        choices=CLOCKS,
        default="lockstep",
        help="lockstep (default): each tick waits for every robot's command; realtime: ticks on the wall clock",
    )
    parser.add_argument("--rate", type=_positive, default=1.0, help="realtime: simulated seconds per wall second")
    parser.add_argument("--start-timeout", type=_positive, default=30.0, help="seconds to wait for the robots (30)")
    parser.add_argument(
        "--command-timeout", type=_positive, default=2.0, help="lockstep: seconds to wait for a tick's commands (2)"
    )
    parser.add_argument(
        "--deadman", type=_positive, default=1.0, help="realtime: stop a robot silent for this many seconds (1)"
    )
    parser.add_argument("--stats", metavar="FILE", help="write timing samples (JSON) to FILE at the end")
    add_force_argument(parser, "the output files (--stats, --record)")
