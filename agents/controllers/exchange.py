"""The slot-exchange controller: rank neighbours that stand out of order swap places, so the team sorts on the
very set of x it started from.

The paper's flow keeps the set of positions only while it is integrated exactly (the flow is isospectral);
speed limits, noise and avoidance break that, and the lifelike team ends tens of metres off. This controller
keeps the set by construction. Each robot owns a *slot*, an x of the initial set: at first its own start.
Two rank neighbours r and r + 1 whose slots are out of order (x_(r+1) < x_r) exchange them: each climbs in
its own slot's column to a lane, drives along it and comes down the other's column
(agents/controllers/exchange_motion.py: columns, four one-way lanes, the drive). The slots are only ever swapped, never
made, so when no pair is out of order the robots stand sorted on the initial set. It is odd-even transposition sort, run
by robots.

Same information as the paper's controller: its own y and heading, range and bearing to r - 1 and r + 1,
its laser, its rank (and, like `infer_neighbours`, that r + 1 exists once some higher id was seen). It
measures its own x displacement by integrating its commands over the measured heading (odometry), which is
exact while it touches nobody.

Agreeing without talking. Both robots of a pair must decide to swap at the same tick, from what each sees of
the other. Decisions are taken only at instants t = k * DECIDE_EVERY (every robot has the clock), and at
instant k only the pairs (r, r + 1) with r = k mod 2 may swap, so no robot is asked by both neighbours at once.
A pair swaps when each has seen the other for the whole STILL_WINDOW with the range between them unchanged
(the range, not the bearing: both measure it alike, to +-1.5 cm, so they come to the same answer), both
averaged at a resting height over those readings (a robot in a lane is busy, even when traffic holds it
still), and they are out of order by more than MIN_GAP. Each test is one both take on the same quantities:
a robot that is resting or still coming down into its slot decides as its partner sees it. A robot that
decided starts with a LUNGE along x, so that its other neighbour sees it move at the next instant; on its way
it climbs, travels, and sways while it waits above the partner's column. Should one of the pair still decide
alone, it finds the other still in the slot it came for, or leaving for somewhere else, and goes back (`undo`)
by the other lane of its side: the set stays whole.

Resting heights. The robots rest off the line, at heights in +-REST_BAND spread by rank, so that lines of
sight run between bodies. A robot whose neighbour it must still see (never seen, or last seen moving or out
of order) has been hidden for HOP_AFTER seconds moves to another height in the band, or to a lookout above
or below the lanes, which opens other lines of sight.

Limits (measured, docs/controllers.md): it sorts all 50 lifelike 8-robot runs of the evaluation seeds and 49
of 50 at 16 robots, ending within 0.1-0.2 m of the initial set, untouched; 32 robots sort in about 1900 s, not
in 900. A robot still decides alone now and then, and undoes.
"""

from __future__ import annotations

import math

from msgspec.structs import replace

from fallin.agents.controllers import exchange_motion as motion
from fallin.agents.controllers import paper as controller
from fallin.agents.controllers.draws import keyed_uniform
from fallin.agents.controllers.exchange_memory import CLIMB, DESCEND, REST, TRAVEL, WAIT, Memory, Reading, View
from fallin.agents.controllers.exchange_motion import REST_BAND
from fallin.agents.controllers.kinematics import odometry_dx
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Fiducial, Observation, Status

DECIDE_EVERY = 1.0  # s between decision instants, pairs of one parity at a time: long enough for a robot
# that decided at one instant to be seen moving at the next (its LUNGE takes 0.35 s)
STILL_WINDOW = 2.5  # s a partner must be seen standing still before a swap (a busy robot is seen moving sooner)
STILL_TOLERANCE = 0.05  # m: largest spread of the range over the window that counts as still
SMOOTH = 5  # readings (0.5 s) in each running mean of the range whose spread is judged (noise: about 0.015)
RESTING_MARGIN = 0.3  # m: a neighbour seen this close to the band may be at rest
MIN_GAP = 0.3  # m: a pair closer than this is not judged out of order
IN_SLOT = 0.03  # m: x error that counts as standing in the slot
HEIGHT_AT_MOST = 8.0  # s a resting robot may try to reach a new height before it settles for the nearest one
HOP_AFTER = 4.0  # s a needed neighbour may stay hidden before the robot changes its resting height
RECHECK_AFTER = 30.0  # s the same for a neighbour last seen settled: it may have swapped with its other
# neighbour since, out of sight, and two robots that each still take the other for settled never look again
UNDO_DISTANCE = 0.6  # m along x from its column beyond which a partner has left it, at any height
LEFT_COLUMN = 0.3  # m: the same for a partner seen in a lane
OFF_COLUMN = 0.5  # m back from the column given up at which a robot switches lanes (slots are 1 m apart)
HIDDEN_GONE = 0.5  # s a partner must stay hidden from a robot above its column to count as gone
LANES_HALF_SPAN = 0.55  # m: a neighbour this close to the middle of a side's two lanes is in a lane
WAIT_AT_MOST = 6.0  # s before the new column before giving it back (a partner that swaps leaves within 3-6 s)
DESCEND_AT_MOST = 10.0  # s
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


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
        lower=_look(memory.lower, lower, obs, memory.x, -1),
        upper=_look(memory.upper, upper, obs, memory.x, +1),
        seen_lower=memory.seen_lower or lower is not None,
        seen_upper=memory.seen_upper or upper is not None,
        upper_exists=memory.upper_exists or any(f.id > memory.robot for f in obs.fiducials),
    )
    if memory.phase in (REST, DESCEND):
        memory = _decide(obs, memory, params)
    if memory.phase == REST:
        memory = _hop(obs, memory, params)
    else:
        memory = _advance(obs, memory, params, memory.lower if memory.partner < memory.robot else memory.upper)
    vx, vy = motion.desired_velocity(obs, memory, params)
    command = motion.drive(obs, memory, params, vx, vy)
    return command, replace(memory, linear=command.linear, lateral=command.lateral)


def _odometry(obs: Observation, memory: Memory) -> Memory:
    """Integrate the last command over the tick, along the arc between the two measured headings."""
    if memory.t is None:
        rest_y = first_rest_height(memory.robot)
        return replace(memory, t=obs.t, heading=obs.heading, rest_y=rest_y, phase_since=obs.t)
    dx = odometry_dx(memory.heading, obs.heading, memory.linear, memory.lateral, obs.t - memory.t)
    return replace(memory, t=obs.t, heading=obs.heading, x=memory.x + dx)


def first_rest_height(robot: int) -> float:
    """The first resting height of `robot`, relative to the line: ranks spread over the band by the golden
    ratio, so that rank neighbours rest far apart in height."""
    return REST_BAND * (2.0 * ((robot * GOLDEN) % 1.0) - 1.0)


def _look(view: View, reading: Fiducial | None, obs: Observation, x: float, side: int) -> View:
    """Update what is known of the neighbour on `side` (-1 lower, +1 upper) from this tick's reading, the
    robot at odometry x `x`."""
    if reading is None:
        hidden = view.hidden_since if view.hidden_since is not None else obs.t
        last = view.readings[-5:] if view.readings else view.last
        return replace(view, since=None, readings=(), hidden_since=hidden, last=last)
    angle = obs.heading + reading.bearing
    dx = reading.range * math.cos(angle)
    recent = tuple(r for r in view.readings if r[0] > obs.t - STILL_WINDOW - 1e-9)
    readings = (*recent, (obs.t, x + dx, reading.range, obs.y + reading.range * math.sin(angle), obs.y))
    since = view.since if view.since is not None else obs.t
    still = _still(readings, since, obs.t)
    settled = view.settled if still is None else still and dx * side > MIN_GAP
    return View(since=since, readings=readings, settled=settled, hidden_since=None, last=view.last)


def _still(readings: tuple[Reading, ...], since: float, now: float) -> bool | None:
    """Did the distance between the two stay put over the whole window? None while the window is not yet
    full. Judged on the range, which both robots of a pair measure alike to +-1.5 cm (the bearing's noise,
    3 degrees, would make them disagree), by the spread of its running means over SMOOTH readings: a spread,
    not one mean, so that a robot swaying or backing off and on counts as moving; of running means, so that
    the two robots' answers differ by about a centimetre of noise, not by the 3 cm between the extremes of
    two sets of raw readings (a range that changed by 3-5 cm, as a resting robot's last centimetres of
    height do, made one decide and the other not)."""
    if now - since < STILL_WINDOW - 1e-9 or len(readings) < SMOOTH:
        return None
    ranges = [r[2] for r in readings]
    means = [sum(ranges[i : i + SMOOTH]) / SMOOTH for i in range(len(ranges) - SMOOTH + 1)]
    return max(means) - min(means) < STILL_TOLERANCE


def resting_height(y: float, params: ControllerParams) -> bool:
    """Could a robot seen at mean height `y` be at rest? Resting robots stand in the band or at a lookout;
    one in a lane, or between, is on its way somewhere, even when traffic holds it still. The lookouts' edge
    is halfway to the outer lane: a partner at a lookout 24 m off is seen 0.3 m low now and then (the
    bearing's noise), and taken for one in a lane, while it takes itself, exactly, for one at rest."""
    offset = abs(y - params.y0)
    return offset < REST_BAND + RESTING_MARGIN or offset > (motion.OUTER + motion.LOOKOUT) / 2


def _decide(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """At a decision instant, swap slots with this instant's partner if the range between the two stayed
    put over the window, they are out of order, and both were at a resting height. Every test is one both
    robots of the pair take on the same quantities (the range, and the two heights averaged over the same
    readings), so that they come to the same answer: a robot does not also ask that it stood still itself,
    which its partner may not see (a descent far off along x barely changes the range), and a robot still
    coming down into its slot decides like one at rest, as its partner sees it at a resting height."""
    instant = math.floor(obs.t / DECIDE_EVERY + 1e-6)
    if abs(obs.t - instant * DECIDE_EVERY) > 1e-6:
        return memory
    side = 1 if (instant - memory.robot) % 2 == 0 else -1
    view = memory.upper if side > 0 else memory.lower
    if view.since is None or not _still(view.readings, view.since, obs.t):
        return memory
    count = len(view.readings)
    dx = sum(r[1] for r in view.readings) / count - memory.x
    partner_y = sum(r[3] for r in view.readings) / count
    own_y = sum(r[4] for r in view.readings) / count
    if dx * side >= -MIN_GAP or not (resting_height(partner_y, params) and resting_height(own_y, params)):
        return memory
    lane = motion.lane_y(params, memory.rest_y or 0.0, dx < 0.0)
    return replace(
        memory,
        phase=CLIMB,
        partner=memory.robot + side,
        slot=memory.x + dx,
        old_slot=memory.slot,
        column=memory.x - math.copysign(motion.LUNGE, dx),
        lane_y=lane,
        lead=math.copysign(motion.wait_lead(params, lane, partner_y), dx),
        undone=False,
        phase_since=obs.t,
    )


def _hop(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """Move to another resting height when a neighbour that must still be seen has been hidden too long. A
    robot that could not reach its new height in HEIGHT_AT_MOST (a robot in a lane stands in its column)
    rests at the nearest resting height instead, which clears the lane it stands in."""
    offset = obs.y - params.y0
    if abs(offset - (memory.rest_y or 0.0)) > motion.AT_HEIGHT and obs.t - memory.height_since > HEIGHT_AT_MOST:
        heights = (max(-REST_BAND, min(REST_BAND, offset)), motion.LOOKOUT, -motion.LOOKOUT)
        nearest = min(heights, key=lambda height: abs(height - offset))
        return replace(memory, rest_y=nearest, height_since=obs.t)
    needs = ((memory.robot > 1, memory.lower), (memory.upper_exists, memory.upper))
    for exists, view in needs:
        hidden = view.hidden_since
        if hidden is None or not exists:
            continue
        if obs.t - hidden >= (RECHECK_AFTER if view.settled else HOP_AFTER):
            lower = replace(memory.lower, hidden_since=obs.t) if memory.lower.hidden_since is not None else memory.lower
            upper = replace(memory.upper, hidden_since=obs.t) if memory.upper.hidden_since is not None else memory.upper
            return replace(_new_height(memory, obs.t), lower=lower, upper=upper)
    return memory


def _new_height(memory: Memory, now: float) -> Memory:
    """Another resting height, drawn: a third of the draws give a height in the band, the rest a lookout above
    or below the lanes, from where the line of sight runs over everyone resting in the band. A robot at a
    lookout goes to the band or stays at it, and never crosses all four lanes to the other one."""
    choice = keyed_uniform(memory.seed, memory.robot, memory.draws, -1.5, 1.5)
    side = memory.rest_y if memory.rest_y is not None and abs(memory.rest_y) > REST_BAND else choice
    rest_y = 2 * REST_BAND * choice if abs(choice) < 0.5 else math.copysign(motion.LOOKOUT, side)
    return replace(memory, rest_y=rest_y, height_since=now, draws=memory.draws + 1)


def _advance(obs: Observation, memory: Memory, params: ControllerParams, partner: View) -> Memory:
    """The phases of a swap: climb in the column to the lane, travel along it, wait short of the new column
    until the partner has left it, descend into it. One change of phase a tick, so that the time in a phase
    is counted from its own start."""
    phase, elapsed = memory.phase, obs.t - memory.phase_since
    reached = (2.0 if motion.held_climb(obs, memory) else 1.0) * motion.AT_HEIGHT
    if phase == CLIMB and abs(obs.y - memory.lane_y) < reached:
        return _enter(obs, memory, TRAVEL)
    if phase == TRAVEL and abs(memory.slot - memory.lead - memory.x) < motion.AT_HEIGHT:
        return _enter(obs, memory, DESCEND if memory.undone else WAIT)
    if phase == WAIT:
        verdict = _partner_verdict(memory, partner, params, obs.t)
        if verdict == "undo" or (verdict == "wait" and elapsed > WAIT_AT_MOST):
            return _undo(obs, memory, params)  # it stays in the slot I came for, or went elsewhere
        return _enter(obs, memory, DESCEND) if verdict == "go" else memory
    if phase == DESCEND and elapsed > DESCEND_AT_MOST:
        if not memory.undone and _partner_verdict(memory, partner, params, obs.t) != "go":
            return _undo(obs, memory, params)  # the partner is back in sight, in the slot: it never left
        # The partner left, and my old slot is its now: giving this one back would leave two robots on one
        # slot. Something else stands in my way in the column: come down to another height of it.
        return replace(_new_height(memory, obs.t), phase_since=obs.t)
    rest_y = params.y0 + (memory.rest_y or 0.0)
    if phase == DESCEND and abs(memory.x - memory.slot) < 2 * IN_SLOT and abs(obs.y - rest_y) < motion.AT_HEIGHT:
        return _enter(obs, memory, REST)  # which lines the robot up along x and closes the last centimetres
    return memory


def _enter(obs: Observation, memory: Memory, phase: str) -> Memory:
    return replace(memory, phase=phase, phase_since=obs.t)


def _partner_verdict(memory: Memory, partner: View, params: ControllerParams, now: float) -> str:
    """Short of the new column: "go" once the partner has left it toward my old slot, "undo" when it left
    the other way (it is swapping with its other neighbour, who is on its other side, and took me for a robot
    at rest), "wait" while it is still in or next to its column. A robot right above the column looks down
    it, clear of everyone else's: a partner hidden from there for HIDDEN_GONE has left. Off the column, a
    hidden partner is judged where it was last seen."""
    recent = partner.readings[-5:]
    if not recent:
        hidden = partner.hidden_since if partner.hidden_since is not None else now
        if memory.lead == 0.0 and now - max(hidden, memory.phase_since) >= HIDDEN_GONE:
            return "go"
        recent = partner.last
        if not recent:
            return "wait"
    toward = math.copysign(1.0, memory.old_slot - memory.slot)
    moved = toward * (sum(r[1] for r in recent) / len(recent) - memory.slot)
    in_lane = abs(abs(sum(r[3] for r in recent) / len(recent) - params.y0) - (motion.INNER + motion.OUTER) / 2)
    if moved > UNDO_DISTANCE or (moved > LEFT_COLUMN and in_lane < LANES_HALF_SPAN):
        return "go"
    return "undo" if moved < -LEFT_COLUMN else "wait"


def _undo(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """The partner never left: take my old slot back (the set stays whole), by the other lane of my side,
    which runs the other way, without crossing the band. The robot switches lanes halfway between the
    partner's column and the next one back: not in the partner's column, where the partner may be changing
    height, nor in the next, where a robot resting in the band stands 0.2 m from the inner lane."""
    return replace(
        memory,
        phase=CLIMB,
        slot=memory.old_slot,
        old_slot=memory.slot,
        column=memory.slot + math.copysign(OFF_COLUMN, memory.old_slot - memory.slot),
        lane_y=motion.other_lane(params, memory.lane_y),
        lead=0.0,
        undone=True,
        phase_since=obs.t,
    )
