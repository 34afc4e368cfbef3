"""The controller parameters on the wire (a `ClaimReply` carries them): a JSON object of every field of
`ControllerParams`, an infinite max_speed written "inf". The controller's `name` is left out when it is the
paper's (its default), the flow's gain schedule when it is none (gain 1 throughout), and the tick and body when
they are the lifelike profile's, so that such a run's params are the ones they were before controllers had names,
gains and bodies, and a robot that knows only the paper's controller at gain 1 refuses any other by its unknown
field."""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, Literal

import msgspec

from fallin.agents import settings
from fallin.agents.params import ControllerParams
from fallin.agents.wire.checks import check_bool, check_fields, check_float, check_int, check_str
from fallin.agents.wire.contract import INT64_MAX, MAX_PAYLOAD, WireError

PARAM_TYPES: dict[str, type] = {
    f.name: typing.get_type_hints(ControllerParams)[f.name] for f in fields(ControllerParams)
}
_NONFINITE = frozenset(name for name, (_, rule) in settings.declared(ControllerParams).items() if rule.infinite)
"""Parameters whose declared range takes inf (the ideal profile has no speed limit); they travel as
"inf"/"-inf"."""
_INFINITIES = {"inf": math.inf, "-inf": -math.inf}
LEFT_OUT_WHEN = {
    "name": "paper",
    "flow_gain_min": 1.0,
    "flow_gain_rate": 0.0,
    "tick": 0.1,
    "body_length": 0.44,
    "body_width": 0.38,
}
_ABSENT = object()
"""Parameters written only when they differ from these values (and read as these when absent)."""
if not set(PARAM_TYPES.values()) <= {float, int, bool, str}:  # pragma: no cover - a new kind of parameter
    raise TypeError(f"fallin.agents.wire cannot carry ControllerParams field types {PARAM_TYPES}")


def _value(name: str, value: Any, path: str, outgoing: bool) -> Any:
    kind = PARAM_TYPES[name]
    where = f"{path}.{name}"
    if kind is bool:
        return check_bool(value, where)
    if kind is str:
        return check_str(value, where, MAX_PAYLOAD)
    if kind is int:
        return check_int(value, where, -INT64_MAX - 1, INT64_MAX, outgoing=True)
    if name in _NONFINITE:
        if isinstance(value, str) and value in _INFINITIES:
            return value if outgoing else _INFINITIES[value]
        if isinstance(value, float) and math.isinf(value):
            return ("inf" if value > 0 else "-inf") if outgoing else value
    return check_float(value, where, None, None, outgoing=True)


def params_to_dict(params: ControllerParams) -> dict[str, Any]:
    """The JSON-ready dict of `params` (every field; an infinite max_speed as "inf")."""
    if not isinstance(params, ControllerParams):
        raise WireError(f"params: must be a ControllerParams, got {type(params).__name__}")
    return {
        name: _value(name, getattr(params, name), "params", outgoing=True)
        for name in PARAM_TYPES
        if LEFT_OUT_WHEN.get(name, _ABSENT) != getattr(params, name)
    }


def params_from_dict(data: Mapping[str, Any]) -> ControllerParams:
    """The ControllerParams of a dict made by `params_to_dict`: every field, of its type. WireError if not."""
    return load_params(data, "params")


def load_params(data: Any, path: str) -> ControllerParams:
    if isinstance(data, Mapping) and not isinstance(data, dict):
        data = dict(data)
    if isinstance(data, dict):
        data = {**LEFT_OUT_WHEN, **data}
    check_fields(data, path, tuple(PARAM_TYPES))
    values = {name: _value(name, data[name], path, outgoing=False) for name in PARAM_TYPES}
    try:
        return ControllerParams(**values)
    except ValueError as error:  # ControllerParams validates itself
        raise WireError(f"{path}: invalid controller parameters: {error}") from None


def check_params(value: Any, path: str, outgoing: bool) -> dict[str, Any]:
    """`value` (controller parameters as a dict) in the canonical form of `params_to_dict`."""
    return params_to_dict(load_params(value, path))


def _schema_type(name: str, kind: type) -> Any:
    if name in _NONFINITE:
        return float | Literal[tuple(_INFINITIES)]
    return kind


_SCHEMA_STRUCT = msgspec.defstruct(
    "ControllerParams",
    [(name, _schema_type(name, kind)) for name, kind in PARAM_TYPES.items() if name not in LEFT_OUT_WHEN]
    + [(name, _schema_type(name, PARAM_TYPES[name]), default) for name, default in LEFT_OUT_WHEN.items()],
    forbid_unknown_fields=True,
)
PARAMS_SCHEMA: dict[str, Any] = msgspec.json.schema(_SCHEMA_STRUCT)["$defs"]["ControllerParams"]
"""The JSON Schema of the parameters' dict (for `ClaimReply.params`)."""
PARAMS_SCHEMA.pop("title", None)
