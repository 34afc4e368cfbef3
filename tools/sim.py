"""Run a scenario in one process: the world and every robot's controller, tick by tick, until the robots are
sorted and still (or --max-time). Prints a summary; exit status 0 when converged sorted, 1 when not, 2 on bad
input."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from agents import controller
from agents.wire import Command, Observation, WorldState
from tools.progress import Progress, print_summary
from world import scenario as scenarios
from world.monitor import ConvergenceMonitor, exit_status, summary
from world.world import World

# Called once per tick with what was observed, what was commanded, and the ground truth that followed.
TickObserver = Callable[[dict[int, Observation], dict[int, Command], dict[int, controller.Memory], WorldState], None]


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every command that builds a scenario shares (sim, world, run)."""
    parser.add_argument("--scenario", default="paper-a", help="built-in name or a .toml path (default paper-a)")
    parser.add_argument("--profile", choices=sorted(scenarios.PROFILES), help="override the scenario's profile")
    parser.add_argument("--robots", type=int, help="number of robots (random: any n; paper-*: the first n)")
    parser.add_argument("--seed", type=int, help="seed of the layout (random), the noise and the controllers")
    parser.add_argument("--max-time", type=float, help="simulated seconds before giving up (default 900)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def scenario_from_args(args: argparse.Namespace) -> scenarios.Scenario:
    return scenarios.load(
        args.scenario, profile=args.profile, robots=args.robots, seed=args.seed, max_time=args.max_time
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)


def simulate(scenario: scenarios.Scenario, observers: tuple[TickObserver, ...] = ()) -> dict:
    """Run `scenario` to convergence or its max time and return the summary."""
    world = World(scenario)
    params = scenario.profile.controller
    memories = {spec.id: controller.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
    monitor = ConvergenceMonitor(scenario.profile.convergence)
    initial = state = world.state()
    progress = Progress(scenario)
    while state.t < scenario.max_time - 1e-9:
        observations = world.observe()
        commands = {}
        for robot_id, obs in observations.items():
            commands[robot_id], memories[robot_id] = controller.step(obs, memories[robot_id], params)
        state = world.step(commands)
        for observer in observers:
            observer(observations, commands, memories, state)
        converged = monitor.update(state)
        progress.update(state, monitor)
        if converged:
            break
    progress.close()
    return summary(scenario, initial, state, monitor, closest_approach=world.closest_approach)


def run(args: argparse.Namespace) -> int:
    try:
        scenario = scenario_from_args(args)
    except scenarios.ScenarioError as exc:
        print(f"fallin sim: {exc}", file=sys.stderr)
        return 2
    report = simulate(scenario)
    if args.json:
        print(json.dumps(report))
    else:
        print_summary(report)
    return exit_status(report)
