"""Reading a scenario file: a built-in one by name or a TOML file by path, checked as bounded, UTF-8, shallow TOML
before any of its settings are (world/scenario.py checks those)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

MAX_BYTES = 1_048_576
"""The largest scenario file read (bytes): the built-in ones are under 2 KiB, 1024 listed robots about 40 KiB."""
MAX_DEPTH = 8
"""The deepest nesting of tables and arrays in a scenario (a robots list of tables is 3)."""


class ScenarioError(ValueError):
    """A scenario that cannot be run, with a message a user can act on."""


def builtin_names() -> list[str]:
    return sorted(p.stem for p in resources.files("fallin.world.scenarios").iterdir() if p.name.endswith(".toml"))


def read(name_or_path: str) -> dict[str, Any]:
    """The parsed TOML of a built-in scenario (by name) or of a file (by path), before any validation: a caller
    may change its tables (`fallin sweep --set`) before `from_dict` checks them."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        try:
            with open(path, "rb") as stream:
                raw = stream.read(MAX_BYTES + 1)
        except OSError as exc:
            raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from None
    else:
        resource = resources.files("fallin.world.scenarios") / f"{name_or_path}.toml"
        if not resource.is_file():
            raise ScenarioError(
                f"unknown scenario {name_or_path!r}: built-in scenarios are {', '.join(builtin_names())}, "
                "or give the path of a .toml file"
            )
        raw = resource.read_bytes()
    return parse(raw, name_or_path)


def parse(raw: bytes, name: str = "<scenario>") -> dict[str, Any]:
    """The TOML document in `raw`, checked for its size, its encoding (UTF-8) and its depth (MAX_DEPTH)."""
    if len(raw) > MAX_BYTES:
        raise ScenarioError(f"scenario {name}: larger than {MAX_BYTES} bytes, no scenario is that big")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario {name}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {name}: malformed TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"scenario {name}: nested deeper than {MAX_DEPTH} tables and arrays") from None
    if _depth(data) > MAX_DEPTH:
        raise ScenarioError(f"scenario {name}: nested deeper than {MAX_DEPTH} tables and arrays")
    return data


def _depth(value: Any) -> int:
    """How deep tables and arrays nest in `value` (a scalar is 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            deepest = max(deepest, depth + 1)
            stack.extend((child, depth + 1) for child in children)
    return deepest
