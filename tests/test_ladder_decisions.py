"""The ladder's decisions one by one, as pure functions: its timetable from the parameters, deciding at the first
observation of an instant, waiting for a partner not seen, steering a swap onto its slot, correcting x by the
neighbours' gaps, and refusing at load what it cannot run."""

from __future__ import annotations

import math

import pytest
from msgspec.structs import replace

from fallin.agents.controllers import ladder
from fallin.agents.controllers import ladder_motion as motion
from fallin.agents.controllers import ladder_plan as plan
from fallin.agents.controllers import ladder_sight as sight
from fallin.agents.params import ControllerParams
from fallin.agents.wire import MAX_LABEL, MAX_ROBOTS, Fiducial, LaserScan, Observation, Status, decode, encode
from fallin.world import scenario as sc

PIONEER = ControllerParams(name="ladder")
SLOW_TURN = ControllerParams(name="ladder", max_turn_rate=1.0)
COARSE = ControllerParams(name="ladder", tick=0.2)


def _random(n: int = 4, **sections: dict) -> sc.Scenario:
    return sc.from_dict({"name": "random", "random": {"count": n}, **sections}, robots=n, controller="ladder")


def test_the_pioneer_timetable_is_the_one_the_ladder_was_measured_with() -> None:
    assert plan.hop(PIONEER) == pytest.approx(0.2) and plan.round_time(1.0, PIONEER) == pytest.approx(2.1)
    assert plan.min_spacing(PIONEER) == plan.MIN_SPACING == 0.6
    # A coarser tick or a slower turn stretches the round: the half circle (pi / turn rate) in whole ticks, then
    # two ticks to square up.
    assert plan.round_time(1.0, COARSE) == pytest.approx((math.ceil(math.pi / 1.7 / 0.2) + 2) * 0.2)
    assert plan.hop(COARSE) == pytest.approx(0.4)
    assert plan.round_time(1.0, SLOW_TURN) == pytest.approx((math.ceil(math.pi / 0.1) + 2) * 0.1)
    # A larger body needs wider slots: two neighbours turning on the spot at once sweep their half diagonals.
    big = ControllerParams(name="ladder", body_length=0.6, body_width=0.5)
    assert plan.min_spacing(big) == pytest.approx(2 * math.hypot(0.3, 0.25) + plan.CLEARANCE)
    assert plan.supported(1.0, big) and not plan.supported(0.7, big)


def test_the_scenario_tells_the_controller_its_tick_body_and_drive_bounds() -> None:
    told = _random(world={"tick": 0.2}, body={"length": 0.6, "width": 0.5, "max_turn_rate": 1.0}).profile.controller
    assert (told.tick, told.body_length, told.body_width, told.max_turn_rate) == (0.2, 0.6, 0.5, 1.0)
    # The controller's own bound stays where it is the lower one.
    assert _random(controller={"max_speed": 0.9}).profile.controller.max_speed == 0.9
    with pytest.raises(sc.ScenarioError, match=r"controller\.tick is not a setting of its own: world\.tick sets it"):
        _random(controller={"tick": 0.2})


@pytest.mark.parametrize(
    ("sections", "refusal"),
    [
        ({"world": {"tick": 0.5}}, r"max_turn_rate x tick <= 0\.785 rad"),
        ({"body": {"max_turn_rate": 0.2}}, r"needs a turn sign seen within a tick"),
        ({"body": {"max_speed": 0.5}}, r"needs max_speed x tick >= 0\.08 m"),
        ({"body": {"length": 0.8, "width": 0.7}}, r"evenly spaced 1.07-3 m apart along x \(for a 0.8 x 0.7 m body\)"),
    ],
    ids=["tick too coarse", "turn too slow", "drive too slow", "body too large"],
)
def test_what_the_ladder_cannot_run_is_refused_at_load_with_the_reason(sections: dict, refusal: str) -> None:
    with pytest.raises(sc.ScenarioError, match=refusal):
        _random(**sections)


def test_a_decision_falls_on_the_first_observation_of_an_instant_once() -> None:
    period = plan.round_time(1.0, PIONEER)
    assert plan.due_instant(7 * period, 6, 1.0, PIONEER) == 7
    # A tick between instants, a late or a missed observation: the next one decides, within LATE_TICKS.
    assert plan.due_instant(7 * period + 0.1, 6, 1.0, PIONEER) == 7
    assert plan.due_instant(7 * period + plan.LATE_TICKS * 0.1, 6, 1.0, PIONEER) == 7
    assert plan.due_instant(7 * period + (plan.LATE_TICKS + 1) * 0.1, 6, 1.0, PIONEER) is None
    assert plan.due_instant(7 * period + 0.1, 7, 1.0, PIONEER) is None  # decided already
    # A clock a little behind still reads the instant's own tick; one a tick behind is a tick early: not yet.
    assert plan.due_instant(7 * period - 0.0005, 6, 1.0, PIONEER) == 7
    assert plan.due_instant(7 * period - 0.1, 6, 1.0, PIONEER) is None
    # A 0.2 s tick never lands on the odd instants of a 2.1 s round; it now decides one tick after them.
    assert plan.due_instant(2.2, 0, 1.0, ControllerParams(name="ladder", tick=0.2)) is None  # round 2.4 s
    assert plan.due_instant(4.8, 1, 1.0, COARSE) == 2


def _resting(index: int = 0, **fields: object) -> ladder.Memory:
    base = ladder.Memory(robot=3, t=0.0, dt=0.1, spacing=1.0, index=index, from_right=1 - index, n=2)
    return replace(base, **{"phase": ladder.REST, **fields})


def test_a_partner_not_seen_is_waited_for_then_passed_over_until_the_next_instant() -> None:
    period = plan.round_time(1.0, PIONEER)
    first = math.ceil(plan.ready_at(0, 2, PIONEER) / period / 2) * 2  # an even instant: slot 0 pairs right
    scan = LaserScan(angle_min=-math.pi / 2, angle_increment=math.pi / 179, range_max=8.0, ranges=(math.inf,) * 180)
    obs = Observation(robot=3, tick=1, t=first * period, y=0.7, heading=math.pi / 2, laser=scan)
    waiting = ladder._decide(obs, _resting(), PIONEER)
    assert (waiting.phase, waiting.doubts, waiting.decided) == (ladder.REST, 0, -1)  # looked for at the next tick
    passed = ladder._decide(replace(obs, t=first * period + 2 * PIONEER.tick), waiting, PIONEER)
    assert (passed.phase, passed.doubts, passed.decided) == (ladder.REST, 1, first)
    assert ladder.status(passed, 0).state == "rest"  # not stopped for good
    later = ladder._decide(replace(obs, t=(first + 2) * period), replace(passed, right_id=1), PIONEER)
    assert (later.phase, later.side, later.index) == (ladder.SWAP, 1, 1)


def _drive(memory: ladder.Memory, y: float, linear_scale: float, turn_scale: float) -> tuple[float, float, int]:
    """A unicycle driving the swap's commands with its drive's scale errors: where it ends, and in how many ticks.
    The robot's x estimate is its own command's odometry (the errors are what it cannot know)."""
    x, heading, dt = memory.x, memory.facing * math.pi / 2, PIONEER.tick
    true_x = x
    for tick in range(100):
        obs = Observation(robot=3, tick=tick, t=tick * dt, y=y, heading=ladder.wrap(heading))
        arc = motion.swap_command(obs, replace(memory, x=x, phase_ticks=tick), PIONEER)
        if arc is None:
            return true_x, y, tick
        linear, angular = arc
        step_heading = heading + angular * turn_scale * dt
        dx = ladder.odometry_dx(heading, step_heading, linear, 0.0, dt)
        x += dx  # what the robot believes: its command, along its measured heading
        true_x += dx * linear_scale
        y += ladder.odometry_dx(heading - math.pi / 2, step_heading - math.pi / 2, linear * linear_scale, 0.0, dt)
        heading = step_heading
    raise AssertionError("the swap never ended")


@pytest.mark.parametrize("turn_scale", [0.95, 1.0, 1.05])
def test_a_swap_ends_square_on_its_slot_whatever_its_turn_rate(turn_scale: float) -> None:
    memory = _resting(side=1, slot=1.0, target_y=0.7, phase=ladder.SWAP)
    x, y, ticks = _drive(memory, 0.7, 1.0, turn_scale)
    # On the new slot's x; off in y by what the pursuit's last, planned stretch turns wrong (the level phase
    # after it drives out a y error, which the robot measures).
    assert abs(x - 1.0) < 0.015 and abs(y - 0.7) < 0.06, (x, y)
    planned = plan.arc_ticks(1.0, PIONEER)
    assert abs(ticks - planned / turn_scale) <= 1.5  # ends on its measured heading, not a count of ticks


def test_a_swap_started_off_its_slot_is_steered_back_onto_it() -> None:
    # The robot believes itself 5 cm left of its slot at the start: the pursuit ends it on the new slot.
    memory = _resting(side=1, slot=1.0, target_y=0.7, x=-0.05, phase=ladder.SWAP)
    x, _, _ = _drive(memory, 0.7, 1.0, 1.0)
    assert abs(x - 1.0) < 0.015, x


def test_the_neighbours_gaps_correct_the_x_estimate_half_way() -> None:
    half = plan.half_width(PIONEER)
    memory = _resting(index=1, slot=0.0, x=0.0)
    memory = replace(memory, n=3)
    # The right neighbour's near face is 0.1 m nearer than its slot's: the robot is 0.1 m right of where it thinks.
    right_near = [(0.9 - half, 0.05), (0.9 - half, 0.15)]
    assert ladder.relocated(right_near, memory, PIONEER) == pytest.approx(0.05)
    # The left neighbour's face is 0.1 m further than its slot's too: both put the robot 0.1 m right.
    both = [*right_near, (-1.1 + half, 0.05)]
    assert ladder.relocated(both, memory, PIONEER) == pytest.approx(0.1)
    # A face that would put the robot further off than RELOCATE_WITHIN is not a neighbour at rest.
    assert ladder.relocated([(0.5 - half, 0.05)], memory, PIONEER) == 0.0
    # The left end has no left neighbour to go by: hits there (the next column's, seen far) do not count.
    end = replace(memory, index=0, from_right=2)
    assert ladder.relocated([(-0.9 + half, 0.05)], end, PIONEER) == 0.0


def test_a_drifted_neighbour_is_still_found_in_its_column() -> None:
    half = plan.half_width(PIONEER)
    hits = [(0.7 - half, 0.1), (2.0 - half, 0.3), (-0.2, 0.5)]  # the neighbour 0.3 m closer; the next column
    heights, ahead = sight.column(hits, 1, 1.0, PIONEER)
    assert heights == [0.1] and ahead == [pytest.approx(0.7 - half)]


def test_a_stopped_robot_reports_its_problem_in_a_status_the_wire_carries() -> None:
    problems = [
        "uneven line: 0.60 m to the left, 1.00 m to the right",
        "spacing 0.45 m unsupported",
        "not facing +y at the start",
        f"rank {MAX_ROBOTS} in a team of {MAX_ROBOTS - 1}",
        "no laser",
    ]
    for problem in problems:
        memory = replace(ladder.initial_memory(3, 1), problem=problem)
        status = ladder.status(memory, 7)
        assert decode(encode(status), Status) == status
        assert status.state == problem.partition(":")[0] and len(status.state) <= MAX_LABEL


def _swapping(partner_at: tuple[float, float]) -> tuple[ladder.Memory, Observation]:
    """Robot 3 two ticks into a swap to the right (slot 0 to 1, spacing 1 m) with robot 1, whose fiducial is at
    `partner_at` (world x, y) while the robot is still at (0, 0.7) facing up."""
    memory = replace(_resting(), phase=ladder.SWAP, side=1, slot=1.0, index=1, partner=1, target_y=0.7)
    dx, dy = partner_at[0], partner_at[1] - 0.7
    seen = Fiducial(id=1, range=math.hypot(dx, dy), bearing=math.atan2(dy, dx) - math.pi / 2)
    return memory, Observation(robot=3, tick=2, t=0.2, y=0.7, heading=math.pi / 2, fiducials=(seen,))


def test_a_swap_turns_back_when_its_partner_does_not_move() -> None:
    first, check, last = plan.check_ticks(1.0, PIONEER)
    assert first < check < last
    memory, obs = _swapping((1.0, 0.7))
    noted = ladder._checked(obs, replace(memory, phase_ticks=first), PIONEER)
    assert noted.partner_at == pytest.approx((1.0, 0.7)) and noted.phase == ladder.SWAP
    early = ladder._checked(obs, replace(noted, phase_ticks=check - 1), PIONEER)
    assert early.phase == ladder.SWAP  # not judged before the check tick
    back = ladder._checked(obs, replace(noted, phase_ticks=check), PIONEER)
    assert (back.phase, back.slot, back.index, back.aborts) == (ladder.LEVEL, 0.0, 0, 1)
    _, moved = _swapping((0.85, 0.4))  # the partner underneath, on its way left
    going = ladder._checked(moved, replace(noted, phase_ticks=check), PIONEER)
    assert (going.phase, going.partner_moved, going.aborts) == (ladder.SWAP, True, 0)
    unseen = ladder._checked(replace(obs, fiducials=()), replace(noted, phase_ticks=check), PIONEER)
    assert unseen.phase == ladder.SWAP  # not seen: looked for until the last check tick
    blind = ladder._checked(replace(obs, fiducials=()), replace(memory, phase_ticks=last), PIONEER)
    assert (blind.phase, blind.aborts) == (ladder.LEVEL, 1)  # never seen since the decision: not swapped blind


def test_the_round_is_timed_for_the_line_s_own_spacing() -> None:
    # Up to 1.41 m the half circle is bound by the turn rate (2.1 s rounds); beyond, by the top speed.
    assert plan.round_time(0.6, PIONEER) == plan.round_time(1.4, PIONEER) == pytest.approx(2.1)
    assert plan.round_time(2.0, PIONEER) == pytest.approx(2.9) and plan.round_time(3.0, PIONEER) == pytest.approx(4.2)
    # Each robot rounds its measured spacing to 0.1 m: 1.99 and 2.03 keep the same instants.
    assert plan.round_time(1.99, PIONEER) == plan.round_time(2.03, PIONEER)


def test_a_spacing_at_a_timing_step_is_refused_and_one_beside_it_loads() -> None:
    # 1.95 m rounds to 1.9 or 2.0 as a laser reads it a cm short or long: 2.8 s rounds or 2.9 s.
    with pytest.raises(sc.ScenarioError, match=r"whose round is the same 0.03 m either side"):
        _random(4, random={"count": 4, "spacing": 1.95})
    assert _random(4, random={"count": 4, "spacing": 2.0}).profile.controller.name == "ladder"
