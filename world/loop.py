"""One run of a scenario, tick by tick, without any transport: the world, the convergence monitor, the
progress line and the summary. The in-process simulator and the world server both drive it, so they stop at
the same tick and report the same summary."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from agents.wire import Command, WorldState
from tools.terminal import Progress
from world.monitor import ConvergenceMonitor, summary
from world.scenario import Scenario
from world.world import World


class TickLoop:
    """`while loop.running: loop.step(commands)`, then `loop.report()`."""

    def __init__(self, scenario: Scenario, progress: Progress | None = None) -> None:
        self.scenario = scenario
        self.world = World(scenario)
        self.monitor = ConvergenceMonitor(scenario.profile.convergence)
        self.initial = self.state = self.world.state()
        self.progress = progress if progress is not None else Progress(scenario)
        self.converged = False

    @property
    def running(self) -> bool:
        """Neither converged nor at the scenario's max time."""
        return not self.converged and self.state.t < self.scenario.max_time - 1e-9

    def step(self, commands: Mapping[int, Command]) -> WorldState:
        """Advance the world one tick with `commands` and update the monitor and the progress line."""
        self.state = self.world.step(commands)
        self.converged = self.monitor.update(self.state)
        self.progress.update(self.state, self.monitor)
        return self.state

    def report(self, **extra: Any) -> dict[str, Any]:
        """The summary of the run so far (clears the progress line)."""
        self.progress.close()
        return summary(
            self.scenario, self.initial, self.state, self.monitor, closest_approach=self.world.closest_approach, **extra
        )
