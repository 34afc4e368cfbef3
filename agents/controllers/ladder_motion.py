"""The ladder's motion: the half circle of a swap, and holding a slot's column on the line (facing up or down).
Pure functions of the observation, the memory and the parameters, as the rest of the controller."""

from __future__ import annotations

import math

from fallin.agents.controllers import ladder_plan as plan
from fallin.agents.controllers.kinematics import wrap
from fallin.agents.controllers.ladder_memory import Memory
from fallin.agents.controllers.ladder_plan import UP
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation

PURSUE_UNTIL = 0.3  # rad of the half turn left below which the swap runs at planned speed (pursuit is ill-posed)
AT_REST = 0.01  # m of height error, and rad of heading error, that count as arrived
STEER_OVER = 0.1  # m: a move along the axis this long also steers out an x error (a shorter one turning would
# still be turning when it arrives)


def swap_command(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[float, float] | None:
    """(linear, angular) of the swap's half circle, or None once the measured heading has turned by pi. The
    turn runs at the rate that ends it in whole ticks (its last tick cut to what is left); the speed is steered
    by pure pursuit onto the circle through the robot, tangent to its motion, that ends on the new slot at the
    rung's height, so that a drive a little faster or slower, or a start a little off, still ends there."""
    ticks = plan.arc_ticks(memory.spacing, params)
    rate = math.pi / (ticks * params.tick)
    direction = memory.turn
    end = -memory.facing * UP
    left = (direction * (end - obs.heading)) % (2 * math.pi)  # angle still to turn, in [0, 2 pi)
    if left > 1.5 * math.pi:  # turned past the end
        left = 0.0
    dt = params.tick  # a command acts for one tick, however long ago the last observation was
    if left <= rate * dt / 2 or memory.phase_ticks >= 2 * ticks:
        return None
    turn = min(rate, left / dt)
    sign = -direction * memory.side * memory.facing  # forward (+1) or backing (-1): whichever starts it up or down
    speed = memory.spacing / 2 * turn
    if left > PURSUE_UNTIL:
        ux, uy = sign * math.cos(obs.heading), sign * math.sin(obs.heading)
        dx, dy = memory.slot - memory.x, memory.target_y - obs.y
        curvature = 2 * (ux * dy - uy * dx) / max(dx * dx + dy * dy, 1e-9)  # left of the motion is +
        if direction * curvature > 1e-6:  # a circle turning the robot's way reaches the end
            speed = min(turn / abs(curvature), params.max_speed)
    return sign * speed, direction * turn


def hold(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[Command, bool]:
    """Drive to (slot, target_y) along the robot's vertical axis, facing up or down (`memory.facing`): deadbeat
    on the height (the drive is exact while nothing is touched), the axis tilted a little to take out an x
    error, then turning square."""
    ey = memory.target_y - obs.y
    ex = memory.slot - memory.x
    dt = params.tick  # a command acts for one tick: after a lost observation, a deadbeat step is still one tick's
    square = memory.facing * UP
    linear = max(-params.max_speed, min(params.max_speed, memory.facing * ey / dt))
    tilt = max(-0.3, min(0.3, ex / max(abs(ey), 0.25))) * (1.0 if ey >= 0 else -1.0)
    facing = square - tilt if abs(ey) > STEER_OVER else square
    angular = max(-params.max_turn_rate, min(params.max_turn_rate, -wrap(obs.heading - facing) / dt))
    arrived = abs(ey) < AT_REST and abs(wrap(obs.heading - square)) < AT_REST
    if arrived:
        linear, angular = 0.0, 0.0
    return Command(memory.robot, obs.tick, linear, 0.0, angular), arrived
