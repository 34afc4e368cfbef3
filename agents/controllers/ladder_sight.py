"""What the ladder reads from its laser (the points it hits, and those on the body one column over) and from its
fiducial finder (which robot rests in each column beside its own, and how far its own height and heading are off
the line its neighbours rest on). Pure functions of one observation and the line's
spacing (`agents/controllers/ladder.py` keeps what they find in its memory).

The finder's bearing is relative to the robot's heading, as the laser's is; positions below are (dx, dy) from
the robot in world axes, by the heading the robot observes.
"""

from __future__ import annotations

import math

from fallin.agents.controllers import ladder_plan as plan
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Observation

ID_WINDOW = 0.3  # of a spacing: a fiducial this close along x to a neighbouring column's resting place, and
# within ID_HEIGHT of the robot's height, is that column's robot (a robot passing by in a swap is further off)
ID_HEIGHT = 0.5  # m: two robots' dead-reckoned heights drift apart by a few cm a swap
LEVEL_COLUMNS = 2  # columns either side whose resting robots' fiducials give the line's height and direction
LEVEL_BAND = ID_HEIGHT  # m: a fiducial further than this from the robot's height is a robot in a swap
LEVEL_GAIN = (0.7, 0.3)  # of the measured height and heading offsets taken out at each instant: the slope of
# a fit over a few columns is the noisier, with the finder's bearing noise
LEVEL_STEP = (0.15, 0.05)  # m and rad: the most one instant moves the y and heading biases, so that a fit
# thrown by a robot still moving cannot throw the robot

NEXT_COLUMN = 1.5  # spacings: a laser hit nearer than this along x, beyond the robot's own body, is on the
# neighbour's body (the column after it starts at 2 spacings less half a body), however far the two have drifted


def hits(obs: Observation) -> list[tuple[float, float]]:
    """Every laser return as a point (dx, dy) from the robot, in world axes. (Plain Python: a robot process
    imports no numpy, and the ladder reads its laser only at the start and at its swap instants.)"""
    scan = obs.laser
    assert scan is not None
    start, step = obs.heading + scan.angle_min, scan.angle_increment
    return [
        (r * math.cos(start + i * step), r * math.sin(start + i * step))
        for i, r in enumerate(scan.ranges)
        if r <= scan.range_max  # inf (no return) is not
    ]


def column(
    hits: list[tuple[float, float]], side: int, spacing: float, params: ControllerParams
) -> tuple[list[float], list[float]]:
    """Of the laser `hits`, those on the body in the column `side` (-1 left, +1 right) of the robot's: their
    heights (dy) and their distances along x. The column is found where the laser sees it, not where the slot
    should be: two neighbours that have drifted together or apart are still each other's neighbours."""
    near, far = plan.half_width(params), NEXT_COLUMN * spacing
    mine = [(dy, side * dx) for dx, dy in hits if near < side * dx < far]
    return [dy for dy, _ in mine], [ahead for _, ahead in mine]


def _seen(obs: Observation) -> list[tuple[int, float, float]]:
    """Every fiducial as (id, dx, dy)."""
    return [
        (f.id, f.range * math.cos(obs.heading + f.bearing), f.range * math.sin(obs.heading + f.bearing))
        for f in obs.fiducials
    ]


def beside(obs: Observation, spacing: float) -> tuple[int | None, int | None]:
    """The ids of the robots resting in the columns left and right of the robot's (None where none is seen):
    within ID_WINDOW of a spacing along x of the column, and ID_HEIGHT of the robot's height."""
    found: dict[int, int] = {}
    for robot, dx, dy in _seen(obs):
        for side in (-1, 1):
            if abs(dx - side * spacing) < ID_WINDOW * spacing and abs(dy) < ID_HEIGHT:
                found[side] = robot
    return found.get(-1), found.get(1)


def offsets(obs: Observation, spacing: float) -> tuple[float, float] | None:
    """(height, heading) offsets of the robot from the line the robots within LEVEL_COLUMNS columns rest on: a
    straight line fitted to their heights against x has the robot's height error (how far the line is above it)
    as its offset and its heading error as its slope (a heading off by e turns every bearing by e). None when no
    resting robot is seen; the slope is 0 when they stand in one column only."""
    points = []
    for _, dx, dy in _seen(obs):
        column = round(dx / spacing)
        resting = abs(dx - column * spacing) < ID_WINDOW * spacing and abs(dy) < LEVEL_BAND
        if 0 < abs(column) <= LEVEL_COLUMNS and resting:
            points.append((dx, dy))
    if not points:
        return None
    count = len(points)
    sx, sy = sum(dx for dx, _ in points), sum(dy for _, dy in points)
    sxx, sxy = sum(dx * dx for dx, _ in points), sum(dx * dy for dx, dy in points)
    det = count * sxx - sx * sx
    if len({round(dx / spacing) for dx, _ in points}) < 2 or det <= 1e-9:
        return sy / count, 0.0
    return (sxx * sy - sx * sxy) / det, math.atan((count * sxy - sx * sy) / det)


def position_of(obs: Observation, robot: int | None) -> tuple[float, float] | None:
    """Where (dx, dy) from the robot the fiducial of `robot` is, or None when it is not seen."""
    return next(((dx, dy) for seen, dx, dy in _seen(obs) if seen == robot), None)
