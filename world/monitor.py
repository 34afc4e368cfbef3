"""Watching a run from the ground truth: is it sorted, has it converged, and the summary at its end.

`RunSummary` is the one typed end-of-run report: `fallin sim` and `fallin world` print it (`to_dict()` is the
`--json` output and the "finished" event's detail), and `fallin analyze` reads it back (`from_dict`)."""

from __future__ import annotations

import itertools
import math
import statistics
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fallin.agents.wire import WorldState
from fallin.world.scenario import ConvergenceParams, Scenario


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


def position_set_error(x0: Iterable[float], x1: Iterable[float]) -> float:
    """How far (m) the final set of x positions is from the initial set: the largest gap between the two sets,
    each sorted (0 for no robots)."""
    return max((abs(a - b) for a, b in zip(sorted(x0), sorted(x1), strict=True)), default=0.0)


def nearest_rank(ordered: Sequence[float], q: float) -> float:
    """The q-quantile (0 < q <= 1) of sorted, non-empty `ordered` by the nearest-rank method."""
    return ordered[max(math.ceil(q * len(ordered)) - 1, 0)]


@dataclass(frozen=True)
class Percentiles:
    """count / median / p99 (nearest rank) / max of microsecond samples (None when there are none)."""

    count: int = 0
    median_us: float | None = None
    p99_us: float | None = None
    max_us: float | None = None

    @classmethod
    def of(cls, samples_us: Iterable[float]) -> Percentiles:
        ordered = sorted(samples_us)
        if not ordered:
            return cls()
        return cls(len(ordered), statistics.median(ordered), nearest_rank(ordered, 0.99), ordered[-1])


@dataclass(frozen=True)
class RobotSummary:
    id: int
    x0: float
    y0: float
    x: float
    y: float


@dataclass(frozen=True)
class Timing:
    wall_time: float
    ticks_per_second: float | None
    obs_to_cmd: Percentiles
    overruns: int


@dataclass(frozen=True)
class ServedRun:
    """What a world server adds to the summary: its run and clock, and the counts of its traffic."""

    run: str
    clock: str
    rejected: Mapping[str, int]
    late_commands: Mapping[str, int]
    missed_ticks: Mapping[str, int]
    robots_lost: int
    robots_joined: int
    timing: Timing
    robots_alive_at_end: tuple[int, ...] | None = None
    """The robots whose processes were alive (held their tokens) when the run ended; None in a summary written
    before this field existed."""

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass(frozen=True)
class RunSummary:
    """The end-of-run report (see the module docstring); `served` is None for a run without a server."""

    scenario: str
    profile: str
    seed: int
    sorted: bool
    convergence_time: float | None
    sim_time: float
    ticks: int
    collisions: int
    robots: tuple[RobotSummary, ...]
    closest_approach: float
    served: ServedRun | None = None

    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def converged(self) -> bool:
        return self.convergence_time is not None

    @property
    def position_set_error(self) -> float:
        return position_set_error((r.x0 for r in self.robots), (r.x for r in self.robots))

    @property
    def all_alive(self) -> bool:
        """Every robot's process was alive at the end (a run without a server has no processes to lose). A
        held-still body may stand sorted and quiet, so a run that lost robots is no success."""
        alive = self.served.robots_alive_at_end if self.served is not None else None
        return alive is None or set(alive) >= {robot.id for robot in self.robots}

    def succeeded(self) -> bool:
        """The run did what it is for: it ended sorted and converged, with every robot alive."""
        return self.sorted and self.converged and self.all_alive

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict, keys in the order `--json` has always printed them."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "profile": self.profile,
            "seed": self.seed,
            "n": self.n,
            "sorted": self.sorted,
            "converged": self.converged,
            "convergence_time": self.convergence_time,
            "sim_time": self.sim_time,
            "ticks": self.ticks,
            "collisions": self.collisions,
            "position_set_error": self.position_set_error,
            "robots": [vars(robot).copy() for robot in self.robots],
            "closest_approach": self.closest_approach,
        }
        if self.served is not None:
            served = self.served
            timing, alive = served.timing, served.robots_alive_at_end
            out |= {
                "run": served.run,
                "clock": served.clock,
                "rejected": dict(served.rejected),
                "rejected_total": served.rejected_total,
                "late_commands": dict(served.late_commands),
                "missed_ticks": dict(served.missed_ticks),
                "robots_lost": served.robots_lost,
                "robots_joined": served.robots_joined,
                "robots_alive_at_end": None if alive is None else list(alive),
                "all_alive": self.all_alive,
                "timing": {**vars(timing), "obs_to_cmd": vars(timing.obs_to_cmd).copy()},
            }
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSummary:
        """The summary of a dict made by `to_dict` (and perhaps through JSON, where an infinite closest approach
        became null). ValueError, naming the field, for anything else."""
        try:
            served = _served_from_dict(data) if "run" in data else None
            closest = data["closest_approach"]
            return cls(
                scenario=_typed(data, "scenario", str),
                profile=_typed(data, "profile", str),
                seed=_typed(data, "seed", int),
                sorted=_typed(data, "sorted", bool),
                convergence_time=_typed(data, "convergence_time", float, optional=True),
                sim_time=_typed(data, "sim_time", float),
                ticks=_typed(data, "ticks", int),
                collisions=_typed(data, "collisions", int),
                robots=tuple(_robot_from_dict(robot) for robot in data["robots"]),
                closest_approach=math.inf if closest is None else _typed(data, "closest_approach", float),
                served=served,
            )
        except KeyError as error:
            raise ValueError(f"run summary: missing field {error}") from None
        except TypeError as error:
            raise ValueError(f"run summary: {error}") from None


def _typed(data: Mapping[str, Any], key: str, kind: type, optional: bool = False) -> Any:
    value = data[key]
    if value is None and optional:
        return None
    ok = isinstance(value, bool) if kind is bool else isinstance(value, kind) and not isinstance(value, bool)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not ok:
        raise TypeError(f"{key} must be {kind.__name__}, got {value!r}")
    return value


def _robot_from_dict(data: Mapping[str, Any]) -> RobotSummary:
    if not isinstance(data, Mapping) or set(data) != {"id", "x0", "y0", "x", "y"}:
        raise TypeError(f"each robot must be {{id, x0, y0, x, y}}, got {data!r}")
    coordinates = (_typed(data, key, float) for key in ("x0", "y0", "x", "y"))
    return RobotSummary(_typed(data, "id", int), *coordinates)


def _ids(value: Any) -> tuple[int, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in value):
        raise TypeError(f"robots_alive_at_end must be a list of robot ids, got {value!r}")
    return tuple(value)


def _served_from_dict(data: Mapping[str, Any]) -> ServedRun:
    timing = data["timing"]
    return ServedRun(
        run=_typed(data, "run", str),
        clock=_typed(data, "clock", str),
        rejected=dict(data["rejected"]),
        late_commands=dict(data["late_commands"]),
        missed_ticks=dict(data["missed_ticks"]),
        robots_lost=_typed(data, "robots_lost", int),
        robots_joined=_typed(data, "robots_joined", int),
        robots_alive_at_end=_ids(data.get("robots_alive_at_end")),
        timing=Timing(
            wall_time=_typed(timing, "wall_time", float),
            ticks_per_second=_typed(timing, "ticks_per_second", float, optional=True),
            obs_to_cmd=Percentiles(**timing["obs_to_cmd"]),
            overruns=_typed(timing, "overruns", int),
        ),
    )


def summarise(
    scenario: Scenario, initial: WorldState, final: WorldState, monitor: ConvergenceMonitor, closest_approach: float
) -> RunSummary:
    """The summary of a run from `initial` to `final` (no server part)."""
    start = {r.id: r for r in initial.robots}
    robots = tuple(
        RobotSummary(id=r.id, x0=start[r.id].x, y0=start[r.id].y, x=r.x, y=r.y)
        for r in sorted(final.robots, key=lambda r: r.id)
    )
    return RunSummary(
        scenario=scenario.name,
        profile=scenario.profile.name,
        seed=scenario.seed,
        sorted=is_sorted(final),
        convergence_time=monitor.converged_at,
        sim_time=final.t,
        ticks=final.tick,
        collisions=final.collisions,
        robots=robots,
        closest_approach=closest_approach,
    )


def exit_status(summary: RunSummary) -> int:
    """0 when the run succeeded, 1 when it did not."""
    return 0 if summary.succeeded() else 1
