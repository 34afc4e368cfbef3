"""The robot sorting controller of Section 4.2 (Fig. 3), as a pure function.

`step(observation, memory, params) -> (command, memory)` is all a robot runs, in a unit test, in the
in-process simulator and behind zenoh alike. Memory is a frozen dataclass: the paper's robots remember only
their dispersal and avoidance timers and what they have learnt of their place in the queue, and so does this
one (plus a counter that makes its random draws reproducible).

Ranks and roles. Robot r (its id) seeks the place r along x, ascending. Its neighbours are r - 1 (lower) and
r + 1 (upper). The sorter's equations are written in the reverse index (see `agents.sorter`), so in rank terms
the corrected Eq. 5-9 read, with y' = y - y0 + epsilon:

    first   (has seen only r + 1):  dx/dt = -2 y'_up^2,            y' held at 0    (Eq. 8-9)
    between (has seen both):        dx/dt = 2 (y'^2 - y'_up^2),   dy/dt = y' dx_low   (Eq. 6-7)
    last    (has seen only r - 1):  dx/dt = 2 y'^2,               dy/dt = y' dx_low   (Eq. 5, 7)
    alone   (has seen neither):     stands still

where y'_up = y' + (vertical offset of r + 1) and dx_low = x_{r-1} - x_r, both measured by the fiducial finder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from agents.params import ControllerParams
from agents.wire import Command, Observation, Status

# Controller states (Fig. 3).
DISPERSE = "disperse"
FLOW = "flow"
OCCLUDED = "occluded"
AVOID = "avoid"
STATES = (DISPERSE, FLOW, OCCLUDED, AVOID)

# Roles, named in the sought ascending order.
ALONE = "alone"
FIRST = "first"
LAST = "last"
BETWEEN = "between"
ROLES = (ALONE, FIRST, LAST, BETWEEN)


@dataclass(frozen=True)
class Memory:
    """What a robot keeps between observations."""

    robot: int
    seed: int
    draws: int = 0
    dispersal_until: float | None = None
    dispersal_speed: float = 0.0
    seen_lower: bool = False
    seen_upper: bool = False
    state: str = DISPERSE
    avoid_until: float = -math.inf
    avoid_turn: float = 0.0
    direction: tuple[float, float] = (0.0, 0.0)

    @property
    def role(self) -> str:
        if self.seen_lower and self.seen_upper:
            return BETWEEN
        if self.seen_upper:
            return FIRST
        if self.seen_lower:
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
        memory = replace(memory, dispersal_until=obs.t + params.dispersal_duration, dispersal_speed=speed)
    lower = obs.fiducial(memory.robot - 1)
    upper = obs.fiducial(memory.robot + 1)
    memory = replace(
        memory,
        seen_lower=memory.seen_lower or lower is not None,
        seen_upper=memory.seen_upper or upper is not None,
    )

    if obs.t < memory.dispersal_until:
        memory = replace(memory, state=DISPERSE)
        if params.drive == "holonomic":
            linear, lateral = _to_body(0.0, memory.dispersal_speed, obs.heading)
            return Command(memory.robot, obs.tick, linear, lateral, 0.0), memory
        along = math.copysign(1.0, math.sin(obs.heading)) if math.sin(obs.heading) != 0 else 1.0
        command = Command(memory.robot, obs.tick, linear=memory.dispersal_speed * along)
        return _avoid_collisions(obs, command, memory, params)

    vx, vy, state = _desired_velocity(obs, memory, params, lower, upper)
    speed = math.hypot(vx, vy)
    if state == FLOW and speed > 0.0:
        memory = replace(memory, direction=(vx / speed, vy / speed))
    if speed > params.max_speed:
        vx, vy = vx / speed * params.max_speed, vy / speed * params.max_speed
        speed = params.max_speed
    memory = replace(memory, state=state)

    if params.drive == "holonomic":
        linear, lateral = _to_body(vx, vy, obs.heading)
        return Command(memory.robot, obs.tick, linear, lateral, 0.0), memory
    command = Command(memory.robot, obs.tick, *_steer(vx, vy, speed, obs.heading, params))
    return _avoid_collisions(obs, command, memory, params)


def _desired_velocity(
    obs: Observation, memory: Memory, params: ControllerParams, lower, upper
) -> tuple[float, float, str]:
    """The world-frame velocity Eq. 5-9 ask for, or the slow straight drive while a neighbour is hidden."""
    role = memory.role
    if role == ALONE:
        return 0.0, 0.0, FLOW
    needs_lower = role in (LAST, BETWEEN)
    needs_upper = role in (FIRST, BETWEEN)
    if (needs_lower and lower is None) or (needs_upper and upper is None):
        dx, dy = memory.direction
        return dx * params.occlusion_speed, dy * params.occlusion_speed, OCCLUDED

    yp = obs.y - params.y0 + params.epsilon
    if role == FIRST:
        yp_up = yp + upper.range * math.sin(obs.heading + upper.bearing)
        return -2.0 * yp_up * yp_up, -params.line_gain * yp, FLOW
    dx_low = lower.range * math.cos(obs.heading + lower.bearing)
    vy = yp * dx_low
    if role == LAST:
        return 2.0 * yp * yp, vy, FLOW
    yp_up = yp + upper.range * math.sin(obs.heading + upper.bearing)
    return 2.0 * (yp * yp - yp_up * yp_up), vy, FLOW


def _steer(vx: float, vy: float, speed: float, heading: float, params: ControllerParams) -> tuple[float, float, float]:
    """Eq. 10-11 with the sign corrected: turn toward the desired direction, drive at |v| cos(error)."""
    if speed == 0.0:
        return 0.0, 0.0, 0.0
    error = _wrap(heading - math.atan2(vy, vx))
    angular = max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * error))
    return speed * math.cos(error), 0.0, angular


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
    """The smallest laser reading within `half_angle` of the heading, and its angle (right is negative)."""
    scan = obs.laser
    ranges = np.asarray(scan.ranges, dtype=float)
    angles = scan.angle_min + scan.angle_increment * np.arange(ranges.size)
    ranges = np.where(np.abs(angles) <= half_angle, ranges, math.inf)
    index = int(np.argmin(ranges))
    return float(ranges[index]), float(angles[index])


def _uniform(memory: Memory, low: float, high: float) -> tuple[float, Memory]:
    """A reproducible draw from U(low, high): the stream is keyed by (seed, robot, draw count)."""
    value = np.random.default_rng([memory.seed, memory.robot, memory.draws]).uniform(low, high)
    return float(value), replace(memory, draws=memory.draws + 1)


def _to_body(vx: float, vy: float, heading: float) -> tuple[float, float]:
    c, s = math.cos(heading), math.sin(heading)
    return c * vx + s * vy, -s * vx + c * vy


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))
