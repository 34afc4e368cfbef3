"""What a person at a terminal sees: a one-line progress display while a run goes, and the summary after."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from agents.wire import WorldState
from world.monitor import ConvergenceMonitor, RunSummary, inversions
from world.scenario import Scenario


class Progress:
    """Redraws one status line on stderr, at most `interval` seconds apart, and only on a terminal. It is a tick
    hook (`world.loop.TickHook`); it is also a stream for log lines, which it writes on a line of their own."""

    def __init__(self, scenario: Scenario, stream: TextIO = sys.stderr, interval: float = 0.25) -> None:
        self.scenario = scenario
        self.stream = stream
        self.interval = interval
        self.enabled = stream.isatty()
        self._last = 0.0

    def __call__(self, state: WorldState, monitor: ConvergenceMonitor) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < self.interval:
            return
        self._last = now
        line = (
            f"{self.scenario.name} [{self.scenario.profile.name}] t={state.t:7.1f}s "
            f"inversions={inversions(state):3d} moving={monitor.moving:3d}/{len(state.robots)} "
            f"collisions={state.collisions}"
        )
        self.stream.write("\r" + line + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def write(self, text: str) -> None:
        """Write `text` (whole lines) after clearing the status line; the next update redraws it."""
        self.stream.write("\r\x1b[K" + text if self.enabled else text)

    def flush(self) -> None:
        self.stream.flush()


def print_summary(report: RunSummary, stream: TextIO = sys.stdout) -> None:
    """The summary as a small table."""
    convergence = report.convergence_time
    when = f"{convergence:.1f} s" if convergence is not None else "never"
    lines = [
        f"scenario {report.scenario}  profile {report.profile}  seed {report.seed}  robots {report.n}",
        f"sorted {'yes' if report.sorted else 'no'}   converged {'yes' if report.converged else 'no'}"
        f" (at {when})   sim time {report.sim_time:.1f} s   collisions {report.collisions}",
        f"final x set differs from the initial set by at most {report.position_set_error:.3f} m",
    ]
    if not report.all_alive and report.served is not None and report.served.robots_alive_at_end is not None:
        dead = sorted({robot.id for robot in report.robots} - set(report.served.robots_alive_at_end))
        lines.append(f"robots not alive at the end: {', '.join(map(str, dead))} (held still): no success")
    lines += [
        "",
        "  id       x0       y0   ->       x        y",
    ]
    for robot in report.robots:
        lines.append(f"{robot.id:4d} {robot.x0:8.3f} {robot.y0:8.3f}   -> {robot.x:8.3f} {robot.y:8.3f}")
    stream.write("\n".join(lines) + "\n")
