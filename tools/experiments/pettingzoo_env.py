"""The in-process world as a PettingZoo Parallel environment: each robot an agent (`robot_1` ...), its observation
the robot's Observation flattened to a fixed-size vector (`Layout`), its action the Command it sends.

Observation vector, float64: [robot id, t, y, heading], then for each robot id k = 1..n the triple (seen, range,
bearing) of its fiducial (zeros when not seen, the robot's own slot included), then the laser's beams, a beam
that hit nothing reading the laser's range_max (none in a profile without a laser). Action, float64: (linear,
lateral, angular) in the body frame, as a Command, clipped to the action space (`LIMIT_SPEED`, `LIMIT_TURN` or
the profile's own tighter bounds); a non-finite one is dropped, the robot standing still for the tick, as
`fallin sim` does.

Reward, the same for every agent each tick: the number of rank inversions the tick removed (added ones count
negative), minus `time_cost` per second of simulated time; a run's total is the inversions sorted away less the
time it took. Every agent terminates when the run converges (sorted and still, the scenario's convergence test)
and is truncated at the scenario's max_time. `reset(seed=s)` (or `seed(s)`) makes the episodes that follow
reproducible: each reset without a seed draws the next scenario seed from a generator seeded there.

`Layout.controller(policy)` wraps a policy written against this environment, `policy(vector) -> action`, as a
fallin controller that flattens each Observation the same way, so what is trained here runs as a zenoh swarm.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import msgspec
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from fallin.agents.controllers.contract import Controller
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation, Status
from fallin.world import scenario as scenarios
from fallin.world.loop import TickLoop
from fallin.world.monitor import inversions

LIMIT_SPEED = 2.0
"""Bound of |linear| and |lateral| in the action space (m/s), where the profile's own bound is looser."""
LIMIT_TURN = 2.0
"""Bound of |angular| in the action space (rad/s), where the profile's own bound is looser."""
HEAD = 4


@dataclass(frozen=True)
class Layout:
    """How an Observation of a team of `robots` with `beams` laser beams becomes a vector, and the bounds of an
    action; the environment and `controller` share it, so a policy sees the same vector in both."""

    robots: int
    beams: int = 0
    range_max: float = 0.0
    speed: float = LIMIT_SPEED
    turn: float = LIMIT_TURN

    @property
    def size(self) -> int:
        return HEAD + 3 * self.robots + self.beams

    def flatten(self, obs: Observation) -> np.ndarray:
        vector = np.zeros(self.size)
        vector[:HEAD] = (obs.robot, obs.t, obs.y, obs.heading)
        for fiducial in obs.fiducials:
            if 1 <= fiducial.id <= self.robots:
                at = HEAD + 3 * (fiducial.id - 1)
                vector[at : at + 3] = (1.0, fiducial.range, fiducial.bearing)
        if obs.laser is not None and self.beams:
            ranges = np.minimum(np.asarray(obs.laser.ranges[: self.beams], dtype=float), self.range_max)
            vector[HEAD + 3 * self.robots : HEAD + 3 * self.robots + len(ranges)] = ranges
        return vector

    def command(self, obs: Observation, action: Any) -> Command:
        """The action as `obs`'s Command, clipped to the bounds."""
        linear, lateral, angular = (float(value) for value in np.asarray(action, dtype=float).reshape(3))
        return Command(
            obs.robot, obs.tick, _clip(linear, self.speed), _clip(lateral, self.speed), _clip(angular, self.turn)
        )

    def observation_space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self.size,), dtype=np.float64)

    def action_space(self) -> spaces.Box:
        high = np.array([self.speed, self.speed, self.turn])
        return spaces.Box(-high, high, dtype=np.float64)

    def controller(self, policy: Any) -> Controller:
        """`policy(vector) -> action` as a fallin controller (memory: the robot's id, status: "policy")."""
        return Controller(
            initial_memory=lambda robot, seed: PolicyMemory(robot),
            step=functools.partial(_policy_step, self, policy),
            status=lambda memory, tick: Status(robot=memory.robot, tick=tick, role="policy", state="policy"),
        )


def _clip(value: float, bound: float) -> float:
    """`value` within +-bound; NaN stays NaN (the command is then dropped, not moved to a bound)."""
    return max(-bound, min(bound, value)) if math.isfinite(value) else value


class PolicyMemory(msgspec.Struct, frozen=True):
    robot: int


def _policy_step(layout: Layout, policy: Any, obs: Observation, memory: PolicyMemory, params: ControllerParams):
    return layout.command(obs, policy(layout.flatten(obs))), memory


def layout_of(scenario: scenarios.Scenario) -> Layout:
    """The Layout of `scenario`'s team, its laser and its profile's bounds."""
    first = next(iter(TickLoop(scenario).world.observe().values()))
    beams = len(first.laser.ranges) if first.laser is not None else 0
    profile = scenario.profile
    speed = min(LIMIT_SPEED, profile.body.max_speed, profile.controller.max_speed)
    turn = min(LIMIT_TURN, profile.body.max_turn_rate)
    return Layout(scenario.n, beams, first.laser.range_max if beams else 0.0, speed, turn)


class FallinParallelEnv(ParallelEnv):
    """The PettingZoo Parallel environment of one scenario (module docstring: spaces, reward, termination)."""

    metadata: ClassVar[dict[str, Any]] = {"name": "fallin_v0", "render_modes": []}

    def __init__(self, scenario: str = "paper-a", *, time_cost: float = 0.01, **overrides: Any) -> None:
        self._name, self._overrides, self.time_cost = scenario, overrides, time_cost
        self.scenario = scenarios.load(scenario, **overrides)
        self.layout = layout_of(self.scenario)
        self.possible_agents = [f"robot_{spec.id}" for spec in sorted(self.scenario.robots, key=lambda s: s.id)]
        self.agents: list[str] = []
        self._observation_space = self.layout.observation_space()
        self._action_spaces = {agent: self.layout.action_space() for agent in self.possible_agents}
        self._seeds = np.random.default_rng(self.scenario.seed)
        self._loop: TickLoop | None = None
        self._observations: dict[int, Observation] = {}
        self._inversions = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def seed(self, seed: int | None = None) -> None:
        """Seed the generator of the scenario seeds of the episodes that follow."""
        self._seeds = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.seed(seed)
        episode_seed = int(self._seeds.integers(0, 2**32))
        self.scenario = scenarios.load(self._name, **{**self._overrides, "seed": episode_seed})
        self._loop = TickLoop(self.scenario)
        self._inversions = inversions(self._loop.state)
        self.agents = list(self.possible_agents)
        self._observations = self._loop.world.observe()
        return self._vectors(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._loop is None or not self.agents:
            raise RuntimeError("step() before reset(), or after the episode ended")
        commands = {}
        for robot_id, obs in self._observations.items():
            action = actions.get(f"robot_{robot_id}")
            command = self.layout.command(obs, action) if action is not None else None
            if command is not None and command.is_finite():
                commands[robot_id] = command
        state = self._loop.step(commands)
        now = inversions(state)
        reward = float(self._inversions - now) - self.time_cost * self.scenario.profile.world.tick
        self._inversions = now
        self._observations = self._loop.world.observe()
        done, cut = self._loop.converged, not self._loop.running and not self._loop.converged
        live = list(self.agents)
        if done or cut:
            self.agents = []
        return (
            self._vectors(live),
            dict.fromkeys(live, reward),
            dict.fromkeys(live, done),
            dict.fromkeys(live, cut),
            {agent: {} for agent in live},
        )

    def _vectors(self, agents: list[str] | None = None) -> dict[str, np.ndarray]:
        wanted = set(self.agents if agents is None else agents)
        vectors = {f"robot_{rid}": self.layout.flatten(obs) for rid, obs in self._observations.items()}
        return {agent: vector for agent, vector in vectors.items() if agent in wanted}

    def close(self) -> None:
        self._loop = None
