"""Watching a run from the ground truth: is it sorted, has it converged, and the summary at its end."""

from __future__ import annotations

import itertools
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
    """Converged once sorted with every speed below `params.speed` for `params.hold` seconds; the convergence
    time is when that quiet, sorted stretch began."""

    params: ConvergenceParams
    quiet_since: float | None = None
    converged_at: float | None = None
    moving: int = field(default=0)

    def update(self, state: WorldState) -> bool:
        self.moving = sum(1 for r in state.robots if r.speed >= self.params.speed)
        if self.moving == 0 and is_sorted(state):
            if self.quiet_since is None:
                self.quiet_since = state.t
            if state.t - self.quiet_since >= self.params.hold - 1e-9:
                self.converged_at = self.quiet_since
        else:
            self.quiet_since = None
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
