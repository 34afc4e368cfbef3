"""How a robot of the exchange controller moves (agents/controllers/exchange.py decides where to): the heights it uses,
the velocity of each phase of a swap, and the drive that follows it around the others.

Columns and lanes. A robot rests at its slot's x, off the line at a height of its own, and moves in y only in
its slot's *column*: it climbs to a lane and comes down from it with its x held. Slots of the initial set are
a metre apart, so a robot in its column passes 0.6 m clear of a neighbour resting in the next column, and a
climb or descent never waits for anyone at rest. Along x it moves only in a lane, above or below the resting
band, one lane per direction on each side, so that no lane carries traffic both ways:

    LOOKOUT     resting above everyone (a robot looking for a hidden neighbour)
    +OUTER      right-movers of the upper side
    +INNER      left-movers of the upper side
    band        resting heights, +-REST_BAND
    -INNER      right-movers of the lower side
    -OUTER      left-movers of the lower side
    -LOOKOUT

`side` picks the side of a swap (`lane_y`); a robot that gives its new slot back switches to the other lane
of its side, and never crosses the band on the way.
"""

from __future__ import annotations

import math

from fallin.agents.controllers.exchange_memory import CLIMB, REST, TRAVEL, WAIT, Memory
from fallin.agents.controllers.kinematics import wrap
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation

REST_BAND = 0.6  # m: resting heights are within this of the line
INNER, OUTER = 1.2, 1.8  # m: the lanes of each side, 0.6 m apart (a body is 0.38 m wide)
LOOKOUT = 2.6  # m: the resting height above or below the lanes from which a robot looks over the band
AT_HEIGHT = 0.1  # m: y error that counts as being at a lane or resting height
CORRIDOR = 0.35  # m: half-width of the path the laser keeps clear; climbing and descending robots give way
CLIMB_HELD_AFTER = 6.0  # s: a climb takes 1-3 s; one held up longer keeps only the LANE_CORRIDOR clear
LANE_CORRIDOR = 0.22  # m: the same in a lane (and switching lanes), narrower, so that a lane never waits for a
# robot beside it
STOP_AT = 0.45  # m of clear path in front at which a robot stops (its own half length + 0.23 m)
SLOW_FROM = 1.5  # m of clear path below which it slows
CREEP = 0.05  # the smallest fraction of its speed a robot drives at before it counts as blocked
POSITION_GAIN = 1.5  # 1/s: speed per metre of error near a target
SLOT_DEADBAND = 0.02  # m: x error a resting robot leaves alone
LUNGE = 0.15  # m along x, away from the new slot, that a robot drives at once when it starts a swap
LUNGE_TIME, LUNGE_GAIN = 0.35, 5.0  # s and 1/s of that first move (it covers about 0.13 m)
BACK_UP_TO = 0.5  # m: a resting robot backs up for moves this short rather than turn round (blind)
TURN_FIRST = math.radians(20.0)  # a robot turns on the spot until this close to its direction, before moving
WAIT_SWAY, WAIT_PERIOD = 0.4, 2.0  # m/s and s of the sway of a waiting robot (+-0.13 m)
WAIT_LEAD = 0.6  # m short of its new column at which a robot waits in a lane its partner must cross: the
# waiting body ends 0.38 m from the column, outside the CORRIDOR the partner's climb keeps clear
APPROACH_SPEED = 0.2  # m/s added to the proportional speed along a lane, so that a robot arrives
BLOCKED_BACK = 0.2  # m/s a blocked robot backs off for half a second every WAIT_PERIOD


def lane_y(params: ControllerParams, rest_y: float, moving_left: bool) -> float:
    """The lane of a swap for a robot resting at `rest_y` (relative to the line): a robot resting at a lookout
    keeps to its side, one in the band goes up to move left and down to move right. On each side the inner
    lane carries the direction of that default, so the two of a pair in the band take the two inner lanes.
    A robot never waits for its partner at a height its partner must cross (see the module docstring)."""
    upper = rest_y > REST_BAND if abs(rest_y) > REST_BAND else moving_left
    if upper:
        return params.y0 + (INNER if moving_left else OUTER)
    return params.y0 - (OUTER if moving_left else INNER)


def wait_lead(params: ControllerParams, lane: float, partner_y: float) -> float:
    """How far short of the partner's column a robot in `lane` waits for it to leave: right above it, where
    it blocks nobody else's column, unless the partner rests at the lookout of this side and must come down
    through this lane, the outer one, to reach its own. Then WAIT_LEAD short, clear of its climb."""
    offset, partner_offset = lane - params.y0, partner_y - params.y0
    crossing = abs(offset) > INNER + 1e-9 and offset * partner_offset > 0 and abs(partner_offset) > abs(offset)
    return WAIT_LEAD if crossing else 0.0


def other_lane(params: ControllerParams, lane: float) -> float:
    """The lane of the other direction on the same side."""
    offset = lane - params.y0
    magnitude = OUTER if abs(abs(offset) - INNER) < 1e-9 else INNER
    return params.y0 + math.copysign(magnitude, offset)


def desired_velocity(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[float, float]:
    """World-frame velocity of the current phase: in the column while the robot changes height, along the
    lane otherwise, and toward the slot along x at the end of a lane (the descent starts above the slot)."""
    vmax = params.max_speed
    rest_y = params.y0 + (memory.rest_y or 0.0)
    ex = memory.slot - memory.x
    if memory.phase == REST:
        ey = rest_y - obs.y if abs(rest_y - obs.y) > AT_HEIGHT else 0.0
        return capped(POSITION_GAIN * ex if abs(ex) > SLOT_DEADBAND else 0.0, POSITION_GAIN * ey, vmax)
    if memory.phase == CLIMB:
        # In its column (or, switching lanes, where it is), x held by odometry. A climb from rest starts with
        # a LUNGE along x, away from the partner: a turn on the spot would leave the range to the other
        # neighbour unchanged, and that neighbour could take the robot for one still at rest.
        ex = memory.column - memory.x
        if not memory.undone and obs.t - memory.phase_since < LUNGE_TIME:
            return capped(LUNGE_GAIN * ex, 0.0, vmax)
        return capped(POSITION_GAIN * ex, math.copysign(vmax, memory.lane_y - obs.y), vmax)
    if memory.phase == WAIT:
        return 0.0, 0.0  # `drive` sways it
    if memory.phase == TRAVEL or (abs(ex) > AT_HEIGHT and abs(obs.y - memory.lane_y) < 2 * AT_HEIGHT):
        if memory.phase == TRAVEL:
            ex -= memory.lead  # where it waits for the partner to leave the column
        speed = min(vmax, POSITION_GAIN * abs(ex) + APPROACH_SPEED)
        return capped(math.copysign(speed, ex), POSITION_GAIN * (memory.lane_y - obs.y), vmax)
    ey = rest_y - obs.y
    return capped(POSITION_GAIN * ex, math.copysign(min(vmax, POSITION_GAIN * abs(ey)), ey), vmax)


def capped(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    speed = math.hypot(vx, vy)
    return (vx, vy) if speed <= vmax else (vx / speed * vmax, vy / speed * vmax)


def drive(obs: Observation, memory: Memory, params: ControllerParams, vx: float, vy: float) -> Command:
    """Follow (vx, vy): holonomic robots directly; unicycles turn toward it (or its opposite, backing, for a
    short move at rest) and drive at |v| cos(error), slowed by whatever the laser sees in their path. A
    unicycle turns on the spot while more than TURN_FIRST off, so that a move in y does not shift it in x."""
    speed = math.hypot(vx, vy)
    if memory.phase == WAIT and params.drive != "holonomic":
        return Command(memory.robot, obs.tick, sway(obs, memory), 0.0, 0.0)
    if params.drive == "holonomic":
        c, s = math.cos(obs.heading), math.sin(obs.heading)
        return Command(memory.robot, obs.tick, c * vx + s * vy, -s * vx + c * vy, 0.0)
    if speed == 0.0:
        return Command(memory.robot, obs.tick, 0.0, 0.0, turn_to_axis(obs.heading, params))
    error = wrap(obs.heading - math.atan2(vy, vx))
    short = memory.phase == REST or (memory.phase == CLIMB and vy == 0.0)  # a lunge is short too
    backing = short and abs(vy) < POSITION_GAIN * BACK_UP_TO and abs(error) > math.pi / 2
    if backing:
        error = wrap(error + math.pi)
    linear = 0.0 if abs(error) > TURN_FIRST else speed * math.cos(error) * (-1.0 if backing else 1.0)
    if linear > 0.0 and params.collision_avoidance:
        between_lanes = memory.phase in (TRAVEL, WAIT) or (memory.phase == CLIMB and memory.undone)
        linear *= clearance(obs, LANE_CORRIDOR if between_lanes or held_climb(obs, memory) else CORRIDOR)
        if linear == 0.0 and memory.phase != REST and (obs.t - memory.phase_since) % WAIT_PERIOD < 0.5:
            linear = -BLOCKED_BACK  # blocked on its way: back off a little now and then, to be seen moving
    angular = max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * 2.0 * error))
    return Command(memory.robot, obs.tick, linear, 0.0, angular)


def held_climb(obs: Observation, memory: Memory) -> bool:
    """Has a climb been held up past CLIMB_HELD_AFTER? Then something stands in its way that will not move off:
    a robot at rest beside its column (slots drift by a few centimetres a swap, and two can come 0.7 m apart),
    or one climbing the other way in the same column. It squeezes past with the lane's corridor, and takes a
    lane it is within 2 AT_HEIGHT of as reached (exchange._advance), so that of two robots head on in a column
    the one nearer its lane drives off along it."""
    return memory.phase == CLIMB and obs.t - memory.phase_since > CLIMB_HELD_AFTER


def sway(obs: Observation, memory: Memory) -> float:
    """Forward and back along the axis, +-0.13 m: what a robot waiting in its lane does, so that its
    neighbours see it moving (they judge a partner by the range to it staying put)."""
    return WAIT_SWAY * math.cos(2.0 * math.pi * (obs.t - memory.phase_since) / WAIT_PERIOD)


def turn_to_axis(heading: float, params: ControllerParams) -> float:
    """At rest a robot lines its axis up with x, so that a correction of its x needs no turn."""
    error = wrap(2.0 * heading) / 2.0  # to the nearest of 0 and pi
    if abs(error) < math.radians(2.0):
        return 0.0
    return max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * 2.0 * error))


def clearance(obs: Observation, corridor: float) -> float:
    """1 with a clear path ahead, falling to 0 at STOP_AT: the laser beams that hit within the robot's
    corridor (`corridor` either side of its axis), by their distance ahead. Below CREEP it is 0, so that a
    robot closing in on an obstacle stops and counts as blocked rather than creep ever slower."""
    if obs.laser is None:
        return 1.0
    scan = obs.laser
    nearest = math.inf
    for i, value in enumerate(scan.ranges):
        if math.isfinite(value):
            angle = scan.angle_min + scan.angle_increment * i
            ahead = value * math.cos(angle)
            if ahead > 0.0 and abs(value * math.sin(angle)) < corridor:
                nearest = min(nearest, ahead)
    if nearest == math.inf:
        return 1.0
    fraction = min(max((nearest - STOP_AT) / (SLOW_FROM - STOP_AT), 0.0), 1.0)
    return fraction if fraction >= CREEP else 0.0
