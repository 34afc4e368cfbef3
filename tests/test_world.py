"""fallin.world.world.World: sensors, drive, contacts, determinism and bookkeeping."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pymunk
import pytest

from fallin.agents.wire import Command, Fiducial, LaserScan, Observation
from fallin.world import geometry
from fallin.world.bodies import ANGLE, VELOCITY, BodyTable, X, Y
from fallin.world.scenario import Scenario, from_dict
from fallin.world.world import World


def make(
    xs: list[float],
    headings: list[float] | None = None,
    *,
    profile: str = "lifelike",
    seed: int = 1,
    **tables: dict[str, Any],
) -> Scenario:
    """A scenario with robots 1..n at the given x (headings in degrees, default 90); `tables` are the
    scenario file's [sensors], [world], [body] ... overrides."""
    headings = headings if headings is not None else [90.0] * len(xs)
    data: dict[str, Any] = {
        "profile": profile,
        "seed": seed,
        "robots": [{"id": k + 1, "x": x, "heading": h} for k, (x, h) in enumerate(zip(xs, headings, strict=True))],
    }
    data.update(tables)
    return from_dict(data)


def with_sensors(scenario: Scenario, **changes: Any) -> Scenario:
    profile = scenario.profile
    return dataclasses.replace(
        scenario, profile=dataclasses.replace(profile, sensors=dataclasses.replace(profile.sensors, **changes))
    )


def quiet(**extra: Any) -> dict[str, Any]:
    """A [sensors] table without noise."""
    return {"range_noise": 0.0, "bearing_noise": 0.0, **extra}


def seen(world: World, robot: int) -> set[int]:
    return {f.id for f in world.observe()[robot].fiducials}


def drive(world: World, ticks: int, **commands: tuple[float, float] | tuple[float, float, float]) -> None:
    """Step `ticks` times; commands are given as r<id>=(linear, angular[, lateral])."""
    for _ in range(ticks):
        cmds = {}
        for key, values in commands.items():
            rid = int(key[1:])
            linear, angular, *rest = values
            cmds[rid] = Command(rid, world.tick, linear=linear, angular=angular, lateral=rest[0] if rest else 0.0)
        world.step(cmds)


# ------------------------------------------------------------------ fiducials


def test_middle_robot_hides_the_ends_until_it_leaves_the_line() -> None:
    world = World(make([0.0, 2.0, 4.0], sensors=quiet()))
    assert seen(world, 1) == {2}
    assert seen(world, 3) == {2}
    assert seen(world, 2) == {1, 3}
    drive(world, 10, r2=(0.6, 0.0))  # heading 90 degrees: forward is +y, 0.6 m off the line
    assert world.state().robots[1].y == pytest.approx(0.61)
    assert seen(world, 1) == {2, 3}
    assert seen(world, 3) == {1, 2}


def test_no_occlusion_when_switched_off() -> None:
    world = World(make([0.0, 2.0, 4.0], sensors=quiet(occlusion=False)))
    assert seen(world, 1) == {2, 3}


def test_readings_are_exact_without_noise() -> None:
    world = World(make([0.0, 3.0], [0.0, 90.0], sensors=quiet()))
    obs = world.observe()
    assert obs[1].fiducials == (Fiducial(2, 3.0, 0.0),)
    (reading,) = obs[2].fiducials
    assert reading.id == 1 and reading.range == pytest.approx(3.0)
    assert reading.bearing == pytest.approx(math.pi / 2)  # heading +y, robot 1 at -x: to the left


def test_fiducials_sorted_by_id() -> None:
    world = World(make([5.0, -3.0, 1.0, 9.0, -7.0], sensors=quiet(occlusion=False)))
    for obs in world.observe().values():
        ids = [f.id for f in obs.fiducials]
        assert ids == sorted(ids) and obs.robot not in ids


def test_noise_stays_within_bounds_and_spreads_across_them() -> None:
    range_noise, bearing_noise = 0.015, math.radians(3.0)
    scenario = make([0.0, 2.0, 1.0], [90.0, 30.0, -45.0], sensors={"occlusion": False})
    world = World(scenario)
    range_errors, bearing_errors = [], []
    for _ in range(150):
        world.step({})
        truth = {r.id: r for r in world.state().robots}
        for rid, obs in world.observe().items():
            me = truth[rid]
            for f in obs.fiducials:
                other = truth[f.id]
                true_range = math.hypot(other.x - me.x, other.y - me.y)
                true_bearing = math.atan2(other.y - me.y, other.x - me.x) - me.heading
                range_errors.append(f.range - true_range)
                bearing_errors.append(geometry.wrap_angle(f.bearing - true_bearing))
    range_errors, bearing_errors = np.array(range_errors), np.array(bearing_errors)
    assert len(range_errors) == 150 * 6
    assert np.all(np.abs(range_errors) <= range_noise + 1e-12)
    assert np.all(np.abs(bearing_errors) <= bearing_noise + 1e-12)
    # Spread over the whole interval, centred, not stuck at zero.
    assert range_errors.min() < -0.9 * range_noise and range_errors.max() > 0.9 * range_noise
    assert bearing_errors.min() < -0.9 * bearing_noise and bearing_errors.max() > 0.9 * bearing_noise
    assert abs(range_errors.mean()) < 0.1 * range_noise
    assert range_errors.std() == pytest.approx(range_noise / math.sqrt(3), rel=0.15)


def test_fiducial_range_limit() -> None:
    world = World(make([0.0, 2.9, 5.8], sensors=quiet(occlusion=False, fiducial_range=3.0)))
    assert seen(world, 1) == {2}
    assert seen(world, 2) == {1, 3}
    assert seen(world, 3) == {2}


def test_fiducial_field_of_view() -> None:
    # All face +x; a 90-degree finder sees only robots within 45 degrees of straight ahead.
    scenario = with_sensors(
        make([0.0, 3.0, -3.0], [0.0, 0.0, 0.0], sensors=quiet(occlusion=False)), fiducial_fov=math.pi / 2
    )
    world = World(scenario)
    assert seen(world, 1) == {2}
    assert seen(world, 2) == set()
    assert seen(world, 3) == {1, 2}
    # Turn robot 2 round: it now sees both, behind it before.
    drive(world, 1, r2=(0.0, math.pi / 0.1))  # clamped to 1.7 rad/s: 0.17 rad per tick
    turns = math.ceil(math.pi / 0.17) - 1
    drive(world, turns, r2=(0.0, 1.7))
    assert abs(world.observe()[2].heading) > 3 * math.pi / 4
    assert seen(world, 2) == {1, 3}


def test_inactive_robot_is_still_seen() -> None:
    world = World(make([0.0, 2.0], sensors=quiet()))
    world.set_active(2, False)
    world.step({})
    assert seen(world, 1) == {2}


# ------------------------------------------------------------------ laser


def test_laser_reads_distance_to_the_near_face() -> None:
    scenario = make([0.0, 2.0], [0.0, 0.0], sensors=quiet())
    length = scenario.profile.body.length
    # With an odd number of beams one points straight ahead.
    world = World(with_sensors(scenario, laser_samples=181))
    scan = world.observe()[1].laser
    assert isinstance(scan, LaserScan)
    assert len(scan.ranges) == 181
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle(180) == pytest.approx(math.pi / 2)
    assert scan.angle(90) == pytest.approx(0.0, abs=1e-12)
    assert scan.ranges[90] == pytest.approx(2.0 - length / 2, abs=1e-9)
    assert min(scan.ranges) == pytest.approx(2.0 - length / 2, abs=1e-9)
    # Robot 2 looks away from robot 1: nothing in its half plane.
    assert all(r == math.inf for r in world.observe()[2].laser.ranges)
    # The default 180 beams straddle the heading, half an increment (pi / 358) either side.
    scan = World(scenario).observe()[1].laser
    assert scan.range_max == scenario.profile.sensors.laser_range
    centre = scan.ranges[89:91]
    assert centre == pytest.approx([(2.0 - length / 2) / math.cos(math.pi / 358)] * 2, abs=1e-9)


def test_laser_reads_inf_when_nothing_is_in_range() -> None:
    world = World(make([0.0, 8.5], [0.0, 0.0], sensors=quiet()))  # range 8 m, the near face is 8.28 m away
    assert all(r == math.inf for r in world.observe()[1].laser.ranges)
    assert World(make([0.0])).observe()[1].laser.ranges == (math.inf,) * 180


def test_no_laser_when_switched_off() -> None:
    world = World(make([0.0, 2.0], sensors=quiet(laser=False)))
    assert world.observe()[1].laser is None


def test_laser_and_occlusion_match_brute_force() -> None:
    """The culled computations agree with the all-pairs geometry on scattered, turning robots."""
    rng = np.random.default_rng(7)
    scenario = make([float(x) for x in rng.permutation(12) * 0.7], sensors=quiet(fiducial_range=6.0))
    world = World(scenario)
    body, sensors = scenario.profile.body, scenario.profile.sensors
    for _ in range(12):
        commands = {
            rid: Command(rid, world.tick, linear=float(rng.uniform(-1, 1)), angular=float(rng.uniform(-1.7, 1.7)))
            for rid in world.robot_ids
        }
        world.step(commands)
        robots = world.state().robots
        centres = np.array([[r.x, r.y] for r in robots])
        headings = np.array([r.heading for r in robots])
        for k, obs in enumerate(world.observe().values()):
            others = np.delete(np.arange(len(robots)), k)
            angles = headings[k] + np.array([obs.laser.angle(i) for i in range(len(obs.laser.ranges))])
            origins = np.repeat(centres[k : k + 1], len(angles), axis=0)
            distances = geometry.rays_boxes_matrix(
                origins, angles, centres[others], headings[others], body.length, body.width
            ).min(axis=1)
            distances[distances > sensors.laser_range] = math.inf
            np.testing.assert_allclose(obs.laser.ranges, distances, rtol=0, atol=1e-12)
            expected = set()
            for j in others:
                if np.hypot(*(centres[j] - centres[k])) > sensors.fiducial_range:
                    continue
                thirds = [m for m in others if m != j]
                blocked = geometry.segments_boxes_matrix(
                    centres[k : k + 1], centres[j : j + 1], centres[thirds], headings[thirds], body.length, body.width
                )
                if not blocked.any():
                    expected.add(robots[j].id)
            assert {f.id for f in obs.fiducials} == expected


# ------------------------------------------------------------------ drive


def test_unicycle_has_no_sideways_velocity_without_contacts() -> None:
    world = World(make([0.0], [0.0]))
    for k in range(40):
        world.step({1: Command(1, k, linear=0.8, angular=1.0 if k < 20 else -0.5, lateral=0.7)})  # lateral ignored
        (robot,) = world.state().robots
        sideways = -robot.vx * math.sin(robot.heading) + robot.vy * math.cos(robot.heading)
        assert sideways == pytest.approx(0.0, abs=1e-12)
        assert robot.speed == pytest.approx(0.8, abs=1e-12)


def test_unicycle_speed_and_turn_rate_bounds() -> None:
    scenario = make([0.0], [0.0])
    body = scenario.profile.body
    world = World(scenario)
    world.step({1: Command(1, 0, linear=50.0)})
    (robot,) = world.state().robots
    assert robot.speed == pytest.approx(body.max_speed)
    assert robot.x == pytest.approx(body.max_speed * 0.1, abs=1e-12)
    world.step({1: Command(1, 1, linear=-50.0, angular=-40.0)})
    (robot,) = world.state().robots
    assert robot.speed == pytest.approx(body.max_speed)
    assert robot.omega == pytest.approx(-body.max_turn_rate)
    assert robot.heading == pytest.approx(-body.max_turn_rate * 0.1, abs=1e-12)


def test_holonomic_drive_moves_sideways_within_the_speed_bound() -> None:
    scenario = make([0.0], [90.0], controller={"drive": "holonomic"})
    world = World(scenario)
    world.step({1: Command(1, 0, linear=0.3, lateral=0.4)})  # heading +y: forward is +y, left is -x
    (robot,) = world.state().robots
    assert (robot.vx, robot.vy) == pytest.approx((-0.4, 0.3), abs=1e-12)
    world.step({1: Command(1, 1, linear=3.0, lateral=4.0)})  # 5 m/s, clamped to 1.2 along the same direction
    (robot,) = world.state().robots
    assert (robot.vx, robot.vy) == pytest.approx((-0.96, 0.72), abs=1e-12)


def test_ideal_integration_is_exact() -> None:
    scenario = make([1.0, 5.0], [0.0, 0.0], profile="ideal")
    tick = scenario.profile.world.tick
    assert scenario.profile.world.substeps == 1
    world = World(scenario)
    x, y = 1.0, scenario.y0 + scenario.initial_offset
    for k in range(1000):
        world.step({1: Command(1, k, linear=0.7, lateral=-0.3), 2: Command(2, k, linear=-40.0)})
        x += 0.7 * tick
        y += -0.3 * tick
    robot, other = world.state().robots
    assert (robot.x, robot.y) == (x, y)
    assert robot.x == pytest.approx(1.0 + 700.0 * tick, abs=1e-12)
    assert robot.y == pytest.approx(scenario.y0 + scenario.initial_offset - 300.0 * tick, abs=1e-12)
    # No speed limit, and no contacts: robot 2 went straight through robot 1.
    assert other.x == pytest.approx(5.0 - 40000.0 * tick, abs=1e-9)
    assert world.collisions == 0


def test_missing_command_stops_the_robot() -> None:
    world = World(make([0.0, 3.0]))
    world.step({1: Command(1, 0, linear=1.0), 2: Command(2, 0, linear=1.0)})
    world.step({2: Command(2, 1, linear=1.0)})
    one, two = world.state().robots
    assert (one.vx, one.vy, one.omega) == (0.0, 0.0, 0.0)
    assert two.speed == pytest.approx(1.0)


def test_non_finite_command_is_an_error_that_leaves_the_world_unchanged() -> None:
    world = World(make([0.0, 3.0]))
    world.step({1: Command(1, 0, linear=1.0)})
    before = world.state()
    for bad in (
        {1: Command(1, 1, linear=math.nan)},
        {2: Command(2, 1, angular=math.inf)},
        {1: Command(1, 1, lateral=-math.inf)},
    ):
        with pytest.raises(ValueError, match="non-finite"):
            world.step(bad)
    assert world.state() == before and world.tick == before.tick
    world.step({1: Command(1, 1, linear=1.0)})
    assert world.state().robots[0].speed == pytest.approx(1.0)


def test_unknown_robot_ids_raise_key_error() -> None:
    world = World(make([0.0, 3.0]))
    with pytest.raises(KeyError, match="unknown robot id 7"):
        world.step({7: Command(7, 0, linear=1.0)})
    with pytest.raises(KeyError, match="unknown robot id 0"):
        world.set_active(0, False)
    assert world.tick == 0


# ------------------------------------------------------------------ contacts


@pytest.mark.parametrize(("tick", "substeps"), [(0.1, 10), (0.01, 1)])
@pytest.mark.parametrize("gap", [2.0, 2.006, 2.012, 2.018])
def test_head_on_crash_does_not_overlap(tick: float, substeps: int, gap: float) -> None:
    """Two robots driven at full speed into each other: at most a skin's worth of penetration (the starting
    gaps vary the phase of first contact within a sub-step; with substeps = 1 every sub-step is checked)."""
    scenario = make([0.0, gap], [0.0, 180.0], world={"tick": tick, "substeps": substeps})
    body = scenario.profile.body
    world = World(scenario)
    worst = 0.0
    for k in range(round(3.0 / tick)):
        a, b = world.step({1: Command(1, k, linear=9.0), 2: Command(2, k, linear=9.0)}).robots
        worst = max(
            worst, geometry.box_penetration((a.x, a.y), a.heading, (b.x, b.y), b.heading, body.length, body.width)
        )
    assert worst < 0.02
    assert world.collisions >= 1
    assert world.state().collisions == world.collisions
    assert body.length - 0.02 < world.closest_approach < body.length + 0.02
    assert b.x - a.x == pytest.approx(body.length, abs=0.02)  # pressed together, not passed through


def test_no_contacts_when_collisions_are_off() -> None:
    world = World(make([0.0, 2.0], [0.0, 180.0], world={"collisions": False}))
    drive(world, 20, r1=(1.0, 0.0), r2=(1.0, 0.0))
    a, b = world.state().robots
    assert world.collisions == 0
    assert a.x == pytest.approx(2.0) and b.x == pytest.approx(0.0)
    assert world.closest_approach < 0.1


def test_inactive_robot_stays_put_even_when_hit() -> None:
    world = World(make([0.0, 1.0], [0.0, 0.0]))
    world.set_active(2, False)
    assert world.state().robots[1].active is False
    start = world.state().robots[1]
    drive(world, 20, r1=(1.0, 0.0), r2=(1.0, 0.5))
    one, two = world.state().robots
    assert (two.x, two.y, two.heading) == (start.x, start.y, start.heading)
    assert two.speed == 0.0 and not two.active
    assert world.collisions >= 1
    assert two.x - one.x == pytest.approx(0.44, abs=0.02)  # robot 1 stopped against it
    world.set_active(2, True)
    drive(world, 5, r2=(1.0, 0.0))
    # Still touching robot 1 when the command came, it takes it up one 0.01 s sub-step late.
    assert world.state().robots[1].x == pytest.approx(start.x + 0.5 - 0.01, abs=1e-9)
    assert world.state().robots[1].active


def test_a_stopped_robot_can_be_pushed() -> None:
    world = World(make([0.0, 1.0], [0.0, 0.0]))
    drive(world, 20, r1=(1.0, 0.0))
    one, two = world.state().robots
    assert two.x > 1.2  # pushed along
    assert two.x - one.x == pytest.approx(0.44, abs=0.02)


# ------------------------------------------------------------------ determinism and bookkeeping


def run(scenario: Scenario, ticks: int = 30) -> list[tuple[Any, ...]]:
    """Drive a crowd with a fixed random command sequence; all that the world reported, tick by tick."""
    world = World(scenario)
    rng = np.random.default_rng(99)
    record: list[tuple[Any, ...]] = [(world.state(), world.observe())]
    for k in range(ticks):
        commands = {
            rid: Command(rid, k, linear=float(rng.uniform(-1.5, 1.5)), angular=float(rng.uniform(-2, 2)))
            for rid in world.robot_ids
        }
        record.append((world.step(commands), world.observe()))
    record.append((world.collisions, world.closest_approach))
    return record


def test_same_seed_same_world() -> None:
    scenario = make([0.0, 0.5, 1.0, 1.5, 2.0, 2.5], [0.0, 180.0, 0.0, 180.0, 90.0, -90.0], seed=4)
    first, second = run(scenario), run(scenario)
    assert first == second
    assert first[-1][0] >= 1  # the crowd did collide, so contacts are deterministic too


def test_different_seed_different_noise() -> None:
    xs = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    first, second = run(make(xs, seed=4), ticks=3), run(make(xs, seed=5), ticks=3)
    assert first[0][0] == second[0][0]  # the same start
    assert first[0][1] != second[0][1]  # but other readings
    ranges = [[f.range for f in obs.fiducials] for obs in first[0][1].values()]
    other_ranges = [[f.range for f in obs.fiducials] for obs in second[0][1].values()]
    assert ranges != other_ranges


def test_observation_carries_nothing_about_x() -> None:
    for cls in (Observation, Fiducial, LaserScan):
        names = set(cls.__struct_fields__)
        assert not any(name == "x" or name.startswith("x_") or name.endswith("_x") for name in names), cls
    assert set(Observation.__struct_fields__) == {
        "robot", "tick", "t", "y", "heading", "fiducials", "laser", "odometry"
    }  # fmt: skip
    world = World(make([3.0, 7.0], [400.0, -200.0]))
    obs = world.observe()[1]
    truth = world.state().robots[0]
    assert obs.odometry is not None and obs.odometry.x == 0.0  # the odometry counts from the start, not from x = 0
    assert obs.y == truth.y
    assert obs.heading == pytest.approx(math.radians(40.0)) and -math.pi < obs.heading <= math.pi
    assert world.observe()[2].heading == pytest.approx(math.radians(160.0))


def test_tick_and_time_accounting() -> None:
    scenario = make([0.0, 2.0])
    world = World(scenario)
    assert (world.tick, world.t) == (0, 0.0)
    assert {obs.tick for obs in world.observe().values()} == {0}
    for k in range(1, 8):
        state = world.step({})
        assert world.tick == state.tick == k
        assert world.t == state.t == k * 0.1  # multiplied, not accumulated
        assert all(obs.tick == k and obs.t == k * 0.1 for obs in world.observe().values())
        assert world.state() is state
    assert world.t == 7 * 0.1 != sum([0.1] * 7)


def test_starting_poses() -> None:
    scenario = make([2.0, 6.0, 1.0], [90.0, 0.0, -45.0])
    robots = World(scenario).state().robots
    assert [r.id for r in robots] == [1, 2, 3]
    assert [r.x for r in robots] == [2.0, 6.0, 1.0]
    assert all(r.y == scenario.y0 + scenario.initial_offset for r in robots)
    assert [r.heading for r in robots] == pytest.approx([math.pi / 2, 0.0, -math.pi / 4])
    assert all(r.speed == 0.0 and r.active for r in robots)


def crowd_run(scenario: Scenario, bulk_drive: bool, ticks: int = 40) -> list[Any]:
    """A crowd driven by random commands (lateral ones too), robot 3 inactive for ticks 10-19: every state."""
    world = World(scenario, bulk_drive=bulk_drive)
    rng = np.random.default_rng(7)
    states: list[Any] = [world.state()]
    for k in range(ticks):
        if k in (10, 20):
            world.set_active(3, k == 20)
        linear, lateral, angular = rng.uniform(-1.5, 1.5, (3, len(world.robot_ids))).tolist()
        commands = {
            rid: Command(rid, k, linear=linear[j], lateral=lateral[j], angular=angular[j])
            for j, rid in enumerate(world.robot_ids)
        }
        states.append(world.step(commands))
    states.append((world.collisions, world.closest_approach, world.observe()))
    return states


@pytest.mark.parametrize("drive", ["unicycle", "holonomic"])
def test_bulk_drive_is_the_callback_drive(drive: str) -> None:
    """Bulk writes for robots touching nobody, callbacks for robots in contact (world/world.py's docstring):
    float for float what a callback on every body gives, through contacts and an inactive robot's return."""
    xs = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5]
    scenario = make(xs, [0.0, 180.0, 0.0, 180.0, 90.0, -90.0, 45.0, 200.0], seed=4, controller={"drive": drive})
    bulk, callbacks = crowd_run(scenario, bulk_drive=True), crowd_run(scenario, bulk_drive=False)
    assert bulk == callbacks
    assert bulk[-1][0] >= 5  # the crowd did collide


def test_body_table_rows_follow_the_given_order_not_pymunks() -> None:
    """pymunk.batch walks bodies in the space's order; the table reads and writes them in the order it was given."""
    space = pymunk.Space()
    bodies = [pymunk.Body(1.0, 1.0) for _ in range(4)]
    for k, body in enumerate(bodies):
        body.position = (float(k), 10.0 * k)
        body.angle = 0.5 * k
    for body in reversed(bodies):
        space.add(body, pymunk.Circle(body, 0.1))
    table = BodyTable(space, bodies)
    assert table.read()[:, [X, Y, ANGLE]].tolist() == [[float(k), 10.0 * k, 0.5 * k] for k in range(4)]
    table.write_velocities(np.array([[k, -k, 0.1 * k] for k in range(4)], dtype=np.float64))
    assert [(*b.velocity, b.angular_velocity) for b in bodies] == [(k, -k, 0.1 * k) for k in range(4)]
    assert table.read()[:, VELOCITY].tolist() == [[k, -k, 0.1 * k] for k in range(4)]
    space.add(pymunk.Body(1.0, 1.0))
    with pytest.raises(RuntimeError, match="5 bodies"):
        table.reorder()
