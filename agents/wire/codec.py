"""The JSON codec of the wire: `encode` and `decode`, on msgspec.

A payload is compact UTF-8 JSON `{"v": WIRE_VERSION, "type": <type name>, ...fields}` with every field
present, in declaration order. Floats are written as Python's repr writes them (so they round-trip exactly and
read the same in every process), a laser beam without a return (math.inf) as null. These are the bytes of wire
version 2 (tests/test_wire_golden.py pins them); `decode` also reads version 1 (`contract.READABLE_VERSIONS`).

msgspec writes the shortest round-trip digits, as repr does, but lays out some exponents differently (1e-7
for 1e-07, 1e16 for 1e+16, 0.00001 for 1e-05); `_repr_floats` rewrites those tokens, which is safe only in a
payload whose strings cannot hold digits. A message type with floats and free text (an event, a claim reply)
is rare, and is written by the standard library's json instead.

`decode` takes a payload in that canonical form by the fast path: msgspec decodes and validates it, and
re-encoding must give the same bytes (which also rules out a duplicated key, which msgspec would take
silently). Any other payload goes the strict way: the standard library parses it (rejecting duplicate keys
and non-finite numbers), `explain` checks it with the contract's reasons, msgspec builds the message.
`decode` raises only WireError, whatever the bytes.
"""

from __future__ import annotations

import json
import math
import numbers
import re
from typing import Any, Union

import msgspec
import msgspec.inspect as mi

from fallin.agents.wire.contract import (
    ADDED_FIELDS,
    MAX_PAYLOAD,
    READABLE_VERSIONS,
    WIRE_VERSION,
    WireError,
    kind,
    show,
)
from fallin.agents.wire.explain import FIELD_CHECKS, explain, struct_info
from fallin.agents.wire.messages import MESSAGE_TYPES

_NAMES: dict[type, str] = {cls: name for name, cls in MESSAGE_TYPES.items()}
_PREFIX = b'{"v":%d,' % WIRE_VERSION


def _number(value: Any) -> Any:
    """msgspec's enc_hook: numbers of other kinds (numpy's) travel as the int or float they are."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise TypeError(f"not a JSON value: {type(value).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=_number)
_DECODER = msgspec.json.Decoder(Union[tuple(MESSAGE_TYPES.values())])  # noqa: UP007 - a runtime tuple


def _kinds(info: mi.Type, seen: set[type]) -> set[type]:
    """The msgspec type-info classes under `info` (the field types of a message, recursively)."""
    if isinstance(info, mi.StructType):
        if info.cls in seen:
            return set()
        seen.add(info.cls)
        return set().union(*(_kinds(f.type, seen) for f in info.fields))
    if isinstance(info, mi.UnionType):
        return set().union(*(_kinds(t, seen) for t in info.types))
    if isinstance(info, mi.VarTupleType):
        return _kinds(info.item_type, seen)
    return {type(info)}


def _writer(cls: type) -> str:
    kinds = _kinds(struct_info(cls), set())
    free = {mi.DictType, mi.AnyType}  # free-form JSON may hold floats and any text
    if not kinds & {mi.FloatType, *free}:
        return "msgspec"
    return "stdlib" if kinds & {mi.StrType, mi.LiteralType, *free} else "rewrite"


_WRITERS = {name: _writer(cls) for name, cls in MESSAGE_TYPES.items()}
"""How each type is written: by msgspec as is (no floats), by msgspec with `_repr_floats` (floats, no free
text), or by the standard library (floats and free text)."""

_ODD_EXPONENT = re.compile(rb"e(?:[0-9]|-[0-9](?![0-9]))")
_POSITIVE_EXPONENT = re.compile(rb"e(?=[0-9])")
_SHORT_EXPONENT = re.compile(rb"e-(?=[0-9](?![0-9]))")
_FIFTH = re.compile(rb"0\.0000[0-9]+")


def _fifth(match: re.Match[bytes]) -> bytes:
    start = match.start()
    if start and match.string[start - 1 : start].isdigit():  # 10.00001 is no 1e-05
        return match.group()
    return repr(float(match.group())).encode()


def _repr_floats(data: bytes) -> bytes:
    """`data` (msgspec's JSON of a message without free text) with its floats laid out as repr lays them out."""
    if _ODD_EXPONENT.search(data) is not None:
        data = _SHORT_EXPONENT.sub(b"e-0", _POSITIVE_EXPONENT.sub(b"e+", data))
    return _FIFTH.sub(_fifth, data) if b"0.0000" in data else data


def _text(message: Any, name: str) -> bytes:
    """The payload of a valid message."""
    writer = _WRITERS[name]
    if writer == "stdlib":
        body = msgspec.to_builtins(message, enc_hook=_number)
        text = json.dumps({"v": WIRE_VERSION, **body}, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
        return text.encode("utf-8")
    data = _PREFIX + _ENCODER.encode(message)[1:]
    return _repr_floats(data) if writer == "rewrite" else data


def type_name(message: object) -> str:
    """The wire type name of a message ("obs", "cmd", ...); WireError if it is not a top-level message."""
    name = _NAMES.get(type(message))
    if name is None:
        raise WireError(f"not a wire message: {type(message).__name__}")
    return name


def _with_field_checks(message: Any, source: Any, name: str, outgoing: bool) -> Any:
    """`message` with its free-form fields (taken from `source`) checked and in canonical form."""
    cls = type(message)
    changes = {
        field: check(getattr(source, field) if outgoing else source[field], f"{name}.{field}", outgoing)
        for (owner, field), check in FIELD_CHECKS.items()
        if owner is cls
    }
    return msgspec.structs.replace(message, **changes) if changes else message


_MSGSPEC_ERRORS = (msgspec.MsgspecError, TypeError, ValueError, OverflowError, UnicodeEncodeError, RecursionError)


def encode(message: object) -> bytes:
    """`message` as compact UTF-8 JSON in the wire envelope; WireError if any value breaks the contract."""
    name = type_name(message)
    cls = type(message)
    try:
        # to_builtins then convert: msgspec's validation of a Python value, which also makes ints in float
        # fields floats and lists tuples, so that equal messages give equal bytes.
        canonical = msgspec.convert(msgspec.to_builtins(message, enc_hook=_number), cls)
        canonical = _with_field_checks(canonical, message, name, outgoing=True)
        return _text(canonical, name)
    except WireError:
        raise
    except _MSGSPEC_ERRORS as exc:
        explain(message, cls, name, outgoing=True)
        raise WireError(f"{name}: cannot encode: {exc}") from None


def _read(payload: Any) -> bytes:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise WireError(f"payload must be bytes, bytearray or memoryview, got {type(payload).__name__}")
    try:
        size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
        if size > MAX_PAYLOAD:
            raise WireError(f"payload too large: {size} bytes > MAX_PAYLOAD {MAX_PAYLOAD}")
        return bytes(payload)
    except (ValueError, TypeError, BufferError) as exc:  # a released memoryview
        if isinstance(exc, WireError):
            raise
        raise WireError(f"payload cannot be read: {exc}") from None


_STRICT_ONLY = frozenset(_NAMES[owner] for owner, _ in FIELD_CHECKS)
"""Types with free-form fields always take the strict path (they are rare)."""


def _fast(data: bytes) -> Any:
    """The message in a canonical payload of a type without free-form fields, else None."""
    if not data.startswith(_PREFIX):
        return None
    try:
        message = _DECODER.decode(b"{" + data[len(_PREFIX) :])
    except (msgspec.MsgspecError, RecursionError, ValueError):
        return None
    name = _NAMES[type(message)]
    if name in _STRICT_ONLY or _text(message, name) != data:
        return None
    return message


def decode(payload: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """The message in `payload`, strictly validated; if `expected` (a message class) is given, the message
    must be of that type. Raises WireError, and nothing else, for any payload that breaks the contract."""
    if expected is not None and (not isinstance(expected, type) or expected not in _NAMES):
        raise WireError(f"expected must be a message type, got {show(expected)}")
    data = _read(payload)
    message = _fast(data)
    if message is None:
        message = _strict(data, expected)
    elif expected is not None and type(message) is not expected:
        raise WireError(f"expected a {_NAMES[expected]!r} message, got {_NAMES[type(message)]!r}")
    return message


def _reject_constant(token: str) -> Any:
    raise WireError(f"non-finite number {token} is not allowed")


def _parse_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise WireError(f"non-finite number {show(token)} is not allowed (out of float range)")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise WireError(f"duplicate key {show(key)} in JSON object")
        out[key] = value
    return out


def _parse(data: bytes) -> dict[str, Any]:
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
        raise WireError(f"message must be a JSON object, got {kind(obj)}")
    return obj


def _strict(data: bytes, expected: type | None) -> Any:
    obj = _parse(data)
    if "v" not in obj:
        raise WireError("message has no wire version field 'v'")
    version = obj.pop("v")
    if type(version) is not int or version not in READABLE_VERSIONS:
        readable = ", ".join(map(str, READABLE_VERSIONS))
        raise WireError(f"unsupported wire version {show(version)} (this side speaks {WIRE_VERSION}, reads {readable})")
    if "type" not in obj:
        raise WireError("message has no 'type' field")
    name = obj.pop("type")
    if not isinstance(name, str) or name not in MESSAGE_TYPES:
        raise WireError(f"unknown message type {show(name)}")
    for added, absent in ADDED_FIELDS.get(version, {}).get(name, {}).items():
        if added in obj:
            raise WireError(f"{name}.{added} is not a field of wire version {version}")
        obj[added] = absent
    cls = MESSAGE_TYPES[name]
    if expected is not None and expected is not cls:
        raise WireError(f"expected a {_NAMES[expected]!r} message, got {name!r}")
    explain(obj, cls, name, outgoing=False)
    try:
        message = msgspec.convert({"type": name, **obj}, cls)
    except _MSGSPEC_ERRORS as exc:  # pragma: no cover - explain has found every problem msgspec finds
        raise WireError(f"{name}: {exc}") from None
    return _with_field_checks(message, obj, name, outgoing=False)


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
