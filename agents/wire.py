"""The wire contract: the messages a robot receives and sends.

Everything a robot is allowed to know arrives in an `Observation`: its own y and heading (it is localised
in y and orientation only), the fiducials it can see, its laser scan and the time. It never learns its own
x nor anybody's position. It answers with a `Command` in its body frame, and reports a `Status`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

WIRE_VERSION = 1


@dataclass(frozen=True)
class Fiducial:
    """One fiducial reading: which robot, how far (m) and at what bearing from the heading (rad, left +)."""

    id: int
    range: float
    bearing: float


@dataclass(frozen=True)
class LaserScan:
    """A planar scan, named as ROS's sensor_msgs/LaserScan: ranges[i] is at angle_min + i * angle_increment
    from the heading; a beam that hit nothing within range_max reads math.inf."""

    angle_min: float
    angle_increment: float
    range_max: float
    ranges: tuple[float, ...]

    def angle(self, index: int) -> float:
        return self.angle_min + index * self.angle_increment


@dataclass(frozen=True)
class Observation:
    """What robot `robot` senses at tick `tick` (time `t`, s)."""

    robot: int
    tick: int
    t: float
    y: float
    heading: float
    fiducials: tuple[Fiducial, ...] = ()
    laser: LaserScan | None = None

    def fiducial(self, robot_id: int) -> Fiducial | None:
        for reading in self.fiducials:
            if reading.id == robot_id:
                return reading
        return None


@dataclass(frozen=True)
class Command:
    """A velocity command in the robot's body frame, like a ROS Twist: `linear` forward (m/s), `lateral`
    to the left (m/s, holonomic drive only), `angular` counter-clockwise (rad/s), for tick `tick`."""

    robot: int
    tick: int
    linear: float = 0.0
    lateral: float = 0.0
    angular: float = 0.0

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.linear, self.lateral, self.angular))


@dataclass(frozen=True)
class Status:
    """The robot's own account of itself: its role in the ordering and its controller state."""

    robot: int
    tick: int
    role: str
    state: str
    seen: tuple[int, ...] = field(default=())


@dataclass(frozen=True)
class RobotTruth:
    """Ground truth of one robot's body: pose, world-frame velocity, and whether it is driven by a live
    controller (an inactive robot is held still where it is)."""

    id: int
    x: float
    y: float
    heading: float
    vx: float
    vy: float
    omega: float
    active: bool = True

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True)
class WorldState:
    """Ground truth after tick `tick` (time `t`); `collisions` counts contacts begun since the start."""

    tick: int
    t: float
    robots: tuple[RobotTruth, ...]
    collisions: int = 0
