"""The controller as a pure function: states, roles, transitions, Eq. 5-11, avoidance, reproducibility."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from msgspec.structs import replace as evolve

from fallin.agents.controllers import paper as ctl
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Fiducial, LaserScan, Observation

LIFELIKE = ControllerParams()
IDEAL = ControllerParams(drive="holonomic", max_speed=math.inf, dispersal_duration=0.0, collision_avoidance=False)


def seen(robot_id: int, dx: float, dy: float, heading: float) -> Fiducial:
    """The exact fiducial reading of a robot at offset (dx, dy) from an observer with `heading`."""
    return Fiducial(robot_id, math.hypot(dx, dy), math.atan2(dy, dx) - heading)


def laser(ranges: dict[float, float] | None = None, samples: int = 181) -> LaserScan:
    """A 180 degree scan reading inf except at the given angles (degrees) -> range."""
    values = [math.inf] * samples
    for angle, value in (ranges or {}).items():
        values[round(angle + 90)] = value
    return LaserScan(-math.pi / 2, math.pi / (samples - 1), 8.0, tuple(values))


def obs(robot=2, t=10.0, y=0.5, heading=0.0, fiducials=(), scan=None, tick=100) -> Observation:
    return Observation(robot=robot, tick=tick, t=t, y=y, heading=heading, fiducials=tuple(fiducials), laser=scan)


def after_dispersal(robot: int = 2, **flags) -> ctl.Memory:
    return evolve(ctl.initial_memory(robot, seed=7), dispersal_until=0.0, **flags)


def test_roles_follow_what_has_been_seen():
    memory = after_dispersal()
    assert memory.role == ctl.ALONE
    _, memory = ctl.step(obs(fiducials=[seen(3, 1.0, 0.2, 0.0)]), memory, IDEAL)
    assert memory.role == ctl.FIRST
    _, memory = ctl.step(obs(fiducials=[seen(1, -1.0, 0.0, 0.0)]), memory, IDEAL)
    assert memory.role == ctl.BETWEEN
    # Having seen both, losing sight of one does not forget it.
    _, memory = ctl.step(obs(fiducials=[]), memory, IDEAL)
    assert memory.role == ctl.BETWEEN
    assert ctl.status(memory, 5).seen == (1, 3)


def test_last_role_from_lower_only():
    _, memory = ctl.step(obs(fiducials=[seen(1, -2.0, 0.0, 0.0)]), after_dispersal(), IDEAL)
    assert memory.role == ctl.LAST


def test_alone_first_rank_stands_still():
    command, memory = ctl.step(obs(robot=1), after_dispersal(robot=1), IDEAL)
    assert (command.linear, command.lateral, command.angular) == (0.0, 0.0, 0.0)
    assert memory.role == ctl.ALONE and memory.state == ctl.FLOW


def test_a_robot_above_rank_one_knows_its_lower_neighbour_exists():
    _, memory = ctl.step(obs(robot=2), after_dispersal(robot=2), IDEAL)
    assert memory.role == ctl.ALONE and memory.state == ctl.OCCLUDED
    paper = replace(IDEAL, infer_neighbours=False)
    _, memory = ctl.step(obs(robot=2), after_dispersal(robot=2), paper)
    assert memory.state == ctl.FLOW


def test_seeing_a_higher_id_means_the_upper_neighbour_exists():
    # Robot 1 sees robot 3 but not robot 2: robot 2 must exist, so robot 1 is occluded, not alone and still.
    _, memory = ctl.step(obs(robot=1, fiducials=[seen(3, 2.0, 0.5, 0.0)]), after_dispersal(robot=1), IDEAL)
    assert memory.upper_exists and memory.role == ctl.ALONE and memory.state == ctl.OCCLUDED


def test_between_follows_eq_6_and_7():
    # Robot 2 at y' = 0.5; robot 3 (upper) 0.3 above it; robot 1 (lower) 2 m to its left.
    observation = obs(y=0.5, fiducials=[seen(1, -2.0, 0.1, 0.0), seen(3, 1.0, 0.3, 0.0)])
    command, memory = ctl.step(observation, after_dispersal(), IDEAL)
    assert memory.state == ctl.FLOW
    assert command.linear == pytest.approx(2 * (0.5**2 - 0.8**2))
    assert command.lateral == pytest.approx(0.5 * -2.0)


def test_last_follows_corrected_eq_5():
    command, _ = ctl.step(obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)]), after_dispersal(), IDEAL)
    assert command.linear == pytest.approx(2 * 0.5**2)  # 2 y'^2, not the printed 2 y'
    assert command.lateral == pytest.approx(0.5 * 3.0)


def test_first_follows_eq_8_and_holds_the_line():
    params = replace(IDEAL, line_gain=2.0)
    observation = obs(robot=1, y=0.25, fiducials=[seen(2, 1.0, 0.5, 0.0)])
    command, memory = ctl.step(observation, after_dispersal(robot=1), params)
    assert memory.role == ctl.FIRST
    assert command.linear == pytest.approx(-2 * 0.75**2)
    assert command.lateral == pytest.approx(-2.0 * 0.25)


def test_epsilon_and_y0_enter_y_prime():
    params = replace(IDEAL, y0=1.0, epsilon=0.1)
    command, _ = ctl.step(obs(y=1.4, fiducials=[seen(1, 3.0, 0.0, 0.0)]), after_dispersal(), params)
    assert command.linear == pytest.approx(2 * 0.5**2)


def test_holonomic_command_is_in_the_body_frame():
    observation = obs(y=0.5, heading=math.pi / 2, fiducials=[seen(1, 3.0, 0.0, math.pi / 2)])
    command, _ = ctl.step(observation, after_dispersal(), IDEAL)
    # World (0.5, 1.5) seen from a robot facing +y: forward 1.5, to the right 0.5.
    assert command.linear == pytest.approx(1.5)
    assert command.lateral == pytest.approx(-0.5)


def test_speed_is_clamped_in_the_desired_direction():
    params = replace(IDEAL, max_speed=1.2)
    command, _ = ctl.step(obs(y=2.0, fiducials=[seen(1, 3.0, 0.0, 0.0)]), after_dispersal(), params)
    assert math.hypot(command.linear, command.lateral) == pytest.approx(1.2)
    assert math.atan2(command.lateral, command.linear) == pytest.approx(math.atan2(6.0, 8.0))


def test_occlusion_keeps_direction_at_the_slow_speed():
    memory = after_dispersal()
    flow = obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)])
    _, memory = ctl.step(flow, memory, IDEAL)
    direction = memory.direction
    command, memory = ctl.step(obs(y=0.5, fiducials=[]), memory, IDEAL)
    assert memory.state == ctl.OCCLUDED
    assert math.hypot(command.linear, command.lateral) == pytest.approx(IDEAL.occlusion_speed)
    assert math.atan2(command.lateral, command.linear) == pytest.approx(math.atan2(direction[1], direction[0]))
    _, memory = ctl.step(flow, memory, IDEAL)
    assert memory.state == ctl.FLOW


def test_dispersal_drives_vertically_then_ends():
    memory = ctl.initial_memory(3, seed=11)
    command, memory = ctl.step(obs(robot=3, t=0.0, heading=math.pi / 2), memory, LIFELIKE)
    assert memory.state == ctl.DISPERSE
    assert abs(memory.dispersal_speed) <= LIFELIKE.dispersal_speed
    assert command.linear == memory.dispersal_speed and command.angular == 0.0
    _, memory = ctl.step(obs(robot=3, t=1.4, heading=math.pi / 2), memory, LIFELIKE)
    assert memory.state == ctl.DISPERSE
    _, memory = ctl.step(obs(robot=3, t=1.5, heading=math.pi / 2), memory, LIFELIKE)
    assert memory.state != ctl.DISPERSE


def test_dispersal_speeds_spread_over_the_interval_and_differ_between_robots():
    memories = [ctl.step(obs(robot=r, t=0.0), ctl.initial_memory(r, 5), LIFELIKE)[1] for r in range(1, 41)]
    speeds = [memory.dispersal_speed for memory in memories]
    assert min(speeds) < -0.3 and max(speeds) > 0.3
    assert len(set(speeds)) == 40


def test_unicycle_turns_toward_the_desired_direction_eq_10_11():
    # Desired direction is +x (last robot, y' > 0 with lower robot at the same height); heading is 0.5 rad
    # to the left of it, so the robot must turn right (negative angular) and drive at |v| cos(0.5).
    params = replace(LIFELIKE, max_speed=math.inf, collision_avoidance=False, heading_gain=1.0, max_turn_rate=9.0)
    observation = obs(y=0.5, heading=0.5, fiducials=[seen(1, 0.0, 0.0, 0.5)])
    observation = evolve(observation, fiducials=(Fiducial(1, 1e-9, 0.0),))
    command, _ = ctl.step(observation, after_dispersal(), params)
    assert command.angular == pytest.approx(-0.5)
    assert command.linear == pytest.approx(2 * 0.25 * math.cos(0.5), rel=1e-6)
    assert command.lateral == 0.0


def test_turn_rate_is_bounded():
    params = replace(LIFELIKE, collision_avoidance=False)
    observation = obs(y=0.5, heading=3.0, fiducials=[seen(1, 2.0, 0.0, 3.0)])
    command, _ = ctl.step(observation, after_dispersal(), params)
    assert abs(command.angular) == pytest.approx(params.max_turn_rate)


def test_obstacle_on_the_right_turns_left_for_a_random_duration():
    params = LIFELIKE
    observation = obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)], scan=laser({-20.0: 0.8}))
    command, memory = ctl.step(observation, after_dispersal(), params)
    assert memory.state == ctl.AVOID
    assert command.angular == pytest.approx(params.avoid_turn_rate)
    assert command.linear == pytest.approx(params.avoid_speed)
    assert params.avoid_duration_min <= memory.avoid_until - observation.t <= params.avoid_duration_max
    # The manoeuvre goes on while it lasts, whatever the flow asks.
    clear = evolve(observation, t=observation.t + 0.5, laser=laser())
    command, memory = ctl.step(clear, memory, params)
    assert memory.state == ctl.AVOID and command.angular > 0
    done = evolve(observation, t=memory.avoid_until + 0.01, laser=laser())
    _, memory = ctl.step(done, memory, params)
    assert memory.state == ctl.FLOW


def test_obstacle_on_the_left_turns_right_and_too_close_stops():
    observation = obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)], scan=laser({15.0: 0.3}))
    command, memory = ctl.step(observation, after_dispersal(), LIFELIKE)
    assert memory.state == ctl.AVOID
    assert command.angular == pytest.approx(-LIFELIKE.avoid_turn_rate)
    assert command.linear == 0.0


def test_obstacle_behind_the_front_sector_or_far_is_ignored():
    base = obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)])
    for scan in (laser({85.0: 0.4}), laser({0.0: 1.5})):
        _, memory = ctl.step(evolve(base, laser=scan), after_dispersal(), LIFELIKE)
        assert memory.state == ctl.FLOW


def test_same_inputs_same_outputs():
    observation = obs(t=0.0, scan=laser({0.0: 0.7}))
    first = ctl.step(observation, ctl.initial_memory(4, 9), LIFELIKE)
    second = ctl.step(observation, ctl.initial_memory(4, 9), LIFELIKE)
    assert first == second
    other = ctl.step(observation, ctl.initial_memory(4, 10), LIFELIKE)
    assert other[1].dispersal_speed != first[1].dispersal_speed


def test_command_carries_the_observation_tick():
    command, _ = ctl.step(obs(tick=42), after_dispersal(), IDEAL)
    assert command.tick == 42 and command.robot == 2


def test_occluded_creep_reverses_after_a_random_leg():
    memory = after_dispersal()
    _, memory = ctl.step(obs(y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)]), memory, IDEAL)
    command, memory = ctl.step(obs(t=10.0, y=0.5), memory, IDEAL)
    first_leg_end = memory.sweep_until
    assert 0.5 * IDEAL.occlusion_sweep <= first_leg_end - 10.0 <= 1.5 * IDEAL.occlusion_sweep
    forward = command.linear
    command, memory = ctl.step(obs(t=first_leg_end, y=0.5), memory, IDEAL)
    assert command.linear == pytest.approx(-forward) and memory.sweep_until > first_leg_end
    # Seeing again ends the sweep; the next occlusion starts a fresh leg in the flow's direction.
    _, memory = ctl.step(obs(t=first_leg_end + 1, y=0.5, fiducials=[seen(1, 3.0, 0.0, 0.0)]), memory, IDEAL)
    assert memory.sweep_until is None and memory.sweep_sign == 1.0


def test_squared_offset_of_a_noisy_reading_is_unbiased():
    import numpy as np

    noise = math.radians(3.0)
    params = replace(IDEAL, fiducial_bearing_noise=noise, fiducial_range_noise=0.015)
    rng = np.random.default_rng(0)
    speeds = []
    for _ in range(4000):
        # Robot 1 on the line, robot 2 on the line 8 m ahead: the true dx/dt of robot 1 is 0.
        reading = Fiducial(2, 8.0 + rng.uniform(-0.015, 0.015), rng.uniform(-noise, noise))
        command, _ = ctl.step(obs(robot=1, y=0.0, fiducials=[reading]), after_dispersal(robot=1), params)
        speeds.append(command.linear)
    assert abs(np.mean(speeds)) < 0.01  # biased, it would be -2 (8 * 3 deg)^2 / 3 = -0.117 m/s
    biased = replace(params, unbiased_squares=False)
    command, _ = ctl.step(obs(robot=1, y=0.0, fiducials=[Fiducial(2, 8.0, noise)]), after_dispersal(1), biased)
    assert command.linear == pytest.approx(-2 * (8.0 * math.sin(noise)) ** 2)


def test_reverse_backs_along_the_axis_instead_of_turning_round():
    params = replace(LIFELIKE, collision_avoidance=False, max_speed=math.inf)
    # Desired +x, heading -x (pi): with reverse the robot backs up without turning.
    observation = obs(y=0.5, heading=math.pi, fiducials=[seen(1, 0.0, 0.0, math.pi)])
    observation = evolve(observation, fiducials=(Fiducial(1, 1e-9, 0.0),))
    command, _ = ctl.step(observation, after_dispersal(), params)
    assert command.linear == pytest.approx(-2 * 0.25) and abs(command.angular) < 1e-6
    command, _ = ctl.step(observation, after_dispersal(), replace(params, reverse=False))
    assert abs(command.angular) == pytest.approx(params.max_turn_rate)
