"""Watching a run from the ground truth: is it sorted, has it converged, and the summary at its end."""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from agents.wire import WorldState
from world.scenario import ConvergenceParams, Scenario


def is_sorted(state: WorldState) -> bool:
    """True when the robots stand in rank order along x, strictly ascending."""
    xs = [r.x for r in sorted(state.robots, key=lambda r: r.id)]
    return all(a < b for a, b in itertools.pairwise(xs))


def inversions(state: WorldState) -> int:
    """How many pairs of robots are out of rank order along x."""
    xs = [r.x for r in sorted(state.robots, key=lambda r: r.id)]
    return sum(1 for i in range(len(xs)) for j in range(i + 1, len(xs)) if xs[i] > xs[j])


@dataclass
class ConvergenceMonitor:
    """Converged once the robots have stayed sorted for `params.hold` seconds while none of them moved
    further than `params.speed * params.hold` from where it was at the start of that stretch: their mean
    speeds are near zero, whatever jitter sensor noise leaves in the instantaneous ones. The convergence
    time is when that quiet, sorted stretch began."""

    params: ConvergenceParams
    converged_at: float | None = None
    moving: int = 0
    _window: deque[tuple[float, dict[int, tuple[float, float]]]] = field(default_factory=deque)

    def update(self, state: WorldState) -> bool:
        self.moving = sum(1 for r in state.robots if r.speed >= self.params.speed)
        if not is_sorted(state):
            self._window.clear()
            return False
        window = self._window
        window.append((state.t, {r.id: (r.x, r.y) for r in state.robots}))
        hold = self.params.hold - 1e-9
        while len(window) > 1 and state.t - window[1][0] >= hold:
            window.popleft()
        start_t, start = window[0]
        if state.t - start_t >= hold:
            reach = self.params.speed * self.params.hold
            if all(math.dist(start[r.id], (r.x, r.y)) <= reach for r in state.robots if r.id in start):
                self.converged_at = start_t
        return self.converged_at is not None


def summary(
    scenario: Scenario,
    initial: WorldState,
    final: WorldState,
    monitor: ConvergenceMonitor,
    **extra: Any,
) -> dict[str, Any]:
    """The end-of-run report that `fallin sim`, `fallin world` and `fallin analyze` print."""
    start = {r.id: r for r in initial.robots}
    robots = [
        {"id": r.id, "x0": start[r.id].x, "y0": start[r.id].y, "x": r.x, "y": r.y}
        for r in sorted(final.robots, key=lambda r: r.id)
    ]
    x0 = sorted(r["x0"] for r in robots)
    x1 = sorted(r["x"] for r in robots)
    return {
        "scenario": scenario.name,
        "profile": scenario.profile.name,
        "seed": scenario.seed,
        "n": scenario.n,
        "sorted": is_sorted(final),
        "converged": monitor.converged_at is not None,
        "convergence_time": monitor.converged_at,
        "sim_time": final.t,
        "ticks": final.tick,
        "collisions": final.collisions,
        "position_set_error": max((abs(a - b) for a, b in zip(x0, x1, strict=True)), default=0.0),
        "robots": robots,
        **extra,
    }


def exit_status(report: dict[str, Any]) -> int:
    return 0 if report["sorted"] and report["converged"] else 1
