"""The in-process loop: the world and every robot's controller, tick by tick, in one process.

This is one of the two thin loops around the same `controller.step` (the other is the robot process,
agents/robot.py), running the controller the scenario names (`fallin.agents.controllers.registry`); in lockstep the
distributed run ends on exactly the floats of this one.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from fallin.agents.controllers import registry as controllers
from fallin.agents.wire import Command, Observation, WorldState
from fallin.tools.processes.supervisor import fewer_gc_pauses
from fallin.world.log import Log, Stream
from fallin.world.loop import TickHook, TickLoop
from fallin.world.monitor import RunSummary
from fallin.world.scenario import Scenario

# Called once per tick with what was observed, what was commanded, each robot's controller memory, and the
# ground truth that followed.
TickObserver = Callable[[dict[int, Observation], dict[int, Command], dict[int, Any], WorldState], None]


def simulate(
    scenario: Scenario,
    observers: tuple[TickObserver, ...] = (),
    on_start: tuple[Callable[[WorldState], None], ...] = (),
    hooks: tuple[TickHook, ...] = (),
    log: Stream = sys.stderr,
) -> RunSummary:
    """Run `scenario` to convergence or its max time and return the summary. `on_start` get the initial world
    state, each observer every tick, and `hooks` every tick's state with the convergence monitor. A non-finite
    command (a controller that blew up) is dropped and logged, and that robot stands still for the tick, as the
    world server treats one that arrives over zenoh, so a lockstep run still ends on this run's floats."""
    loop = TickLoop(scenario, hooks)
    warn, dropped = Log("fallin sim", log), 0
    for hook in on_start:
        hook(loop.initial)
    params = scenario.profile.controller
    brain = controllers.get(params.name)
    memories = {spec.id: brain.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
    with fewer_gc_pauses():
        while loop.running:
            observations = loop.world.observe()
            commands = {}
            for robot_id, obs in observations.items():
                command, memories[robot_id] = brain.step(obs, memories[robot_id], params)
                if command.is_finite():
                    commands[robot_id] = command
                else:
                    dropped += 1
                    warn.limited("non_finite", f"dropped a non-finite command ({dropped} so far): {command}")
            state = loop.step(commands)
            for observer in observers:
                observer(observations, commands, memories, state)
    return loop.report()
