"""The simulated world: pymunk bodies on a plane, a fiducial finder and a laser on every robot.

`World.step` runs four fixed phases per tick:

1. commands: each robot's body-frame command is checked, clamped to its drive's bounds, scaled by its
   actuation errors (`fallin.world.field`) and stored (a missing or inactive robot's command is a stop; a non-finite
   one is a ValueError);
2. physics: `world.substeps` pymunk steps of `world.tick / world.substeps` seconds each;
3. sensors: the observations for the new tick, computed from the true poses (`fallin.world.sensors`), with the
   errors of the profile's `[errors]` (`fallin.world.field`: laser, fiducials, odometry, clocks);
4. ground truth: the `WorldState` of the new tick.

How the drive reaches pymunk. A robot's velocity is its command from its current heading (unicycle: linear *
(cos h, sin h); holonomic: R(h) (linear, lateral)) and its angular velocity the commanded turn rate, imposed at
every sub-step. Pymunk's sub-step first moves every body by its velocity (p += v * dt, h += omega * dt: no
forces, no damping), then finds the contacts, then integrates velocities (a body's velocity callback) and runs
its contact solver, which removes any approach velocity into a contact.

- A robot that touches nobody is driven in bulk (`fallin.world.bodies`): before every sub-step, and once after the
  last, World reads every body's heading and writes that robot's velocity, all bodies in one pymunk.batch call
  each. Its move in the next sub-step is then exactly v(h) * dt, and with no contact the solver leaves the
  velocity alone, so this is what a callback run in the previous sub-step would have left there.
- A robot in contact is driven by a velocity callback on its body, attached when its first contact begins
  and removed when its last one separates (pymunk calls begin and separate during the sub-step, before it
  integrates velocities, so the callback already runs in the sub-step whose contact attached it). The
  callback sets the commanded velocity from the heading just reached, and then the solver acts on it: the
  drive is re-imposed every sub-step and the only sideways velocity is what a contact causes during that
  sub-step, and the bulk write leaves such a robot's solved velocity as it is. (Setting every velocity from
  outside before each `space.step` would move a robot in contact by the raw command before the solver sees
  it, and head-on robots would sink tens of centimetres into each other.)

So a new command acts from the first sub-step on a robot that touches nobody; with no contacts (and so
always in the ideal profile, where contacts are off) each sub-step moves a robot by exactly v * dt. A robot in
contact starts the tick with its last solved velocity and takes up the new command one sub-step later.
`World(..., bulk_drive=False)` keeps a callback on every body instead, as before the bulk drive: the oracle
and the benchmark's baseline (tools/bench/world_step.py). The two end on the same floats (tests/test_world.py
compares them through contacts); the only room for a difference is numpy's cos and sin in the bulk path
against math's in the callback, which agreed on 2 million random angles on the machine this was written on.

Contacts. The collision shapes are the body boxes with a 5 mm rounded skin (pymunk's polygon radius), and
pymunk may leave 1 mm of overlap (collision slop). Contacts are found after bodies move, so two boxes can
overlap by up to closing speed * sub-step before the solver acts; the skin absorbs the first 10 mm of that,
so in the lifelike profile (0.01 s sub-steps, 1.2 m/s bodies, at most 2.4 cm closing per sub-step) the body
rectangles overlap by at most about 1.5 cm, and the solver pushes them apart within a few sub-steps. Two
robots pressed together rest about 9 mm apart. The sensors see the true rectangles, not the skin.

Inactive robots become kinematic bodies held still: nothing they are told moves them, and a robot driving
into one stops against it (it cannot be pushed). A robot that is merely stopped (no command) remains a
dynamic body with its velocity forced to zero each sub-step, so a robot driving into it pushes it at about
half speed (equal masses, equal motors).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import pymunk

from fallin.agents.wire import Command, Observation, RobotTruth, WorldState
from fallin.world import geometry
from fallin.world.bodies import ANGLE, OMEGA, VELOCITY, VX, VY, BodyTable, X, Y
from fallin.world.field import FieldErrors
from fallin.world.scenario import Scenario
from fallin.world.sensors import DenseSensors, Sensors

ROBOT_COLLISION_TYPE = 1
CONTACT_SKIN = 0.005  # m, rounded skin around each collision box
COLLISION_SLOP = 0.001  # m, overlap pymunk leaves uncorrected
COLLISION_BIAS = 1e-6  # fraction of an overlap left uncorrected after one second
SOLVER_ITERATIONS = 10


class World:
    """A deterministic simulated world for one scenario (all state lives on the object).

    Robots start at (spec.x, scenario.y0 + scenario.initial_offset), heading spec.heading. `observe()` gives
    the observations of the current tick, `step(commands)` advances one tick and returns the new ground truth.
    `sensors` is the sensor model (`fallin.world.sensors`: the spatial-index one, or the dense oracle); `bulk_drive`
    False drives every body through its velocity callback (the module docstring), the bulk drive's oracle.
    """

    def __init__(
        self, scenario: Scenario, sensors: type[Sensors | DenseSensors] = Sensors, *, bulk_drive: bool = True
    ) -> None:
        self._scenario = scenario
        profile = scenario.profile
        self._world = profile.world
        self._sensors = profile.sensors
        self._body = profile.body
        specs = sorted(scenario.robots, key=lambda s: s.id)
        self._ids: tuple[int, ...] = tuple(spec.id for spec in specs)
        self._index: dict[int, int] = {rid: k for k, rid in enumerate(self._ids)}
        if len(self._index) != len(self._ids):
            raise ValueError(f"robot ids must be distinct, got {list(self._ids)}")
        n = len(self._ids)
        self._n = n
        self._holonomic = profile.controller.drive == "holonomic"
        self._bulk_drive = bulk_drive

        self._tick = 0
        self._collisions = 0
        self._closest = math.inf
        # The commanded velocity of each robot in its body frame: the lists for the velocity callbacks, the
        # array (linear, lateral, angular rows) for the bulk drive.
        self._linear = [0.0] * n
        self._lateral = [0.0] * n
        self._angular = [0.0] * n
        self._command = np.zeros((3, n))
        self._active = [True] * n
        self._touching = np.zeros(n, dtype=np.int64)  # contacts each robot is in now

        self._space = space = pymunk.Space()
        space.iterations = SOLVER_ITERATIONS
        space.collision_slop = COLLISION_SLOP
        space.collision_bias = COLLISION_BIAS
        self._moment = pymunk.moment_for_box(self._body.mass, (self._body.length, self._body.width))
        self._callbacks = [self._velocity_callback(k) for k in range(n)]
        self._shape_index: dict[pymunk.Shape, int] = {}
        y_start = scenario.y0 + scenario.initial_offset
        self._bodies = [self._add_body(k, spec.x, y_start, spec.heading) for k, spec in enumerate(specs)]
        space.on_collision(ROBOT_COLLISION_TYPE, ROBOT_COLLISION_TYPE, begin=self._on_begin, separate=self._on_separate)

        self._table = BodyTable(space, self._bodies)
        self._sensor_model = sensors(self._sensors, self._body, self._ids, scenario.seed)

        table = self._table.read()
        errors = profile.errors
        self._field = (
            FieldErrors(errors, self._ids, scenario.seed, _pose(table)) if errors.odometry or errors.any else None
        )
        self._observations = self._sense(table)
        self._state = self._truth(table)

    def _add_body(self, k: int, x: float, y: float, heading: float) -> pymunk.Body:
        """Robot k's body and collision box, added to the space."""
        length, width = self._body.length, self._body.width
        body = pymunk.Body(self._body.mass, self._moment)
        body.position = (x, y)
        body.angle = heading
        if not self._bulk_drive:
            body.velocity_func = self._callbacks[k]
        shape = pymunk.Poly.create_box(body, (length, width), radius=CONTACT_SKIN)
        shape.friction = 0.0
        shape.elasticity = 0.0
        shape.collision_type = ROBOT_COLLISION_TYPE
        if not self._world.collisions:
            shape.filter = pymunk.ShapeFilter(group=1)  # shapes in one group never collide
        self._space.add(body, shape)
        self._shape_index[shape] = k
        return body

    # ---------------------------------------------------------------- public API

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return self._ids

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def t(self) -> float:
        return self._tick * self._world.tick

    @property
    def collisions(self) -> int:
        """Contacts begun between two robot bodies since the start (pymunk `begin` events)."""
        return self._collisions

    @property
    def closest_approach(self) -> float:
        """The smallest centre-to-centre distance (m) between two robots seen so far, sampled at every tick
        (at the sensor phase, after the physics); math.inf with fewer than two robots."""
        return self._closest

    def observe(self) -> dict[int, Observation]:
        """The observations of the current tick, by robot id."""
        return dict(self._observations)

    def state(self) -> WorldState:
        """The ground truth of the current tick."""
        return self._state

    def is_active(self, robot_id: int) -> bool:
        return self._active[self._lookup(robot_id, "is_active")]

    def set_active(self, robot_id: int, active: bool) -> None:
        """An inactive robot is held still where it is and ignores its commands, but remains a body that the
        others see and hit. Takes effect from the next step."""
        k = self._lookup(robot_id, "set_active")
        active = bool(active)
        if active == self._active[k]:
            return
        body = self._bodies[k]
        self._active[k] = active
        self._linear[k] = self._lateral[k] = self._angular[k] = 0.0
        if active:
            body.body_type = pymunk.Body.DYNAMIC
            body.mass = self._body.mass
            body.moment = self._moment
        else:
            body.body_type = pymunk.Body.KINEMATIC
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self._table.reorder()
        self._state = self._truth(self._table.read())

    def step(self, commands: Mapping[int, Command]) -> WorldState:
        """Advance one tick: apply `commands` (by robot id; the key names the robot), run the physics,
        compute the next observations and return the new ground truth."""
        self._apply(commands)
        before = self._table.read() if self._field is not None and not self._field.exact else None
        dt = self._world.tick / self._world.substeps
        self._drive()
        for _ in range(self._world.substeps):
            self._space.step(dt)
            if self._bulk_drive:
                self._drive()
        self._tick += 1
        table = self._table.read()
        if self._field is not None:
            self._field.count(None if before is None else _pose(before), _pose(table), self._tick)
        self._observations = self._sense(table)
        self._state = self._truth(table)
        return self._state

    # ---------------------------------------------------------------- phase 1: commands

    def _lookup(self, robot_id: int, what: str) -> int:
        try:
            return self._index[robot_id]
        except (KeyError, TypeError):
            raise KeyError(
                f"{what}: unknown robot id {robot_id!r}; this world's robots are {list(self._ids)}"
            ) from None

    def _apply(self, commands: Mapping[int, Command]) -> None:
        indexed = [(self._lookup(robot_id, "step"), command) for robot_id, command in commands.items()]
        indexed = [(k, command) for k, command in indexed if self._active[k]]
        values = np.array([(c.linear, c.lateral, c.angular) for _, c in indexed], dtype=np.float64).reshape(-1, 3)
        finite = np.isfinite(values).all(axis=1)
        if not finite.all():  # the server rejects these (counted) before they reach the world
            k, command = indexed[int(np.argmin(finite))]
            raise ValueError(f"step: robot {self._ids[k]}'s command has a non-finite value: {command}")
        max_speed, max_turn = self._body.max_speed, self._body.max_turn_rate
        forward, left, turn = (
            values[:, 0].copy(),
            values[:, 1].copy(),
            np.minimum(np.maximum(values[:, 2], -max_turn), max_turn),
        )
        if self._holonomic:
            # math.hypot, as when this ran per command: np.hypot may differ from it by an ulp
            speed = np.array([math.hypot(f, b) for f, b in zip(forward.tolist(), left.tolist(), strict=True)])
            over = speed > max_speed
            forward[over] = forward[over] * max_speed / speed[over]
            left[over] = left[over] * max_speed / speed[over]
        else:
            forward, left = np.minimum(np.maximum(forward, -max_speed), max_speed), np.zeros_like(forward)
        command = np.zeros((3, self._n))
        command[:, [k for k, _ in indexed]] = (forward, left, turn)
        if self._field is not None and self._field.actuates:
            command = self._field.actuate(command, self._tick)
        self._command = command
        self._linear[:], self._lateral[:], self._angular[:] = command.tolist()

    # ---------------------------------------------------------------- phase 2: physics

    def _drive(self) -> None:
        """Set every robot that touches nobody to its commanded velocity from its current heading, in one
        write; a robot in contact keeps the velocity the solver left it (its callback drives it)."""
        table = self._table.read()
        cos, sin = np.cos(table[:, ANGLE]), np.sin(table[:, ANGLE])
        linear, lateral, angular = self._command
        velocities = np.empty((self._n, 3))
        velocities[:, 0] = linear * cos - lateral * sin
        velocities[:, 1] = linear * sin + lateral * cos
        velocities[:, 2] = angular
        touching = np.flatnonzero(self._touching)
        velocities[touching] = table[touching, VELOCITY]
        self._table.write_velocities(velocities)

    def _velocity_callback(self, k: int) -> Callable[[pymunk.Body, object, float, float], None]:
        linear, lateral, angular = self._linear, self._lateral, self._angular

        def drive(body: pymunk.Body, gravity: object, damping: float, dt: float) -> None:
            cos, sin = math.cos(body.angle), math.sin(body.angle)
            forward, left = linear[k], lateral[k]
            body.velocity = (forward * cos - left * sin, forward * sin + left * cos)
            body.angular_velocity = angular[k]

        return drive

    def _on_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._collisions += 1
        for shape in arbiter.shapes:
            k = self._shape_index.get(shape)
            if k is not None:
                self._touching[k] += 1
                if self._bulk_drive and self._touching[k] == 1:
                    self._bodies[k].velocity_func = self._callbacks[k]

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        for shape in arbiter.shapes:
            k = self._shape_index.get(shape)
            if k is not None and self._touching[k] > 0:
                self._touching[k] -= 1
                if self._bulk_drive and self._touching[k] == 0:
                    self._bodies[k].velocity_func = pymunk.Body.update_velocity  # no forces: v stays

    # ---------------------------------------------------------------- phase 3: sensors

    def _sense(self, table: np.ndarray) -> dict[int, Observation]:
        positions, headings = np.ascontiguousarray(table[:, X : Y + 1]), np.ascontiguousarray(table[:, ANGLE])
        phase = self._sensor_model.observe(positions, headings, self._tick, self.t)
        self._closest = min(self._closest, phase.closest)
        if self._field is not None:
            return self._field.observe(phase.observations, self._tick, self.t)
        return phase.observations

    # ---------------------------------------------------------------- phase 4: ground truth

    def _truth(self, table: np.ndarray) -> WorldState:
        headings = geometry.wrap_angle(table[:, ANGLE]).tolist()
        x, y, vx, vy, omega = (table[:, column].tolist() for column in (X, Y, VX, VY, OMEGA))
        robots = tuple(
            RobotTruth(id=rid, x=x[k], y=y[k], heading=headings[k], vx=vx[k], vy=vy[k], omega=omega[k], active=active)
            for k, (rid, active) in enumerate(zip(self._ids, self._active, strict=True))
        )
        return WorldState(tick=self._tick, t=self.t, robots=robots, collisions=self._collisions)


def _pose(table: np.ndarray) -> np.ndarray:
    """(n, 3): every body's x, y and unwrapped heading (pymunk's angle keeps counting past a turn)."""
    return table[:, [X, Y, ANGLE]]
