"""The parameters of a run, as frozen dataclasses: the body, sensors, world and convergence settings, the error
models (`fallin.world.errors`), the three profiles (`ideal`, `lifelike`, `field`) that fill all of them, and a scenario
(robots, start line, seed, profile).
world/scenario.py loads them from TOML and is the one place they are validated."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from fallin.agents import settings
from fallin.agents.params import ControllerParams
from fallin.agents.settings import setting
from fallin.agents.wire.contract import MAX_LASER_SAMPLES
from fallin.world.errors import ErrorParams, field_errors

MAX_TICK = 10.0
"""The longest tick (s) a world takes."""
MAX_SUBSTEPS = 1000
"""The most pymunk steps per tick."""
MAX_SIZE = 100.0
"""The longest or widest body (m)."""
MAX_MASS = 1e6
"""The heaviest body (kg)."""


@dataclass(frozen=True)
class BodyParams:
    """A Pioneer 2-DX: footprint (m), mass (kg), and the bounds its drive enforces (m/s, rad/s)."""

    length: float = setting(0.44, low=0, high=MAX_SIZE, open_low=True)
    width: float = setting(0.38, low=0, high=MAX_SIZE, open_low=True)
    mass: float = setting(9.0, low=0, high=MAX_MASS, open_low=True)
    max_speed: float = setting(1.2, low=0, open_low=True, infinite=True)
    max_turn_rate: float = setting(1.7, low=0, open_low=True, infinite=True)

    def __post_init__(self) -> None:
        settings.check("body", self)


@dataclass(frozen=True)
class SensorParams:
    """The fiducial finder and laser range finder.

    The paper leaves the fiducial finder to Stage. Its scheme needs a robot to see its neighbours on either
    side whatever its heading, so the finder looks all round (fov 2 pi). A lifelike run spreads the team far
    wider than it started (the final x set of 8 robots on a 1 m grid is often 10-30 m off), and a robot that
    loses its neighbour out of range never finds it again: with a 20 m range 7 of 20 random 8-robot runs
    failed, with 50 m none did. Noise is uniform, as in the paper: +-range_noise m,
    +-bearing_noise rad.
    """

    fiducial_range: float = setting(50.0, low=0, open_low=True, infinite=True)
    fiducial_fov: float = setting(2 * math.pi, low=0, high=2 * math.pi, open_low=True)
    range_noise: float = setting(0.015, low=0)
    bearing_noise: float = setting(math.radians(3.0), low=0)
    occlusion: bool = setting(True)
    laser: bool = setting(True)
    laser_fov: float = setting(math.pi, low=0, high=2 * math.pi, open_low=True)
    laser_samples: int = setting(180, low=2, high=MAX_LASER_SAMPLES)
    laser_range: float = setting(8.0, low=0, open_low=True)

    def __post_init__(self) -> None:
        settings.check("sensors", self)


@dataclass(frozen=True)
class WorldParams:
    """The world's clock and physics: tick (s), pymunk sub-steps per tick, and contacts. (The bodies' drive is
    the controller's: `ControllerParams.drive`.)"""

    tick: float = setting(0.1, low=0, high=MAX_TICK, open_low=True)
    substeps: int = setting(10, low=1, high=MAX_SUBSTEPS)
    collisions: bool = setting(True)

    def __post_init__(self) -> None:
        settings.check("world", self)


@dataclass(frozen=True)
class ConvergenceParams:
    """The run is converged once the robots are sorted by rank along x and every robot's speed has stayed
    below `speed` (m/s) for `hold` seconds: the paper runs "until the speeds of all robots converge to a
    near-zero value"."""

    speed: float = setting(0.02, low=0, open_low=True)
    hold: float = setting(3.0, low=0)

    def __post_init__(self) -> None:
        settings.check("convergence", self)


@dataclass(frozen=True)
class Profile:
    name: str
    world: WorldParams
    sensors: SensorParams
    body: BodyParams
    controller: ControllerParams
    convergence: ConvergenceParams
    errors: ErrorParams = ErrorParams()  # noqa: RUF009 - frozen, so one shared default is safe


@dataclass(frozen=True)
class RobotSpec:
    """A robot: its id is its rank in the sought order (1..n); it starts at (x, y0 + initial_offset)."""

    id: int
    x: float
    heading: float = math.pi / 2


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    robots: tuple[RobotSpec, ...]
    y0: float
    initial_offset: float
    epsilon: float
    profile: Profile
    seed: int
    max_time: float

    @property
    def n(self) -> int:
        return len(self.robots)


def drawing(scenario: Scenario) -> dict[str, Any]:
    """What a viewer needs to draw the run and cannot see in the world state: the body footprint (m) and the y
    of the start line. The world puts it in its "started" event (`fallin.tools.foxglove.scene.layout_from_event` reads
    it)."""
    body = scenario.profile.body
    return {"body": {"length": body.length, "width": body.width}, "y0": scenario.y0}


def ideal_profile() -> Profile:
    """The paper's "idealistic" run: holonomic points, no speed limit, no contacts, exact unoccluded sensing."""
    return Profile(
        name="ideal",
        world=WorldParams(tick=0.005, substeps=1, collisions=False),
        sensors=SensorParams(fiducial_range=math.inf, range_noise=0.0, bearing_noise=0.0, occlusion=False, laser=False),
        body=BodyParams(max_speed=math.inf, max_turn_rate=math.inf),
        controller=ControllerParams(
            drive="holonomic",
            max_speed=math.inf,
            dispersal_duration=0.0,
            collision_avoidance=False,
            integration="ab4",
            flow_gain_rate=0.005,
        ),
        convergence=ConvergenceParams(speed=0.01, hold=1.0),
        errors=ErrorParams(odometry=False),
    )


def lifelike_profile() -> Profile:
    """The paper's Stage run: Pioneer bodies that collide, unicycle drive, noisy occluded sensing, Table 1."""
    return Profile(
        name="lifelike",
        world=WorldParams(),
        sensors=SensorParams(),
        body=BodyParams(),
        controller=ControllerParams(),
        convergence=ConvergenceParams(speed=0.05, hold=5.0),
    )


def field_profile() -> Profile:
    """`lifelike` with the errors of real robots (`fallin.world.errors.field_errors`): actuation scale and slip, Stage's
    default odometry localization, laser noise and dropouts, missed fiducials, and robots' clocks that disagree
    (docs/field.md lists each with its source)."""
    return replace(lifelike_profile(), name="field", errors=field_errors())


PROFILES = {"ideal": ideal_profile, "lifelike": lifelike_profile, "field": field_profile}
