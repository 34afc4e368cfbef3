"""What a person at a terminal sees: one status line while something goes (a run, a replay), and tables after."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Sequence
from typing import TextIO

from fallin.agents.wire import WorldState
from fallin.world.monitor import ConvergenceMonitor, RunSummary, inversions
from fallin.world.scenario import Scenario


class StatusLine:
    """One line on a terminal, redrawn in place at most `interval` seconds apart; nothing when `stream` is no
    terminal. Every progress display of fallin draws through it."""

    def __init__(self, stream: TextIO = sys.stderr, interval: float = 0.25) -> None:
        self.stream = stream
        self.interval = interval
        self.enabled = stream.isatty()
        self._last = 0.0

    def due(self) -> bool:
        """Whether a redraw now would be shown (so a caller can skip building the text)."""
        return self.enabled and time.monotonic() - self._last >= self.interval

    def show(self, text: str, force: bool = False) -> None:
        if not self.enabled or not (force or self.due()):
            return
        self._last = time.monotonic()
        self.stream.write("\r" + text + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


class Progress(StatusLine):
    """The status line of a run: time, inversions, robots moving, collisions. It is a tick hook
    (`fallin.world.loop.TickHook`); it is also a stream for log lines, which it writes on a line of their own."""

    def __init__(self, scenario: Scenario, stream: TextIO = sys.stderr, interval: float = 0.25) -> None:
        super().__init__(stream, interval)
        self.scenario = scenario

    def __call__(self, state: WorldState, monitor: ConvergenceMonitor) -> None:
        if not self.due():
            return
        self.show(
            f"{self.scenario.name} [{self.scenario.profile.name}] t={state.t:7.1f}s "
            f"inversions={inversions(state):3d} moving={monitor.moving:3d}/{len(state.robots)} "
            f"collisions={state.collisions}"
        )

    def write(self, text: str) -> None:
        """Write `text` (whole lines) after clearing the status line; the next update redraws it."""
        self.stream.write("\r\x1b[K" + text if self.enabled else text)

    def flush(self) -> None:
        self.stream.flush()


def table(headers: Sequence[str], rows: Iterable[Sequence[str]], left: int = 0) -> str:
    """A plain-text table: a header, a rule of dashes, then `rows`; the first `left` columns flush left, the others
    right (numbers)."""
    lines = [tuple(headers), *(tuple(row) for row in rows)]
    widths = [max(len(cell) for cell in column) for column in zip(*lines, strict=True)]

    def render(line: Sequence[str]) -> str:
        cells = (c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths, strict=True)))
        return "  ".join(cells).rstrip()

    return "\n".join([render(lines[0]), "  ".join("-" * w for w in widths), *map(render, lines[1:])])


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
