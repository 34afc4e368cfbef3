"""The messages a robot receives and sends, as frozen msgspec Structs whose annotations are the contract.

Everything a robot is allowed to know arrives in an `Observation`: its own y and heading (it is localised
in y and orientation only), the fiducials it can see, its laser scan, its wheel odometry and the time. It never
learns its own x nor anybody's position. It answers with a `Command` in its body frame, and reports a `Status`.

Each top-level message is tagged with its wire type name (the "type" field). Construction does not validate
(a message is checked when it is encoded); the `Meta` bounds below are what `encode` and `decode` enforce.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta, Struct

from fallin.agents.params import ControllerParams
from fallin.agents.wire.contract import (
    EVENT_KINDS,
    FLOAT_MAX,
    INT64_MAX,
    MAX_ANGLE,
    MAX_LABEL,
    MAX_LASER_SAMPLES,
    MAX_ROBOTS,
    MAX_SPEED,
    MAX_TURN,
    RUN_PATTERN,
    UINT64_MAX,
    WireError,
    kind,
    show,
)
from fallin.agents.wire.params import PARAMS_SCHEMA, params_from_dict

RobotId = Annotated[int, Meta(ge=1, le=MAX_ROBOTS)]
Tick = Annotated[int, Meta(ge=0, le=INT64_MAX)]
Count = Annotated[int, Meta(ge=0, le=INT64_MAX)]
Finite = Annotated[float, Meta(ge=-FLOAT_MAX, le=FLOAT_MAX)]
Time = Annotated[float, Meta(ge=0.0, le=FLOAT_MAX)]
Distance = Annotated[float, Meta(ge=0.0, le=FLOAT_MAX)]
Angle = Annotated[float, Meta(ge=-MAX_ANGLE, le=MAX_ANGLE)]
Speed = Annotated[float, Meta(ge=-MAX_SPEED, le=MAX_SPEED)]
Turn = Annotated[float, Meta(ge=-MAX_TURN, le=MAX_TURN)]
Label = Annotated[str, Meta(max_length=MAX_LABEL)]
Beam = Annotated[float, Meta(ge=0.0)] | None
"""One laser range; a beam with no return is math.inf in Python and null on the wire."""
Detail = Annotated[dict[str, Any], Meta(extra_json_schema={"type": "object"})]
Seed = Annotated[int, Meta(ge=0, extra_json_schema={"maximum": UINT64_MAX})]
"""msgspec bounds ints within int64 only; `explain.FIELD_CHECKS` checks the top of the uint64 range."""
Params = Annotated[dict[str, Any], Meta(extra_json_schema=PARAMS_SCHEMA)]

_INF = math.inf
_OPTIONS: dict[str, Any] = {"frozen": True, "forbid_unknown_fields": True, "gc": False}
"""gc=False: a message holds no reference cycles, and the collector need not track the thousands decoded per
tick."""


class Fiducial(Struct, **_OPTIONS):
    """One fiducial reading: which robot, how far (m) and at what bearing from the heading (rad, left +)."""

    id: RobotId
    range: Distance
    bearing: Angle


class LaserScan(Struct, **_OPTIONS):
    """A planar scan, named as ROS's sensor_msgs/LaserScan: ranges[i] is at angle_min + i * angle_increment
    from the heading; a beam that hit nothing within range_max reads math.inf."""

    angle_min: Angle
    angle_increment: Angle
    range_max: Distance
    ranges: Annotated[tuple[Beam, ...], Meta(max_length=MAX_LASER_SAMPLES)]

    def __post_init__(self) -> None:
        if None in self.ranges:  # null on the wire: no return
            msgspec.structs.force_setattr(self, "ranges", tuple([_INF if r is None else r for r in self.ranges]))

    def angle(self, index: int) -> float:
        return self.angle_min + index * self.angle_increment


class Odometry(Struct, **_OPTIONS):
    """What the robot's wheel encoders report, dead-reckoned: its pose in its odometry frame, which is the world
    frame moved along x so that the robot starts at x = 0 (m, m, rad; the heading is not wrapped, so a turn of
    more than a half circle keeps counting). It drifts from the truth as the robot moves (docs/field.md)."""

    x: Finite
    y: Finite
    heading: Finite


class Observation(Struct, tag="obs", **_OPTIONS):
    """What robot `robot` senses at tick `tick` (time `t`, s, as the robot's own clock reads it). `odometry` is
    null when the profile gives the robot no encoders (the ideal profile)."""

    robot: RobotId
    tick: Tick
    t: Time
    y: Finite
    heading: Angle
    fiducials: Annotated[tuple[Fiducial, ...], Meta(max_length=MAX_ROBOTS)] = ()
    laser: LaserScan | None = None
    odometry: Odometry | None = None

    def fiducial(self, robot_id: int) -> Fiducial | None:
        for reading in self.fiducials:
            if reading.id == robot_id:
                return reading
        return None


class Command(Struct, tag="cmd", **_OPTIONS):
    """A velocity command in the robot's body frame, like a ROS Twist: `linear` forward (m/s), `lateral`
    to the left (m/s, holonomic drive only), `angular` counter-clockwise (rad/s), for tick `tick`."""

    robot: RobotId
    tick: Tick
    linear: Speed = 0.0
    lateral: Speed = 0.0
    angular: Turn = 0.0

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.linear, self.lateral, self.angular))


class Status(Struct, tag="status", **_OPTIONS):
    """The robot's own account of itself: its role in the ordering and its controller state."""

    robot: RobotId
    tick: Tick
    role: Label
    state: Label
    seen: Annotated[tuple[RobotId, ...], Meta(max_length=MAX_ROBOTS)] = ()


class RobotTruth(Struct, **_OPTIONS):
    """Ground truth of one robot's body: pose, world-frame velocity, and whether it is driven by a live
    controller (an inactive robot is held still where it is)."""

    id: RobotId
    x: Finite
    y: Finite
    heading: Angle
    vx: Finite
    vy: Finite
    omega: Finite
    active: bool = True

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)


class WorldState(Struct, tag="world_state", **_OPTIONS):
    """Ground truth after tick `tick` (time `t`); `collisions` counts contacts begun since the start."""

    tick: Tick
    t: Time
    robots: Annotated[tuple[RobotTruth, ...], Meta(max_length=MAX_ROBOTS)]
    collisions: Count = 0


class Event(Struct, tag="event", **_OPTIONS):
    """Something that happened to the run at tick `tick` (time `t`): one of EVENT_KINDS, about robot `robot`
    when it concerns one. `detail` is free-form JSON (a "finished" event carries the run summary); its arrays
    decode as lists."""

    kind: Literal[EVENT_KINDS]  # type: ignore[valid-type]
    tick: Tick
    t: Time
    robot: RobotId | None = None
    detail: Detail = msgspec.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise WireError(f"event kind must be one of {', '.join(EVENT_KINDS)}; got {show(self.kind)}")
        if not isinstance(self.detail, dict):
            raise WireError(f"event detail must be a dict, got {kind(self.detail)}")


class ClaimRequest(Struct, tag="claim_request", **_OPTIONS):
    """A robot asks the world for an id: `robot`, or any free one when None."""

    robot: RobotId | None = None


class ClaimReply(Struct, tag="claim_reply", **_OPTIONS):
    """The world grants robot id `robot` in run `run`, with the run's seed and the controller parameters
    (`params`, as made by `params_to_dict`)."""

    robot: RobotId
    run: Annotated[str, Meta(max_length=64, pattern=f"^{RUN_PATTERN}$")]
    seed: Seed
    params: Params

    def controller_params(self) -> ControllerParams:
        """The controller parameters carried by this reply."""
        return params_from_dict(self.params)


MESSAGE_TYPES: dict[str, type] = {
    cls.__struct_config__.tag: cls  # type: ignore[attr-defined]
    for cls in (Observation, Command, Status, WorldState, Event, ClaimRequest, ClaimReply)
}
"""Type name -> message class, for every top-level message."""
