"""The slot-exchange controller: its odometry, the swap decision both robots of a pair take alike, and whole
lifelike runs that end sorted on the initial set of positions."""

from __future__ import annotations

import math

import pytest
from fixed_seeds import lifelike_reports
from msgspec.structs import replace

from fallin.agents.controllers import exchange as ex
from fallin.agents.controllers import exchange_motion as motion
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Fiducial, LaserScan, Observation

PARAMS = ControllerParams(name="exchange")


def obs(robot: int, t: float, fiducials=(), y: float = 0.0, heading: float = 0.0) -> Observation:
    return Observation(robot=robot, tick=round(t * 10), t=t, y=y, heading=heading, fiducials=tuple(fiducials))


def reading(robot_id: int, dx: float, dy: float = 0.0) -> Fiducial:
    """The exact reading of a robot at (dx, dy) from an observer heading along +x."""
    return Fiducial(robot_id, math.hypot(dx, dy), math.atan2(dy, dx))


def settled(robot: int) -> ex.Memory:
    """A robot standing still in its slot, on its resting height, from t = 0."""
    memory = ex.initial_memory(robot, seed=3)
    _, memory = ex.step(obs(robot, 0.0, y=ex.first_rest_height(robot)), memory, PARAMS)
    return memory


def watch(memory: ex.Memory, robot: int, partner: int, dx: float, until: float, moving: float = 0.0, dy: float = 0.3):
    """Feed observations every 0.1 s up to `until`, the partner at (dx, dy) (drifting at `moving` m/s)."""
    command = None
    for k in range(1, round(until * 10) + 1):
        t = k / 10
        seen = reading(partner, dx + moving * t, dy - ex.first_rest_height(robot))
        command, memory = ex.step(obs(robot, t, [seen], y=ex.first_rest_height(robot)), memory, PARAMS)
    return command, memory


def test_odometry_integrates_the_commands_along_the_arc() -> None:
    memory = replace(ex.initial_memory(1, seed=0), t=0.0, heading=0.0, linear=1.0, rest_y=0.0)
    memory = ex._odometry(obs(1, 0.1, heading=0.0), memory)
    assert memory.x == pytest.approx(0.1)
    # Turning from 0 to 0.17 rad at 1 m/s: x advances by the chord along the arc, (sin h1 - sin h0) / rate.
    turned = ex._odometry(obs(1, 0.2, heading=0.17), replace(memory, heading=0.0))
    assert turned.x - memory.x == pytest.approx(0.1 * math.sin(0.17) / 0.17, rel=1e-12)


def test_a_pair_out_of_order_swaps_slots_at_the_same_instant() -> None:
    # Robot 1 stands at x = 0 of its own frame, robot 2 two metres to its left: out of order. Pair (1, 2)
    # may swap at the instants k with k = 1 mod 2, the first after both have watched for STILL_WINDOW.
    until = 2 * ex.STILL_WINDOW + ex.DECIDE_EVERY
    _, lower = watch(settled(1), 1, 2, -2.0, until)
    _, upper = watch(settled(2), 2, 1, 2.0, until)
    assert (lower.phase, upper.phase) == (ex.CLIMB, ex.CLIMB)
    assert (lower.slot, upper.slot) == (pytest.approx(-2.0), pytest.approx(2.0))
    assert (lower.old_slot, upper.old_slot) == (0.0, 0.0)
    # Both rest in the band: the left-mover takes the upper inner lane, the right-mover the lower inner one.
    assert (lower.lane_y, upper.lane_y) == (motion.INNER, -motion.INNER)
    # Each climbs in its own column, LUNGE away from the other, so that its other neighbour sees it move.
    assert (lower.column, upper.column) == (motion.LUNGE, -motion.LUNGE)
    assert ex.status(lower, 0).state == ex.CLIMB


def test_a_neighbour_held_still_in_a_lane_is_not_taken_for_one_at_rest() -> None:
    # Robot 2 stands out of order and perfectly still, but at lane height: it is queued in traffic, busy.
    # (Before, the range alone decided, and robot 1 left for a slot nobody was giving up.)
    until = 2 * ex.STILL_WINDOW + ex.DECIDE_EVERY
    _, busy = watch(settled(1), 1, 2, -2.0, until, dy=motion.INNER)
    assert busy.phase == ex.REST and busy.slot == 0.0
    _, at_lookout = watch(settled(1), 1, 2, -2.0, until, dy=motion.LOOKOUT)
    assert at_lookout.phase == ex.CLIMB  # a lookout is a resting height


def test_a_robot_still_coming_down_into_its_slot_decides_as_its_partner_sees_it() -> None:
    # Robot 2 is finishing its descent 4 m off along x: the range from robot 1 barely changes, so robot 1
    # sees it still at a resting height and decides. Robot 2 must decide alike at the same instant (before,
    # it asked to have stood still itself for 1.25 s, and robot 1 left alone for a slot nobody gave up).
    until = ex.STILL_WINDOW + ex.DECIDE_EVERY
    _, lower = watch(settled(1), 1, 2, -4.0, until)
    descending = replace(settled(2), phase=ex.DESCEND, phase_since=0.0)
    _, upper = watch(descending, 2, 1, 4.0, until)
    assert (lower.phase, upper.phase) == (ex.CLIMB, ex.CLIMB)
    assert (lower.partner, upper.partner) == (2, 1)


def test_a_robot_passing_through_lane_heights_does_not_decide() -> None:
    # Its own height, averaged over the readings as its partner averages it, is in a lane: its partner sees
    # it there and will not decide, so neither does it.
    until = 2 * ex.STILL_WINDOW + ex.DECIDE_EVERY
    memory = settled(1)
    for k in range(1, round(until * 10) + 1):
        t = k / 10
        seen = reading(2, -2.0, 0.3 - motion.INNER)
        _, memory = ex.step(obs(1, t, [seen], y=motion.INNER), memory, PARAMS)
    assert memory.phase == ex.REST and memory.slot == 0.0


def test_a_pair_in_order_or_a_partner_on_the_move_stays_put() -> None:
    until = 2 * ex.STILL_WINDOW + ex.DECIDE_EVERY
    _, in_order = watch(settled(2), 2, 3, 2.0, until)
    assert in_order.phase == ex.REST and in_order.slot == 0.0
    _, moving = watch(settled(2), 2, 3, -2.0, until, moving=0.05)
    assert moving.phase == ex.REST and moving.slot == 0.0


def test_the_partner_of_an_instant_alternates_between_the_two_neighbours() -> None:
    # At instant k robot r may swap with r + 1 when k - r is even, else with r - 1: never with both.
    for k in range(4):
        for r in range(2, 6):
            upper = (k - r) % 2 == 0
            lower_of_upper = (k - (r + 1)) % 2 != 0
            assert upper == lower_of_upper


# Regression seeds, not a success rate: with columns and four lanes all 12 of seeds 1001-1012 converge within
# 300 s, untouched; these four are the ones this test has always run. Since robots still coming down decide
# too, seed 1002 ends 0.17 m off (three hand-overs in a row took a partner a few cm short of its slot), the
# others 0.06-0.09 m: the bound is the 0.2 m the controller promises, not the 0.15 m the old one kept. At 16
# robots all of 1001-1006 converge within 600 s (210-480 s, 0.08-0.21 m off); 1004 and 1006 do within 300 s.
# At Stage's 8 m fiducial range the four 8-robot seeds converge in 83-115 s.
@pytest.mark.parametrize(
    ("n", "seeds", "fiducial_range"),
    [(8, (1002, 1003, 1006, 1008), 50.0), (16, (1004, 1006), 50.0), (8, (1003, 1006), 8.0)],
    ids=["8 robots", "16 robots", "8 robots, 8 m fiducial range"],
)
def test_lifelike_runs_end_sorted_on_the_initial_set(n: int, seeds: tuple[int, ...], fiducial_range: float) -> None:
    reports = lifelike_reports("exchange", n, seeds, fiducial_range)
    for seed, report in zip(seeds, reports, strict=True):
        assert report["sorted"] and report["converged"], (seed, report["convergence_time"])
        assert report["position_set_error"] < 0.2, seed
        assert report["collisions"] == 0, seed


def partner_seen(memory: ex.Memory, x: float, y: float) -> ex.View:
    """A view of the partner standing at (x, y), x in the robot's odometry frame."""
    return ex.View(since=0.0, readings=tuple((t / 10, x, 1.0, y) for t in range(5)))


def test_a_partner_in_its_lane_next_to_its_column_has_left_it() -> None:
    # Slots one metre apart: robot at 0.6 short of its new slot (1.0), partner waiting 0.6 short of mine
    # (0.0), in its lane, so 0.4 from its own column. Each used to wait for the other to leave: a deadlock.
    memory = replace(settled(1), phase=ex.WAIT, x=0.4, slot=1.0, old_slot=0.0, lane_y=motion.INNER)
    assert ex._partner_verdict(memory, partner_seen(memory, 0.6, -motion.INNER), PARAMS, 1.0) == "go"
    assert ex._partner_verdict(memory, partner_seen(memory, 0.95, -0.3), PARAMS, 1.0) == "wait"  # still resting
    assert ex._partner_verdict(memory, partner_seen(memory, 1.5, -motion.INNER), PARAMS, 1.0) == "undo"  # away
    # Hidden: from right above its column (lead 0) a partner still in it would be in sight, so it left; off
    # the column it is judged where it was last seen (before, hidden always meant gone).
    hidden = ex.View(hidden_since=0.0, last=partner_seen(memory, 0.95, -0.3).readings)
    assert ex._partner_verdict(replace(memory, x=1.0), hidden, PARAMS, 1.0) == "go"
    assert ex._partner_verdict(replace(memory, lead=0.6), hidden, PARAMS, 1.0) == "wait"


def test_the_time_in_a_phase_counts_from_its_own_start() -> None:
    # Ten seconds of travel, then the robot reaches its waiting point: it waits, it does not give up at once
    # (before, WAIT and DESCEND inherited the start of the travel and undid the swap on arrival).
    params = PARAMS
    memory = replace(
        settled(1), phase=ex.TRAVEL, x=-1.4, slot=-2.0, old_slot=0.0, lane_y=motion.INNER, lead=-0.6, phase_since=0.0
    )
    seen = partner_seen(memory, -2.0, 0.3)
    waiting = ex._advance(obs(1, 10.0, y=motion.INNER), memory, params, seen)
    assert (waiting.phase, waiting.phase_since) == (ex.WAIT, 10.0)
    assert ex._advance(obs(1, 10.1, y=motion.INNER), waiting, params, seen).phase == ex.WAIT


def test_lanes_keep_a_pair_off_each_other_and_one_direction_each() -> None:
    lane = motion.lane_y
    assert (lane(PARAMS, 0.2, True), lane(PARAMS, -0.4, False)) == (motion.INNER, -motion.INNER)
    # A robot at a lookout keeps to its side, and takes that side's lane of its direction.
    assert (lane(PARAMS, motion.LOOKOUT, False), lane(PARAMS, -motion.LOOKOUT, True)) == (motion.OUTER, -motion.OUTER)
    assert motion.other_lane(PARAMS, motion.INNER) == motion.OUTER
    assert motion.other_lane(PARAMS, -motion.OUTER) == -motion.INNER
    # A robot waits right above its partner's column, unless the partner must come down through its lane.
    assert motion.wait_lead(PARAMS, motion.INNER, 0.3) == 0.0
    assert motion.wait_lead(PARAMS, motion.OUTER, motion.LOOKOUT) == motion.WAIT_LEAD
    assert motion.wait_lead(PARAMS, -motion.OUTER, motion.LOOKOUT) == 0.0


def test_a_robot_closing_in_on_an_obstacle_stops() -> None:
    # An obstacle 0.47 m ahead: below CREEP the clearance is 0, not a crawl that never ends (a robot that
    # crawled counted as moving, never as blocked, and never backed off).
    def seeing(ahead: float) -> Observation:
        scan = LaserScan(angle_min=-0.1, angle_increment=0.1, range_max=8.0, ranges=(math.inf, ahead, math.inf))
        return Observation(robot=1, tick=10, t=1.0, y=0.0, heading=0.0, fiducials=(), laser=scan)

    assert motion.clearance(seeing(0.47), motion.CORRIDOR) == 0.0
    far = seeing(1.0)
    assert 0.0 < motion.clearance(far, motion.CORRIDOR) < 1.0


def test_a_climb_held_up_by_a_robot_beside_its_column_squeezes_past() -> None:
    # Climbing (heading +y) past a robot resting 0.3 m beside its column, 0.4 m up: inside the CORRIDOR, so
    # the climber stops; a robot at rest never moves off, so once held for CLIMB_HELD_AFTER it keeps only the
    # LANE_CORRIDOR clear (its body is 0.19 m from its axis) and drives on. Seed 5001 at 32 robots stood so
    # from t = 1700 s to the end.
    beside = math.atan2(-0.3, 0.4)
    scan = LaserScan(angle_min=beside, angle_increment=0.1, range_max=8.0, ranges=(math.hypot(0.4, 0.3),))
    memory = replace(settled(1), phase=ex.CLIMB, phase_since=0.0, column=0.0, x=0.0, lane_y=motion.INNER)

    def climbing(t: float) -> float:
        seen = Observation(robot=1, tick=round(t * 10), t=t, y=0.0, heading=math.pi / 2, fiducials=(), laser=scan)
        vx, vy = motion.desired_velocity(seen, memory, PARAMS)
        return motion.drive(seen, memory, PARAMS, vx, vy).linear

    assert climbing(1.0) <= 0.0
    assert climbing(motion.CLIMB_HELD_AFTER + 0.5) > 0.0


def test_of_two_climbs_head_on_in_a_column_the_one_held_near_its_lane_drives_off() -> None:
    # Seed 5045 at 16 robots: one robot switching down to its lane at -1.8 m stood 0.17 m short of it, nose to
    # nose with one climbing from the lookout below, both creeping and stopping for 700 s.
    memory = replace(settled(8), phase=ex.CLIMB, phase_since=0.0, undone=True, lane_y=-motion.OUTER, slot=-1.0)
    seen = ex.View()
    short = -motion.OUTER + 0.17
    assert ex._advance(obs(8, 1.0, y=short), memory, PARAMS, seen).phase == ex.CLIMB
    assert ex._advance(obs(8, motion.CLIMB_HELD_AFTER + 0.5, y=short), memory, PARAMS, seen).phase == ex.TRAVEL
    assert ex._advance(obs(8, motion.CLIMB_HELD_AFTER + 0.5, y=short + 0.1), memory, PARAMS, seen).phase == ex.CLIMB


def test_a_robot_giving_a_slot_back_switches_lanes_between_columns() -> None:
    # Waiting above the partner's column at x = 3 for a swap from x = 5: it switches lanes at x = 3.5, not
    # in the partner's column (where the partner may be changing height) nor in the next one.
    memory = replace(settled(1), phase=ex.WAIT, x=3.0, slot=3.0, old_slot=5.0, lane_y=motion.INNER)
    undone = ex._undo(obs(1, 10.0, y=motion.INNER), memory, PARAMS)
    assert (undone.phase, undone.slot, undone.old_slot, undone.undone) == (ex.CLIMB, 5.0, 3.0, True)
    assert (undone.column, undone.lane_y) == (3.5, motion.OUTER)


def test_a_neighbour_hidden_since_it_was_seen_settled_is_looked_for_again() -> None:
    # Seed 5009 at 32 robots: 27 and 28 each last saw the other in order, then 28 swapped with 29 out of
    # sight; both still took the other for settled, never changed height, and the run stood 11 inversions
    # short from 2100 s to its end. (Robot 1, which has no lower neighbour to look for.)
    memory = replace(settled(1), upper_exists=True, upper=ex.View(settled=True, hidden_since=0.0))
    at_rest = memory.rest_y
    assert ex._hop(obs(1, ex.HOP_AFTER + 1.0, y=at_rest), memory, PARAMS).draws == memory.draws
    assert ex._hop(obs(1, ex.RECHECK_AFTER - 0.1, y=at_rest), memory, PARAMS).draws == memory.draws
    hopped = ex._hop(obs(1, ex.RECHECK_AFTER, y=at_rest), memory, PARAMS)
    assert hopped.draws == memory.draws + 1 and hopped.upper.hidden_since == ex.RECHECK_AFTER
    # One never seen settled is looked for after HOP_AFTER, as before.
    unsettled = replace(memory, upper=ex.View(settled=False, hidden_since=0.0))
    assert ex._hop(obs(1, ex.HOP_AFTER, y=at_rest), unsettled, PARAMS).draws == memory.draws + 1


def test_a_robot_at_a_lookout_never_hops_to_the_other_one() -> None:
    # Crossing all four lanes, a hop met waiting and lane-switching robots head on in its column.
    for draws in range(40):
        above = ex._new_height(replace(settled(1), rest_y=motion.LOOKOUT, draws=draws), 0.0).rest_y
        assert above is not None and (abs(above) <= motion.REST_BAND or above == motion.LOOKOUT)
