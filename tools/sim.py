"""Run a scenario in one process: the world and every robot's controller, tick by tick, until the robots are
sorted and still (or --max-time). Prints a summary; exit status 0 when converged sorted, 1 when not, 2 on bad
input."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from agents.controllers import get as get_controller
from agents.wire import Command, Observation, WorldState
from tools.progress import print_summary
from world import scenario as scenarios
from world.loop import TickLoop
from world.monitor import exit_status

# Called once per tick with what was observed, what was commanded, each robot's controller memory, and the
# ground truth that followed.
TickObserver = Callable[[dict[int, Observation], dict[int, Command], dict[int, Any], WorldState], None]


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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument(
        "--record",
        metavar="OUT.mcap",
        help="also write the run into an MCAP file, as `fallin record` would (read it with fallin info/analyze/replay)",
    )
    parser.add_argument("--run", default="sim", help="run name of the recorded keys, fallin/RUN/... (default sim)")


def simulate(scenario: scenarios.Scenario, observers: tuple[TickObserver, ...] = ()) -> dict:
    """Run `scenario` to convergence or its max time and return the summary."""
    loop = TickLoop(scenario)
    params = scenario.profile.controller
    brain = get_controller(params.name)
    memories = {spec.id: brain.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
    while loop.running:
        observations = loop.world.observe()
        commands = {}
        for robot_id, obs in observations.items():
            commands[robot_id], memories[robot_id] = brain.step(obs, memories[robot_id], params)
        state = loop.step(commands)
        for observer in observers:
            observer(observations, commands, memories, state)
    return loop.report()


def run(args: argparse.Namespace) -> int:
    try:
        scenario = scenario_from_args(args)
    except scenarios.ScenarioError as exc:
        print(f"fallin sim: {exc}", file=sys.stderr)
        return 2
    recording = None
    if getattr(args, "record", None):
        from tools.recording import SimRecording  # only a recording sim needs mcap

        try:
            recording = SimRecording(args.record, args.run, scenario)
        except (OSError, ValueError) as exc:  # ValueError: WireError for a bad --run
            print(f"fallin sim: cannot record into {args.record}: {exc}", file=sys.stderr)
            return 2
    report = None
    try:
        report = simulate(scenario, (recording.observe,) if recording else ())
    finally:
        if recording is not None:
            recording.finish(report)
    if args.json:
        print(json.dumps(report))
    else:
        print_summary(report)
    return exit_status(report)
