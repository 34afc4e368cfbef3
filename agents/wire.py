"""The wire contract: the messages a robot receives and sends.

Everything a robot is allowed to know arrives in an `Observation`: its own y and heading (it is localised
in y and orientation only), the fiducials it can see, its laser scan and the time. It never learns its own
x nor anybody's position. It answers with a `Command` in its body frame, and reports a `Status`.

This module owns the whole contract: the zenoh key expressions of a run (`Keys`), the JSON codec (`encode`,
`decode`) and the JSON Schemas of every message (`SCHEMAS`). Nothing else builds a key string or a payload by
hand. A payload is compact UTF-8 JSON `{"v": WIRE_VERSION, "type": <type name>, ...fields}`; floats are written
with Python's repr, so they round-trip exactly, and a laser beam without a return (math.inf) is written as null.
`decode` validates strictly and raises only `WireError`, whatever the bytes.
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from agents.params import ControllerParams

WIRE_VERSION = 1

ROOT = "fallin"
"""The first chunk of every key expression."""
MAX_ROBOTS = 1024
"""Robot ids are 1..MAX_ROBOTS; no list of robots, fiducials or ids is longer."""
MAX_PAYLOAD = 256 * 1024
"""Largest payload `decode` accepts (bytes); a 64-robot observation with a 180-beam scan is about 4 KiB."""
MAX_LASER_SAMPLES = 4096
MAX_LABEL = 32
"""Longest status role or state string."""
MAX_SPEED = 100.0
"""Bound on |linear| and |lateral| of a command (m/s)."""
MAX_TURN = 100.0
"""Bound on |angular| of a command (rad/s)."""
MAX_ANGLE = 2.0 * math.pi
"""Bearings, headings and scan angles lie within [-MAX_ANGLE, MAX_ANGLE]."""
MAX_DETAIL_DEPTH = 32
"""Deepest nesting of arrays and objects inside an event's detail."""
RUN_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"
"""A run name: one zenoh chunk, no wildcards, no '$', no '/'."""
EVENT_KINDS = ("started", "robot_joined", "robot_lost", "converged", "finished")
"""Kinds of `Event`; "finished" carries the run summary in its detail."""

_INT64_MAX = 2**63 - 1
_UINT64_MAX = 2**64 - 1
_RUN_RE = re.compile(RUN_PATTERN)
_ID_RE = re.compile(r"[1-9][0-9]{0,3}")
_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


class WireError(ValueError):
    """A message that breaks the wire contract: malformed bytes, a bad key, or a value out of range."""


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


@dataclass(frozen=True)
class Event:
    """Something that happened to the run at tick `tick` (time `t`): one of EVENT_KINDS, about robot `robot`
    when it concerns one. `detail` is free-form JSON (a "finished" event carries the run summary); its arrays
    decode as lists."""

    kind: str
    tick: int
    t: float
    robot: int | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise WireError(f"event kind must be one of {', '.join(EVENT_KINDS)}; got {_show(self.kind)}")
        if not isinstance(self.detail, dict):
            raise WireError(f"event detail must be a dict, got {_kind(self.detail)}")


@dataclass(frozen=True)
class ClaimRequest:
    """A robot asks the world for an id: `robot`, or any free one when None."""

    robot: int | None = None


@dataclass(frozen=True)
class ClaimReply:
    """The world grants robot id `robot` in run `run`, with the run's seed and the controller parameters
    (`params`, as made by `params_to_dict`)."""

    robot: int
    run: str
    seed: int
    params: dict[str, Any]

    def controller_params(self) -> ControllerParams:
        """The controller parameters carried by this reply."""
        return params_from_dict(self.params)


# --------------------------------------------------------------------------------------------- key expressions


def check_run(run: str) -> str:
    """`run` if it is a valid run name (RUN_PATTERN), else WireError."""
    if not isinstance(run, str) or not _RUN_RE.fullmatch(run):
        raise WireError(f"run name must match {RUN_PATTERN} (letters, digits, '_', '.', '-'), got {_show(run)}")
    return run


def check_robot_id(robot_id: int) -> int:
    """`robot_id` if it is a valid robot id (an int in 1..MAX_ROBOTS), else WireError."""
    if isinstance(robot_id, bool) or not isinstance(robot_id, int):
        raise WireError(f"robot id must be an integer, got {_kind(robot_id)} {_show(robot_id)}")
    if not 1 <= robot_id <= MAX_ROBOTS:
        raise WireError(f"robot id must be in [1, {MAX_ROBOTS}], got {robot_id}")
    return robot_id


_ROBOT_KINDS = {"obs": "obs", "cmd": "cmd", "status": "status"}
_WORLD_KINDS = {"state": "world_state", "events": "event", "claim": "claim_reply"}


@dataclass(frozen=True)
class Keys:
    """The zenoh key expressions of one run, all under "fallin/<run>"."""

    run: str

    def __post_init__(self) -> None:
        check_run(self.run)

    @property
    def prefix(self) -> str:
        """The root of this run: "fallin/<run>"."""
        return f"{ROOT}/{self.run}"

    @property
    def all(self) -> str:
        """Everything of this run: "fallin/<run>/**"."""
        return f"{self.prefix}/**"

    def obs(self, robot_id: int) -> str:
        """Observations for a robot (world -> robot)."""
        return self._robot(robot_id, "obs")

    def cmd(self, robot_id: int) -> str:
        """Commands from a robot (robot -> world)."""
        return self._robot(robot_id, "cmd")

    def status(self, robot_id: int) -> str:
        """Status reports from a robot."""
        return self._robot(robot_id, "status")

    @property
    def obs_any(self) -> str:
        return f"{self.prefix}/robot/*/obs"

    @property
    def cmd_any(self) -> str:
        return f"{self.prefix}/robot/*/cmd"

    @property
    def status_any(self) -> str:
        return f"{self.prefix}/robot/*/status"

    @property
    def world_state(self) -> str:
        """Ground truth after each tick (`WorldState`)."""
        return f"{self.prefix}/world/state"

    @property
    def world_events(self) -> str:
        """Run events (`Event`)."""
        return f"{self.prefix}/world/events"

    @property
    def world_claim(self) -> str:
        """The world's queryable for ids: the query carries a `ClaimRequest`, the reply a `ClaimReply`."""
        return f"{self.prefix}/world/claim"

    @property
    def alive_world(self) -> str:
        """Liveliness token of the world server."""
        return f"{self.prefix}/alive/world"

    def alive_robot(self, robot_id: int) -> str:
        """Liveliness token of one robot."""
        return f"{self.prefix}/alive/robot/{check_robot_id(robot_id)}"

    @property
    def alive_robots(self) -> str:
        return f"{self.prefix}/alive/robot/*"

    def robot_of(self, key: str) -> int | None:
        """The robot id in a per-robot key of this run (obs, cmd, status, alive/robot), else None."""
        parts = self._parts(key)
        if parts is None:
            return None
        if len(parts) == 3 and parts[0] == "robot" and parts[2] in _ROBOT_KINDS:
            return _parse_id(parts[1])
        if len(parts) == 3 and parts[:2] == ["alive", "robot"]:
            return _parse_id(parts[2])
        return None

    def channel_kind(self, key: str) -> str | None:
        """The type name (a key of SCHEMAS) of the messages on a key of this run, else None. A '*' in place of
        the robot id is accepted. Liveliness keys carry no message: None (see `is_alive`)."""
        parts = self._parts(key)
        if parts is None or len(parts) not in (2, 3):
            return None
        if len(parts) == 3 and parts[0] == "robot" and (parts[1] == "*" or _parse_id(parts[1]) is not None):
            return _ROBOT_KINDS.get(parts[2])
        if len(parts) == 2 and parts[0] == "world":
            return _WORLD_KINDS.get(parts[1])
        return None

    def is_alive(self, key: str) -> bool:
        """Whether `key` is a liveliness key of this run (the world's, or a robot's)."""
        parts = self._parts(key)
        if parts == ["alive", "world"]:
            return True
        if parts is None or len(parts) != 3 or parts[:2] != ["alive", "robot"]:
            return False
        return parts[2] == "*" or _parse_id(parts[2]) is not None

    def _robot(self, robot_id: int, leaf: str) -> str:
        return f"{self.prefix}/robot/{check_robot_id(robot_id)}/{leaf}"

    def _parts(self, key: object) -> list[str] | None:
        """The chunks of `key` after "fallin/<run>/", or None if it is not under this run."""
        text = str(key)  # also takes a zenoh.KeyExpr
        start = self.prefix + "/"
        if not text.startswith(start):
            return None
        return text[len(start) :].split("/")


def _parse_id(chunk: str) -> int | None:
    if not _ID_RE.fullmatch(chunk):
        return None
    value = int(chunk)
    return value if value <= MAX_ROBOTS else None


# ------------------------------------------------------------------------------------------------ value specs


def _kind(value: object) -> str:
    """The JSON name of a value's type (the Python name when it has none)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list | tuple):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _show(value: object, limit: int = 60) -> str:
    """A short repr for error messages."""
    try:
        text = repr(value)
    except Exception:  # a foreign object with a broken __repr__
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_text(value: str, path: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise WireError(f"{path}: must be valid Unicode (no lone surrogates), got {_show(value)}") from None
    return value


class _Spec:
    """How one value travels: `dump` validates a Python value and makes it JSON-ready, `load` validates a
    decoded JSON value and makes the Python value, `schema` is its JSON Schema."""

    def dump(self, value: Any, path: str) -> Any:
        raise NotImplementedError

    def load(self, value: Any, path: str) -> Any:
        raise NotImplementedError

    def schema(self) -> dict[str, Any]:
        raise NotImplementedError


class _Int(_Spec):
    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi = lo, hi

    def _check(self, value: int, path: str) -> int:
        if not self.lo <= value <= self.hi:
            raise WireError(f"{path}: must be in [{self.lo}, {self.hi}], got {_show(value)}")
        return value

    def dump(self, value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise WireError(f"{path}: must be an integer, got {_kind(value)} {_show(value)}")
        return self._check(int(value), path)

    def load(self, value: Any, path: str) -> int:
        if type(value) is not int:
            raise WireError(f"{path}: must be an integer, got {_kind(value)} {_show(value)}")
        return self._check(value, path)

    def schema(self) -> dict[str, Any]:
        return {"type": "integer", "minimum": self.lo, "maximum": self.hi}


class _Float(_Spec):
    def __init__(self, lo: float | None = None, hi: float | None = None) -> None:
        self.lo, self.hi = lo, hi

    def _check(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise WireError(f"{path}: must be a number, got {_kind(value)} {_show(value)}")
        try:
            number = float(value)
        except (OverflowError, ValueError, TypeError):
            raise WireError(f"{path}: must be a finite number, got {_show(value)}") from None
        if not math.isfinite(number):
            raise WireError(f"{path}: must be finite, got {_show(number)}")
        if self.lo is not None and number < self.lo:
            raise WireError(f"{path}: must be >= {self.lo!r}, got {number!r}")
        if self.hi is not None and number > self.hi:
            raise WireError(f"{path}: must be <= {self.hi!r}, got {number!r}")
        return number

    dump = _check

    def load(self, value: Any, path: str) -> float:
        if type(value) not in (int, float):
            raise WireError(f"{path}: must be a number, got {_kind(value)} {_show(value)}")
        return self._check(value, path)

    def schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "number"}
        if self.lo is not None:
            out["minimum"] = self.lo
        if self.hi is not None:
            out["maximum"] = self.hi
        return out


class _Range(_Spec):
    """One laser range: a finite number >= 0, or math.inf (no return) travelling as null."""

    def dump(self, value: Any, path: str) -> float | None:
        if isinstance(value, float) and value == math.inf:
            return None
        return _Float(lo=0.0).dump(value, path)

    def load(self, value: Any, path: str) -> float:
        if value is None:
            return math.inf
        return _Float(lo=0.0).load(value, path)

    def schema(self) -> dict[str, Any]:
        return {"type": ["number", "null"], "minimum": 0.0}


class _Bool(_Spec):
    def dump(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            raise WireError(f"{path}: must be a boolean, got {_kind(value)} {_show(value)}")
        return value

    load = dump

    def schema(self) -> dict[str, Any]:
        return {"type": "boolean"}


class _Str(_Spec):
    def __init__(self, max_length: int, enum: tuple[str, ...] | None = None, pattern: str | None = None) -> None:
        self.max_length, self.enum = max_length, enum
        self.pattern = re.compile(pattern) if pattern else None

    def dump(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise WireError(f"{path}: must be a string, got {_kind(value)} {_show(value)}")
        _check_text(value, path)
        if self.enum is not None and value not in self.enum:
            raise WireError(f"{path}: must be one of {', '.join(self.enum)}; got {_show(value)}")
        if len(value) > self.max_length:
            raise WireError(f"{path}: must be at most {self.max_length} characters, got {len(value)}")
        if self.pattern is not None and not self.pattern.fullmatch(value):
            raise WireError(f"{path}: must match {self.pattern.pattern}, got {_show(value)}")
        return value

    load = dump

    def schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "string", "maxLength": self.max_length}
        if self.enum is not None:
            out["enum"] = list(self.enum)
        if self.pattern is not None:
            out["pattern"] = f"^{self.pattern.pattern}$"
        return out


class _Optional(_Spec):
    """The inner value, or None travelling as null."""

    def __init__(self, inner: _Spec) -> None:
        self.inner = inner

    def dump(self, value: Any, path: str) -> Any:
        return None if value is None else self.inner.dump(value, path)

    def load(self, value: Any, path: str) -> Any:
        return None if value is None else self.inner.load(value, path)

    def schema(self) -> dict[str, Any]:
        out = self.inner.schema()
        out["type"] = [out["type"], "null"]
        if "enum" in out:
            out["enum"] = [*out["enum"], None]
        return out


class _Array(_Spec):
    """A tuple (a list or tuple on the way out) travelling as a JSON array."""

    def __init__(self, item: _Spec, max_items: int) -> None:
        self.item, self.max_items = item, max_items

    def _items(self, value: Any, path: str, accepted: tuple[type, ...]) -> Any:
        if not isinstance(value, accepted):
            raise WireError(f"{path}: must be an array, got {_kind(value)} {_show(value)}")
        if len(value) > self.max_items:
            raise WireError(f"{path}: must have at most {self.max_items} items, got {len(value)}")
        return value

    def dump(self, value: Any, path: str) -> list[Any]:
        return [self.item.dump(v, f"{path}[{i}]") for i, v in enumerate(self._items(value, path, (list, tuple)))]

    def load(self, value: Any, path: str) -> tuple[Any, ...]:
        return tuple(self.item.load(v, f"{path}[{i}]") for i, v in enumerate(self._items(value, path, (list,))))

    def schema(self) -> dict[str, Any]:
        return {"type": "array", "items": self.item.schema(), "maxItems": self.max_items}


def _fields_in(value: Any, path: str, names: tuple[str, ...]) -> None:
    """Check that the JSON object `value` has exactly the fields `names`."""
    if not isinstance(value, dict):
        raise WireError(f"{path}: must be an object, got {_kind(value)} {_show(value)}")
    for name in names:
        if name not in value:
            raise WireError(f"{path}: missing field {name!r}")
    for name in value:
        if name not in names:
            raise WireError(f"{path}: unknown field {_show(name)}")


class _Record(_Spec):
    """A dataclass travelling as a JSON object of all its fields, in declaration order."""

    def __init__(self, cls: type, specs: dict[str, _Spec]) -> None:
        assert tuple(specs) == tuple(f.name for f in fields(cls)), cls
        self.cls, self.specs = cls, specs
        self.names = tuple(specs)

    def dump(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, self.cls):
            raise WireError(f"{path}: must be a {self.cls.__name__}, got {type(value).__name__}")
        return {name: spec.dump(getattr(value, name), f"{path}.{name}") for name, spec in self.specs.items()}

    def load(self, value: Any, path: str) -> Any:
        _fields_in(value, path, self.names)
        return self.cls(**{name: spec.load(value[name], f"{path}.{name}") for name, spec in self.specs.items()})

    def properties(self) -> dict[str, Any]:
        return {name: spec.schema() for name, spec in self.specs.items()}

    def schema(self) -> dict[str, Any]:
        return {
            "type": "object",
            "properties": self.properties(),
            "required": list(self.names),
            "additionalProperties": False,
        }


class _Json(_Spec):
    """A free-form JSON object (an event's detail): string keys, finite numbers, at most MAX_DETAIL_DEPTH deep."""

    def _value(self, value: Any, path: str, depth: int, outgoing: bool) -> Any:
        if value is None or isinstance(value, bool):
            return value
        if isinstance(value, str):
            return _check_text(value, path)
        if isinstance(value, numbers.Integral):
            return int(value)
        if isinstance(value, float):
            if not math.isfinite(value):
                raise WireError(f"{path}: must be finite, got {value!r}")
            return float(value)
        if isinstance(value, list) or (outgoing and isinstance(value, tuple)):
            if depth >= MAX_DETAIL_DEPTH:
                raise WireError(f"{path}: nested deeper than {MAX_DETAIL_DEPTH}")
            return [self._value(v, f"{path}[{i}]", depth + 1, outgoing) for i, v in enumerate(value)]
        if isinstance(value, dict):
            if depth >= MAX_DETAIL_DEPTH:
                raise WireError(f"{path}: nested deeper than {MAX_DETAIL_DEPTH}")
            out = {}
            for key, item in value.items():
                if not isinstance(key, str):
                    raise WireError(f"{path}: object keys must be strings, got {_kind(key)} {_show(key)}")
                _check_text(key, path)
                out[key] = self._value(item, f"{path}.{key}", depth + 1, outgoing)
            return out
        raise WireError(f"{path}: not a JSON value: {type(value).__name__} {_show(value)}")

    def dump(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise WireError(f"{path}: must be an object, got {_kind(value)} {_show(value)}")
        return self._value(value, path, 0, outgoing=True)

    def load(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise WireError(f"{path}: must be an object, got {_kind(value)} {_show(value)}")
        return self._value(value, path, 0, outgoing=False)

    def schema(self) -> dict[str, Any]:
        return {"type": "object"}


# ------------------------------------------------------------------------------------------ controller params

_PARAM_TYPES: dict[str, type] = {
    f.name: typing.get_type_hints(ControllerParams)[f.name] for f in fields(ControllerParams)
}
_PARAM_NONFINITE = frozenset({"max_speed"})
"""Parameters that may legitimately be infinite (the ideal profile has no speed limit); they travel as
"inf"/"-inf"."""
_INFINITIES = {"inf": math.inf, "-inf": -math.inf}
if not set(_PARAM_TYPES.values()) <= {float, int, bool, str}:  # pragma: no cover - a new kind of parameter
    raise TypeError(f"agents.wire cannot carry ControllerParams field types {_PARAM_TYPES}")


def _param_value(name: str, value: Any, path: str, outgoing: bool) -> Any:
    kind = _PARAM_TYPES[name]
    where = f"{path}.{name}"
    if kind is bool:
        return _Bool().dump(value, where)
    if kind is str:
        return _Str(MAX_PAYLOAD).dump(value, where)
    if kind is int:
        return _Int(-_INT64_MAX - 1, _INT64_MAX).dump(value, where)
    if name in _PARAM_NONFINITE:
        if isinstance(value, str) and value in _INFINITIES:
            return value if outgoing else _INFINITIES[value]
        if isinstance(value, float) and math.isinf(value):
            return ("inf" if value > 0 else "-inf") if outgoing else value
    return _Float().dump(value, where)


def params_to_dict(params: ControllerParams) -> dict[str, Any]:
    """The JSON-ready dict of `params` (every field; an infinite max_speed as "inf"). WireError if invalid."""
    if not isinstance(params, ControllerParams):
        raise WireError(f"params: must be a ControllerParams, got {type(params).__name__}")
    return {name: _param_value(name, getattr(params, name), "params", outgoing=True) for name in _PARAM_TYPES}


def params_from_dict(data: Mapping[str, Any]) -> ControllerParams:
    """The ControllerParams of a dict made by `params_to_dict`: every field, of its type. WireError if not."""
    return _params_load(data, "params")


def _params_load(data: Any, path: str) -> ControllerParams:
    if isinstance(data, Mapping) and not isinstance(data, dict):
        data = dict(data)
    _fields_in(data, path, tuple(_PARAM_TYPES))
    values = {name: _param_value(name, data[name], path, outgoing=False) for name in _PARAM_TYPES}
    try:
        return ControllerParams(**values)
    except ValueError as error:  # ControllerParams validates itself
        raise WireError(f"{path}: invalid controller parameters: {error}") from None


class _Params(_Spec):
    """Controller parameters as a dict; travels in the canonical form of `params_to_dict`."""

    def dump(self, value: Any, path: str) -> dict[str, Any]:
        return params_to_dict(_params_load(value, path))

    load = dump

    def schema(self) -> dict[str, Any]:
        properties: dict[str, Any] = {}
        for name, kind in _PARAM_TYPES.items():
            if kind is bool:
                properties[name] = {"type": "boolean"}
            elif kind is str:
                properties[name] = {"type": "string"}
            elif kind is int:
                properties[name] = {"type": "integer"}
            elif name in _PARAM_NONFINITE:
                properties[name] = {"anyOf": [{"type": "number"}, {"enum": list(_INFINITIES)}]}
            else:
                properties[name] = {"type": "number"}
        return {
            "type": "object",
            "properties": properties,
            "required": list(_PARAM_TYPES),
            "additionalProperties": False,
        }


# ------------------------------------------------------------------------------------------------ the messages

_ROBOT = _Int(1, MAX_ROBOTS)
_TICK = _Int(0, _INT64_MAX)
_TIME = _Float(lo=0.0)
_ANGLE = _Float(-MAX_ANGLE, MAX_ANGLE)
_FINITE = _Float()

_FIDUCIAL = _Record(Fiducial, {"id": _ROBOT, "range": _Float(lo=0.0), "bearing": _ANGLE})
_LASER = _Record(
    LaserScan,
    {
        "angle_min": _ANGLE,
        "angle_increment": _ANGLE,
        "range_max": _Float(lo=0.0),
        "ranges": _Array(_Range(), MAX_LASER_SAMPLES),
    },
)
_TRUTH = _Record(
    RobotTruth,
    {
        "id": _ROBOT,
        "x": _FINITE,
        "y": _FINITE,
        "heading": _ANGLE,
        "vx": _FINITE,
        "vy": _FINITE,
        "omega": _FINITE,
        "active": _Bool(),
    },
)

_RECORDS: dict[str, _Record] = {
    "obs": _Record(
        Observation,
        {
            "robot": _ROBOT,
            "tick": _TICK,
            "t": _TIME,
            "y": _FINITE,
            "heading": _ANGLE,
            "fiducials": _Array(_FIDUCIAL, MAX_ROBOTS),
            "laser": _Optional(_LASER),
        },
    ),
    "cmd": _Record(
        Command,
        {
            "robot": _ROBOT,
            "tick": _TICK,
            "linear": _Float(-MAX_SPEED, MAX_SPEED),
            "lateral": _Float(-MAX_SPEED, MAX_SPEED),
            "angular": _Float(-MAX_TURN, MAX_TURN),
        },
    ),
    "status": _Record(
        Status,
        {
            "robot": _ROBOT,
            "tick": _TICK,
            "role": _Str(MAX_LABEL),
            "state": _Str(MAX_LABEL),
            "seen": _Array(_ROBOT, MAX_ROBOTS),
        },
    ),
    "world_state": _Record(
        WorldState,
        {"tick": _TICK, "t": _TIME, "robots": _Array(_TRUTH, MAX_ROBOTS), "collisions": _Int(0, _INT64_MAX)},
    ),
    "event": _Record(
        Event,
        {
            "kind": _Str(MAX_LABEL, enum=EVENT_KINDS),
            "tick": _TICK,
            "t": _TIME,
            "robot": _Optional(_ROBOT),
            "detail": _Json(),
        },
    ),
    "claim_request": _Record(ClaimRequest, {"robot": _Optional(_ROBOT)}),
    "claim_reply": _Record(
        ClaimReply,
        {"robot": _ROBOT, "run": _Str(64, pattern=RUN_PATTERN), "seed": _Int(0, _UINT64_MAX), "params": _Params()},
    ),
}

MESSAGE_TYPES: dict[str, type] = {name: record.cls for name, record in _RECORDS.items()}
"""Type name -> message class, for every top-level message."""
_NAMES: dict[type, str] = {cls: name for name, cls in MESSAGE_TYPES.items()}


def type_name(message: object) -> str:
    """The wire type name of a message ("obs", "cmd", ...); WireError if it is not a top-level message."""
    name = _NAMES.get(type(message))
    if name is None:
        raise WireError(f"not a wire message: {type(message).__name__}")
    return name


def encode(message: object) -> bytes:
    """`message` as compact UTF-8 JSON in the wire envelope; WireError if any value breaks the contract."""
    name = type_name(message)
    body = _RECORDS[name].dump(message, name)
    envelope = {"v": WIRE_VERSION, "type": name, **body}
    try:
        text = json.dumps(envelope, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
        return text.encode("utf-8")
    except (ValueError, TypeError, UnicodeEncodeError, RecursionError) as exc:  # pragma: no cover - dump checked
        raise WireError(f"{name}: cannot encode: {exc}") from None


def _reject_constant(token: str) -> Any:
    raise WireError(f"non-finite number {token} is not allowed")


def _parse_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise WireError(f"non-finite number {_show(token)} is not allowed (out of float range)")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise WireError(f"duplicate key {_show(key)} in JSON object")
        out[key] = value
    return out


def decode(payload: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """The message in `payload`, strictly validated; if `expected` (a message class) is given, the message
    must be of that type. Raises WireError, and nothing else, for any payload that breaks the contract."""
    if expected is not None and (not isinstance(expected, type) or expected not in _NAMES):
        raise WireError(f"expected must be a message type, got {_show(expected)}")
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise WireError(f"payload must be bytes, bytearray or memoryview, got {type(payload).__name__}")
    try:
        size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
        if size > MAX_PAYLOAD:
            raise WireError(f"payload too large: {size} bytes > MAX_PAYLOAD {MAX_PAYLOAD}")
        data = bytes(payload)
    except (ValueError, TypeError, BufferError) as exc:  # a released memoryview
        if isinstance(exc, WireError):
            raise
        raise WireError(f"payload cannot be read: {exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError(f"payload is not valid UTF-8: {exc}") from None
    try:
        obj = json.loads(
            text, parse_constant=_reject_constant, parse_float=_parse_float, object_pairs_hook=_no_duplicates
        )
    except WireError:
        raise
    except RecursionError:
        raise WireError("payload is not valid JSON: nested too deeply") from None
    except ValueError as exc:
        raise WireError(f"payload is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise WireError(f"message must be a JSON object, got {_kind(obj)}")
    if "v" not in obj:
        raise WireError("message has no wire version field 'v'")
    version = obj.pop("v")
    if type(version) is not int or version != WIRE_VERSION:
        raise WireError(f"unsupported wire version {_show(version)} (this side speaks {WIRE_VERSION})")
    if "type" not in obj:
        raise WireError("message has no 'type' field")
    name = obj.pop("type")
    if not isinstance(name, str) or name not in _RECORDS:
        raise WireError(f"unknown message type {_show(name)}")
    if expected is not None and _NAMES[expected] != name:
        raise WireError(f"expected a {_NAMES[expected]!r} message, got {name!r}")
    return _RECORDS[name].load(obj, name)


# ------------------------------------------------------------------------------------------------ JSON Schemas


def _message_schema(name: str) -> dict[str, Any]:
    record = _RECORDS[name]
    doc = (record.cls.__doc__ or "").strip().split("\n\n")[0]
    return {
        "$schema": _SCHEMA_DIALECT,
        "$id": f"urn:fallin:wire:v{WIRE_VERSION}:{name}",
        "title": f"fallin.{name}",
        "description": " ".join(doc.split()),
        "type": "object",
        "properties": {
            "v": {"type": "integer", "const": WIRE_VERSION},
            "type": {"type": "string", "const": name},
            **record.properties(),
        },
        "required": ["v", "type", *record.names],
        "additionalProperties": False,
    }


SCHEMAS: dict[str, dict[str, Any]] = {name: _message_schema(name) for name in _RECORDS}
"""Type name -> JSON Schema (draft 2020-12) of the payload `encode` emits for it."""


def schema_for(type_name: str) -> dict[str, Any]:
    """A copy of the JSON Schema of a message type; WireError for an unknown type name."""
    if type_name not in SCHEMAS:
        raise WireError(f"unknown message type {_show(type_name)}")
    return copy.deepcopy(SCHEMAS[type_name])


def schema_bytes(type_name: str) -> bytes:
    """The JSON Schema of a message type as compact UTF-8 JSON (for an MCAP schema, encoding "jsonschema")."""
    return json.dumps(schema_for(type_name), separators=(",", ":"), ensure_ascii=False).encode("utf-8")


def json_safe(value: Any) -> Any:
    """`value` (nested dicts, lists, numbers) with every non-finite float made None, so that it fits an
    Event's detail, which carries finite numbers only."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(item) for item in value]
    return value
