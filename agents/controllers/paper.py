"""The robot sorting controller of Section 4.2 (Fig. 3), as a pure function.

`step(observation, memory, params) -> (command, memory)` is all a robot runs, in a unit test, in the
in-process simulator and behind zenoh alike. Memory is a frozen struct: the paper's robots remember only
their dispersal and avoidance timers and what they have learnt of their place in the queue, and so does this
one (plus a counter that makes its random draws reproducible).

Ranks and roles. Robot r (its id) seeks the place r along x, ascending. Its neighbours are r - 1 (lower) and
r + 1 (upper). The sorter's equations are written in the reverse index (see `fallin.tools.experiments.sorter`), so in
rank terms the corrected Eq. 5-9 read, with y' = y - y0 + epsilon:

    first   (has seen only r + 1):  dx/dt = -2 y'_up^2,            y' held at 0    (Eq. 8-9)
    between (has seen both):        dx/dt = 2 (y'^2 - y'_up^2),   dy/dt = y' dx_low   (Eq. 6-7)
    last    (has seen only r - 1):  dx/dt = 2 y'^2,               dy/dt = y' dx_low   (Eq. 5, 7)
    alone   (has seen neither):     stands still

where y'_up = y' + (vertical offset of r + 1) and dx_low = x_{r-1} - x_r, both measured by the fiducial finder.
"""

from __future__ import annotations

import functools
import math

from msgspec import Struct
from msgspec.structs import replace

from fallin.agents.controllers.draws import keyed_uniform
from fallin.agents.controllers.kinematics import wrap
from fallin.agents.controllers.multistep import adams_bashforth, flow_gain
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation, Status

# Controller states (Fig. 3).
DISPERSE = "disperse"
FLOW = "flow"
OCCLUDED = "occluded"
AVOID = "avoid"

# Roles, named in the sought ascending order.
ALONE = "alone"
FIRST = "first"
LAST = "last"
BETWEEN = "between"


class Memory(Struct, frozen=True):
    """What a robot keeps between observations. A frozen msgspec Struct rather than a dataclass: a step replaces it
    once or twice, and `msgspec.structs.replace` takes 0.3 µs where `dataclasses.replace` took 6.7, a third of
    `step` (tools/bench/tick_profile.py, controllers)."""

    robot: int
    seed: int
    draws: int = 0
    dispersal_until: float | None = None
    dispersal_speed: float = 0.0
    seen_lower: bool = False
    seen_upper: bool = False
    upper_exists: bool = False
    state: str = DISPERSE
    avoid_until: float = -math.inf
    avoid_turn: float = 0.0
    direction: tuple[float, float] = (0.0, 0.0)
    previous_velocities: tuple[tuple[float, float], ...] = ()  # newest first, for integration "abK"
    sweep_until: float | None = None
    sweep_sign: float = 1.0

    @property
    def role(self) -> str:
        return role_of(self.seen_lower, self.seen_upper)


def role_of(seen_lower: bool, seen_upper: bool) -> str:
    """The role of a robot that has seen its lower and/or upper neighbour."""
    if seen_lower and seen_upper:
        return BETWEEN
    if seen_upper:
        return FIRST
    if seen_lower:
        return LAST
    return ALONE


def initial_memory(robot: int, seed: int) -> Memory:
    """A robot's memory before its first observation; `seed` makes its random choices reproducible."""
    return Memory(robot=robot, seed=seed)


def status(memory: Memory, tick: int) -> Status:
    neighbours = ((memory.robot - 1, memory.seen_lower), (memory.robot + 1, memory.seen_upper))
    seen = tuple(robot_id for robot_id, flag in neighbours if flag)
    return Status(robot=memory.robot, tick=tick, role=memory.role, state=memory.state, seen=seen)


def step(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[Command, Memory]:
    """One control cycle: the command for `obs.tick` and the memory to keep."""
    if memory.dispersal_until is None:
        speed, memory = _uniform(memory, -params.dispersal_speed, params.dispersal_speed)
        memory = replace(
            memory,
            dispersal_until=obs.t + params.dispersal_duration,
            dispersal_speed=speed,
            direction=(0.0, math.copysign(1.0, speed)),
        )
    lower = obs.fiducial(memory.robot - 1)
    upper = obs.fiducial(memory.robot + 1)
    seen_lower = memory.seen_lower or lower is not None
    seen_upper = memory.seen_upper or upper is not None
    upper_exists = memory.upper_exists or any(f.id > memory.robot for f in obs.fiducials)
    if (seen_lower, seen_upper, upper_exists) != (memory.seen_lower, memory.seen_upper, memory.upper_exists):
        memory = replace(memory, seen_lower=seen_lower, seen_upper=seen_upper, upper_exists=upper_exists)

    if obs.t < memory.dispersal_until:
        memory = replace(memory, state=DISPERSE)
        if params.drive == "holonomic":
            linear, lateral = _to_body(0.0, memory.dispersal_speed, obs.heading)
            return Command(memory.robot, obs.tick, linear, lateral, 0.0), memory
        along = math.copysign(1.0, math.sin(obs.heading)) if math.sin(obs.heading) != 0 else 1.0
        command = Command(memory.robot, obs.tick, linear=memory.dispersal_speed * along)
        return _avoid_collisions(obs, command, memory, params)

    hidden = _needed_neighbour_hidden(memory, params, lower, upper)
    memory = _sweep(obs, memory, params, hidden)
    vx, vy, state = _desired_velocity(obs, memory, params, lower, upper, hidden)
    if state == FLOW and params.flow_gain_min < 1.0:
        gain = flow_gain(obs.t, params.flow_gain_min, params.flow_gain_rate)
        vx, vy = gain * vx, gain * vy
    speed = math.hypot(vx, vy)
    direction = (vx / speed, vy / speed) if state == FLOW and speed > 0.0 else memory.direction
    order = int(params.integration[2:]) if params.integration.startswith("ab") else 1
    rates = ((vx, vy), *memory.previous_velocities)[:order] if state == FLOW else ()
    memory = replace(memory, state=state, direction=direction, previous_velocities=rates[: order - 1])
    if len(rates) > 1:
        vx = adams_bashforth(tuple(rate[0] for rate in rates), order)
        vy = adams_bashforth(tuple(rate[1] for rate in rates), order)
        speed = math.hypot(vx, vy)
    if speed > params.max_speed:
        vx, vy = vx / speed * params.max_speed, vy / speed * params.max_speed
        speed = params.max_speed

    if params.drive == "holonomic":
        linear, lateral = _to_body(vx, vy, obs.heading)
        return Command(memory.robot, obs.tick, linear, lateral, 0.0), memory
    command = Command(memory.robot, obs.tick, *_steer(vx, vy, speed, obs.heading, params))
    return _avoid_collisions(obs, command, memory, params)


def _needed_neighbour_hidden(memory: Memory, params: ControllerParams, lower, upper) -> bool:
    """Is a neighbour this robot needs (one it has seen, or knows exists) out of sight now?"""
    needs_lower = memory.seen_lower or (params.infer_neighbours and memory.robot > 1)
    needs_upper = memory.seen_upper or (params.infer_neighbours and memory.upper_exists)
    return (needs_lower and lower is None) or (needs_upper and upper is None)


def _desired_velocity(
    obs: Observation, memory: Memory, params: ControllerParams, lower, upper, hidden: bool
) -> tuple[float, float, str]:
    """The world-frame velocity Eq. 5-9 ask for, or the slow straight drive while a neighbour is hidden."""
    role = memory.role
    yp = obs.y - params.y0 + params.epsilon
    if hidden:
        dx, dy = memory.direction
        sign = memory.sweep_sign
        return sign * dx * params.occlusion_speed, sign * dy * params.occlusion_speed, OCCLUDED
    if role == ALONE:
        return 0.0, 0.0, FLOW

    if role == FIRST:
        return -2.0 * _upper_square(yp, obs.heading, upper, params), -params.line_gain * yp, FLOW
    dx_low = lower.range * math.cos(obs.heading + lower.bearing)
    vy = yp * dx_low
    if role == LAST:
        return 2.0 * yp * yp, vy, FLOW
    return 2.0 * (yp * yp - _upper_square(yp, obs.heading, upper, params)), vy, FLOW


def _sweep(obs: Observation, memory: Memory, params: ControllerParams, hidden: bool) -> Memory:
    """The creep of an occluded robot reverses after legs of random length (so that robots occluded
    together do not lock into one rhythm), around occlusion_sweep seconds each."""
    if not hidden or params.occlusion_sweep <= 0:
        return replace(memory, sweep_until=None, sweep_sign=1.0) if memory.sweep_until is not None else memory
    if memory.sweep_until is not None and obs.t < memory.sweep_until:
        return memory
    sign = 1.0 if memory.sweep_until is None else -memory.sweep_sign
    leg, memory = _uniform(memory, 0.5 * params.occlusion_sweep, 1.5 * params.occlusion_sweep)
    return replace(memory, sweep_until=obs.t + leg, sweep_sign=sign)


def _upper_square(yp: float, heading: float, upper, params: ControllerParams) -> float:
    """y'_up^2 from the fiducial reading of robot r + 1.

    The reading is taken as true (the paper filters nothing), but the square of a noisy offset is biased
    upward by the noise variance: with bearing noise +-b at range d that is about (d b)^2 / 3, which at 8 m
    drives a robot sideways at 0.1 m/s for ever, away from its neighbour, so ever faster. Subtracting the
    variance the finder's specification gives makes the estimate unbiased.
    """
    angle = heading + upper.bearing
    yp_up = yp + upper.range * math.sin(angle)
    if not params.unbiased_squares:
        return yp_up * yp_up
    variance = (
        (upper.range * math.cos(angle) * params.fiducial_bearing_noise) ** 2
        + (math.sin(angle) * params.fiducial_range_noise) ** 2
    ) / 3.0
    return yp_up * yp_up - variance


def _steer(vx: float, vy: float, speed: float, heading: float, params: ControllerParams) -> tuple[float, float, float]:
    """Eq. 10-11 with the sign corrected: turn toward the desired direction, drive at |v| cos(error)."""
    if speed == 0.0:
        return 0.0, 0.0, 0.0
    error = wrap(heading - math.atan2(vy, vx))
    linear = speed * math.cos(error)
    if params.reverse and abs(error) > math.pi / 2:
        error = wrap(error + math.pi)  # align the robot's axis with v and back along it
    angular = max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * error))
    return linear, 0.0, angular


def _avoid_collisions(
    obs: Observation, command: Command, memory: Memory, params: ControllerParams
) -> tuple[Command, Memory]:
    """Laser collision avoidance: stop short of what is in front, and turn away from it for a random time."""
    if not params.collision_avoidance or obs.laser is None:
        return command, memory
    nearest, angle = _nearest_in_front(obs, params.avoid_half_angle)
    if obs.t < memory.avoid_until:
        linear = 0.0 if nearest < params.stop_distance else params.avoid_speed
        turn = Command(memory.robot, obs.tick, linear=linear, angular=memory.avoid_turn * params.avoid_turn_rate)
        return turn, replace(memory, state=AVOID)
    if command.linear <= params.avoid_min_speed or nearest >= params.avoid_distance:
        return command, memory
    duration, memory = _uniform(memory, params.avoid_duration_min, params.avoid_duration_max)
    turn_sign = 1.0 if angle < 0.0 else -1.0  # obstacle on the right: turn left
    memory = replace(memory, avoid_until=obs.t + duration, avoid_turn=turn_sign, state=AVOID)
    linear = 0.0 if nearest < params.stop_distance else params.avoid_speed
    return Command(memory.robot, obs.tick, linear=linear, angular=turn_sign * params.avoid_turn_rate), memory


def _nearest_in_front(obs: Observation, half_angle: float) -> tuple[float, float]:
    """The smallest laser reading within `half_angle` of the heading, and its angle (right is negative); the first
    beam's (inf, angle) if none is in range."""
    scan = obs.laser
    if not scan.ranges:
        raise ValueError("a laser scan without beams")
    start, step = scan.angle_min, scan.angle_increment
    lo, hi = _beams_within(start, step, len(scan.ranges), half_angle)
    window = scan.ranges[lo:hi]
    best = min(window, default=math.inf)
    if not best < math.inf:  # nothing in range (or no beam in the window): the first beam's angle
        return math.inf, start
    return best, start + step * (lo + window.index(best))


@functools.lru_cache(maxsize=8)
def _beams_within(start: float, step: float, count: int, half_angle: float) -> tuple[int, int]:
    """The run lo:hi of beams with |start + step i| <= half_angle: a run, since start + step i is monotonic in i
    (in floats too). Every scan of a run has the same geometry, so this is computed once."""
    inside = [i for i in range(count) if abs(start + step * i) <= half_angle]
    return (inside[0], inside[-1] + 1) if inside else (0, 0)


def _uniform(memory: Memory, low: float, high: float) -> tuple[float, Memory]:
    value = keyed_uniform(memory.seed, memory.robot, memory.draws, low, high)
    return value, replace(memory, draws=memory.draws + 1)


def _to_body(vx: float, vy: float, heading: float) -> tuple[float, float]:
    c, s = math.cos(heading), math.sin(heading)
    return c * vx + s * vy, -s * vx + c * vy
