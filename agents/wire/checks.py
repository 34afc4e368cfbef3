"""Checks of single values that word the contract's error messages ("cmd.linear: must be <= 100.0, got 100.5").

msgspec validates the messages; these functions say why a value fails, in the words the contract has always
used, and check the two free-form parts msgspec cannot type: an event's detail and the controller parameters.
`outgoing` is True for a Python value on its way to `encode` (tuples and any numbers.Real accepted), False for
a value decoded from JSON.
"""

from __future__ import annotations

import math
import numbers
import re
from typing import Any

from fallin.agents.wire.contract import MAX_DETAIL_DEPTH, WireError, kind, show


def check_text(value: str, path: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise WireError(f"{path}: must be valid Unicode (no lone surrogates), got {show(value)}") from None
    return value


def check_int(value: Any, path: str, lo: int | None, hi: int | None, outgoing: bool) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral if outgoing else int):
        raise WireError(f"{path}: must be an integer, got {kind(value)} {show(value)}")
    number = int(value)
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        raise WireError(f"{path}: must be in [{lo}, {hi}], got {show(number)}")
    return number


def check_float(value: Any, path: str, lo: float | None, hi: float | None, outgoing: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real if outgoing else int | float):
        raise WireError(f"{path}: must be a number, got {kind(value)} {show(value)}")
    try:
        number = float(value)
    except (OverflowError, ValueError, TypeError):
        raise WireError(f"{path}: must be a finite number, got {show(value)}") from None
    if not math.isfinite(number):
        raise WireError(f"{path}: must be finite, got {show(number)}")
    if lo is not None and number < lo:
        raise WireError(f"{path}: must be >= {lo!r}, got {number!r}")
    if hi is not None and number > hi:
        raise WireError(f"{path}: must be <= {hi!r}, got {number!r}")
    return number


def check_bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise WireError(f"{path}: must be a boolean, got {kind(value)} {show(value)}")
    return value


def check_str(
    value: Any,
    path: str,
    max_length: int | None = None,
    enum: tuple[str, ...] | None = None,
    pattern: str | None = None,
) -> str:
    if not isinstance(value, str):
        raise WireError(f"{path}: must be a string, got {kind(value)} {show(value)}")
    check_text(value, path)
    if enum is not None and value not in enum:
        raise WireError(f"{path}: must be one of {', '.join(enum)}; got {show(value)}")
    if max_length is not None and len(value) > max_length:
        raise WireError(f"{path}: must be at most {max_length} characters, got {len(value)}")
    if pattern is not None and not re.fullmatch(pattern.removeprefix("^").removesuffix("$"), value):
        raise WireError(f"{path}: must match {pattern.removeprefix('^').removesuffix('$')}, got {show(value)}")
    return value


def check_json(value: Any, path: str, outgoing: bool, depth: int = 0) -> Any:
    """A free-form JSON value (an event's detail): string keys, finite numbers, at most MAX_DETAIL_DEPTH deep.
    Returns it in its JSON form (tuples as lists)."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, str):
        return check_text(value, path)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise WireError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if isinstance(value, list) or (outgoing and isinstance(value, tuple)):
        if depth >= MAX_DETAIL_DEPTH:
            raise WireError(f"{path}: nested deeper than {MAX_DETAIL_DEPTH}")
        return [check_json(v, f"{path}[{i}]", outgoing, depth + 1) for i, v in enumerate(value)]
    if isinstance(value, dict):
        if depth >= MAX_DETAIL_DEPTH:
            raise WireError(f"{path}: nested deeper than {MAX_DETAIL_DEPTH}")
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise WireError(f"{path}: object keys must be strings, got {kind(key)} {show(key)}")
            check_text(key, path)
            out[key] = check_json(item, f"{path}.{key}", outgoing, depth + 1)
        return out
    raise WireError(f"{path}: not a JSON value: {type(value).__name__} {show(value)}")


def check_object(value: Any, path: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise WireError(f"{path}: must be an object, got {kind(value)} {show(value)}")
    return value


def check_detail(value: Any, path: str, outgoing: bool) -> dict[str, Any]:
    return check_json(check_object(value, path), path, outgoing)


def check_fields(value: Any, path: str, names: tuple[str, ...]) -> dict[str, Any]:
    """The JSON object `value` if it has exactly the fields `names`."""
    check_object(value, path)
    for name in names:
        if name not in value:
            raise WireError(f"{path}: missing field {name!r}")
    for name in value:
        if name not in names:
            raise WireError(f"{path}: unknown field {show(name)}")
    return value
