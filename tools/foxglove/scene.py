"""The Foxglove scene of a run, built from Foxglove's own schema classes (`foxglove.messages` of foxglove-sdk), for
the recorder's scene channel and for the live view (`fallin view`) alike.

A `foxglove.SceneUpdate` in frame "world" (x along the line, y up from it, metres):

* `robot/<id>`: the body, a box of the scenario's footprint (`Layout.length` x `Layout.width`, ROBOT_HEIGHT
  tall) at the world state's pose, blue when driven and grey when held still, with its id as a text label.
  Metadata: `tick` and `active`. With the robot's latest observation also: its fiducial lines of sight (green, to
  where it sees each fiducial) and its laser returns (a red line from its centre to every hit).
* `start_line`: the line y = y0 the robots start on and sort back onto, across the robots' x range.

The footprint and y0 come from the run's "started" event (`layout_from_event`; the world and `fallin sim
--record` put `fallin.world.scenario.drawing(scenario)` in its detail), so a live run and a replay of its recording show
the same boxes. Before a started event has been seen (a viewer that joined a run already going), the default
Pioneer footprint is drawn.

The messages encode as protobuf (`SceneUpdate.encode()`), with the schema the SDK gives (`SCENE_SCHEMA`: name
"foxglove.SceneUpdate", encoding "protobuf", a FileDescriptorSet), which Foxglove reads from MCAP and from its
WebSocket protocol alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from foxglove.messages import (
    Color,
    CubePrimitive,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from fallin.agents import wire
from fallin.agents.wire import Event, Keys, Observation, RobotTruth, WireError, WorldState
from fallin.world.scenario import BodyParams

SCENE_SCHEMA = SceneUpdate.get_schema()
"""The SDK's schema of foxglove.SceneUpdate (encoding "protobuf", data a FileDescriptorSet)."""
SCENE_ENCODING = "protobuf"
FRAME = "world"
ROBOT_HEIGHT = 0.25
"""Height of a robot's box (m): the world is planar, this is only for the picture."""
START_LINE = "start_line"
"""The entity id of the start line; a robot's is `entity_id(robot)`."""
START_LINE_MARGIN = 1.0
"""How far (m) the start line reaches past the outermost robots."""

_DRIVEN = Color(r=0.16, g=0.47, b=0.85, a=1.0)
_HELD = Color(r=0.55, g=0.55, b=0.55, a=1.0)
_LABEL = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_SIGHT = Color(r=0.2, g=0.8, b=0.3, a=0.9)
_LASER = Color(r=0.9, g=0.25, b=0.2, a=0.35)
_LINE = Color(r=0.9, g=0.8, b=0.2, a=1.0)


def entity_id(robot: int) -> str:
    return f"robot/{robot}"


def scene_topic(run: str) -> str:
    """The topic of a run's scene, in a recording and in the live view alike."""
    return Keys(run).scene


@dataclass(frozen=True)
class Layout:
    """What the scene needs besides the world state: the body footprint (m) and the start line's y (m).
    `known`: it came from the run's started event (else these are the defaults)."""

    length: float = BodyParams().length
    width: float = BodyParams().width
    y0: float = 0.0
    known: bool = False


def layout_from_event(event: Event) -> Layout | None:
    """The layout in a "started" event's detail (see `fallin.world.scenario.drawing`); None for another event, or one
    whose detail does not carry a usable footprint (an older world)."""
    if event.kind != "started":
        return None
    body = event.detail.get("body")
    y0 = event.detail.get("y0", 0.0)
    try:
        length, width = float(body["length"]), float(body["width"])
        y0 = float(y0)
    except (TypeError, KeyError, ValueError):
        return None
    if not all(math.isfinite(v) for v in (length, width, y0)) or length <= 0 or width <= 0:
        return None
    return Layout(length=length, width=width, y0=y0, known=True)


def _stamp(ns: int) -> Timestamp:
    ns = max(int(ns), 0)
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(x: float, y: float, z: float, heading: float = 0.0) -> Pose:
    half = heading / 2.0
    return Pose(
        position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))
    )


def _list(points: list[Point3], color: Color, thickness: float) -> LinePrimitive:
    return LinePrimitive(
        type=LinePrimitiveLineType.LineList,
        pose=_pose(0.0, 0.0, 0.0),
        thickness=thickness,
        scale_invariant=True,
        points=points,
        color=color,
    )


def _sensor_lines(robot: RobotTruth, obs: Observation, z: float) -> list[LinePrimitive]:
    """Lines of sight to each fiducial the robot sees, and its laser returns, from its true pose."""
    origin = Point3(x=robot.x, y=robot.y, z=z)
    lines = []
    sight = []
    for reading in obs.fiducials:
        angle = robot.heading + reading.bearing
        end = Point3(x=robot.x + reading.range * math.cos(angle), y=robot.y + reading.range * math.sin(angle), z=z)
        sight += [origin, end]
    if sight:
        lines.append(_list(sight, _SIGHT, 2.0))
    if obs.laser is not None:
        beams = []
        for index, distance in enumerate(obs.laser.ranges):
            if math.isfinite(distance):
                angle = robot.heading + obs.laser.angle(index)
                hit = Point3(x=robot.x + distance * math.cos(angle), y=robot.y + distance * math.sin(angle), z=z)
                beams += [origin, hit]
        if beams:
            lines.append(_list(beams, _LASER, 1.0))
    return lines


def robot_entity(
    robot: RobotTruth, tick: int, stamp: Timestamp, layout: Layout, obs: Observation | None
) -> SceneEntity:
    """One robot: its box, its id as a label and, given its observation, what it senses."""
    return SceneEntity(
        timestamp=stamp,
        frame_id=FRAME,
        id=entity_id(robot.id),
        metadata=[
            KeyValuePair(key="tick", value=str(tick)),
            KeyValuePair(key="active", value="true" if robot.active else "false"),
        ],
        cubes=[
            CubePrimitive(
                pose=_pose(robot.x, robot.y, ROBOT_HEIGHT / 2, robot.heading),
                size=Vector3(x=layout.length, y=layout.width, z=ROBOT_HEIGHT),
                color=_DRIVEN if robot.active else _HELD,
            )
        ],
        lines=_sensor_lines(robot, obs, ROBOT_HEIGHT / 2) if obs is not None else [],
        texts=[
            TextPrimitive(
                pose=_pose(robot.x, robot.y, ROBOT_HEIGHT + 0.15),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=_LABEL,
                text=str(robot.id),
            )
        ],
    )


def start_line_entity(robots: Sequence[RobotTruth], stamp: Timestamp, layout: Layout) -> SceneEntity:
    xs = [r.x for r in robots] or [0.0]
    low, high = min(xs) - START_LINE_MARGIN, max(xs) + START_LINE_MARGIN
    points = [Point3(x=low, y=layout.y0, z=0.0), Point3(x=high, y=layout.y0, z=0.0)]
    return SceneEntity(timestamp=stamp, frame_id=FRAME, id=START_LINE, lines=[_list(points, _LINE, 2.0)])


def scene_update(
    state: WorldState,
    stamp_ns: int,
    layout: Layout = Layout(),
    observations: Mapping[int, Observation] | None = None,
    deletions: Sequence[str] = (),
) -> SceneUpdate:
    """The scene of `state` at `stamp_ns` (ns): every robot (with what it senses, for those in `observations`) and
    the start line; the entity ids in `deletions` are removed first."""
    stamp = _stamp(stamp_ns)
    robots = sorted(state.robots, key=lambda r: r.id)
    observations = observations or {}
    entities = [robot_entity(r, state.tick, stamp, layout, observations.get(r.id)) for r in robots]
    entities.append(start_line_entity(robots, stamp, layout))
    return SceneUpdate(
        deletions=[SceneEntityDeletion(timestamp=stamp, id=entity_id) for entity_id in deletions],
        entities=entities,
    )


class SceneTracker:
    """Follows one run's messages (`feed`) and draws its scene (`update`): the layout from its started event, each
    robot's latest observation (kept as bytes, decoded only when drawn), and the entities drawn last, so that a
    robot gone from the world state (a new run of the same name) is deleted from the picture. Not thread-safe."""

    def __init__(self, run: str, *, sensors: bool = True) -> None:
        self.keys = Keys(run)
        self.sensors = sensors
        self.layout = Layout()
        self._obs: dict[int, bytes] = {}
        self._shown: set[str] = set()

    def feed_event(self, event: Event) -> None:
        """A run event: a started event resets what is known of the run (and gives the layout)."""
        if event.kind == "started":
            self._obs.clear()
            self.layout = layout_from_event(event) or Layout()

    def feed(self, key: str, payload: bytes) -> None:
        """A message of the run (any key); only events and, with `sensors`, observations matter."""
        if key == self.keys.world_events:
            try:
                self.feed_event(wire.decode(payload, Event))
            except WireError:
                return
        elif self.sensors and self.keys.channel_kind(key) == "obs":
            robot = self.keys.robot_of(key)
            if robot is not None:
                self._obs[robot] = bytes(payload)

    def _observations(self) -> dict[int, Observation]:
        out = {}
        for robot, payload in self._obs.items():
            try:
                obs = wire.decode(payload, Observation)
            except WireError:
                continue
            if obs.robot == robot:
                out[robot] = obs
        return out

    def update(self, state: WorldState, stamp_ns: int) -> SceneUpdate:
        """The scene of `state`, deleting what the previous update showed and this one does not."""
        shown = {entity_id(r.id) for r in state.robots} | {START_LINE}
        gone = sorted(self._shown - shown)
        self._shown = shown
        observations = self._observations() if self.sensors else None
        return scene_update(state, stamp_ns, self.layout, observations, gone)
