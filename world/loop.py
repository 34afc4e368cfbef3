"""One run of a scenario, tick by tick, without any transport: the world, the convergence monitor and the
summary. The in-process simulator and the world server both drive it, so they stop at the same tick and report
the same summary. It writes nothing: whoever wants to watch a run (a progress line, a recorder) passes a tick
hook."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace

from fallin.agents.wire import Command, WorldState
from fallin.world.monitor import ConvergenceMonitor, RunSummary, ServedRun, summarise
from fallin.world.scenario import Scenario
from fallin.world.world import World

TickHook = Callable[[WorldState, ConvergenceMonitor], None]
"""Called after every tick with the new ground truth and the monitor that has just seen it."""


class TickLoop:
    """`while loop.running: loop.step(commands)`, then `loop.report()`."""

    def __init__(self, scenario: Scenario, hooks: tuple[TickHook, ...] = ()) -> None:
        self.scenario = scenario
        self.world = World(scenario)
        self.monitor = ConvergenceMonitor(scenario.profile.convergence)
        self.initial = self.state = self.world.state()
        self.hooks = hooks
        self.converged = False

    @property
    def running(self) -> bool:
        """Neither converged nor at the scenario's max time."""
        return not self.converged and self.state.t < self.scenario.max_time - 1e-9

    def step(self, commands: Mapping[int, Command]) -> WorldState:
        """Advance the world one tick with `commands`, update the monitor and call the hooks."""
        self.state = self.world.step(commands)
        self.converged = self.monitor.update(self.state)
        for hook in self.hooks:
            hook(self.state, self.monitor)
        return self.state

    def report(self, served: ServedRun | None = None) -> RunSummary:
        """The summary of the run so far."""
        summary = summarise(self.scenario, self.initial, self.state, self.monitor, self.world.closest_approach)
        return summary if served is None else replace(summary, served=served)
