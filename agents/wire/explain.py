"""Why a message breaks the contract, in the contract's words: a walk over a value beside the msgspec type
of its message, field by field in declaration order, that raises WireError at the first value out of bounds.

It runs only when msgspec has refused a message (or for a payload that is not in canonical form), because
msgspec's own errors neither name the value nor know two rules of the contract: every field is required on
the wire, even one with a Python default, and the free-form event detail and controller parameters.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import msgspec.inspect as mi

from fallin.agents.wire.checks import (
    check_bool,
    check_detail,
    check_fields,
    check_float,
    check_int,
    check_str,
)
from fallin.agents.wire.contract import EVENT_KINDS, MAX_LABEL, UINT64_MAX, WireError, kind, show
from fallin.agents.wire.messages import ClaimReply, Event
from fallin.agents.wire.params import check_params

FieldCheck = Callable[[Any, str, bool], Any]
FIELD_CHECKS: dict[tuple[type, str], FieldCheck] = {
    (Event, "kind"): lambda value, path, outgoing: check_str(value, path, MAX_LABEL, enum=EVENT_KINDS),
    (Event, "detail"): check_detail,
    (ClaimReply, "seed"): lambda value, path, outgoing: check_int(value, path, 0, UINT64_MAX, outgoing),
    (ClaimReply, "params"): check_params,
}
"""The fields msgspec cannot check alone or word as the contract does (free-form dicts, a uint64, the
event kinds in their order), and the check of each, which returns
the canonical value."""


@functools.cache
def struct_info(cls: type) -> mi.StructType:
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType), cls
    return info


def explain(value: Any, cls: type, path: str, outgoing: bool) -> None:
    """Raise WireError for the first value of `value` (a `cls` instance, or its decoded JSON object without
    "v" and "type") that breaks the contract; return if there is none."""
    _struct(value, struct_info(cls), path, outgoing)


def _struct(value: Any, info: mi.StructType, path: str, outgoing: bool) -> None:
    names = tuple(f.name for f in info.fields)
    if outgoing:
        if not isinstance(value, info.cls):
            raise WireError(f"{path}: must be a {info.cls.__name__}, got {type(value).__name__}")
        items = [(f, getattr(value, f.name)) for f in info.fields]
    else:
        check_fields(value, path, names)
        items = [(f, value[f.name]) for f in info.fields]
    for field, item in items:
        where = f"{path}.{field.name}"
        special = FIELD_CHECKS.get((info.cls, field.name))
        if special is not None:
            special(item, where, outgoing)
        else:
            _value(item, field.type, where, outgoing)


def _value(value: Any, info: mi.Type, path: str, outgoing: bool) -> None:
    if isinstance(info, mi.IntType):
        check_int(value, path, info.ge, info.le, outgoing)
    elif isinstance(info, mi.FloatType):
        check_float(value, path, info.ge, info.le, outgoing)
    elif isinstance(info, mi.BoolType):
        check_bool(value, path)
    elif isinstance(info, mi.StrType):
        check_str(value, path, info.max_length, pattern=info.pattern)
    elif isinstance(info, mi.UnionType):
        _optional(value, info, path, outgoing)
    elif isinstance(info, mi.VarTupleType):
        _array(value, info, path, outgoing)
    elif isinstance(info, mi.StructType):
        _struct(value, info, path, outgoing)
    else:  # pragma: no cover - a field type this walk does not know
        raise WireError(f"{path}: cannot check a value of type {info}")


def _optional(value: Any, info: mi.UnionType, path: str, outgoing: bool) -> None:
    """None, or a value of the one other type; a nullable float carries math.inf as null (a laser beam)."""
    (inner,) = [t for t in info.types if not isinstance(t, mi.NoneType)]
    if value is None or (outgoing and isinstance(inner, mi.FloatType) and value == float("inf")):
        return
    _value(value, inner, path, outgoing)


def _array(value: Any, info: mi.VarTupleType, path: str, outgoing: bool) -> None:
    if not isinstance(value, (list, tuple) if outgoing else list):
        raise WireError(f"{path}: must be an array, got {kind(value)} {show(value)}")
    if info.max_length is not None and len(value) > info.max_length:
        raise WireError(f"{path}: must have at most {info.max_length} items, got {len(value)}")
    for i, item in enumerate(value):
        _value(item, info.item_type, f"{path}[{i}]", outgoing)
