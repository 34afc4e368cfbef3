"""The ladder on robots other than the lifelike Pioneer at 0.1 s, and with the errors of real robots added around
its step (until the world models them): each run sorts, untouched, near its initial set."""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any

import pytest
from msgspec.structs import replace

from fallin.agents.controllers import registry
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc


def _scenario(n: int, seed: int, **sections: Any) -> sc.Scenario:
    data = {"name": "random", "random": {"count": n}, **sections}
    return sc.from_dict(data, robots=n, seed=seed, controller="ladder", max_time=200.0)


@pytest.mark.parametrize(
    "sections",
    [{"world": {"tick": 0.2}}, {"body": {"length": 0.6, "width": 0.5}}, {"body": {"max_turn_rate": 1.0}}],
    ids=["0.2 s tick", "0.6 x 0.5 m body", "1 rad/s turn"],
)
def test_a_coarser_tick_a_larger_body_or_a_slower_turn_sorts_untouched(sections: dict) -> None:
    summary = simulate(_scenario(8, 5001, **sections))
    assert summary.sorted and summary.converged
    assert summary.collisions == 0 and summary.position_set_error < 0.06


@dataclasses.dataclass(frozen=True)
class Errors:
    """Errors of a real robot, applied around the controller: its drive's scale on linear and angular speed (a
    fixed sign per robot), uniform noise on its y, heading and laser ranges, and laser dropouts."""

    drive: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    laser: float = 0.0
    dropout: float = 0.0

    def around(self, step: Any) -> Any:
        def noisy(obs: Observation, memory: Any, params: ControllerParams) -> tuple[Command, Any]:
            draw = random.Random(f"{obs.robot}/{obs.tick}")
            obs = replace(obs, y=obs.y + draw.uniform(-self.y, self.y))
            obs = replace(obs, heading=obs.heading + draw.uniform(-self.heading, self.heading))
            if obs.laser is not None:
                ranges = tuple(self._beam(r, draw) for r in obs.laser.ranges)
                obs = replace(obs, laser=replace(obs.laser, ranges=ranges))
            command, memory = step(obs, memory, params)
            signs = random.Random(f"{obs.robot}")
            linear, angular = 1 + self.drive * signs.choice((-1, 1)), 1 + self.drive * signs.choice((-1, 1))
            return replace(command, linear=command.linear * linear, angular=command.angular * angular), memory

        return noisy

    def _beam(self, r: float, draw: random.Random) -> float:
        if r == math.inf or draw.random() < self.dropout:
            return math.inf
        return r + draw.uniform(-self.laser, self.laser)


@pytest.mark.parametrize(
    ("errors", "set_error"),
    [
        (Errors(drive=0.01), 0.08),
        (Errors(y=0.01), 0.03),
        (Errors(heading=math.radians(0.5)), 0.03),
        (Errors(laser=0.02, dropout=0.01), 0.08),
        (Errors(drive=0.02, y=0.01, heading=math.radians(0.5), laser=0.02, dropout=0.01), 0.15),
    ],
    ids=["drive 1%", "y 1 cm", "heading 0.5 deg", "laser 2 cm, 1% dropouts", "all, drive 2%"],
)
def test_sixteen_robots_with_real_errors_sort_untouched(
    errors: Errors, set_error: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Each of these errors alone made the ladder collide and not sort (n = 16, seed 5001), before it closed its
    # loops on what it senses.
    ladder = registry.CONTROLLERS["ladder"]
    monkeypatch.setitem(registry.CONTROLLERS, "ladder", dataclasses.replace(ladder, step=errors.around(ladder.step)))
    summary = simulate(_scenario(16, 5002))
    assert summary.sorted and summary.converged
    assert summary.collisions == 0 and summary.position_set_error < set_error


def test_lost_observations_neither_misplace_a_wave_nor_collide(monkeypatch: pytest.MonkeyPatch) -> None:
    # A realtime world holds a robot's last command for a tick whose observation is lost, and the controller's
    # next observation comes two ticks after its last. Its deadbeat steps still act for one tick: a lift that
    # halved (0.075 m instead of 0.12) went unseen for a tick and put a wave, at 1% lost (seed 5001), a slot late.
    ladder = registry.CONTROLLERS["ladder"]
    last: dict[int, Command] = {}

    def lossy(obs: Observation, memory: Any, params: ControllerParams) -> tuple[Command, Any]:
        if obs.robot in last and random.Random(f"{obs.robot}/{obs.tick}/drop").random() < 0.01:
            return replace(last[obs.robot], tick=obs.tick), memory
        command, memory = ladder.step(obs, memory, params)
        last[obs.robot] = command
        return command, memory

    monkeypatch.setitem(registry.CONTROLLERS, "ladder", dataclasses.replace(ladder, step=lossy))
    summary = simulate(_scenario(16, 5001))
    assert summary.sorted and summary.converged
    assert summary.collisions == 0 and summary.position_set_error < 0.02
