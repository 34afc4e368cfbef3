"""The ladder's timetable and geometry, worked out from the controller's parameters: the tick, the body's
footprint and the drive's bounds (`ControllerParams.tick`, `body_length`, `body_width`, `max_speed`,
`max_turn_rate`, which the scenario copies from its [world] and [body]). Every robot computes the same
timetable from the same parameters, so the instants it keeps need no message. With the lifelike profile's
Pioneer (tick 0.1 s, 0.44 x 0.38 m, 1.2 m/s, 1.7 rad/s) the values are the ones the ladder was measured with:
HOP 0.2 s, ROUND 2.1 s for slots 0.6-1.4 m apart (the half circle is bound by the turn rate up to 1.41 m, by the
top speed beyond: 2.9 s at 2 m, 4.2 s at 3 m).

Which start lines and parameters cannot run the scheme is said here too (`line_problems`), so that the
scenario refuses them at load instead of starting a run whose robots then collide or stand still.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from fallin.agents.controllers.kinematics import wrap
from fallin.agents.params import ControllerParams

HOP_TICKS = 2  # ticks from one robot to the next in the start waves: a neighbour's sign is seen one or two ticks on
SQUARE_TICKS = 2  # ticks a round leaves after a swap's half circle, to square up
LATE_TICKS = 2  # ticks after a swap instant within which a robot that missed the instant's tick still decides
LIFT = 0.15  # m the first wave lifts each robot
SEEN_RISE = 0.08  # m a neighbour's top must rise to count as its sign
TURN_SEEN = 0.02  # m a neighbour's near face must come closer to count as turned
SIGN_SLOTS = 2  # wave slots from a robot's last sign to its settling: the turn and its undoing take one each
SETTLE = 0.5  # s from a robot's last wave sign to its first swap: squaring up after the turn sign, with margin
MIN_SPACING = 0.6  # m: the least spacing, for a body no larger than the Pioneer
MAX_SPACING = 3.0  # m: the widest spacing (the laser, 8 m, sees two columns over; a swap's half circle 4.7 m)
TIMING_STEP = 0.1  # m: every robot times its rounds for its measured spacing rounded to this, so that two robots
# whose lasers read the spacing a little differently keep the same instants
TIMING_MARGIN = 0.03  # m: a line this close to where the rounded spacing changes the round is refused
CLEARANCE = 0.01  # m between two neighbours' bodies turning on the spot at once
EVEN = 0.05  # m: the largest difference between two gaps of the start line (every swap moves one spacing)
TURNED = 0.05  # rad off +y at the start that a robot refuses
MIN_TURN_SEEN = 0.01  # m: the least the wave's turn sign may move a near face in a tick to be seen
MAX_TURN_SIGN = math.pi / 4  # rad: the most one tick's turn sign may turn a body (the waves watch near faces)
UP = math.pi / 2


def half_length(params: ControllerParams) -> float:
    """Half the body along its heading (vertical at rest, m)."""
    return params.body_length / 2


def half_width(params: ControllerParams) -> float:
    """Half the body across its heading (along x at rest, m)."""
    return params.body_width / 2


def hop(params: ControllerParams) -> float:
    """Seconds from one robot to the next in the start waves."""
    return HOP_TICKS * params.tick


def arc_ticks(spacing: float, params: ControllerParams) -> int:
    """Ticks in a swap's half circle between slots `spacing` apart: as few as the turn rate and top speed allow."""
    least = max(math.pi / params.max_turn_rate, math.pi * spacing / 2 / params.max_speed)
    return math.ceil(least / params.tick - 1e-6)


def check_ticks(spacing: float, params: ControllerParams) -> tuple[int, int, int]:
    """Ticks into a swap at which a robot notes where its partner is, checks whether it has moved since (a
    quarter of the half circle later: a partner up to LATE_TICKS late has moved 0.77 x the radius by then), and
    gives up looking."""
    check = LATE_TICKS + math.ceil(arc_ticks(spacing, params) / 4)
    return LATE_TICKS, check, check + LATE_TICKS


def round_time(spacing: float, params: ControllerParams) -> float:
    """Seconds between swap instants on a line `spacing` apart: the half circle at the top of its TIMING_STEP,
    then squaring up."""
    timed = (math.floor(spacing / TIMING_STEP + 0.5) + 0.5) * TIMING_STEP
    return (arc_ticks(timed, params) + SQUARE_TICKS) * params.tick


def due_instant(t: float, decided: int, spacing: float, params: ControllerParams) -> int | None:
    """The swap instant a robot at time `t` decides at, if any: the latest instant at or before `t`, once, and
    only within LATE_TICKS of it. A tick that falls between instants (a coarse tick, a late or missed
    observation, a clock a little off) decides at the first observation after the instant."""
    period = round_time(spacing, params)
    slack = params.tick / 2  # a clock a little ahead or behind reads the instant's own tick
    instant = math.floor((t + slack) / period)
    if instant <= decided or t - instant * period > LATE_TICKS * params.tick + slack:
        return None
    return instant


def min_spacing(params: ControllerParams) -> float:
    """The closest slots whose two bodies can turn on the spot at once without touching."""
    return max(MIN_SPACING, 2 * math.hypot(half_length(params), half_width(params)) + CLEARANCE)


def supported(spacing: float, params: ControllerParams) -> bool:
    return min_spacing(params) - 1e-6 <= spacing <= MAX_SPACING + 1e-6  # 1e-6: the grid's x are k * spacing


def settle_start(index: int, n: int, params: ControllerParams) -> float:
    """When the robot in slot `index` has given both wave signs: two wave slots after the later of the two."""
    return (max(index, n - 1 - index) + SIGN_SLOTS) * hop(params)


def ready_at(index: int, n: int, params: ControllerParams) -> float:
    """When the robot in slot `index` surely rests square, ready to swap: both waves have passed it and its turn
    sign is undone."""
    return settle_start(index, n, params) + SETTLE


def line_problems(xs: Sequence[float], headings: Sequence[float], laser: bool, params: ControllerParams) -> list[str]:
    """Why a start line, with these parameters, cannot run the ladder (empty when it can): the scenario refuses
    it with these, so that a run does not start only for its robots to collide or stand still."""
    problems = [] if laser else ["controller ladder needs the laser (sensors.laser = true)"]
    ordered = sorted(xs)
    gaps = [b - a for a, b in itertools.pairwise(ordered)]
    low = min_spacing(params)
    if gaps and (max(gaps) - min(gaps) > EVEN or not supported(min(gaps), params) or not supported(max(gaps), params)):
        problems.append(
            f"controller ladder needs robots evenly spaced {low:.3g}-{MAX_SPACING:g} m apart along x (for a "
            f"{params.body_length:.3g} x {params.body_width:.3g} m body), got gaps {min(gaps):.3g}-{max(gaps):.3g} m"
        )
    if any(abs(wrap(heading - UP)) > TURNED for heading in headings):
        problems.append("controller ladder needs every robot facing +y (heading 90) at the start")
    if gaps and _timing_ambiguous(sum(gaps) / len(gaps), params):
        problems.append(
            f"controller ladder needs a spacing whose round is the same {TIMING_MARGIN} m either side (each robot "
            f"measures it), got {sum(gaps) / len(gaps):.3g} m: move the line a few cm"
        )
    problems.extend(_drive_problems(params))
    return problems


def _timing_ambiguous(spacing: float, params: ControllerParams) -> bool:
    return round_time(spacing - TIMING_MARGIN, params) != round_time(spacing + TIMING_MARGIN, params)


def turn_seen(params: ControllerParams) -> float:
    """How much closer (m) a neighbour's near face must come to count as the turn sign: TURN_SEEN, or less for a
    slow turn (the top corner of the near face moves about half a body length x the tick's turn)."""
    return min(TURN_SEEN, 0.6 * half_length(params) * params.max_turn_rate * params.tick)


def _drive_problems(params: ControllerParams) -> list[str]:
    """What of the tick, body and drive breaks the start waves' signs."""
    problems = []
    if params.max_speed * params.tick < SEEN_RISE:
        problems.append(
            f"controller ladder needs max_speed x tick >= {SEEN_RISE} m (a wave's lift seen within a tick), got "
            f"{params.max_speed:.3g} m/s x {params.tick:.3g} s"
        )
    if turn_seen(params) < MIN_TURN_SEEN:
        problems.append(
            f"controller ladder needs a turn sign seen within a tick: max_turn_rate x tick x body_length >= "
            f"{MIN_TURN_SEEN / 0.3:.3g} m rad, got {params.max_turn_rate * params.tick * params.body_length:.3g}"
        )
    if params.max_turn_rate * params.tick > MAX_TURN_SIGN:
        problems.append(
            f"controller ladder needs max_turn_rate x tick <= {MAX_TURN_SIGN:.3g} rad (a wave's turn sign stays "
            f"small), got {params.max_turn_rate:.3g} rad/s x {params.tick:.3g} s"
        )
    return problems
