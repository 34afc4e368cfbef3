"""Scenarios: data files (TOML) loaded into frozen dataclasses.

A scenario says where the robots start and which profile runs them. A profile (`ideal` or `lifelike`) is a
complete set of world, sensor, body and controller parameters; the scenario file may override any of them
in its `[controller]`, `[sensors]`, `[body]`, `[world]` and `[convergence]` tables. Unknown or ill-typed
keys are errors that name the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from agents.params import ControllerParams


class ScenarioError(ValueError):
    """A scenario that cannot be run, with a message a user can act on."""


@dataclass(frozen=True)
class BodyParams:
    """A Pioneer 2-DX: footprint (m), mass (kg), and the bounds its drive enforces (m/s, rad/s)."""

    length: float = 0.44
    width: float = 0.38
    mass: float = 9.0
    max_speed: float = 1.2
    max_turn_rate: float = 1.7


@dataclass(frozen=True)
class SensorParams:
    """The fiducial finder and laser range finder.

    The paper leaves the fiducial finder to Stage. Its scheme needs a robot to see its neighbours on either
    side whatever its heading, so the finder looks all round (fov 2 pi). A lifelike run spreads the team far
    wider than it started (the final x set of 8 robots on a 1 m grid is often 10-30 m off), and a robot that
    loses its neighbour out of range never finds it again: with a 20 m range 7 of 20 random 8-robot runs
    failed, with 50 m none did (README, "Measured"). Noise is uniform, as in the paper: +-range_noise m,
    +-bearing_noise rad.
    """

    fiducial_range: float = 50.0
    fiducial_fov: float = 2 * math.pi
    range_noise: float = 0.015
    bearing_noise: float = math.radians(3.0)
    occlusion: bool = True
    laser: bool = True
    laser_fov: float = math.pi
    laser_samples: int = 180
    laser_range: float = 8.0


@dataclass(frozen=True)
class WorldParams:
    """The world's clock and physics: tick (s), pymunk sub-steps per tick, drive and contacts."""

    tick: float = 0.1
    substeps: int = 10
    drive: str = "unicycle"
    collisions: bool = True


@dataclass(frozen=True)
class ConvergenceParams:
    """The run is converged once the robots are sorted by rank along x and every robot's speed has stayed
    below `speed` (m/s) for `hold` seconds: the paper runs "until the speeds of all robots converge to a
    near-zero value"."""

    speed: float = 0.02
    hold: float = 3.0


@dataclass(frozen=True)
class Profile:
    name: str
    world: WorldParams
    sensors: SensorParams
    body: BodyParams
    controller: ControllerParams
    convergence: ConvergenceParams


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


def ideal_profile() -> Profile:
    """The paper's "idealistic" run: holonomic points, no speed limit, no contacts, exact unoccluded sensing."""
    return Profile(
        name="ideal",
        world=WorldParams(tick=0.005, substeps=1, drive="holonomic", collisions=False),
        sensors=SensorParams(
            fiducial_range=math.inf, range_noise=0.0, bearing_noise=0.0, occlusion=False, laser=False
        ),
        body=BodyParams(max_speed=math.inf, max_turn_rate=math.inf),
        controller=ControllerParams(
            drive="holonomic",
            max_speed=math.inf,
            dispersal_duration=0.0,
            collision_avoidance=False,
            integration="ab4",
        ),
        convergence=ConvergenceParams(speed=0.01, hold=1.0),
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


PROFILES = {"ideal": ideal_profile, "lifelike": lifelike_profile}
_TOP_KEYS = {
    "name", "description", "profile", "y0", "initial_offset", "epsilon", "seed", "max_time", "robots",
    "random", "controller", "sensors", "body", "world", "convergence",
}
_SECTIONS = {
    "controller": ("controller", ControllerParams),
    "sensors": ("sensors", SensorParams),
    "body": ("body", BodyParams),
    "world": ("world", WorldParams),
    "convergence": ("convergence", ConvergenceParams),
}


def builtin_names() -> list[str]:
    return sorted(p.stem for p in resources.files("world.scenarios").iterdir() if p.name.endswith(".toml"))


def load(
    name_or_path: str,
    *,
    profile: str | None = None,
    robots: int | None = None,
    seed: int | None = None,
    max_time: float | None = None,
    controller: str | None = None,
) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, applying command-line overrides (`controller`:
    the controller's name, as `[controller] name`)."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        try:
            text = path.read_text()
        except OSError as exc:
            raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from None
    else:
        resource = resources.files("world.scenarios") / f"{name_or_path}.toml"
        if not resource.is_file():
            raise ScenarioError(
                f"unknown scenario {name_or_path!r}: built-in scenarios are {', '.join(builtin_names())}, "
                "or give the path of a .toml file"
            )
        text = resource.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {name_or_path}: malformed TOML: {exc}") from None
    return from_dict(data, profile=profile, robots=robots, seed=seed, max_time=max_time, controller=controller)


def from_dict(
    data: dict[str, Any],
    *,
    profile: str | None = None,
    robots: int | None = None,
    seed: int | None = None,
    max_time: float | None = None,
    controller: str | None = None,
) -> Scenario:
    """Build a scenario from parsed TOML; every problem found is reported in one ScenarioError."""
    problems: list[str] = []
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        problems.append(f"unknown key(s) {', '.join(unknown)}; known keys are {', '.join(sorted(_TOP_KEYS))}")

    def number(key: str, default: float, *, positive: bool = False) -> float:
        value = data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            problems.append(f"{key} must be a finite number, got {value!r}")
            return default
        if positive and value <= 0:
            problems.append(f"{key} must be > 0, got {value!r}")
            return default
        return float(value)

    name = data.get("name", "unnamed")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            problems.append(f"{key} must be a string, got {value!r}")
    profile_name = profile or data.get("profile", "lifelike")
    if profile_name not in PROFILES:
        problems.append(f"unknown profile {profile_name!r}: choose one of {', '.join(PROFILES)}")
        profile_name = "lifelike"
    y0 = number("y0", 0.0)
    initial_offset = number("initial_offset", 0.01)
    epsilon = number("epsilon", 0.0)
    run_seed = seed if seed is not None else data.get("seed", 1)
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or run_seed < 0:
        problems.append(f"seed must be a non-negative integer, got {run_seed!r}")
        run_seed = 1
    run_max_time = number("max_time", 900.0, positive=True) if max_time is None else max_time
    if not (isinstance(run_max_time, int | float) and math.isfinite(run_max_time) and run_max_time > 0):
        problems.append(f"max_time must be a positive number of seconds, got {run_max_time!r}")
        run_max_time = 900.0

    base = PROFILES[profile_name]()
    sections = {}
    for section, (attr, cls) in _SECTIONS.items():
        overrides = data.get(section, {})
        if not isinstance(overrides, dict):
            problems.append(f"[{section}] must be a table, got {overrides!r}")
            overrides = {}
        sections[attr] = _override(getattr(base, attr), cls, section, overrides, problems)
    params = replace(
        sections["controller"],
        y0=y0,
        epsilon=epsilon,
        fiducial_range_noise=sections["sensors"].range_noise,
        fiducial_bearing_noise=sections["sensors"].bearing_noise,
    )
    sections["controller"] = params if controller is None else replace(params, name=controller)
    problems.extend(sections["controller"].validate())
    world = sections["world"]
    if world.drive not in ("unicycle", "holonomic"):
        problems.append(f"world.drive must be 'unicycle' or 'holonomic', got {world.drive!r}")
    if world.tick <= 0 or world.substeps < 1:
        problems.append("world.tick must be > 0 and world.substeps >= 1")
    if sections["sensors"].laser_samples < 2:
        problems.append("sensors.laser_samples must be >= 2")
    chosen = Profile(name=profile_name, **sections)

    specs = _robots(data, robots, run_seed, problems)
    if specs and initial_offset + epsilon == 0.0:
        problems.append("initial_offset + epsilon is 0: every y' starts at 0 and the flow never moves")
    if problems:
        raise ScenarioError("; ".join(problems))
    return Scenario(
        name=name,
        description=description,
        robots=specs,
        y0=y0,
        initial_offset=initial_offset,
        epsilon=epsilon,
        profile=chosen,
        seed=run_seed,
        max_time=float(run_max_time),
    )


def _override(base: Any, cls: type, section: str, overrides: dict[str, Any], problems: list[str]) -> Any:
    known = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in overrides.items():
        if key not in known:
            problems.append(f"unknown key {section}.{key}; known keys are {', '.join(sorted(known))}")
            continue
        current = getattr(base, key)
        if isinstance(current, bool):
            ok = isinstance(value, bool)
        elif isinstance(current, int | float):
            ok = isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)
            if ok and isinstance(current, int) and not isinstance(value, int):
                ok = False
        else:
            ok = isinstance(value, type(current))
        if not ok:
            problems.append(f"{section}.{key} must be {type(current).__name__}, got {value!r}")
            continue
        values[key] = float(value) if isinstance(current, float) else value
    return replace(base, **values)


def _robots(data: dict[str, Any], count: int | None, seed: int, problems: list[str]) -> tuple[RobotSpec, ...]:
    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
        problems.append(f"the number of robots must be at least 1, got {count!r}")
        return ()
    if "random" in data:
        spec = data["random"]
        if not isinstance(spec, dict) or set(spec) - {"count", "spacing"}:
            problems.append("[random] takes only count and spacing")
            return ()
        n = count if count is not None else spec.get("count", 8)
        spacing = spec.get("spacing", 1.0)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            problems.append(f"random.count must be an integer >= 1, got {n!r}")
            return ()
        if isinstance(spacing, bool) or not isinstance(spacing, int | float) or not spacing > 0:
            problems.append(f"random.spacing must be a positive number, got {spacing!r}")
            return ()
        order = np.random.default_rng(seed).permutation(n)
        return tuple(RobotSpec(id=rank + 1, x=float(order[rank]) * float(spacing)) for rank in range(n))
    listed = data.get("robots")
    if not isinstance(listed, list) or not listed:
        problems.append("a scenario needs either a robots list or a [random] table")
        return ()
    specs = []
    for entry in listed:
        if not isinstance(entry, dict) or set(entry) - {"id", "x", "heading"} or not {"id", "x"} <= set(entry):
            problems.append(f"each robot is {{id, x[, heading]}}, got {entry!r}")
            continue
        rid, x, heading = entry["id"], entry["x"], entry.get("heading", 90.0)
        if isinstance(rid, bool) or not isinstance(rid, int):
            problems.append(f"robot id must be an integer, got {rid!r}")
            continue
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in (x, heading)):
            problems.append(f"robot {rid}: x and heading must be finite numbers")
            continue
        specs.append(RobotSpec(id=rid, x=float(x), heading=math.radians(heading)))
    specs.sort(key=lambda s: s.id)
    if [s.id for s in specs] != list(range(1, len(specs) + 1)):
        problems.append(f"robot ids must be the ranks 1..n, each once; got {[s.id for s in specs]}")
    if len({s.x for s in specs}) != len(specs):
        problems.append("two robots start at the same x")
    if count is not None:
        if count > len(specs):
            problems.append(f"this scenario places {len(specs)} robots; --robots {count} asks for more")
        specs = specs[:count]
    return tuple(specs)
