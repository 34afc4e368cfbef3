"""The slot-exchange controller: rank neighbours that stand out of order swap places, so the team sorts on the
very set of x it started from.

The paper's flow keeps the set of positions only while it is integrated exactly (the flow is isospectral);
speed limits, noise and avoidance break that, and the lifelike team ends tens of metres off. This controller
keeps the set by construction. Each robot owns a *slot*, an x of the initial set: at first its own start.
Two rank neighbours r and r + 1 whose slots are out of order (x_(r+1) < x_r) exchange them: each drives to
the other's slot, left-movers along an upper lane and right-movers along a lower lane, so that they pass
each other and everyone resting between. The slots are only ever swapped, never made, so when no pair is
out of order the robots stand sorted on the initial set. It is odd-even transposition sort, run by robots.

Same information as the paper's controller: its own y and heading, range and bearing to r - 1 and r + 1,
its laser, its rank (and, like `infer_neighbours`, that r + 1 exists once some higher id was seen). It
measures its own x displacement by integrating its commands over the measured heading (odometry), which is
exact while it touches nobody.

Agreeing without talking. Both robots of a pair must decide to swap at the same tick, from what each sees of
the other. Decisions are taken only at instants t = k * DECIDE_EVERY (every robot has the clock), and at
instant k only the pairs (r, r + 1) with r = k mod 2 may swap, so no robot is asked by both neighbours at once.
A pair swaps when each has stood still in its slot for half a STILL_WINDOW, each has seen the other for the
whole window with the range between them unchanged (the range, not the bearing: both measure it alike, to
+-1.5 cm, so they come to the same answer), and they are out of order by more than MIN_GAP. A robot on its
way never keeps its range to its neighbours for a whole window: it climbs slanting along x, travels, and
sways while it waits above its new slot. Should one of the pair still decide alone, it finds the other
still in the slot it came for, or leaving for somewhere else, and goes back (`undo`): the set stays whole.

Resting heights. The robots rest off the line, at heights in +-REST_BAND spread by rank, so that lines of
sight run between bodies. A robot whose neighbour it must still see (never seen, or last seen moving or out
of order) has been hidden for HOP_AFTER seconds moves to another height in the band, or to a lookout above
or below the lanes, which opens other lines of sight.

Limits (measured, docs/controller.md): it sorts about half of the lifelike 8-robot runs, on the initial set
to a few centimetres when it does; the others end with two robots claiming one slot, after a robot that was
blocked in traffic (so standing still) was taken for one at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from agents import controller
from agents.controller import keyed_uniform, role_of, wrap
from agents.params import ControllerParams
from agents.wire import Command, Fiducial, Observation, Status

REST, CLIMB, TRAVEL, WAIT, DESCEND = "rest", "climb", "travel", "wait", "descend"

DECIDE_EVERY = 1.5  # s between decision instants, pairs of one parity at a time: long enough for a robot
# that decided at one instant to be seen moving (its first turn drives it 0.2-0.3 m along x) at the next
STILL_WINDOW = 4.0  # s a partner must be seen standing still in x before a swap (longer than any climb)
STILL_TOLERANCE = 0.04  # m: largest change of the mean range over the window that counts as still
MIN_GAP = 0.3  # m: a pair closer than this is not judged out of order
ANCHOR = 0.05  # m a robot may move along x and still count as standing still
IN_SLOT = 0.1  # m: x error that counts as standing in the slot
SLOT_DEADBAND = 0.02  # m: x error a resting robot leaves alone
REST_BAND = 0.6  # m: resting heights are within this of the line
LANE = 1.3  # m: the lanes, above (left-movers) and below (right-movers) the resting band
CLIMB_SLANT, BACK_OFF = 0.25, 0.3  # a climb backs off along x at 0.25 of its speed, for at most 0.3 m
LOOKOUT = 2.0  # m: the height, above or below the lanes, at which a robot looks for a hidden neighbour
DESCENT_LEAD = 0.5  # m before the new slot at which a robot in its lane turns down into it
HOP_AFTER = 4.0  # s a needed neighbour may stay hidden before the robot changes its resting height
UNDO_DISTANCE = 0.6  # m: a partner this close to my new slot has not left it yet
WAIT_AT_MOST = 6.0  # s above the new slot before giving it back (a partner that swaps leaves within 3-6 s)
DESCEND_AT_MOST = 8.0  # s
WAIT_SWAY, WAIT_PERIOD = 0.4, 2.0  # m/s and s of the sway of a waiting robot (+-0.13 m)
BLOCKED_BACK = 0.2  # m/s a blocked robot backs off for half a second every WAIT_PERIOD
CORRIDOR = 0.35  # m: half-width of the path the laser keeps clear; climbing and descending robots give way
LANE_CORRIDOR = 0.22  # m: the same in a lane, narrower, so that a lane never waits for a robot beside it
STOP_AT = 0.45  # m of clear path in front at which a robot stops (its own half length + 0.23 m)
SLOW_FROM = 1.5  # m of clear path below which it slows
POSITION_GAIN = 1.5  # 1/s: speed per metre of error near a target
BACK_UP_TO = 0.5  # m: a resting robot backs up for moves this short rather than turn round (blind)
TURN_FIRST = math.radians(20.0)  # a resting robot turns on the spot until this close to its direction
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class View:
    """What a robot has seen of one neighbour since it came into sight: recent readings (x distance,
    neighbour minus me, and range), and whether it was last seen still and in order."""

    since: float | None = None
    readings: tuple[tuple[float, float, float], ...] = ()  # (t, dx, range), oldest first, within STILL_WINDOW
    settled: bool = False
    hidden_since: float | None = None


@dataclass(frozen=True)
class Memory:
    robot: int
    seed: int
    draws: int = 0
    t: float | None = None
    heading: float = 0.0
    linear: float = 0.0
    lateral: float = 0.0
    x: float = 0.0  # odometry: x relative to the start
    slot: float = 0.0  # in the odometry frame
    old_slot: float = 0.0
    rest_y: float | None = None
    phase: str = REST
    partner: int = 0
    lane_y: float = 0.0
    phase_since: float = 0.0
    settled_since: float | None = None  # standing still in the slot since
    anchor: float | None = None  # the x where it stands still
    lower: View = View()
    upper: View = View()
    seen_lower: bool = False
    seen_upper: bool = False
    upper_exists: bool = False

    @property
    def role(self) -> str:
        return role_of(self.seen_lower, self.seen_upper)

    @property
    def state(self) -> str:
        return self.phase


def initial_memory(robot: int, seed: int) -> Memory:
    """A robot's memory before its first observation; `seed` keys its random draws."""
    return Memory(robot=robot, seed=seed)


def status(memory: Memory, tick: int) -> Status:
    """The robot's status message: the paper controller's, with the phase of a swap as its state."""
    return controller.status(memory, tick)  # type: ignore[arg-type]  # the same fields, by name


def step(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[Command, Memory]:
    """One control cycle: the command for `obs.tick` and the memory to keep."""
    memory = _odometry(obs, memory)
    lower, upper = obs.fiducial(memory.robot - 1), obs.fiducial(memory.robot + 1)
    memory = replace(
        memory,
        lower=_look(memory.lower, lower, obs, memory, -1),
        upper=_look(memory.upper, upper, obs, memory, +1),
        seen_lower=memory.seen_lower or lower is not None,
        seen_upper=memory.seen_upper or upper is not None,
        upper_exists=memory.upper_exists or any(f.id > memory.robot for f in obs.fiducials),
    )
    memory = _settle(obs, memory)
    if memory.phase == REST:
        memory = _decide(obs, memory, params)
    if memory.phase == REST:
        memory = _hop(obs, memory, params)
    else:
        memory = _advance(obs, memory, params, memory.lower if memory.partner < memory.robot else memory.upper)
    vx, vy, forward_only = _desired_velocity(obs, memory, params)
    command = _drive(obs, memory, params, vx, vy, forward_only, turn_first=memory.phase == REST)
    return command, replace(memory, linear=command.linear, lateral=command.lateral)


def _odometry(obs: Observation, memory: Memory) -> Memory:
    """Integrate the last command over the tick, along the arc between the two measured headings."""
    if memory.t is None:
        rest_y = first_rest_height(memory.robot)
        return replace(memory, t=obs.t, heading=obs.heading, rest_y=rest_y, phase_since=obs.t)
    dt = obs.t - memory.t
    turn = wrap(obs.heading - memory.heading)
    if abs(turn) > 1e-9:
        along = (math.sin(obs.heading) - math.sin(memory.heading)) / turn
        across = (math.cos(memory.heading) - math.cos(obs.heading)) / turn
    else:
        along, across = math.cos(memory.heading), math.sin(memory.heading)
    # Body frame (forward, left) to world x: forward * cos(h) - left * sin(h), averaged over the arc.
    dx = dt * (memory.linear * along - memory.lateral * across)
    return replace(memory, t=obs.t, heading=obs.heading, x=memory.x + dx)


def first_rest_height(robot: int) -> float:
    """The first resting height of `robot`, relative to the line: ranks spread over the band by the golden
    ratio, so that rank neighbours rest far apart in height."""
    return REST_BAND * (2.0 * ((robot * GOLDEN) % 1.0) - 1.0)


def _look(view: View, reading: Fiducial | None, obs: Observation, memory: Memory, side: int) -> View:
    """Update what is known of the neighbour on `side` (-1 lower, +1 upper) from this tick's reading."""
    if reading is None:
        hidden = view.hidden_since if view.hidden_since is not None else obs.t
        return replace(view, since=None, readings=(), hidden_since=hidden)
    angle = obs.heading + reading.bearing
    dx = reading.range * math.cos(angle)
    recent = tuple(r for r in view.readings if r[0] > obs.t - STILL_WINDOW - 1e-9)
    readings = (*recent, (obs.t, dx, reading.range))
    since = view.since if view.since is not None else obs.t
    still = _still(readings, since, obs.t)
    settled = view.settled if still is None else still and dx * side > MIN_GAP
    return View(since=since, readings=readings, settled=settled, hidden_since=None)


def _still(readings: tuple[tuple[float, float, float], ...], since: float, now: float) -> bool | None:
    """Did the distance between the two stay put over the whole window? None while the window is not yet
    full. Judged on the range, which both robots of a pair measure alike to +-1.5 cm (the bearing's
    noise, 3 degrees, would make them disagree), so that the two come to the same answer."""
    if now - since < STILL_WINDOW - 1e-9 or len(readings) < 3:
        return None
    third = max(1, len(readings) // 3)
    first, last = readings[:third], readings[-third:]
    return abs(sum(r[2] for r in last) - sum(r[2] for r in first)) / third < STILL_TOLERANCE


def _mean_dx(view: View) -> float:
    return sum(r[1] for r in view.readings) / len(view.readings)


def _settle(obs: Observation, memory: Memory) -> Memory:
    """Start or stop the clock of standing still in the slot, in x (a resting robot may change height). A
    robot offers to swap once it has stood so for half a STILL_WINDOW, and its partner once it saw the x
    distance between them unchanged for the whole window: so whoever passes the partner's test passes its
    own, and the two agree. A robot on its way to another slot never keeps its x for a whole window (its
    climbs and descents are shorter), so nobody picks a partner that is busy."""
    anchor = memory.anchor
    if memory.phase != REST or abs(memory.x - memory.slot) > IN_SLOT:
        return replace(memory, settled_since=None, anchor=None) if anchor is not None else memory
    if anchor is None or abs(memory.x - anchor) > ANCHOR:
        return replace(memory, settled_since=obs.t, anchor=memory.x)
    return memory


def _decide(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """At a decision instant, swap slots with this instant's partner if the two stand still out of order."""
    instant = math.floor(obs.t / DECIDE_EVERY + 1e-6)
    if abs(obs.t - instant * DECIDE_EVERY) > 1e-6 or memory.settled_since is None:
        return memory
    if obs.t - memory.settled_since < STILL_WINDOW / 2:
        return memory
    side = 1 if (instant - memory.robot) % 2 == 0 else -1
    view = memory.upper if side > 0 else memory.lower
    if view.since is None or not _still(view.readings, view.since, obs.t):
        return memory
    dx = _mean_dx(view)
    if dx * side >= -MIN_GAP:
        return memory
    target = memory.x + dx
    return _start(obs, memory, params, memory.robot + side, target, memory.slot)


def _start(
    obs: Observation, memory: Memory, params: ControllerParams, partner: int, target: float, old: float
) -> Memory:
    moving_left = target < memory.x
    lane_y = params.y0 + (LANE if moving_left else -LANE)
    return replace(memory, phase=CLIMB, partner=partner, slot=target, old_slot=old, lane_y=lane_y, phase_since=obs.t)


def _hop(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """Move to another resting height when a neighbour that must still be seen has been hidden too long."""
    needs = ((memory.robot > 1, memory.lower), (memory.upper_exists, memory.upper))
    for exists, view in needs:
        hidden = view.hidden_since
        if exists and not view.settled and hidden is not None and obs.t - hidden >= HOP_AFTER:
            choice = keyed_uniform(memory.seed, memory.robot, memory.draws, -1.5, 1.5)
            # A third of the hops go to another height in the band, the rest to a lookout above or below the
            # lanes, from where the line of sight runs over everyone resting in the band.
            rest_y = 2 * REST_BAND * choice if abs(choice) < 0.5 else math.copysign(LOOKOUT, choice)
            lower = replace(memory.lower, hidden_since=obs.t) if memory.lower.hidden_since is not None else memory.lower
            upper = replace(memory.upper, hidden_since=obs.t) if memory.upper.hidden_since is not None else memory.upper
            return replace(memory, rest_y=rest_y, draws=memory.draws + 1, lower=lower, upper=upper)
    return memory


def _advance(obs: Observation, memory: Memory, params: ControllerParams, partner: View) -> Memory:
    """The phases of a swap: climb to the lane, travel along it, wait above the new slot until the partner
    has left it, descend into it."""
    sign = 1.0 if memory.slot > memory.old_slot else -1.0
    rest_y = params.y0 + memory.rest_y
    phase = memory.phase
    if phase == CLIMB and abs(obs.y - memory.lane_y) < 0.1:
        phase = TRAVEL
    if phase == TRAVEL and sign * (memory.slot - memory.x) <= DESCENT_LEAD:
        phase = WAIT
    if phase == WAIT:
        verdict = _partner_verdict(memory, partner)
        if verdict == "undo" or (verdict == "wait" and obs.t - memory.phase_since > WAIT_AT_MOST):
            return _undo(obs, memory)  # it stays in the slot I came for, or went elsewhere: no swap with me
        if verdict == "go":
            phase = DESCEND
    if phase == DESCEND and obs.t - memory.phase_since > DESCEND_AT_MOST:
        return _undo(obs, memory)  # something (hidden) sits in the slot and will not leave
    if phase == DESCEND and abs(memory.x - memory.slot) < 2 * IN_SLOT and abs(obs.y - rest_y) < 0.1:
        phase = REST  # which lines the robot up along x and closes the last centimetres
    if phase != memory.phase:
        memory = replace(memory, phase=phase, phase_since=obs.t)
    return memory


def _partner_verdict(memory: Memory, partner: View) -> str:
    """Above the new slot: "wait" while the partner still stands in it, "go" once it has left for my old
    slot (or cannot be seen), "undo" when it left for somewhere else (it is swapping with its other
    neighbour, and took me for a robot at rest)."""
    if not partner.readings:
        return "go"
    now_x = memory.x + partner.readings[-1][1]
    then_x = memory.x + partner.readings[0][1]
    if abs(now_x - memory.slot) < UNDO_DISTANCE:
        return "wait"
    closing = abs(then_x - memory.old_slot) - abs(now_x - memory.old_slot)
    return "go" if closing > UNDO_DISTANCE / 2 or abs(now_x - memory.old_slot) < UNDO_DISTANCE else "undo"


def _undo(obs: Observation, memory: Memory) -> Memory:
    """The partner never left: take my old slot back (the set stays whole), along the lane I am in."""
    return replace(memory, phase=TRAVEL, slot=memory.old_slot, old_slot=memory.slot, phase_since=obs.t)


def _desired_velocity(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[float, float, bool]:
    """World-frame velocity for the current phase, and whether the robot must drive forward, where its laser
    looks (everything but the last centimetres along x in a slot)."""
    vmax = params.max_speed
    rest_y = params.y0 + (memory.rest_y or 0.0)
    sign = 1.0 if memory.slot > memory.old_slot else -1.0
    if memory.phase == REST:
        ex = memory.slot - memory.x if abs(memory.slot - memory.x) > SLOT_DEADBAND else 0.0
        ey = rest_y - obs.y if abs(rest_y - obs.y) > 0.1 else 0.0
        return (*_capped(POSITION_GAIN * ex, POSITION_GAIN * ey, vmax), abs(ey) > BACK_UP_TO)
    if memory.phase == CLIMB:
        # Slant away from the new slot, up to BACK_OFF: the two of a pair part along x while they cross
        # each other's height, and keep moving along x, which tells their other neighbours they are busy.
        back = -sign * CLIMB_SLANT * vmax if sign * (memory.x - memory.old_slot) > -BACK_OFF else 0.0
        return (*_capped(back, vmax if memory.lane_y > obs.y else -vmax, vmax), True)
    if memory.phase == TRAVEL:
        return (*_capped(sign * vmax, POSITION_GAIN * (memory.lane_y - obs.y), vmax), True)
    if memory.phase == WAIT:
        return 0.0, 0.0, True  # `_drive` sways it
    ex, ey = memory.slot - memory.x, rest_y - obs.y
    distance = math.hypot(ex, ey)
    speed = min(vmax, POSITION_GAIN * distance)
    return ex / distance * speed if distance else 0.0, ey / distance * speed if distance else 0.0, True


def _capped(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    speed = math.hypot(vx, vy)
    return (vx, vy) if speed <= vmax else (vx / speed * vmax, vy / speed * vmax)


def _drive(
    obs: Observation,
    memory: Memory,
    params: ControllerParams,
    vx: float,
    vy: float,
    forward_only: bool,
    turn_first: bool,
) -> Command:
    """Follow (vx, vy): holonomic robots directly; unicycles turn toward it (or its opposite, backing) and
    drive at |v| cos(error), slowed by whatever the laser sees in their path. With `turn_first` a unicycle
    turns on the spot while more than TURN_FIRST off, so that a move in y does not shift it in x."""
    speed = math.hypot(vx, vy)
    if memory.phase == WAIT and params.drive != "holonomic":
        return Command(memory.robot, obs.tick, _sway(obs, memory), 0.0, 0.0)
    if params.drive == "holonomic":
        c, s = math.cos(obs.heading), math.sin(obs.heading)
        return Command(memory.robot, obs.tick, c * vx + s * vy, -s * vx + c * vy, 0.0)
    if speed == 0.0:
        return Command(memory.robot, obs.tick, 0.0, 0.0, _turn_to_axis(obs.heading, params))
    error = wrap(obs.heading - math.atan2(vy, vx))
    if not forward_only and abs(error) > math.pi / 2:
        error = wrap(error + math.pi)
        linear = -speed * max(0.0, math.cos(error))
    else:
        linear = speed * max(0.0, math.cos(error))
    if turn_first and abs(error) > TURN_FIRST:
        linear = 0.0
    if linear > 0.0 and params.collision_avoidance:
        linear *= _clearance(obs, LANE_CORRIDOR if memory.phase == TRAVEL else CORRIDOR)
        if linear == 0.0 and memory.phase != REST and (obs.t - memory.phase_since) % WAIT_PERIOD < 0.5:
            linear = -BLOCKED_BACK  # blocked on its way: back off a little now and then, to be seen moving
    angular = max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * 2.0 * error))
    return Command(memory.robot, obs.tick, linear, 0.0, angular)


def _sway(obs: Observation, memory: Memory) -> float:
    """Forward and back along the axis, +-0.13 m: what a robot waiting above its new slot does, so that its
    neighbours see it moving (they judge a partner by the range to it staying put)."""
    return WAIT_SWAY * math.cos(2.0 * math.pi * (obs.t - memory.phase_since) / WAIT_PERIOD)


def _turn_to_axis(heading: float, params: ControllerParams) -> float:
    """At rest a robot lines its axis up with x, so that a swap starts by moving along x at once."""
    error = wrap(2.0 * heading) / 2.0  # to the nearest of 0 and pi
    if abs(error) < math.radians(2.0):
        return 0.0
    return max(-params.max_turn_rate, min(params.max_turn_rate, -params.heading_gain * 2.0 * error))


def _clearance(obs: Observation, corridor: float) -> float:
    """1 with a clear path ahead, falling to 0 at STOP_AT: the laser beams that hit within the robot's
    corridor (`corridor` either side of its axis), by their distance ahead."""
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
    return min(max((nearest - STOP_AT) / (SLOW_FROM - STOP_AT), 0.0), 1.0)
