"""The ladder controller: the start waves give every robot its slot's index and the team's size, fixed seeds
sort untouched on the initial set, and a robot that cannot run the scheme says why and stands still."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest
from fixed_seeds import lifelike_reports
from msgspec.structs import replace

from fallin.agents.controllers import ladder
from fallin.agents.controllers import ladder_plan as plan
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Fiducial, LaserScan, Observation
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc


def _scenario(n: int, seed: int, **sections: Any) -> sc.Scenario:
    data = {"name": "random", "random": {"count": n, "spacing": sections.pop("spacing", 1.0)}, **sections}
    return sc.from_dict(data, robots=n, seed=seed, controller="ladder", max_time=300.0)


# Regression seeds, not a success rate (the 50-seed sweeps in docs/controllers.md are that). The ladder uses no
# fiducial: at Stage's 8 m range it runs float for float as at 50 m.
@pytest.mark.parametrize(
    ("n", "seeds", "fiducial_range"),
    [(8, (1001, 1002, 1003, 1004), 50.0), (16, (1001, 1002), 50.0), (8, (1003, 1006), 8.0), (64, (1001,), 50.0)],
    ids=["8 robots", "16 robots", "8 robots, 8 m fiducial range", "64 robots"],
)
def test_lifelike_runs_sort_untouched_on_the_initial_set(n: int, seeds: tuple[int, ...], fiducial_range: float) -> None:
    reports = lifelike_reports("ladder", n, seeds, fiducial_range)
    for seed, report in zip(seeds, reports, strict=True):
        assert report["sorted"] and report["converged"], (seed, report["convergence_time"])
        assert report["position_set_error"] < 0.05, seed  # levelling on the finder's noisy bearings costs a few cm
        assert report["collisions"] == 0, seed
        # Once every pair takes its turns, odd-even transposition sorts in n rounds (the last one's move ends
        # within the round after).
        last_ready = plan.ready_at(0, n, ControllerParams())
        assert report["convergence_time"] <= last_ready + plan.round_time(1.0, ControllerParams()) * (n + 1), seed
        if n == 64:  # issue 13's target: within 3x the physical bound
            assert report["convergence_time"] <= 3 * report["bound"], seed


@pytest.mark.parametrize("spacing", [plan.MIN_SPACING, plan.MAX_SPACING])
def test_the_ends_of_the_supported_spacing_sort_untouched(spacing: float) -> None:
    scenario = _scenario(16, 2, spacing=spacing)
    summary = simulate(scenario)
    assert summary.sorted and summary.converged
    assert summary.collisions == 0 and summary.position_set_error < 0.05  # the levelling's few cm, as above


def test_the_waves_give_every_robot_its_slot_index_and_the_team_size() -> None:
    scenario = _scenario(13, 7)
    start = {spec.id: spec.x for spec in scenario.robots}
    order = sorted(start, key=start.__getitem__)
    seen: dict[int, ladder.Memory] = {}

    def observe(observations: Any, commands: Any, memories: dict[int, ladder.Memory], state: Any) -> None:
        if not seen and all(m.phase != ladder.LINE for m in memories.values()):
            seen.update(memories)

    simulate(scenario, observers=(observe,))
    assert {robot: memory.index for robot, memory in seen.items()} == {robot: order.index(robot) for robot in start}
    assert {memory.n for memory in seen.values()} == {13}
    assert {memory.from_right for memory in seen.values()} == set(range(13))


def _fiducials(seen: list[tuple[int, float, float]], tilt: float = 0.0) -> tuple[Fiducial, ...]:
    """Fiducial readings of robots at (dx, dy) from a robot facing +y, whose heading reads `tilt` too far left."""
    return tuple(
        Fiducial(id=i, range=math.hypot(dx, dy), bearing=math.atan2(dy, dx) - math.pi / 2 + tilt) for i, dx, dy in seen
    )


def test_the_robots_beside_are_told_by_their_fiducials_where_they_rest() -> None:
    # Robot 5 facing up, spacing 1 m: robot 2 rests one column left, robot 7 one right but 0.3 m higher (a drifted
    # height), robot 9 two columns right, robot 4 passes above the right column in a swap (0.8 m up).
    fiducials = _fiducials([(2, -1.0, 0.0), (7, 1.0, 0.3), (9, 2.0, 0.0), (4, 1.0, 0.8)])
    obs = Observation(robot=5, tick=0, t=0.0, y=0.0, heading=math.pi / 2, fiducials=fiducials)
    found = ladder._neighbours(obs, ladder.Memory(robot=5, spacing=1.0))
    assert (found.left_id, found.right_id) == (2, 7)
    missed = ladder._neighbours(replace(obs, fiducials=fiducials[2:]), found)
    assert (missed.left_id, missed.right_id) == (2, 7)  # a reading missed keeps the robot last seen there


def test_a_robot_levels_its_height_and_heading_on_the_robots_around_it() -> None:
    # Its odometry says it is on the line and square; in truth it is 0.1 m low and its heading reads 0.03 rad too
    # far left, so the four neighbours on the (level) line appear 0.1 m up and tilted. Between instants the robot
    # moves onto what its corrected y and heading say is the line, square (here the test moves it).
    memory = ladder.Memory(robot=5, spacing=1.0)
    for _ in range(20):
        low = 0.1 - memory.y_bias
        seen = [(10 + k, dx, low) for k, dx in enumerate((-2.0, -1.0, 1.0, 2.0))]
        fiducials = _fiducials(seen, tilt=0.03 - memory.heading_bias)
        obs = Observation(robot=5, tick=0, t=0.0, y=0.0, heading=math.pi / 2, fiducials=fiducials)
        memory = ladder._levelled(obs, memory)
    assert memory.y_bias == pytest.approx(0.1, abs=0.005)
    assert memory.heading_bias == pytest.approx(0.03, abs=0.002)


def test_without_a_laser_a_robot_says_so_and_stands_still() -> None:
    obs = Observation(robot=1, tick=0, t=0.0, y=0.0, heading=math.pi / 2)
    command, memory = ladder.step(obs, ladder.initial_memory(1, 0), ControllerParams(name="ladder"))
    assert (command.linear, command.angular) == (0.0, 0.0)
    assert ladder.status(memory, 0).state == "no laser"


def test_a_line_the_ladder_cannot_run_is_refused_when_the_scenario_loads() -> None:
    spaced = r"evenly spaced 0.6-3 m apart along x \(for a 0.44 x 0.38 m body\), got gaps 1-3 m"
    with pytest.raises(sc.ScenarioError, match=spaced):
        sc.load("paper-a", controller="ladder")  # x = 2, 6, 1, 3
    with pytest.raises(sc.ScenarioError, match=r"needs the laser"):
        sc.load("random", robots=4, profile="ideal", controller="ladder")
    with pytest.raises(sc.ScenarioError, match=r"facing \+y"):
        sc.from_dict(
            {"name": "t", "robots": [{"id": 1, "x": 0.0, "heading": 0}, {"id": 2, "x": 1.0}]}, controller="ladder"
        )


def test_robots_on_a_line_they_cannot_run_say_why_and_stand_still() -> None:
    # Past the scenario's check (a world built from a scenario edited in code): each robot refuses by itself.
    scenario = _scenario(4, 3)
    wide = tuple(dataclasses.replace(spec, x=4.0 * spec.x) for spec in scenario.robots)
    memories: dict[int, ladder.Memory] = {}

    def observe(observations: Any, commands: Any, latest: dict[int, ladder.Memory], state: Any) -> None:
        memories.update(latest)

    summary = simulate(dataclasses.replace(scenario, robots=wide, max_time=5.0), observers=(observe,))
    assert not summary.sorted
    assert {ladder.status(m, 0).state for m in memories.values()} == {"spacing 4.00 m unsupported"}
    assert all(abs(r.x - r.x0) < 1e-9 and abs(r.y - r.y0) < 1e-9 for r in summary.robots)


def test_a_pair_swaps_when_the_left_one_has_the_higher_rank() -> None:
    # Robot 2 in slot 0 at the first even instant its pair is ready (slot 0 pairs to its right): it swaps with
    # robot 1 on its right, and not with robot 3.
    params = ControllerParams(name="ladder")
    ready, period = plan.ready_at(0, 2, params), plan.round_time(1.0, params)
    instant = math.ceil(ready / period / 2) * 2
    empty = LaserScan(angle_min=-math.pi / 2, angle_increment=math.pi / 179, range_max=8.0, ranges=(math.inf,) * 180)
    memory = ladder.Memory(robot=2, dt=0.1, spacing=1.0, index=0, from_right=1, n=2, phase=ladder.REST)
    obs = Observation(robot=2, tick=1, t=instant * period, y=0.6, heading=math.pi / 2, laser=empty)
    assert ladder._decide(obs, replace(memory, right_id=1), params).phase == ladder.SWAP
    assert ladder._decide(obs, replace(memory, right_id=3), params).phase == ladder.REST
    early = replace(obs, t=(instant - 2) * period)  # the even instant before: the pair is not surely ready
    assert early.t < ready
    assert ladder._decide(early, replace(memory, right_id=1), params).phase == ladder.REST
