"""Scenarios: data files (TOML) loaded into frozen dataclasses.

A scenario says where the robots start and which profile runs them. A profile (`ideal`, `lifelike` or `field`)
is a complete set of world, sensor, body, controller and error parameters; the scenario file may override any
of them in its `[controller]`, `[sensors]`, `[body]`, `[world]`, `[convergence]` and `[errors]` tables. Unknown
or ill-typed keys are errors that name the key, as are values out of their range.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from fallin.agents import settings
from fallin.agents.controllers import registry as controllers
from fallin.agents.params import ControllerParams
from fallin.agents.settings import Range
from fallin.agents.wire.contract import MAX_ROBOTS, UINT64_MAX
from fallin.world.errors import ErrorParams
from fallin.world.params import (  # noqa: F401 - re-exported: scenarios and their parameters are one API
    PROFILES,
    BodyParams,
    ConvergenceParams,
    Profile,
    RobotSpec,
    Scenario,
    SensorParams,
    WorldParams,
    drawing,
    field_profile,
    ideal_profile,
    lifelike_profile,
)
from fallin.world.scenario_file import (  # noqa: F401 - re-exported: the file's limits and its error are the loader's
    MAX_BYTES,
    MAX_DEPTH,
    ScenarioError,
    builtin_names,
    parse,
    read,
)

# The largest tick x gain x spread of the start positions that a ramped flow starts at (`_with_flow_gain`).
FLOW_STIFFNESS = 0.05


_TOP_KEYS = {
    "name",
    "description",
    "profile",
    "y0",
    "initial_offset",
    "epsilon",
    "seed",
    "max_time",
    "robots",
    "random",
    "controller",
    "sensors",
    "body",
    "world",
    "convergence",
    "errors",
}
_MOVED = {
    "world.drive": "the world drives the bodies by controller.drive, the one drive setting",
    # The scenario tells the controller these (`_profile`); a value of their own would be overwritten unseen.
    "controller.y0": "the scenario's top-level y0 sets it",
    "controller.epsilon": "the scenario's top-level epsilon sets it",
    "controller.fiducial_range_noise": "sensors.range_noise sets it",
    "controller.fiducial_bearing_noise": "sensors.bearing_noise sets it",
    "controller.tick": "world.tick sets it",
    "controller.body_length": "body.length sets it",
    "controller.body_width": "body.width sets it",
}
_TOP_NUMBERS = {"y0": Range(), "initial_offset": Range(), "epsilon": Range(), "max_time": Range(low=0, open_low=True)}
"""The top-level numbers' declarations (the sections' are their dataclasses' fields: agents/settings.py)."""
_RANDOM_KEYS = ("count", "spacing")
_SECTIONS = {
    "controller": ("controller", ControllerParams),
    "sensors": ("sensors", SensorParams),
    "body": ("body", BodyParams),
    "world": ("world", WorldParams),
    "convergence": ("convergence", ConvergenceParams),
    "errors": ("errors", ErrorParams),
}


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
    return from_dict(
        read(name_or_path), profile=profile, robots=robots, seed=seed, max_time=max_time, controller=controller
    )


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
        named = ", ".join(_key("", key) for key in unknown)
        problems.append(f"unknown key(s) {named}; known keys are {', '.join(sorted(_TOP_KEYS))}")
    top = _top_level(data, problems, profile=profile, seed=seed, max_time=max_time)
    chosen = _profile(data, top["profile"], top["y0"], top["epsilon"], problems, controller)
    specs = _robots(data, robots, top["seed"], problems)
    try:
        brain = controllers.get(chosen.controller.name)
    except ValueError as error:
        problems.append(str(error))
        brain = None
    if specs and brain is not None:
        xs, headings = [spec.x for spec in specs], [spec.heading for spec in specs]
        problems.extend(brain.line_problems(xs, headings, chosen.sensors.laser, chosen.controller))
    if specs and top["initial_offset"] + top["epsilon"] == 0.0:
        problems.append("initial_offset + epsilon is 0: every y' starts at 0 and the flow never moves")
    if problems:
        raise ScenarioError("; ".join(problems))
    return Scenario(robots=specs, **{**top, "profile": _with_flow_gain(chosen, specs, data)})


def _top_level(
    data: dict[str, Any], problems: list[str], *, profile: str | None, seed: int | None, max_time: float | None
) -> dict[str, Any]:
    """The scenario's own top-level values (command-line overrides first), a problem noted for each bad one."""

    def number(key: str, default: float) -> float:
        value = data.get(key, default)
        message = settings.problem("", key, float, _TOP_NUMBERS[key], value)
        if message is not None:
            problems.append(message.lstrip("."))
            return default
        return float(value)

    name = data.get("name", "unnamed")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            problems.append(f"{key} must be a string, got {value!r}")
    profile_name = profile or data.get("profile", "lifelike")
    if not isinstance(profile_name, str) or profile_name not in PROFILES:
        problems.append(f"unknown profile {profile_name!r}: choose one of {', '.join(PROFILES)}")
        profile_name = "lifelike"
    y0, initial_offset, epsilon = number("y0", 0.0), number("initial_offset", 0.01), number("epsilon", 0.0)
    run_seed = seed if seed is not None else data.get("seed", 1)
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or not 0 <= run_seed <= UINT64_MAX:
        problems.append(f"seed must be an integer in [0, 2**64 - 1], got {run_seed!r}")
        run_seed = 1
    run_max_time = number("max_time", 900.0) if max_time is None else max_time
    if not (isinstance(run_max_time, int | float) and math.isfinite(run_max_time) and run_max_time > 0):
        problems.append(f"max_time must be a positive number of seconds, got {run_max_time!r}")
        run_max_time = 900.0
    return {
        "name": name,
        "description": description,
        "profile": profile_name,
        "y0": y0,
        "initial_offset": initial_offset,
        "epsilon": epsilon,
        "seed": run_seed,
        "max_time": float(run_max_time),
    }


def _profile(
    data: dict[str, Any], name: str, y0: float, epsilon: float, problems: list[str], controller: str | None = None
) -> Profile:
    """Profile `name` with the scenario's section overrides, the controller told the line, its sensors' noise,
    the tick, its body and its drive's bounds (and, given `controller`, that controller's name)."""
    base = PROFILES[name]()
    sections = {}
    for section, (attr, cls) in _SECTIONS.items():
        overrides = data.get(section, {})
        if not isinstance(overrides, dict):
            problems.append(f"[{section}] must be a table, got {overrides!r}")
            overrides = {}
        sections[attr] = _override(getattr(base, attr), cls, section, overrides, problems)
    sensors, body, control = sections["sensors"], sections["body"], sections["controller"]
    told = {
        "y0": y0,
        "epsilon": epsilon,
        "fiducial_range_noise": sensors.range_noise,
        "fiducial_bearing_noise": sensors.bearing_noise,
        # A controller plans with what its body can do: bounds above the drive's are clipped by the world unseen.
        "max_speed": min(control.max_speed, body.max_speed),
        "max_turn_rate": min(control.max_turn_rate, body.max_turn_rate),
        "tick": sections["world"].tick,
        "body_length": body.length,
        "body_width": body.width,
        **({"name": controller} if controller is not None else {}),
    }
    sections["controller"] = _replaced(sections["controller"], told, problems)
    return Profile(name=name, **sections)


def _with_flow_gain(profile: Profile, specs: tuple[RobotSpec, ...], data: dict[str, Any]) -> Profile:
    """`profile` with the flow's starting gain set from the spread of the start positions, where the profile
    ramps its gain (controller.flow_gain_rate > 0) and the scenario does not set controller.flow_gain_min.

    The flow's fastest rates, in its first phase, are about the spread of its spectrum, which is the spread of
    the start positions: the step of a tick is stiff in proportion to tick x gain x spread. At FLOW_STIFFNESS
    64 robots end at most 5.7 mm off their set over 20 seeds; at 0.063, 8.4 mm (docs/controllers.md). Called on a
    valid scenario only: the positions are distinct, so the spread is > 0.
    """
    controller = profile.controller
    overrides = data.get("controller")
    if controller.flow_gain_rate <= 0.0 or len(specs) < 2:
        return profile
    if isinstance(overrides, dict) and "flow_gain_min" in overrides:
        return profile
    spread = max(s.x for s in specs) - min(s.x for s in specs)
    gain = min(1.0, FLOW_STIFFNESS / (profile.world.tick * spread))
    return replace(profile, controller=replace(controller, flow_gain_min=gain))


def _replaced(base: Any, values: dict[str, Any], problems: list[str]) -> Any:
    """`base` with `values`, or `base` itself with a problem noted if they make it invalid (ControllerParams
    validates itself)."""
    try:
        return replace(base, **values)
    except ValueError as error:
        problems.append(str(error))
        return base


def _override(base: Any, cls: type, section: str, overrides: dict[str, Any], problems: list[str]) -> Any:
    """`base` with a section's `overrides`, each checked against its field's declaration before use."""
    known = settings.declared(cls)
    values = {}
    for key, value in overrides.items():
        if f"{section}.{key}" in _MOVED:
            problems.append(f"{section}.{key} is not a setting of its own: {_MOVED[f'{section}.{key}']}")
            continue
        if key not in known:
            problems.append(f"unknown key {_key(section, key)}; known keys are {', '.join(sorted(known))}")
            continue
        kind, rule = known[key]
        message = settings.problem(section, key, kind, rule, value)
        if message is not None:
            problems.append(message)
            continue
        values[key] = float(value) if kind is float else value
    return _replaced(base, values, problems)


def _robots(data: dict[str, Any], count: int | None, seed: int, problems: list[str]) -> tuple[RobotSpec, ...]:
    """The robots, checked against the wire's limit (ids 1..MAX_ROBOTS) before anything is made for them."""
    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_ROBOTS):
        problems.append(f"the number of robots must be in [1, {MAX_ROBOTS}], got {count!r}")
        return ()
    if "random" in data:
        spec = data["random"]
        if not isinstance(spec, dict):
            problems.append(f"[random] must be a table of {' and '.join(_RANDOM_KEYS)}, got {spec!r}")
            return ()
        unknown = sorted(set(spec) - set(_RANDOM_KEYS))
        if unknown:
            named = ", ".join(_key("random", key) for key in unknown)
            problems.append(f"unknown key(s) {named}; known keys are count, spacing")
            return ()
        n = count if count is not None else spec.get("count", 8)
        spacing = spec.get("spacing", 1.0)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_ROBOTS:
            problems.append(f"random.count must be an integer in [1, {MAX_ROBOTS}], got {n!r}")
            return ()
        if not (_finite(spacing) and spacing > 0 and _finite(float(spacing) * n)):
            problems.append(f"random.spacing must be a positive number (the line finite), got {spacing!r}")
            return ()
        order = np.random.default_rng(seed).permutation(n)
        return tuple(RobotSpec(id=rank + 1, x=float(order[rank]) * float(spacing)) for rank in range(n))
    listed = data.get("robots")
    if not isinstance(listed, list) or not listed:
        problems.append("a scenario needs either a robots list or a [random] table")
        return ()
    if len(listed) > MAX_ROBOTS:
        problems.append(f"a scenario holds at most {MAX_ROBOTS} robots, this one lists {len(listed)}")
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
        if not (_finite(x) and _finite(heading)):
            problems.append(f"robot {rid}: x and heading must be finite numbers, got x={x!r}, heading={heading!r}")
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


def _finite(value: Any) -> bool:
    """Whether `value` is a number (not a bool) that is a finite float (an integer too large for one is not)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def settings_table() -> list[str]:
    """The Markdown rows of every setting and what it takes (docs/scenarios.md shows them; a test keeps them)."""
    rows = ["| setting | takes |", "|---|---|"]
    rows += [f"| `{key}` | {rule.describe(float)} |" for key, rule in _TOP_NUMBERS.items()]
    for section, (_, cls) in _SECTIONS.items():
        for key, (kind, rule) in settings.declared(cls).items():
            if f"{section}.{key}" not in _MOVED:
                rows.append(f"| `{section}.{key}` | {rule.describe(kind)} |")
    return rows


def _key(section: str, key: str) -> str:
    """`section.key` as a message names it: quoted when the key is not a bare TOML key (it may hold a newline)."""
    bare = key.replace("_", "a").replace("-", "a")
    name = key if bare.isascii() and bare.isalnum() else repr(key)
    return f"{section}.{name}" if section else name
