"""The simulated world: pymunk bodies on a plane, a fiducial finder and a laser on every robot.

`World.step` runs four fixed phases per tick:

1. commands: each robot's body-frame command is checked, clamped to its drive's bounds and stored (a
   missing, non-finite or inactive robot's command is a stop);
2. physics: `world.substeps` pymunk steps of `world.tick / world.substeps` seconds each;
3. sensors: the observations for the new tick, computed from the true poses with numpy (`world.geometry`);
4. ground truth: the `WorldState` of the new tick.

How the drive reaches pymunk. Every robot body carries a velocity callback that, at every sub-step, sets its
velocity to the commanded one from its current heading (unicycle: linear * (cos h, sin h); holonomic:
R(h) (linear, lateral)) and its angular velocity to the commanded turn rate. Pymunk calls that callback after
it has moved the bodies and found the contacts, and before its contact solver runs, so the solver then
removes any approach velocity into a contact and the next sub-step moves the bodies by the solved velocity:
the drive is re-imposed every sub-step and the only sideways velocity is what a contact causes during that
sub-step. (Setting body.velocity from outside before each `space.step` would move the bodies by the raw
command before the solver sees it, and head-on robots would sink tens of centimetres into each other.)
At the start of a tick a robot that touches nobody also gets its new velocity set directly, so the new
command acts from the first sub-step: with no contacts (and so in the ideal profile, where contacts are off)
each sub-step moves a robot by exactly v * dt, pymunk's integrator without forces or damping being
p += v * dt. A robot in contact starts the tick with its last solved velocity and takes up the new command
one sub-step later.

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

from agents.wire import Command, Fiducial, LaserScan, Observation, RobotTruth, WorldState
from world import geometry
from world.scenario import Scenario

# The noise generator is seeded from SeedSequence([scenario.seed, NOISE_STREAM]); controllers must use other
# streams, so sensor noise never shares a stream with them.
NOISE_STREAM = 0x5E_4503
ROBOT_COLLISION_TYPE = 1
CONTACT_SKIN = 0.005  # m, rounded skin around each collision box
COLLISION_SLOP = 0.001  # m, overlap pymunk leaves uncorrected
COLLISION_BIAS = 1e-6  # fraction of an overlap left uncorrected after one second
SOLVER_ITERATIONS = 10


class World:
    """A deterministic simulated world for one scenario (all state lives on the object).

    Robots start at (spec.x, scenario.y0 + scenario.initial_offset), heading spec.heading. `observe()` gives
    the observations of the current tick, `step(commands)` advances one tick and returns the new ground truth.
    """

    def __init__(self, scenario: Scenario) -> None:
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
        self._holonomic = self._world.drive == "holonomic"
        self._rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, NOISE_STREAM]))

        self._tick = 0
        self._collisions = 0
        self._rejected = 0
        self._closest = math.inf
        # The commanded velocity of each robot in its body frame, read by the pymunk velocity callbacks.
        self._linear = [0.0] * n
        self._lateral = [0.0] * n
        self._angular = [0.0] * n
        self._active = [True] * n
        self._touching = [0] * n

        space = pymunk.Space()
        space.iterations = SOLVER_ITERATIONS
        space.collision_slop = COLLISION_SLOP
        space.collision_bias = COLLISION_BIAS
        self._space = space
        length, width, mass = self._body.length, self._body.width, self._body.mass
        self._moment = pymunk.moment_for_box(mass, (length, width))
        self._bodies: list[pymunk.Body] = []
        self._shape_index: dict[pymunk.Shape, int] = {}
        y_start = scenario.y0 + scenario.initial_offset
        for k, spec in enumerate(specs):
            body = pymunk.Body(mass, self._moment)
            body.position = (spec.x, y_start)
            body.angle = spec.heading
            body.velocity_func = self._velocity_callback(k)
            shape = pymunk.Poly.create_box(body, (length, width), radius=CONTACT_SKIN)
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.collision_type = ROBOT_COLLISION_TYPE
            if not self._world.collisions:
                shape.filter = pymunk.ShapeFilter(group=1)  # shapes in one group never collide
            space.add(body, shape)
            self._bodies.append(body)
            self._shape_index[shape] = k
        space.on_collision(ROBOT_COLLISION_TYPE, ROBOT_COLLISION_TYPE, begin=self._on_begin, separate=self._on_separate)

        sensors = self._sensors
        self._laser_angles = (
            -sensors.laser_fov / 2
            + np.arange(sensors.laser_samples) * (sensors.laser_fov / (sensors.laser_samples - 1))
            if sensors.laser
            else np.zeros(0)
        )
        self._laser_increment = sensors.laser_fov / (sensors.laser_samples - 1)
        self._half_diagonal = math.hypot(length, width) / 2

        self._observations = self._sense()
        self._state = self._truth()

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
    def rejected_commands(self) -> int:
        """Commands with a non-finite value, each of which was treated as a stop."""
        return self._rejected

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
        self._state = self._truth()

    def step(self, commands: Mapping[int, Command]) -> WorldState:
        """Advance one tick: apply `commands` (by robot id; the key names the robot), run the physics,
        compute the next observations and return the new ground truth."""
        self._apply(commands)
        dt = self._world.tick / self._world.substeps
        for _ in range(self._world.substeps):
            self._space.step(dt)
        self._tick += 1
        self._observations = self._sense()
        self._state = self._truth()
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
        n = self._n
        linear, lateral, angular = [0.0] * n, [0.0] * n, [0.0] * n
        max_speed, max_turn = self._body.max_speed, self._body.max_turn_rate
        indexed = [(self._lookup(robot_id, "step"), command) for robot_id, command in commands.items()]
        for k, command in indexed:
            if not self._active[k]:
                continue
            if not command.is_finite():
                self._rejected += 1
                continue
            turn = min(max(float(command.angular), -max_turn), max_turn)
            if self._holonomic:
                forward, left = float(command.linear), float(command.lateral)
                speed = math.hypot(forward, left)
                if speed > max_speed:
                    forward, left = forward * max_speed / speed, left * max_speed / speed
            else:
                forward, left = min(max(float(command.linear), -max_speed), max_speed), 0.0
            linear[k], lateral[k], angular[k] = forward, left, turn
        self._linear[:], self._lateral[:], self._angular[:] = linear, lateral, angular
        for k, body in enumerate(self._bodies):
            if self._active[k] and self._touching[k] == 0:
                cos, sin = math.cos(body.angle), math.sin(body.angle)
                body.velocity = (linear[k] * cos - lateral[k] * sin, linear[k] * sin + lateral[k] * cos)
                body.angular_velocity = angular[k]

    # ---------------------------------------------------------------- phase 2: physics callbacks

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

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        for shape in arbiter.shapes:
            k = self._shape_index.get(shape)
            if k is not None:
                self._touching[k] = max(0, self._touching[k] - 1)

    # ---------------------------------------------------------------- phase 3: sensors

    def _poses(self) -> tuple[np.ndarray, np.ndarray]:
        positions = np.array([tuple(body.position) for body in self._bodies], dtype=np.float64).reshape(-1, 2)
        headings = np.array([body.angle for body in self._bodies], dtype=np.float64)
        return positions, headings

    def _sense(self) -> dict[int, Observation]:
        sensors = self._sensors
        n = self._n
        positions, headings = self._poses()
        x, y = positions[:, 0], positions[:, 1]
        # [i, j]: robot j as seen from robot i.
        dx = x[None, :] - x[:, None]
        dy = y[None, :] - y[:, None]
        dist = np.hypot(dx, dy)
        bearing = geometry.wrap_angle(np.arctan2(dy, dx) - headings[:, None])
        off_diagonal = ~np.eye(n, dtype=bool)
        if n >= 2:
            self._closest = min(self._closest, float(dist[off_diagonal].min()))

        visible = off_diagonal & (dist <= sensors.fiducial_range)
        if sensors.fiducial_fov < 2 * math.pi:
            visible &= np.abs(bearing) <= sensors.fiducial_fov / 2
        if sensors.occlusion and n >= 3:
            visible &= ~self._occlusion(positions, headings, visible)
        # Always draw a full matrix of noise, so a reading's noise does not depend on what else is seen.
        range_noise = self._rng.uniform(-sensors.range_noise, sensors.range_noise, size=(n, n))
        bearing_noise = self._rng.uniform(-sensors.bearing_noise, sensors.bearing_noise, size=(n, n))
        ranges = np.maximum(dist + range_noise, 0.0)
        bearings = geometry.wrap_angle(bearing + bearing_noise)

        scans = self._laser(positions, headings, dist, bearing) if sensors.laser else None

        tick, t = self._tick, self.t
        ids = self._ids
        head_wrapped = geometry.wrap_angle(headings).tolist()
        y_list = y.tolist()
        rows, cols = np.nonzero(visible)  # row-major, so each robot's readings come sorted by index = by id
        readings: list[list[Fiducial]] = [[] for _ in range(n)]
        for i, j, r, b in zip(
            rows.tolist(), cols.tolist(), ranges[rows, cols].tolist(), bearings[rows, cols].tolist(), strict=True
        ):
            readings[i].append(Fiducial(ids[j], r, b))
        observations = {}
        for k, rid in enumerate(ids):
            laser = None
            if scans is not None:
                laser = LaserScan(
                    angle_min=float(self._laser_angles[0]),
                    angle_increment=self._laser_increment,
                    range_max=sensors.laser_range,
                    ranges=tuple(scans[k]),
                )
            observations[rid] = Observation(
                robot=rid,
                tick=tick,
                t=t,
                y=y_list[k],
                heading=head_wrapped[k],
                fiducials=tuple(readings[k]),
                laser=laser,
            )
        return observations

    def _occlusion(self, positions: np.ndarray, headings: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """(n, n) matrix: True where the segment between the centres of i and j crosses a third body. Only the
        pairs in `wanted` (either way round) are tested; the test is symmetric."""
        n = self._n
        length, width = self._body.length, self._body.width
        first, second = np.nonzero(np.triu(wanted | wanted.T, 1))
        occluded = np.zeros((n, n), dtype=bool)
        if first.size == 0:
            return occluded
        # Cull with axis-aligned bounding boxes before the exact test.
        cos, sin = np.abs(np.cos(headings)), np.abs(np.sin(headings))
        ex = length / 2 * cos + width / 2 * sin
        ey = length / 2 * sin + width / 2 * cos
        x, y = positions[:, 0], positions[:, 1]
        sx0, sx1 = np.minimum(x[first], x[second]), np.maximum(x[first], x[second])
        sy0, sy1 = np.minimum(y[first], y[second]), np.maximum(y[first], y[second])
        candidate = (
            ((x - ex)[None, :] <= sx1[:, None])
            & ((x + ex)[None, :] >= sx0[:, None])
            & ((y - ey)[None, :] <= sy1[:, None])
            & ((y + ey)[None, :] >= sy0[:, None])
        )
        pairs = np.arange(first.size)
        candidate[pairs, first] = False
        candidate[pairs, second] = False
        seg, box = np.nonzero(candidate)
        if seg.size == 0:
            return occluded
        a, b = first[seg], second[seg]
        hit = geometry.segment_hits_box(x[a], y[a], x[b], y[b], x[box], y[box], headings[box], length, width)
        blocked = np.zeros(first.size, dtype=bool)
        blocked[seg[hit]] = True
        occluded[first[blocked], second[blocked]] = True
        occluded |= occluded.T
        return occluded

    def _laser(
        self, positions: np.ndarray, headings: np.ndarray, dist: np.ndarray, bearing: np.ndarray
    ) -> list[list[float]]:
        """Each robot's laser ranges: for every beam the distance from its centre to the nearest other body
        rectangle, math.inf beyond laser_range."""
        sensors, body = self._sensors, self._body
        n, samples = self._n, sensors.laser_samples
        ranges = np.full((n, samples), np.inf)
        reach = self._half_diagonal
        near = (dist <= sensors.laser_range + reach) & ~np.eye(n, dtype=bool)
        viewer, target = np.nonzero(near)
        if viewer.size:
            # A beam can only hit a box if it passes within `reach` of the box's centre: pick, for each
            # (viewer, target) pair, the run of beams within asin(reach / d) of the target's bearing (trying the
            # bearing +-2 pi too, for a wide laser), and test only those.
            d = dist[viewer, target]
            inside = d <= reach
            with np.errstate(divide="ignore"):
                half = np.arcsin(np.minimum(1.0, reach / d)) / self._laser_increment
            first, count, owner = [], [], []
            for shift in (0.0, 2 * math.pi, -2 * math.pi):
                centre = (bearing[viewer, target] + shift - self._laser_angles[0]) / self._laser_increment
                lo = np.maximum(np.ceil(centre - half - 1e-9), 0).astype(np.int64)
                hi = np.minimum(np.floor(centre + half + 1e-9), samples - 1).astype(np.int64)
                if shift == 0.0:
                    lo = np.where(inside, 0, lo)
                    hi = np.where(inside, samples - 1, hi)
                else:
                    hi = np.where(inside, -1, hi)
                first.append(lo)
                count.append(np.maximum(hi - lo + 1, 0))
                owner.append(np.arange(viewer.size))
            lo, cnt, own = np.concatenate(first), np.concatenate(count), np.concatenate(owner)
            total = int(cnt.sum())
            if total:
                pair = np.repeat(own, cnt)
                beam = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
                v, tg = viewer[pair], target[pair]
                hits = geometry.ray_box_distance(
                    positions[v, 0], positions[v, 1], headings[v] + self._laser_angles[beam],
                    positions[tg, 0], positions[tg, 1], headings[tg], body.length, body.width,
                )  # fmt: skip
                np.minimum.at(ranges, (v, beam), hits)
        ranges[ranges > sensors.laser_range] = np.inf
        return ranges.tolist()

    # ---------------------------------------------------------------- phase 4: ground truth

    def _truth(self) -> WorldState:
        robots = []
        for k, rid in enumerate(self._ids):
            body = self._bodies[k]
            px, py = body.position
            vx, vy = body.velocity
            robots.append(
                RobotTruth(
                    id=rid,
                    x=px,
                    y=py,
                    heading=geometry.wrap_angle(body.angle),
                    vx=vx,
                    vy=vy,
                    omega=body.angular_velocity,
                    active=self._active[k],
                )
            )
        return WorldState(tick=self._tick, t=self.t, robots=tuple(robots), collisions=self._collisions)
