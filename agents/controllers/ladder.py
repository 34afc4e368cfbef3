"""The ladder controller: robots that sort by swapping places with the robot beside them on the line, in the
rounds of odd-even transposition, so that n rounds sort any order.

Where the exchange controller swaps rank neighbours, n/3 slots apart on average (docs/controllers.md), the ladder
runs odd-even transposition on the robots' *places*: each swap is between two robots one slot apart.

- **Start waves.** To take turns, a robot must know its slot's index k (pairs (k, k + 1) with k + j even swap at
  instant j) and, to know whether a slot beyond it exists, the team's size n. Both come from two waves through
  the line at its start, at once: the left end (nothing to its left) lifts by LIFT at t = 0 and each robot lifts
  one HOP after it sees its left neighbour lift, so robot k lifts at k * HOP; the right end turns on the spot and
  back, and each robot turns one HOP after its right neighbour, at (n - 1 - k) * HOP. Every robot has the clock,
  so the two times give k and n. Each robot can then tell when any slot's robot surely rests square, ready
  (`ready_at`), so a pair's first swap needs no look.
- **Rounds.** Instants j * ROUND (`ladder_plan.round_time`, from the spacing, tick and drive). A robot decides at
  the first observation at or after an instant (within LATE_TICKS: a coarse tick, a late or missed observation, a
  clock a little off). A pair swaps when the left one has the higher rank: each robot reads its neighbours' ranks
  from their fiducials, as it sees them resting in the columns beside its own since the last instant (one
  missed reading does not hide a neighbour). A robot that has not seen its partner waits for it until the instant
  is LATE_TICKS old, and then lets the instant pass, as its partner does when it cannot see the robot.
- **Swaps.** The two cross in one half circle each, one over the top of the pair's strip and one underneath,
  each forward or backing, until the measured heading says the half turn is done; both end facing the other way.
  At even instants the right-mover goes over the top (both turn clockwise), at odd ones underneath (both turn
  counter-clockwise): a robot that swaps at consecutive instants turns back and forth, so the error of a heading
  dead-reckoned with a scale error (Stage's `odom_error`) grows with its net turn, a few half turns at most,
  instead of with every turn it makes (odd-even transposition at n = 64: a median robot's net turn is 1 half
  turn, against 31 when every swap turns clockwise). A pair's move stays between its two columns, and the pairs
  of one instant are disjoint, so no path ever meets another robot's: there is no collision avoidance to run.
- **The partner check.** A quarter of the way into a swap a robot looks whether its partner's fiducial has moved;
  one that has not (it missed the instant, or did not see the robot) is not swapping, and the robot turns back.
- **Levelling.** At each instant a robot fits a line to its resting neighbours' fiducials and takes the offset
  (its y error) and the slope (its heading error) out of what it observes (`ladder_sight.offsets`).
- **The set.** Slots are the start line's x, spaced evenly (the robot measures the spacing at t = 0); a robot
  tracks its x by the wheel odometry and corrects it at each instant by the gaps its laser sees to its resting
  neighbours, so that the team ends on the set it started from.

The tick, the body's footprint and the drive's bounds come from the parameters (`agents/controllers/
ladder_plan.py` works out the timetable and the geometry from them). Limits: the line must be evenly spaced,
`ladder_plan.min_spacing` (0.6 m for the Pioneer) to MAX_SPACING apart, the robots facing +y at the start, and
each robot's command must act within the tick of its observation (in process and lockstep runs; a hop allows
one tick more). The scenario refuses any other line, tick or drive at load (`line_problems`); a robot that meets
one anyway says why and stands still, as one without a laser does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from msgspec.structs import replace

from fallin.agents.controllers import ladder_motion as motion
from fallin.agents.controllers import ladder_plan as plan
from fallin.agents.controllers import ladder_sight as sight
from fallin.agents.controllers.kinematics import odometry_dx, wrap
from fallin.agents.controllers.ladder_memory import LEVEL, LINE, REST, SETTLE, SWAP, Memory
from fallin.agents.controllers.ladder_plan import EVEN, LIFT, MAX_SPACING, SEEN_RISE, TURNED, UP
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation, Status

WAVE_SLACK = 0.25  # hops: a neighbour's sign is seen one or two ticks (half a hop or a hop) after its slot, and a
# clock that reads a little off still puts it in the right one
RELOCATE_GAIN = 0.5  # of the way toward where a neighbour's gap puts the robot (both sides of a gap correct)
RELOCATE_WITHIN = 0.3  # m: a neighbour's gap that puts the robot further off than this is not its at-rest face
ABORT_MOVE = 0.4  # of the half circle's radius: how far a partner must have moved in a swap's first quarter
# (`ladder_plan.check_ticks`); one swapping moves 0.77 radii or more, one at rest reads as moved by the finder's
# noise, about 0.1 radii (+-3 degrees at a spacing's distance)
LINE_BAND = 0.3  # m: at the start, a laser hit this close in y to the robot is on the line


def initial_memory(robot: int, seed: int) -> Memory:
    """A robot's memory before its first observation (the ladder draws nothing at random: `seed` is unused)."""
    del seed
    return Memory(robot=robot)


def status(memory: Memory, tick: int) -> Status:
    """The robot's status: its place on the line as its role, its phase as its state."""
    if memory.index is None or memory.n is None:
        role = "unplaced"
    elif memory.n == 1:
        role = "alone"
    else:
        role = "left end" if memory.index == 0 else "right end" if memory.index == memory.n - 1 else "between"
    return Status(robot=memory.robot, tick=tick, role=role, state=memory.state)


def line_problems(xs: Sequence[float], headings: Sequence[float], laser: bool, params: ControllerParams) -> list[str]:
    """Why a start line, with these parameters, cannot run the ladder (`ladder_plan.line_problems`)."""
    return plan.line_problems(xs, headings, laser, params)


def step(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[Command, Memory]:
    """One control cycle: the command for `obs.tick` and the memory to keep."""
    obs = replace(obs, y=obs.y - memory.y_bias, heading=wrap(obs.heading - memory.heading_bias))
    memory = _odometry(obs, memory, params)
    if obs.laser is None or memory.problem:
        return Command(memory.robot, obs.tick), replace(memory, problem=memory.problem or "no laser", linear=0.0)
    if memory.phase != SWAP:
        memory = _neighbours(obs, memory)
    if memory.phase == LINE:
        memory = _waves(obs, memory, params)
    elif memory.phase in (REST, LEVEL):  # squaring up after a swap is no reason to miss an instant
        memory = _decide(obs, memory, params)
    command, memory = _move(obs, memory, params)
    return command, replace(memory, linear=command.linear, phase_ticks=memory.phase_ticks + 1)


def _odometry(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """x moved on by the wheel odometry's step, or by the last command (`kinematics.odometry_dx`) on a base
    without encoders; at the first observation, what the start line looks like."""
    odometry = (obs.odometry.x, obs.odometry.y) if obs.odometry is not None else None
    if memory.t is None:
        return replace(_start(obs, memory, params), wheels=odometry)
    dt = obs.t - memory.t
    if odometry is not None and memory.wheels is not None:
        dx = odometry[0] - memory.wheels[0]
    else:
        dx = odometry_dx(memory.heading, obs.heading, memory.linear, 0.0, dt)
    return replace(memory, t=obs.t, dt=dt or memory.dt, heading=obs.heading, x=memory.x + dx, wheels=odometry)


def _start(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """Where the neighbours on the line are: the nearest laser hits either side, within LINE_BAND of the robot's
    height. Their distance is the spacing (the bodies face +y, so a neighbour's near face is half a body's width
    short of its centre)."""
    memory = replace(memory, t=obs.t, dt=params.tick, heading=obs.heading, line_y=obs.y, target_y=obs.y)
    if obs.laser is None:
        return memory
    on_line = [(dx, dy) for dx, dy in sight.hits(obs) if abs(dy) < LINE_BAND]
    half = plan.half_width(params)
    faces = []
    for side in (-1, 1):
        ahead = [side * dx for dx, _ in on_line if side * dx > half]
        faces.append(min(ahead) if ahead and min(ahead) < 3.0 * MAX_SPACING else None)
    left, right = faces
    gaps = [face + half for face in faces if face is not None]
    spacing = sum(gaps) / len(gaps) if gaps else 1.0
    problem = "" if plan.supported(spacing, params) else f"spacing {spacing:.2f} m unsupported"
    if len(gaps) == 2 and abs(gaps[0] - gaps[1]) > EVEN:
        problem = f"uneven line: {gaps[0]:.2f} m to the left, {gaps[1]:.2f} m to the right"
    if abs(wrap(obs.heading - UP)) > TURNED:
        problem = "not facing +y at the start"
    return replace(memory, left_face=left, right_face=right, spacing=spacing, problem=problem)


def _risen(hits: list[tuple[float, float]], memory: Memory, params: ControllerParams) -> bool:
    """Has the left neighbour, level with this robot until now, lifted by SEEN_RISE? (A turn on the spot, the
    other wave's sign, raises its top by a few cm at most.)"""
    heights = sight.column(hits, -1, memory.spacing, params)[0]
    return bool(heights) and max(heights) > plan.half_length(params) + SEEN_RISE


def _turned(hits: list[tuple[float, float]], memory: Memory, params: ControllerParams) -> bool:
    """Has the right neighbour turned counter-clockwise on the spot? Its top left corner, the highest point of
    its near face (in view even when this robot has lifted and it has not), comes `turn_seen` closer."""
    assert memory.right_face is not None
    near = sight.column(hits, +1, memory.spacing, params)[1]
    return bool(near) and min(near) < memory.right_face - plan.turn_seen(params)


def _wave_slot(t: float, params: ControllerParams) -> int:
    """The first wave slot at or after `t`: a neighbour's sign at slot m is seen within a hop, so its follower
    gives its own at slot m + 1."""
    return math.ceil(t / plan.hop(params) - WAVE_SLACK)


def _waves(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """The two start waves, at once: a lift from the left end (nothing to its left: slot 0) and a turn from the
    right end, each robot giving the sign at the wave slot after its neighbour's. The slots of the two are the
    robot's index from the left and from the right, so their sum is n - 1."""
    index, from_right = memory.index, memory.from_right
    hits = sight.hits(obs)
    if index is None and (memory.left_face is None or _risen(hits, memory, params)):
        index = 0 if memory.left_face is None else _wave_slot(obs.t, params)
    if from_right is None and (memory.right_face is None or _turned(hits, memory, params)):
        from_right = 0 if memory.right_face is None else _wave_slot(obs.t, params)
    n = index + from_right + 1 if index is not None and from_right is not None else None
    if n is not None and memory.robot > n:
        return replace(memory, problem=f"rank {memory.robot} in a team of {n}")
    return replace(memory, index=index, from_right=from_right, n=n)


def _neighbours(obs: Observation, memory: Memory) -> Memory:
    """The ranks of the robots resting beside the robot (`ladder_sight.beside`); a side not seen keeps its last."""
    if memory.spacing <= 0.0:
        return memory
    left, right = sight.beside(obs, memory.spacing)
    return replace(
        memory, left_id=memory.left_id if left is None else left, right_id=memory.right_id if right is None else right
    )


def _levelled(obs: Observation, memory: Memory) -> Memory:
    """The y and heading biases moved toward what the resting neighbours show (`ladder_sight.offsets`)."""
    offsets = sight.offsets(obs, memory.spacing) if memory.spacing > 0.0 else None
    if offsets is None:
        return memory
    (offset, tilt), (gain_y, gain_heading), (most_y, most_heading) = offsets, sight.LEVEL_GAIN, sight.LEVEL_STEP
    return replace(
        memory,
        y_bias=memory.y_bias + max(-most_y, min(most_y, gain_y * offset)),
        heading_bias=memory.heading_bias + max(-most_heading, min(most_heading, gain_heading * tilt)),
    )


def relocated(hits: list[tuple[float, float]], memory: Memory, params: ControllerParams) -> float:
    """The robot's x, corrected toward where its neighbours at rest, seen by the laser, say it is: each seen
    neighbour's near face puts the robot one gap from that neighbour's slot, and the robot moves its estimate
    RELOCATE_GAIN of the way there (the neighbour, seeing it, does the same from its side). This closes the x
    loop on the laser: odometry alone lets every robot's error grow with the distance it has travelled."""
    assert memory.index is not None and memory.n is not None
    x = memory.x
    for side in (-1, 1):
        if not 0 <= memory.index + side < memory.n:
            continue
        ahead = sight.column(hits, side, memory.spacing, params)[1]
        if not ahead:
            continue
        gap = min(ahead) + plan.half_width(params)
        implied = memory.slot + side * (memory.spacing - gap)
        if abs(implied - memory.x) < RELOCATE_WITHIN:
            x += RELOCATE_GAIN * (implied - memory.x)
    return x


def _decide(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """At a swap instant, swap with this instant's partner if the pair is out of order: the left one has the
    higher rank. A partner not seen since the last instant is waited for until the instant is LATE_TICKS old
    (its partner, not seeing it either, lets the instant pass too)."""
    assert memory.index is not None and memory.n is not None
    instant = plan.due_instant(obs.t, memory.decided, memory.spacing, params)
    if instant is None:
        return memory
    side = 1 if (memory.index + instant) % 2 == 0 else -1
    partner = memory.index + side
    at = instant * plan.round_time(memory.spacing, params)
    ready = max(plan.ready_at(memory.index, memory.n, params), plan.ready_at(partner, memory.n, params))
    if not 0 <= partner < memory.n or at < ready - params.tick / 2:
        return replace(memory, decided=instant, left_id=None, right_id=None)
    partner_id = memory.right_id if side > 0 else memory.left_id
    if partner_id is None:
        if obs.t - at < plan.LATE_TICKS * params.tick - params.tick / 2:
            return memory  # looked for again at the next observation
        return replace(memory, decided=instant, doubts=memory.doubts + 1, left_id=None, right_id=None)
    if abs(obs.t - at) < params.tick / 2:  # on time: the neighbours are at rest
        memory = _levelled(obs, memory)
        memory = replace(memory, x=relocated(sight.hits(obs), memory, params))
    memory = replace(memory, decided=instant, left_id=None, right_id=None)
    if (memory.robot > partner_id) == (side > 0):
        slot = memory.slot + side * memory.spacing
        swap = {"side": side, "slot": slot, "index": partner, "partner": partner_id}
        return replace(memory, phase=SWAP, phase_ticks=0, partner_at=None, partner_moved=False, **swap)
    return memory


def _checked(obs: Observation, memory: Memory, params: ControllerParams) -> Memory:
    """In a swap's first ticks: is the partner swapping too? Its fiducial has then moved ABORT_MOVE between the
    first two of `ladder_plan.check_ticks` (or the first tick it is seen after, until the third). One that has
    not (it did not see the robot, or was still finishing its last swap) is not swapping, and the robot turns
    back to its own slot before their paths meet."""
    seen = sight.position_of(obs, memory.partner)
    first, check, last = plan.check_ticks(memory.spacing, params)
    if seen is None and memory.phase_ticks == last:  # not seen since the decision: not to be swapped with blind
        return _turned_back(memory)
    if seen is None or not first <= memory.phase_ticks <= last:
        return memory
    at = (memory.x + seen[0], obs.y + seen[1])
    if memory.partner_at is None:
        return replace(memory, partner_at=at) if memory.phase_ticks < check else replace(memory, partner_moved=True)
    if memory.phase_ticks < check:
        return memory
    if math.dist(at, memory.partner_at) >= ABORT_MOVE * memory.spacing / 2:
        return replace(memory, partner_moved=True)
    return _turned_back(memory)


def _turned_back(memory: Memory) -> Memory:
    """A swap given up: back to the robot's own slot, facing as it did."""
    back = {"slot": memory.slot - memory.side * memory.spacing, "index": (memory.index or 0) - memory.side}
    return replace(memory, phase=LEVEL, phase_ticks=0, aborts=memory.aborts + 1, **back)


def _move(obs: Observation, memory: Memory, params: ControllerParams) -> tuple[Command, Memory]:
    """The command of the phase under way, and the next phase once it has ended."""
    if (
        memory.phase == SWAP
        and not memory.partner_moved
        and memory.phase_ticks <= plan.check_ticks(memory.spacing, params)[2]
    ):
        memory = _checked(obs, memory, params)
    if memory.phase == SWAP:
        arc = motion.swap_command(obs, memory, params)
        if arc is not None:
            return Command(memory.robot, obs.tick, arc[0], 0.0, arc[1]), memory
        memory = replace(memory, phase=LEVEL, phase_ticks=0, facing=-memory.facing)
    hop = plan.hop(params)
    if memory.phase == LINE:
        slack = params.tick / 2  # the robots' clocks disagree by far less than half a tick
        lifted = memory.index is not None and obs.t >= memory.index * hop - slack
        memory = replace(memory, target_y=memory.line_y + (LIFT if lifted else 0.0))
        if memory.n is not None and obs.t >= plan.settle_start(memory.index or 0, memory.n, params) - slack:
            memory = replace(memory, phase=SETTLE, target_y=memory.line_y + LIFT)
    command, arrived = motion.hold(obs, memory, params)
    if memory.phase == LINE and memory.from_right is not None:
        since = obs.t - memory.from_right * hop + params.tick / 2
        if 0.0 <= since < hop:  # the second wave's sign: a turn on the spot at full rate, undone as fast
            command = replace(command, angular=params.max_turn_rate)
        elif hop <= since < 2 * hop:
            command = replace(command, angular=-params.max_turn_rate)
    if arrived and memory.phase in (SETTLE, LEVEL):
        memory = replace(memory, phase=REST, phase_ticks=0)
    return command, memory
